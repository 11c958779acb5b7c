"""The Python API of silo-uq, for notebooks and scripts::

    import silo_uq as su

    curves = su.read_curves(su.bundled_data_path())  # a file, or a DataFrame of its columns
    fit = su.calibrate(curves, seed=2018)
    fit.summary                                      # DataFrame: summary.csv
    su.propagate(fit)                                # DataFrame: qoi.csv
    su.plot_fit(fit, "mixture-4.3-250", ax=None)     # a matplotlib Figure

Every table in and out is a pandas DataFrame whose columns carry their unit
(``time_s``, ``mass_g``, ``flow_rate_g_s``; the names of SPEC §4 and §5).
Scenes (:class:`Scene`) and the model's own arrays are SI (m, kg, s).
Nothing here chooses a matplotlib backend: the plot functions draw on the
``ax`` given (else on a new figure of pyplot's current backend) and return
the Figure.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from silo_uq import model
from silo_uq.model import Scene
from silo_uq.uq.curves import CurveSet, bundled_data_path, curves_frame, load_curves, parse_curves
from silo_uq.uq.priors import PriorSet, load_priors

__all__ = ["Scene", "Fit", "bundled_data_path", "calibrate", "curves_frame", "load_priors", "measure_surge",
           "plot_curve", "plot_fit", "propagate", "read_curves", "simulate", "sobol"]


def read_curves(source, name: str = "<DataFrame>") -> CurveSet:
    """Curves from a tidy CSV file (SPEC §4) or a DataFrame with its columns
    (validated alike: a bad value raises ``DataError`` naming curve and row)."""
    if isinstance(source, pd.DataFrame):
        return parse_curves(source.to_csv(index=False), name)
    return load_curves(source)


def simulate(scene: Scene, params: dict, times) -> pd.DataFrame:
    """M(t), Q(t) and the levels of one parameter set at ``times`` [s]:
    columns time_s, mass_g, flow_rate_g_s, level_grains_cm, level_liquid_cm
    (those of ``silo-uq simulate``'s curve.csv); ``ValueError`` outside the
    model's domain."""
    times = np.asarray(times, dtype=float)
    result = model.simulate(scene, params, times)
    if not result.valid[0]:
        raise ValueError(f"parameters outside the model's domain: {result.reason[0]}")
    frame = pd.DataFrame({"time_s": times, "mass_g": 1e3 * result.mass[0], "flow_rate_g_s": 1e3 * result.flow_rate[0],
                          "level_grains_cm": 1e2 * result.level_grains[0],
                          "level_liquid_cm": 1e2 * result.level_liquid[0]})
    frame.attrs |= {"scene": scene, "t_surge_s": float(result.t_surge[0]), "t_empty_s": float(result.t_empty[0])}
    return frame


@dataclass
class Fit:
    """A calibration: the study it ran, emcee's result and the InferenceData
    (``idata``: what ``silo-uq calibrate`` writes as posterior.nc)."""

    study: object
    result: object
    idata: object

    @property
    def converged(self) -> bool:
        return bool(self.result.converged)

    @property
    def summary(self) -> pd.DataFrame:
        """summary.csv: mean, sd, 94% HDI, ESS and R-hat of every parameter (fixed ones with their value)."""
        from silo_uq.uq import posterior

        return posterior.summary(self.idata)

    def draws(self, n: int = 1000, seed: int = 0) -> pd.DataFrame:
        """``n`` posterior draws (seeded), one column per parameter (per-curve ones as ``t0[<curve>]``)."""
        from silo_uq.uq.propagation import draws_from

        return pd.DataFrame(draws_from(self.idata, "posterior", n, seed))


def calibrate(curves: CurveSet, priors: PriorSet | str | None = None, *, variant: str = "paper", seed: int = 2018,
              max_steps: int = 20000, min_ess: float = 1000.0, workers: int = 1, progress: bool = True) -> Fit:
    """Sample the posterior of ``curves`` (as ``silo-uq calibrate``, without
    files); ``priors`` a :class:`PriorSet` or a priors file (default: the
    bundled ``priors/paper.toml``); ``progress`` reports on stderr."""
    from silo_uq.uq import calibration, posterior
    from silo_uq.uq.study import Study

    priors = priors if isinstance(priors, PriorSet) else load_priors(priors)
    study = Study(curves, priors, variant=variant, seed=seed, workers=workers)
    post = calibration.Posterior(study.likelihood(), study.priors)
    from silo_uq.progress import mcmc_progress

    report, close = mcmc_progress(max_steps, min_ess) if progress else (None, lambda: None)
    try:
        result = calibration.calibrate(post, seed=seed, max_steps=max_steps, min_ess=min_ess, progress=report,
                                       workers=workers)
    finally:
        close()
    return Fit(study, result, posterior.inference_data(result, post, study))


def measure_surge(curves: CurveSet, priors: PriorSet | str | None = None, *, seed: int = 2018,
                  window: float | None = None, workers: int = 1) -> pd.DataFrame:
    """measured.csv (as ``silo-uq surge``, without files): each curve's
    t_open and, for mixtures, t_surge, q_before, q_after [g/s] (mean flow
    rates over ``window`` s, default 5, each side of the break) and
    flow_ratio, from the data alone, under the observation model of
    ``priors`` (a :class:`PriorSet` or a priors file)."""
    from silo_uq.uq import surge

    priors = priors if isinstance(priors, PriorSet) else load_priors(priors)
    return surge.measure_all(curves, priors, seed, window=window, workers=workers)[0]


def propagate(fit: Fit, scenes=None, draws: int = 1000) -> pd.DataFrame:
    """qoi.csv: posterior (and prior) intervals of every QoI of ``scenes``
    (default: the scenes of the fitted curves), with a ``unit`` column (SPEC
    §3: s, kg/s, or "" for the ratio); a per-curve φ is drawn for a new fill."""
    from silo_uq.uq import propagation

    study = fit.study
    post = propagation.with_new_fill(propagation.draws_from(fit.idata, "posterior", draws, study.seed),
                                     study.priors, study.seed + 2)
    prior = propagation.with_new_fill(propagation.draws_from(fit.idata, "prior", draws, study.seed + 1),
                                      study.priors, study.seed + 3)
    scenes = study.report_scenes if scenes is None else [study.with_variant(s) for s in scenes]
    table = propagation.qoi_table(list(scenes), post, prior)
    table.insert(table.columns.get_loc("qoi") + 1, "unit", table.qoi.map(model.QOI_UNITS))
    return table


def sobol(scenes, priors: PriorSet | str | None = None, qoi: str = "t_surge", *, seed: int = 2018, n: int = 1024,
          n_max: int = 2**16, tol: float = 0.02, workers: int = 1) -> pd.DataFrame:
    """sobol.csv for ``qoi`` in each of ``scenes``: S1, ST and their 95%
    confidence half-widths of every active parameter, N doubled from ``n``
    until every total index is known to ``tol``."""
    from silo_uq.uq import sensitivity

    priors = priors if isinstance(priors, PriorSet) else load_priors(priors)
    results = sensitivity.run_many(priors.for_new_fill(), [(s, qoi) for s in scenes], seed=seed,
                                   workers=workers, n_start=n, n_max=n_max, tol=tol)
    return sensitivity.indices_table(results)


def plot_curve(frame: pd.DataFrame, column: str = "mass_g", ax=None):
    """One column of :func:`simulate`'s frame against t, the surge marked; the Figure."""
    from silo_uq.reports.curves import draw_curve

    return draw_curve(_axes(ax), frame, column).figure


def plot_fit(fit: Fit, curve: str, ax=None, draws: int = 200):
    """One calibrated curve as the gauge read it, with the posterior median
    and 95% band of the model (its own t0, φ and tare); the Figure."""
    from silo_uq.reports.calibration import draw_fit, fit_panels
    from silo_uq.uq.propagation import draws_from

    curves = {c.id: c for c in fit.study.likelihood().curves}
    if curve not in curves:
        raise KeyError(f"no calibrated curve {curve!r}; the fit has {', '.join(curves)}")
    panel, = fit_panels([curves[curve]], draws_from(fit.idata, "posterior", draws, seed=0))
    ax = draw_fit(_axes(ax), *panel)
    ax.set(xlabel="time t [s]", ylabel="mass in silo M [g]")
    ax.legend(fontsize=8)
    return ax.figure


def _axes(ax):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=(6.4, 4.0), layout="constrained")[1]
