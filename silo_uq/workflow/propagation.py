"""The propagation stage: posterior (and prior) draws pushed through the
model on every scene to report: qoi.csv, claims.csv, coverage.csv,
qoi_fills.csv and the band figures."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from silo_uq.uq.study import Study, StudyError

#: Offsets of the seeds of the draws from the study's seed: posterior, prior, and a new fill's φ for each.
_SEEDS = {"posterior": 0, "prior": 1, "posterior_fill": 2, "prior_fill": 3}


@dataclass(frozen=True)
class PropagationOptions:
    """How many draws are propagated.

    Parameters
    ----------
    draws : int
        Posterior (and prior) draws behind the QoIs and the coverage, at least 10.
    band_draws : int
        Of those, the draws behind the curve bands, at least 10.
    """

    draws: int = 1000
    band_draws: int = 400

    def __post_init__(self):
        if self.draws < 10 or self.band_draws < 10:
            raise StudyError("--draws and --band-draws must be at least 10")


@dataclass(frozen=True)
class Propagation:
    """What :func:`run_propagation` computed.

    Attributes
    ----------
    study : Study
    qoi : DataFrame
        qoi.csv: each QoI of each scene with its unit, posterior mean, sd and
        2.5/50/97.5% quantiles, and the prior's 2.5/97.5%.
    claims : DataFrame
        claims.csv: the paper's claims, prior and posterior probability.
    coverage : DataFrame
        coverage.csv: share of each curve's points inside its 50/90/95%
        posterior-predictive bands.
    fills : DataFrame
        qoi_fills.csv: each calibrated fill's QoIs at its own φ and a new fill's (empty without a φ per fill).
    bands : dict
        kind → [(title, bands, data)]: the credible bands of every scene, for the figures.
    seconds : float
        Wall time [s].

    Examples
    --------
    >>> prediction = su.propagate(fit, scenes="mixture:8:300")  # doctest: +SKIP
    >>> prediction.qoi[["qoi", "unit", "q2.5", "q50", "q97.5"]]  # doctest: +SKIP
    >>> prediction.write("out/propagate")  # qoi.csv, claims.csv, coverage.csv, band figures  # doctest: +SKIP
    """

    study: Study
    qoi: pd.DataFrame
    claims: pd.DataFrame
    coverage: pd.DataFrame
    fills: pd.DataFrame
    bands: dict
    seconds: float

    def write(self, out, executor=None) -> list:
        """The tables and band figures into the folder ``out``; the figures drawn."""
        from silo_uq.files import write_csv
        from silo_uq.reports.figures import draw_figures
        from silo_uq.reports.pages import propagation as page

        out = Path(out)
        write_csv(out / "qoi.csv", self.qoi)
        write_csv(out / "claims.csv", self.claims)
        write_csv(out / "coverage.csv", self.coverage)
        if not self.fills.empty:
            write_csv(out / "qoi_fills.csv", self.fills)
        return draw_figures(page.figure_jobs(self), out, self.study.workers, executor)


def check_evaluable(study: Study, idata) -> None:
    """Every scene to report needs only parameters the posterior holds (``StudyError`` naming the first that does not)."""
    import json

    held = set(idata.posterior.data_vars) | set(json.loads(idata.attrs["fixed_parameters"]))
    for scene in study.report_scenes:
        lacking = [n for n in scene.parameters if n not in held]
        if lacking:
            raise StudyError(f"{scene.label()} needs {', '.join(lacking)}, which the posterior does not hold "
                             f"(its curves are {', '.join(sorted({c.scene.kind for c in study.curves}))}); "
                             "choose other scenes (--scenes)")


def run_propagation(study: Study, idata, options: PropagationOptions = PropagationOptions()) -> Propagation:
    """Push the posterior of ``idata`` (and its prior) through the model on the
    study's scenes to report.

    Parameters
    ----------
    study : Study
        The calibrated study (its seed seeds the draws; its ``scenes`` the scenes reported).
    idata : arviz.InferenceData
        The calibration's posterior (``Calibration.idata``, or posterior.nc read back).
    options : PropagationOptions

    Returns
    -------
    Propagation
    """
    from silo_uq import paper
    from silo_uq.uq import propagation
    from silo_uq.uq.curves import setup_difference
    from silo_uq.uq.posterior import calibrated_curves
    from silo_uq.uq import noise as noise_models

    check_evaluable(study, idata)
    started = time.perf_counter()
    seed = study.seed
    post = propagation.with_new_fill(propagation.draws_from(idata, "posterior", options.draws, seed + _SEEDS["posterior"]),
                                     study.priors, seed + _SEEDS["posterior_fill"])  # scenes: a new fill's φ
    prior = propagation.with_new_fill(propagation.draws_from(idata, "prior", options.draws, seed + _SEEDS["prior"]),
                                      study.priors, seed + _SEEDS["prior_fill"])
    curves = calibrated_curves(idata, study)
    scenes = list(study.report_scenes)
    qoi = propagation.qoi_table(scenes, post, prior)
    observation = noise_models.get(study.noise)
    coverage = propagation.predictive_coverage(curves, post, seed=seed, observation=observation)
    band_params = {k: v[: options.band_draws] for k, v in post.items()}
    data_by_scene = {c.scene: propagation.model_frame(c, post) for c in curves}
    bands = {}
    for scene in scenes:
        scene_bands = propagation.curve_bands(scene, band_params, seed=seed, observation=observation)
        if scene_bands is not None:
            other = setup_difference(scene.kind, propagation.setup_columns(scene))
            title = scene.label().split(" ", 1)[1] + (f"\n{other}" if other else "")
            bands.setdefault(scene.kind, []).append((title, scene_bands, data_by_scene.get(scene)))
    return Propagation(study, qoi, paper.claims_table(post, prior, study.variant), coverage,
                       propagation.fill_table(curves, post), bands, time.perf_counter() - started)
