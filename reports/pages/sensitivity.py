"""sensitivity.html: the Sobol indices of a :class:`~silo_uq.workflow.Sensitivity`."""
from __future__ import annotations

from .. import sensitivity as plots
from ..page import SETUP_CAPTION, page, priors_fact, setup_table


def figure_jobs(sensitivity):
    """The figures of the page (:func:`silo_uq.reports.sensitivity.figure_jobs`)."""
    return plots.figure_jobs(sensitivity.indices, sensitivity.time_indices)


def build(sensitivity, drawn) -> str:
    """The page, given the figures ``drawn``."""
    from silo_uq import __version__

    study, options, runs = sensitivity.study, sensitivity.options, sensitivity.runs
    done = runs[runs.evaluations > 0]
    n_range = f"{done.n_base.min()}-{done.n_base.max()}" if len(done) else "0 (no scene could be analysed)"
    facts = [
        f"silo-uq {__version__} sobol; variant {study.variant}; seed {study.seed}",
        priors_fact(study.priors_in_use()),
        f"tolerance: widest 95% half-width of any total index <= {options.tol}; N from {options.n}, cap "
        f"{options.n_max}; N reached {n_range}; {int(runs.evaluations.sum()):,} model evaluations for the QoIs",
        f"time: {sensitivity.qoi_seconds:.1f} s for the QoIs, {sensitivity.seconds:.1f} s in all (before the report)",
        "parameters whose range depends on the scene (beta: a > 0; k: D - k d > 0) are conditioned on the "
        "scene's domain; p_domain in the runs table is its prior probability",
    ]
    scenes = list(dict.fromkeys(scene for scene, _ in sensitivity.tasks))
    return page("silo-uq sensitivity report", facts, sensitivity.sentences, [(d.caption, d.file) for d in drawn],
                [("Runs: active parameters, N reached, evaluations", runs), (SETUP_CAPTION, setup_table(scenes))])
