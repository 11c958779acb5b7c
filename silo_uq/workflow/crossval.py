"""The cross-validation of a comparison: how well each variant, calibrated
without some scenes, predicts their curves (``silo_uq.uq.crossval``;
docs/guide/variants.md), the refits run on the executor."""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from silo_uq.uq import crossval

from .calibration import SamplerOptions, prepare_posterior

#: Folds of scenes refitted when PSIS-LOO by curve is unreliable (0: never refit; at least the scenes: leave one
#: scene out).
FOLDS = 5
#: The bulk ESS a refit must reach: its draws only feed an average of held-out densities (``crossval.HELDOUT_DRAWS``).
FOLD_ESS = 200.0
#: A refit's chain must be this many autocorrelation times long (the full chain's 20): it starts from the
#: full-data posterior, close to its own, so little burn-in has to be found.
FOLD_TAU_MULTIPLE = 10.0
#: elpd_by_curve.csv's columns.
BY_CURVE_COLUMNS = ["variant", "curve", "fold", "elpd", "pareto_k", "estimate", "refit_converged"]
REFIT_COLUMNS = ["variant", "fold", "held_out", "steps", "converged", "seconds", "failure"]


@dataclass(frozen=True)
class CrossValidation:
    """Each variant's expected log predictive density of whole curves.

    Attributes
    ----------
    estimate : str
        How it was estimated: ``crossval.PSIS_BY_CURVE``, or ``"K-fold by scene"`` / ``"leave-one-scene-out"``.
    elpd : dict
        variant → ``arviz.ELPDData`` (one entry per curve and measured row), for ``arviz.compare``.
    by_curve : DataFrame
        elpd_by_curve.csv: per variant and curve, its fold (0 without refits), elpd, the Pareto k of its
        estimate and whether its fold's refit converged.
    refits : DataFrame
        Per variant and fold: the curves held out, steps, converged, seconds, and why the refit failed (empty
        where it ran; a failed fold's curves keep their PSIS-LOO estimate).
    seconds : float
        Wall time [s].
    """

    estimate: str
    elpd: dict
    by_curve: pd.DataFrame
    refits: pd.DataFrame
    seconds: float = 0.0

    def summary(self, variant: str) -> dict:
        """compare.csv's columns after ArviZ's for one variant: the estimate, its refits and how many converged."""
        rows = self.refits[self.refits.variant == variant] if len(self.refits) else self.refits
        return {"estimate": self.estimate, "refits": len(rows),
                "refits_converged": int(rows.converged.sum()) if len(rows) else 0}


def _refit(task):
    """One fold: the variant calibrated without the fold's curves, started from the full-data posterior's
    draws (``full``: parameter → physical values); ``crossval.HELDOUT_DRAWS`` draws of it (physical units)."""
    from silo_uq.uq.propagation import thinned_draws
    from silo_uq.uq.sampler import calibrate

    study, options, seed, full = task
    started = time.perf_counter()
    try:
        posterior = prepare_posterior(study)
        initial = posterior.priors.to_unconstrained(np.column_stack([full[n] for n in posterior.names]))
        result = calibrate(posterior, seed=seed, walkers=study.sampler.get("walkers"), max_steps=options.max_steps,
                           min_ess=options.min_ess, tau_multiple=FOLD_TAU_MULTIPLE, workers=study.workers,
                           initial=initial)
    except ValueError as exc:  # too few of the draws inside this posterior, or the training curves cannot be calibrated
        return None, False, 0, time.perf_counter() - started, str(exc)
    draws = thinned_draws(result.samples, posterior.names, posterior.priors.fixed, crossval.HELDOUT_DRAWS, seed)
    return draws, result.converged, result.steps, time.perf_counter() - started, ""


