"""The figure of ``silo-uq surge``: each mixture curve with its fit and the
surge's 95% interval, and the measured flow ratio against D/d."""
from __future__ import annotations

import numpy as np

from .figures import ratio_axis


def surge_figure(curves, rows, fits, synthetic: bool = False, ax=None):
    """Each mixture curve of ``curves`` with the fit at the posterior median
    (``fits``: curve id → (t [s], M [g]) or None) and the 95% interval of
    its surge, and below them the measured flow ratio against D/d (the
    paper's Fig. 4a); ``rows``: measured.csv.  ``ax``: one axes per mixture
    curve and one for the ratio, in that order.  The Figure; None without
    mixture curves."""
    mixtures = [c for c in curves if c.scene.kind == "mixture" and c.mass is not None]
    if not mixtures:
        return None
    cols = min(4, len(mixtures))
    panel_rows = int(np.ceil(len(mixtures) / cols)) + 1
    if ax is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(3.2 * cols, 2.5 * panel_rows + 0.6))
        grid = fig.add_gridspec(panel_rows, cols)
        axes = [fig.add_subplot(grid[i // cols, i % cols]) for i in range(len(mixtures))]
        axes.append(fig.add_subplot(grid[-1, :]))
    else:
        axes = list(np.asarray(ax, dtype=object).reshape(-1))
        if len(axes) != len(mixtures) + 1:
            raise ValueError(f"this plot draws on {len(mixtures) + 1} axes (one per mixture curve and the ratio); "
                             f"ax has {len(axes)}")
        fig = axes[0].figure
    value = rows.set_index(["curve", "qoi"])
    for i, (c, panel) in enumerate(zip(mixtures, axes)):
        panel.plot(c.time, 1e3 * c.mass, ".", ms=2.5, color="0.3", label="data")
        if fits.get(c.id) is not None:
            panel.plot(*fits[c.id], color="C0", lw=1, label="fit at the median")
        if (c.id, "t_surge") in value.index:
            t_open = value.loc[(c.id, "t_open"), "q50"]
            lo, hi = value.loc[(c.id, "t_surge"), ["q2.5", "q97.5"]]
            panel.axvspan(t_open + lo, t_open + hi, color="C3", alpha=0.3, lw=0, label="t_surge, 95%")
        panel.set_title(c.id, fontsize=8)
        panel.tick_params(labelsize=7)
        if i == 0:
            panel.legend(fontsize=6)
            panel.set_ylabel("M [g]", fontsize=8)
        if i // cols == panel_rows - 2:
            panel.set_xlabel("data time [s]", fontsize=8)
    panel = axes[-1]
    ratios = rows[rows.qoi == "flow_ratio_window"].dropna(subset=["q50"])
    if len(ratios):
        x = ratios.aperture_mm / (ratios.grain_um * 1e-3)
        panel.errorbar(x, ratios.q50, yerr=[ratios.q50 - ratios["q2.5"], ratios["q97.5"] - ratios.q50], fmt="o",
                       ms=4, capsize=2, label="measured (median, 95%)")
        panel.axhline(1, color="0.6", lw=0.8)
        panel.set_ylim(0, max(4.5, 1.3 * ratios.q50.max()))  # a ratio of two uncertain rates can have a long tail
        ratio_axis(panel, x)
        panel.set_ylabel("Q_l / Q_m (measured)")
        panel.legend(fontsize=7)
    if ax is None:
        fig.suptitle("Surge measured from the data alone" + (" (SYNTHETIC data)" if synthetic else ""), fontsize=10)
        fig.tight_layout()
    return fig
