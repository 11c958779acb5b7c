"""compare.html: which variant of the mixture physics the data prefer, from a
:class:`~silo_uq.workflow.Comparison`."""
from __future__ import annotations

from .. import verdict
from ..compare import ratio_figure
from ..figures import FigureJob
from ..page import page, synthetic_banner


def figure_jobs(comparison) -> list[FigureJob]:
    """The measured flow ratio against D/d with each variant's prediction (a study's headline)."""
    return [FigureJob("Measured flow ratio against D/d, with each variant's prediction (the paper's Fig. 4a)",
                      "compare.png", ratio_figure,
                      (comparison.adequacy, comparison.measured, comparison.study.curves.synthetic), headline=True)]


def build(comparison, drawn) -> str:
    """The page, given the figures ``drawn``."""
    from silo_uq import __version__
    from silo_uq.uq import compare

    study, runs = comparison.study, comparison.runs
    facts = synthetic_banner(study.curves) + [
        f"silo-uq {__version__} compare; data: {study.curves.path} ({len(study.curves)} curves); variants "
        f"{', '.join(runs.variant)}; noise {study.noise}; this run's wall time {comparison.seconds:.0f} s",
        "each chain's sampling time over every run: " + "; ".join(
            f"{r.variant}: {r.steps:,} steps, {'converged' if r.converged else 'NOT converged'}, {r.seconds:.0f} s"
            + (f" (resumed at step {r.resumed_from:,})" if r.resumed_from else "") for r in runs.itertuples()),
        _crossval_fact(comparison.crossval),
        f"verdict per curve: misfit when |z| > {compare.Z_MISFIT:g} for t_surge or the flow ratio (z: difference of "
        f"the medians over the combined spread of both 95% intervals), or when fewer than "
        f"{compare.MISFIT_COVERAGE:.0%} of its points lie inside their 95% posterior-predictive band; the flow "
        "ratios are the mean flow rates 5 s either side of the break, measured and predicted alike",
    ]
    return page(
        "silo-uq: which physics the data prefer", facts, [], [(d.caption, d.file) for d in drawn],
        [(f"How well each variant predicts a curve it has not seen (elpd_loo: {comparison.crossval.estimate}; "
          "arviz.compare, stacking weights): higher is better", comparison.table),
         ("Each curve's elpd under each variant (elpd_by_curve.csv)", comparison.crossval.by_curve),
         ("Adequacy: each curve's measured surge against each variant's prediction",
          comparison.adequacy[compare.ADEQUACY_COLUMNS],
          "not defined for this curve (no surge in a dry or water curve, or no measurement)")],
        verdict=verdict.comparison(comparison.table, comparison.adequacy, runs, by_curve=comparison.crossval.by_curve))


def _crossval_fact(cv) -> str:
    """What was run to estimate the elpd: the estimate, and its refits with their time."""
    if not len(cv.refits):
        return f"elpd of each curve: {cv.estimate} (no refit)"
    converged = int(cv.refits.converged.sum())
    failed = cv.refits[cv.refits.failure != ""]
    failures = (f"; {len(failed)} failed, their curves kept at PSIS-LOO: "
                + "; ".join(f"{r.variant} without {r.held_out}: {r.failure}" for r in failed.itertuples())
                if len(failed) else "")
    return (f"elpd of each curve: {cv.estimate}, {len(cv.refits)} refits ({converged} converged; median "
            f"{cv.refits.steps.median():,.0f} steps{failures}), {cv.seconds:.0f} s")