def run_cross_validation(study, calibrations: dict, options: SamplerOptions, folds: int = FOLDS, *, executor=None,
                         progress: bool = True) -> CrossValidation:
    """PSIS-LOO by curve of each variant, and where any curve's Pareto k
    exceeds ``crossval.GOOD_K``, K-fold cross-validation by scene instead,
    for every variant alike (one estimate for the whole table).

    Parameters
    ----------
    study : Study
        The comparison's study.
    calibrations : dict
        variant → its :class:`~silo_uq.workflow.Calibration` on every curve.
    options : SamplerOptions
        The comparison's; a refit stops at the same ``max_steps``, at ``min(min_ess, FOLD_ESS)`` and at
        :data:`FOLD_TAU_MULTIPLE` autocorrelation times.
    folds : int
        Folds of scenes (0: keep PSIS-LOO by curve, however unreliable).
    executor : optional
        Where the refits run, all variants' folds side by side (``uq.executor``).
    progress : bool
        Report the refits on stderr.
    """
    from silo_uq.progress import count_progress
    from silo_uq.uq.executor import run_tasks
    from silo_uq.uq.propagation import draws_from

    started = time.perf_counter()
    psis = {v: crossval.psis_by_curve(c.idata) for v, c in calibrations.items()}
    curves = next(iter(calibrations.values())).curves
    ids = [c.id for c in curves]
    scenes = len(set(c.scene for c in curves))
    reliable = all(float(np.max(e["pareto_k"].sel(curve=ids).values)) <= crossval.GOOD_K for e in psis.values())
    if reliable or folds < 1 or scenes < 2:
        rows = [{"variant": v, "curve": c, "fold": 0, "elpd": float(e["loo_i"].sel(curve=c)),
                 "pareto_k": float(e["pareto_k"].sel(curve=c)), "estimate": crossval.PSIS_BY_CURVE,
                 "refit_converged": np.nan} for v, e in psis.items() for c in ids]
        return CrossValidation(crossval.PSIS_BY_CURVE, psis, pd.DataFrame(rows, columns=BY_CURVE_COLUMNS),
                               pd.DataFrame(columns=REFIT_COLUMNS),
                               time.perf_counter() - started)
    held_out = crossval.scene_folds(curves, folds)
    estimate = crossval.kfold_name(len(held_out), scenes)
    refit_options = SamplerOptions(options.max_steps, min(options.min_ess, FOLD_ESS))
    executor_workers = getattr(executor, "workers", 1) if executor is not None else 1
    tasks, full = [], {}
    for variant, calibration in calibrations.items():
        full[variant] = draws_from(calibration.idata, "posterior", crossval.FULL_DRAWS, study.seed)
        for f, out in enumerate(held_out):
            keep = tuple(np.delete(np.array(calibration.curves, dtype=object), out))
            train = calibration.study.replace(curves=dataclasses.replace(calibration.study.curves, curves=keep),
                                              workers=1 if executor_workers > 1 else calibration.study.workers)
            tasks.append((train, refit_options, study.seed + 1009 * (f + 1), full[variant]))
    with count_progress(len(tasks), f"cross-validation ({estimate})", "refit", progress) as step:
        done = run_tasks(_refit, tasks, executor=executor, progress=step)
    elpd, by_curve, refits = {}, [], []
    for v_index, (variant, calibration) in enumerate(calibrations.items()):
        heldout, summary = {}, crossval.full_posterior(calibration.posterior, full[variant])
        for f, out in enumerate(held_out):
            draws, converged, steps, seconds, why = done[v_index * len(held_out) + f]
            refits.append({"variant": variant, "fold": f + 1, "held_out": " ".join(ids[i] for i in out),
                           "steps": steps, "converged": converged, "seconds": round(seconds, 1), "failure": why})
            for i in out:
                value = (crossval.heldout_log_density(calibration.posterior, summary, draws, i, study.seed + i)
                         if draws is not None else (float(psis[variant]["loo_i"].sel(curve=ids[i])), np.inf))
                heldout[ids[i]] = value
                by_curve.append({"variant": variant, "curve": ids[i], "fold": f + 1, "elpd": value[0],
                                 "pareto_k": value[1], "estimate": estimate, "refit_converged": converged})
        unconverged = not all(r["converged"] for r in refits if r["variant"] == variant)
        elpd[variant] = crossval.kfold_elpd(psis[variant], heldout, draws=crossval.HELDOUT_DRAWS,
                                            unreliable=unconverged)
    return CrossValidation(estimate, elpd, pd.DataFrame(by_curve, columns=BY_CURVE_COLUMNS),
                           pd.DataFrame(refits, columns=REFIT_COLUMNS),
                           time.perf_counter() - started)
