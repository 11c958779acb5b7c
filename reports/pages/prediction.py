"""prediction.html: the QoIs at scenes nobody measured, from a :class:`~silo_uq.workflow.Prediction`."""
from __future__ import annotations

from silo_uq.uq.domain_edge import describe, domain_edges

from ..figures import FigureJob
from ..page import page, synthetic_banner
from ..prediction import prediction_figure
from ..verdict import domain_edge

#: How the page says what each method is.
METHOD_WORDS = {
    "model": "the preferred variant's posterior alone",
    "stacked": "the variants' posteriors mixed by their LOO stacking weights",
    "discrepancy": ("the preferred variant's prediction corrected by a discrepancy learned from the measured "
                    "scenes, whose uncertainty grows away from them"),
}


#: From this probability of no discrepancy on, an extrapolated QoI's intervals are (nearly) the model's alone.
NO_DISCREPANCY = 0.5


def figure_jobs(prediction) -> list[FigureJob]:
    """The predictions across D/d with the measured values beside them (the paper's Fig. 4a form)."""
    study = prediction.comparison.study
    return [FigureJob("Predicted t_surge and flow ratios against D/d, with the measured values beside them",
                      "prediction.png", prediction_figure,
                      (prediction.table, prediction.comparison.measured, study.curves.synthetic), headline=True)]


def verdict(prediction) -> list:
    """The page's opening lines: the method, where it extrapolates, and the posteriors behind it that lie against
    the edge of the model's domain."""
    table = prediction.table
    lines = [(None, f"Method: {prediction.method}, {METHOD_WORDS[prediction.method]} (from {table.source.iloc[0]}).")]
    outside = table[table.extrapolates.fillna(False).astype(bool)]
    scenes = sorted({f"D={r.aperture_mm:g} mm, d={r.grain_um:g} µm" for r in outside.itertuples()})
    if scenes:
        lines.append((False, f"{len(scenes)} scene(s) lie outside the D/d range of the measured curves: "
                             f"{'; '.join(scenes)}. Their intervals extrapolate"
                             + (" the discrepancy where one was found, and are wider for it."
                                if prediction.method == "discrepancy"
                                else "; the model's physics alone stands behind them.")))
        p_none = outside.p_no_discrepancy.astype(float)
        for qoi, p in p_none[p_none >= NO_DISCREPANCY].groupby(outside.qoi, sort=False):
            lines.append((False, f"{qoi}: the measured scenes show no discrepancy (probability of none "
                                 f"{p.min():.2f}), so beyond their D/d its "
                                 "intervals are the model's own; no measurement tests the model there, and a "
                                 "discrepancy that begins outside the measured range is not in them."))
    for variant in prediction.variants:
        edges = domain_edges(prediction.comparison.posteriors[variant], prediction.comparison.study.curves)
        lines += domain_edge(variant, describe(edges))
    notes = sorted(set(table.note.dropna()) - {""})
    lines += [(None, f"{', '.join(sorted(set(table.qoi[table.note == n])))}: {n}.") for n in notes]
    return lines


def build(prediction, drawn) -> str:
    """The page, given the figures ``drawn``."""
    from silo_uq import __version__

    comparison = prediction.comparison
    study = comparison.study
    facts = synthetic_banner(study.curves) + [
        f"silo-uq {__version__} predict; from the comparison of {', '.join(comparison.table.variant)} on "
        f"{study.curves.path} ({len(study.curves)} curves); {len(prediction.scenes)} scenes; "
        f"{prediction.seconds:.1f} s",
        "every interval is the 95% one; flow_ratio_window is the ratio of the mean flow rates over the windows "
        "either side of the break (what `silo-uq surge` measures), flow_ratio the instantaneous one",
    ]
    return page("silo-uq: predictions at scenes nobody measured", facts, [], [(d.caption, d.file) for d in drawn],
                [("Predictions (prediction.csv)", prediction.table)], verdict=verdict(prediction))
