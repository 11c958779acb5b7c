"""Figures a person wants to look at: D/d axes with their ratios written
out, no empty columns beside one or two panels, titles clear of the panels,
headings in words, one unit convention for a ratio."""
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from silo_uq.reports import calibration, figures  # noqa: E402
from silo_uq.reports.pages import propagation as propagation_page  # noqa: E402


def test_a_d_over_d_axis_writes_the_ratios_of_the_data():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    values = np.array([4.3e-3 / 250e-6, 4.3e-3 / 100e-6, 6.3e-3 / 100e-6])
    ax.plot(values, [1, 2, 3], "o")
    figures.ratio_axis(ax, values)
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    assert labels == ["17", "43", "63"] and not any("10^" in t or "times" in t for t in labels)
    plt.close(fig)


@pytest.mark.parametrize("n, cols", [(1, 1), (2, 2), (3, 3), (6, 4)])
def test_a_grid_has_no_empty_columns_beside_few_panels(n, cols):
    t = np.linspace(0, 10, 5)
    panels = [(f"c{i}", t, np.linspace(1, 0, 5), t, np.linspace(1, 0, 5), np.linspace(0.9, 0, 5),
               np.linspace(1.1, 0, 5)) for i in range(n)]
    fig = calibration.fit_plot("water", panels)
    visible = [a for a in fig.axes if a.get_visible()]
    assert len(visible) == n and len({round(a.get_position().x0, 3) for a in visible}) == cols
    fig.canvas.draw()
    title = fig._suptitle.get_window_extent()  # noqa: SLF001
    for ax in visible:  # the figure's title clear of every panel's title
        assert not title.overlaps(ax.title.get_window_extent())
    matplotlib.pyplot.close(fig)


def test_band_headings_are_words():
    scene_bands = {"probabilities": (0.025, 0.05, 0.25, 0.5, 0.75, 0.95, 0.975), "t": np.linspace(0, 1, 3),
             "mass": np.zeros((7, 3)), "flow_rate": np.zeros((7, 3)), "level": np.linspace(0, 1, 3),
             "flow_at_level": np.zeros((7, 3))}

    class Result:
        qoi = pd.DataFrame({"qoi": []})
        bands = {"mixture": [("D=4.3 mm", scene_bands, None)]}

    captions = [job.caption for job in propagation_page.figure_jobs(Result())]
    assert captions[-1] == "Flow rate against the grain level, Q(h_s): posterior bands, mixture scenes"
    assert not any(code in c for c in captions for code in ("flow_at_level", "flow_rate", "Bands of"))


def test_a_ratio_has_one_unit_everywhere():
    from silo_uq import model
    from silo_uq.uq import surge

    assert surge.UNITS["flow_ratio_window"] == model.QOI_UNITS["flow_ratio"] == ""


def _overlapping_text(fig):
    """Pairs of the figure's title and another title or tick label whose boxes overlap, and
    texts that run past the figure's edges."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    frame = fig.bbox
    texts = [t for t in [fig._suptitle] if t is not None and t.get_text()]
    for ax in fig.axes:
        if ax.get_visible():
            texts += [t for t in (ax.title, ax._left_title, ax._right_title) if t.get_text()]
            low, high = sorted(ax.get_ylim())
            texts += [t for t in ax.get_yticklabels() if t.get_text() and low <= t.get_position()[1] <= high]
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts]
    clipped = [text for text, box in boxes if box.x0 < frame.x0 - 1 or box.x1 > frame.x1 + 1 or box.y1 > frame.y1 + 1]
    overlaps = [(a, b) for i, (a, p) in enumerate(boxes) for b, q in boxes[i + 1:] if p.overlaps(q)]
    return overlaps, clipped


def test_a_long_heatmap_title_wraps_and_overlaps_nothing():
    from silo_uq.reports import sensitivity

    rows = [{"kind": "mixture", "aperture_mm": D, "grain_um": d, "qoi": "flow_ratio", "parameter": "phi", "ST": 0.9,
             "S1": 0.9} for D in (4.3, 6.3) for d in (100.0, 690.0)]
    fig = sensitivity.heatmap(pd.DataFrame(rows), "mixture", "flow_ratio",
                              setup="silo 80 mm, liquid 40 cm, grains 30 cm, rho_s 2500 kg/m3, eta 1.2 mPa s")
    assert _overlapping_text(fig) == ([], [])
    assert "\n" in fig._suptitle.get_text()  # wrapped onto two lines rather than clipped


def test_the_fit_figures_titles_clear_their_panels():
    t = np.linspace(0, 100, 30)
    m = 1.0 - 0.009 * t  # kg
    panels = [(f"curve {i}", t, m, t, m, m - 0.005, m + 0.005) for i in range(3)]
    fig = calibration.fit_plot("mixture", panels)
    overlaps, clipped = _overlapping_text(fig)
    assert overlaps == [] and clipped == []
