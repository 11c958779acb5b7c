"""The Python API of silo-uq, for notebooks and scripts::

    import silo_uq as su

    curves = su.read_curves(su.bundled_data_path())  # a file, or a DataFrame of its columns
    fit = su.calibrate(curves, seed=2018)            # a workflow.Calibration
    fit.summary                                      # DataFrame: summary.csv
    su.propagate(fit).qoi                            # DataFrame: qoi.csv
    su.plot_fit(fit, "mixture-D4.3-d250", ax=None)   # a matplotlib Figure
    fit.write("out")                                 # the files of `silo-uq calibrate --out out`

Each function runs the same stage as its command (:mod:`silo_uq.workflow`)
and returns its result object, whose ``write(out)`` writes the command's
files: for the same data, priors and seed they are the same bytes.  Every
table in and out is a pandas DataFrame whose columns carry their unit
(``time_s``, ``mass_g``, ``flow_rate_g_s``).  Scenes (:class:`Scene`) and
the model's own arrays are SI (m, kg, s).  Nothing here chooses a
matplotlib backend: the plot functions draw on the ``ax`` given (else on a
new figure of pyplot's current backend) and return the Figure.

Inputs are checked as the command line checks them: a misspelled
parameter, a string where a Scene is expected (or ``"mixture:4.3:250"``,
accepted on purpose), a DataFrame where curves are expected (read through
:func:`read_curves`) each raise one ``ValueError`` that names the problem.
"""
from __future__ import annotations

import difflib
from pathlib import Path

import numpy as np
import pandas as pd

from silo_uq import model
from silo_uq.model import Scene
from silo_uq.uq.curves import CurveSet, bundled_data_path, curves_frame, load_curves, parse_curves
from silo_uq.uq.measured import MeasuredQois, read_measured
from silo_uq.uq.priors import PriorSet, load_priors
from silo_uq.uq.study import Study, parse_scenes

from . import workflow
from .common import check_folds
from .workflow import (Calibration, Comparison, Prediction, Propagation, SamplerOptions, Sensitivity, StudyResult,
                       SurgeMeasurement)

__all__ = ["Calibration", "Comparison", "Prediction", "Propagation", "Scene", "Sensitivity", "StudyResult", "SurgeMeasurement",
           "MeasuredQois", "bundled_data_path", "calibrate", "compare", "curves_frame", "load_priors", "measure_surge",
           "plot_curve", "plot_fit", "predict", "propagate", "read_curves", "read_measured", "simulate", "sobol", "study"]


def read_curves(source, name: str = "<DataFrame>") -> CurveSet:
    """Curves from a tidy CSV file or a DataFrame with its columns.

    Parameters
    ----------
    source : str, Path or DataFrame
        The file, or a frame with the columns of a curve file (``curve``,
        ``scene``, ``aperture_mm`` [mm], ``grain_um`` [µm], ``time_s`` [s],
        ``mass_g`` [g], ...).
    name : str
        How errors name a DataFrame.

    Returns
    -------
    CurveSet
        Validated alike: a bad value raises ``DataError`` (a ``ValueError``) naming curve and row.

    Examples
    --------
    >>> curves = su.read_curves(su.bundled_data_path())
    >>> len(curves), curves.synthetic
    (35, True)
    """
    if isinstance(source, CurveSet):
        return source
    if isinstance(source, pd.DataFrame):  # its comment lines (curves_frame's attrs) stay its provenance
        comments = "".join(f"{line if line.startswith('#') else '# ' + line}\n"
                           for line in source.attrs.get("comments", ()))
        return parse_curves(comments + source.to_csv(index=False), name)
    if isinstance(source, (str, Path)):
        return load_curves(source)
    raise TypeError(f"curves must be a curve file's path, a DataFrame of its columns or a CurveSet, "
                    f"not {type(source).__name__}")


def _measured(measured) -> MeasuredQois | None:
    """``measured`` as MeasuredQois (None stays None)."""
    if measured is None or isinstance(measured, MeasuredQois):
        return measured
    return read_measured(measured)


def _priors(priors) -> PriorSet:
    if priors is None or isinstance(priors, (str, Path)):
        return load_priors(priors)
    if isinstance(priors, PriorSet):
        return priors
    raise TypeError(f"priors must be a priors file's path or a PriorSet, not {type(priors).__name__}")


def _scenes(scenes) -> list[Scene]:
    """Scenes from a Scene, a text such as ``"mixture:4.3:250,water:5"`` (mm and µm, as ``--scenes``), or a sequence of either."""
    if isinstance(scenes, (Scene, str)):
        scenes = [scenes]
    out = []
    for s in scenes:
        if isinstance(s, Scene):
            out.append(s)
        elif isinstance(s, str):
            out += parse_scenes(s)
        else:
            raise TypeError(f"a scene must be a Scene or a text like 'mixture:4.3:250' (mm, µm), "
                            f"not {type(s).__name__}")
    return out


def _check_params(scene: Scene, params: dict) -> None:
    """Refuse a parameter ``scene`` does not take (with "did you mean") and one it lacks."""
    if not isinstance(params, dict):
        raise TypeError(f"params must be a dict of parameter name -> value, not {type(params).__name__}")
    takes = scene.parameters
    for name in params:
        if name not in takes:
            near = difflib.get_close_matches(name, takes, n=1)
            raise ValueError(f"unknown parameter {name!r} for a {scene.kind} scene"
                             + (f" (did you mean {near[0]!r}?)" if near else "") + f"; it takes {', '.join(takes)}")
    missing = [n for n in takes if n not in params]
    if missing:
        raise ValueError(f"a {scene.kind} scene needs {', '.join(missing)}; params has {', '.join(params) or 'none'}")


def simulate(scene, params: dict, times) -> pd.DataFrame:
    """M(t), Q(t) and the levels of one parameter set.

    Parameters
    ----------
    scene : Scene or str
        The scene (SI units), or a text like ``"mixture:4.3:250"`` (D in mm, d in µm).
    params : dict
        Every parameter of the scene (``scene.parameters``) → a float.
    times : array_like
        Times since the opening [s].

    Returns
    -------
    DataFrame
        Columns time_s, mass_g, flow_rate_g_s, level_grains_cm,
        level_liquid_cm (those of ``silo-uq simulate``'s curve.csv); attrs
        scene, t_surge_s, t_empty_s.  ``ValueError`` outside the model's domain.

    Examples
    --------
    >>> frame = su.simulate("mixture:4.3:250", {"phi": 0.635, "Cd": 0.9, "kozeny": 180.0, "beta": 5.9}, [0.0, 30.0])
    >>> print(f"M0 {frame.mass_g[0]:.1f} g, surge at {frame.attrs['t_surge_s']:.1f} s")
    M0 1207.4 g, surge at 96.6 s
    """
    scenes = _scenes(scene)
    if len(scenes) != 1:
        raise ValueError(f"simulate takes one scene; {scene!r} names {len(scenes)} (write kind:D_mm[:d_um])")
    scene, = scenes
    _check_params(scene, params)
    times = np.asarray(times, dtype=float)
    result = model.simulate(scene, params, times)
    if not result.valid[0]:
        raise ValueError(f"parameters outside the model's domain: {result.reason[0]}")
    frame = pd.DataFrame({"time_s": times, "mass_g": 1e3 * result.mass[0], "flow_rate_g_s": 1e3 * result.flow_rate[0],
                          "level_grains_cm": 1e2 * result.level_grains[0],
                          "level_liquid_cm": 1e2 * result.level_liquid[0]})
    frame.attrs |= {"scene": scene, "t_surge_s": float(result.t_surge[0]), "t_empty_s": float(result.t_empty[0])}
    return frame


def calibrate(curves, priors=None, *, variant: str = "paper", seed: int = 2018, max_steps: int = 20000,
              min_ess: float = 1000.0, walkers: int | None = None, start: str = "map",
              errors_in_variables: bool = False, moves=None, store=None, measured=None, workers: int = 1,
              progress: bool = True) -> Calibration:
    """Sample the posterior of the curves (``silo-uq calibrate``).

    Parameters
    ----------
    curves : CurveSet, DataFrame or path
        The data (:func:`read_curves`).
    priors : PriorSet or path, optional
        Default: the bundled ``priors/paper.toml``.
    variant : str
        Model variant of the physics.
    seed : int
        Seed of every random step.
    max_steps : int
        Step budget [steps].
    min_ess : float
        Bulk ESS every parameter must reach [draws].
    walkers : int, optional
        Walkers (default: by the number of coordinates).
    start : {"map", "prior"}
        Start at the posterior's mode or from prior draws.
    errors_in_variables : bool
        Inflate each point's variance by (Q·time_sd)² where the data give ``time_sd_s``.
    moves : list of (emcee.moves.Move, float), optional
        The move schedule, as emcee's ``moves=`` (default: silo-uq's own).
    store : path, optional
        HDF5 chain store, resumed if it holds a chain of the same study and schedule.
    measured : MeasuredQois, DataFrame or path, optional
        Measured QoIs observed beside the curves (``--measured``, :func:`read_measured`).
    workers : int
        Processes that share out the curves.
    progress : bool
        Report progress on stderr.

    Returns
    -------
    Calibration

    Examples
    --------
    >>> frame = su.curves_frame(su.read_curves(su.bundled_data_path()))
    >>> fit = su.calibrate(frame[frame.curve == "water-D4.3"], max_steps=2000, min_ess=200, progress=False)
    >>> fit.converged, list(fit.summary.parameter)
    (True, ['Cd', 'sigma_water'])
    """
    sampler = {k: v for k, v in {"walkers": walkers, "start": start,
                                 "errors_in_variables": errors_in_variables}.items() if v}
    curves = read_curves(curves)
    study = Study(curves, _priors(priors), variant=variant, seed=seed, workers=workers, sampler=sampler,
                  measured=_measured(measured))
    return workflow.run_calibration(study, SamplerOptions(max_steps, min_ess), store=store, moves=moves,
                                    progress=progress)


def propagate(fit: Calibration, scenes=None, *, draws: int = 1000, band_draws: int = 400,
              seed: int | None = None) -> Propagation:
    """Posterior (and prior) QoIs, credible bands, coverage and the paper's claims (``silo-uq propagate``).

    Parameters
    ----------
    fit : Calibration
    scenes : Scene, str or sequence, optional
        Scenes to report (default: those of the fitted curves); a per-curve φ is drawn for a new fill.
    draws, band_draws : int
        Draws behind the QoIs and behind the bands.
    seed : int, optional
        Seed of the draws (default: the calibration's).

    Returns
    -------
    Propagation
        ``.qoi`` is qoi.csv (with a ``unit`` column: s, kg/s, or "" for the ratio).

    Examples
    --------
    >>> frame = su.curves_frame(su.read_curves(su.bundled_data_path()))
    >>> fit = su.calibrate(frame[frame.curve == "water-D4.3"], max_steps=2000, min_ess=200, progress=False)
    >>> table = su.propagate(fit, draws=200, band_draws=50).qoi
    >>> list(table.qoi), list(table.unit)
    (['t_empty', 'q_initial'], ['s', 'kg/s'])
    """
    if not isinstance(fit, Calibration):
        raise TypeError(f"propagate takes the Calibration of su.calibrate, not {type(fit).__name__}")
    changes = {} if seed is None else {"seed": seed}
    if scenes is not None:
        changes["scenes"] = tuple(_scenes(scenes))
    study = fit.study.replace(**changes) if changes else fit.study
    return workflow.run_propagation(study, fit.idata, workflow.PropagationOptions(draws, band_draws))


def sobol(scenes=None, priors=None, qoi="t_surge", *, variant: str | None = None, seed: int = 2018, n: int = 1024,
          n_max: int = 2**16, tol: float = 0.02, time_resolved: bool = True, workers: int = 1,
          progress: bool = True) -> Sensitivity:
    """Sobol indices of the QoIs ``qoi`` on each of ``scenes`` (``silo-uq sobol`` with ``--scenes`` and ``--qoi``).

    Parameters
    ----------
    scenes : Scene, str or sequence, optional
        The scenes (default: the paper's grid).
    priors : PriorSet or path, optional
    qoi : str or sequence of str
        QoIs of ``model.QOI_NAMES``.
    variant : str, optional
        Model variant of the physics (default: the scenes' own, if they share one, else "paper").
    seed : int
        Seed of the Sobol sequence's scrambling and of the bootstrap.
    n, n_max : int
        Starting and largest base sample N (powers of two).
    tol : float
        Target widest 95% half-width of any total index [–].
    time_resolved : bool
        Also the indices of M(t) and Q(t).
    workers : int
        Processes of this machine that share the work (default 1 here; the commands' ``--workers`` default is 2).
    progress : bool
        Report progress on stderr.

    Returns
    -------
    Sensitivity
        ``.indices`` is sobol.csv.

    Examples
    --------
    >>> result = su.sobol("water:5", qoi="t_empty", n=256, n_max=256, time_resolved=False, progress=False)
    >>> result.indices[["parameter", "ST"]].round(2).values.tolist()
    [['Cd', 1.0]]
    """
    qois = (qoi,) if isinstance(qoi, str) else tuple(qoi)
    scenes = None if scenes is None else tuple(_scenes(scenes))
    if variant is None:
        variants = {s.variant for s in scenes or ()} - {"paper"}
        variant = variants.pop() if len(variants) == 1 else "paper"
    study = Study(None, _priors(priors), variant=variant, seed=seed, workers=workers, scenes=scenes)
    options = workflow.SobolOptions(qois=qois, n=n, n_max=n_max, tol=tol, time_resolved=time_resolved,
                                    every_qoi=True)
    return workflow.run_sobol(study, options, progress=progress)


def measure_surge(curves, priors=None, *, seed: int = 2018, window: float | None = None, workers: int = 1,
                  progress: bool = True) -> SurgeMeasurement:
    """Each curve's t_open and, for mixtures, t_surge, q_before, q_after [g/s]
    with flow_ratio_window (their ratio) and the instantaneous flow_ratio, from the data alone (``silo-uq surge``).

    Parameters
    ----------
    curves : CurveSet, DataFrame or path
    priors : PriorSet or path, optional
        The observation model (noise model, ``t0`` and ``tcorr_<kind>`` priors).
    seed : int
        Seed of the measurement's sampling.
    window : float, optional
        Width [s] of the mean flow rates either side of the break (default 5).
    workers : int
        Processes of this machine that share the work (default 1 here; the commands' ``--workers`` default is 2).
    progress : bool
        Report progress on stderr.

    Returns
    -------
    SurgeMeasurement
        ``.measured`` is measured.csv.

    Examples
    --------
    >>> frame = su.curves_frame(su.read_curves(su.bundled_data_path()))
    >>> surge = su.measure_surge(frame[frame.curve == "mixture-D4.3-d250"], progress=False)
    >>> sorted(surge.measured.qoi)  # doctest: +NORMALIZE_WHITESPACE
    ['flow_ratio', 'flow_ratio_window', 'q_after', 'q_before', 't_open', 't_surge']
    """
    study = Study(read_curves(curves), _priors(priors), seed=seed, workers=workers, physics=False)
    return workflow.run_surge(study, window=window, progress=progress)


def compare(curves, priors=None, variants="all", *, seed: int = 2018, max_steps: int = 20000,
            min_ess: float = 1000.0, measured=None, surge=None, folds: int = workflow.FOLDS, workers: int = 1,
            progress: bool = True) -> Comparison:
    """Calibrate each variant of the mixture physics and compare them (``silo-uq compare``).

    Parameters
    ----------
    curves : CurveSet, DataFrame or path
    priors : PriorSet or path, optional
        Priors of every variant's parameters.
    variants : sequence of str or "all"
        At least two variants of the mixture physics (``model.registry``).
    seed : int
        Seed of every random step.
    max_steps, min_ess
        When each chain stops: the step budget, and the bulk ESS every parameter must reach.
    measured : MeasuredQois, DataFrame or path, optional
        Measured QoIs observed beside the curves by every variant (:func:`read_measured`).
    surge : DataFrame or path, optional
        measured.csv of the surge measurement of the curves themselves (default: measured here).
    folds : int
        Folds of scenes refitted where PSIS-LOO by curve is unreliable (0: never refit; docs/guide/variants.md).
    workers : int
        Processes of this machine that share the work (default 1 here; the commands' ``--workers`` default is 2).
    progress : bool
        Report progress on stderr.

    Returns
    -------
    Comparison

    Examples
    --------
    >>> comparison = su.compare(su.bundled_data_path(), variants=["paper", "viscous_jet"])  # doctest: +SKIP
    >>> comparison.preferred, comparison.misfits()  # doctest: +SKIP
    >>> comparison.write("out/compare")  # doctest: +SKIP
    """
    curves = read_curves(curves)
    study = Study(curves, _priors(priors), seed=seed, workers=workers, measured=_measured(measured))
    if surge is not None and not isinstance(surge, pd.DataFrame):
        surge = workflow.read_surge(surge, study.curves)
    return workflow.run_comparison(study, variants, SamplerOptions(max_steps, min_ess), surge=surge,
                                   folds=check_folds(folds), progress=progress)


def predict(comparison, scenes, method: str | None = None, *, draws: int = 2000) -> Prediction:
    """The QoIs at scenes nobody measured, from a comparison of variants (``silo-uq predict``).

    Parameters
    ----------
    comparison : Comparison, str or Path
        :func:`compare`'s result, or the folder of ``silo-uq compare`` (or ``study --variants``).
    scenes : Scene, str or sequence
        Where to predict (``"mixture:8:300"``, a Scene in SI units, or a list of them).
    method : {"model", "stacked", "discrepancy"}, optional
        Default: the one the validation supports (docs/guide/predict.md).
    draws : int
        Posterior draws behind each prediction.

    Returns
    -------
    Prediction
        ``.table`` is prediction.csv; ``.write(out)`` writes prediction.csv, prediction.png and prediction.html.

    Examples
    --------
    >>> prediction = su.predict("out/compare", "mixture:8:300")  # doctest: +SKIP
    >>> prediction.table[["qoi", "method", "q2.5", "q50", "q97.5"]]  # doctest: +SKIP
    """
    if isinstance(comparison, (str, Path)):
        comparison = workflow.read_comparison(comparison)
    if isinstance(scenes, str):
        scenes = parse_scenes(scenes, comparison.study)
    return workflow.run_prediction(comparison.study, comparison, tuple(_scenes(scenes)),
                                   method or workflow.prediction.DEFAULT_METHOD, draws=draws)


def study(curves=None, priors=None, *, scenes=None, variant: str = "paper", variants=(), seed: int = 2018,
          max_steps: int = 20000, min_ess: float = 1000.0, draws: int = 1000, sobol_n_max: int = 2**16,
          measured=None, folds: int = workflow.FOLDS, workers: int = 1, progress: bool = True) -> StudyResult:
    """The whole study (``silo-uq study``): Sobol, calibration, propagation and, with ``variants``, their comparison.

    Parameters
    ----------
    curves : CurveSet, DataFrame or path, optional
        Default: the bundled SYNTHETIC data.
    priors : PriorSet or path, optional
    scenes : Scene, str or sequence, optional
        Scenes to report (default: the data's own).
    variant : str
        The study's variant of the physics.
    variants : sequence of str or "all"
        Variants to compare (none: no comparison).
    seed, max_steps, min_ess, draws, sobol_n_max, folds, workers, progress
        As the command's options.
    measured : MeasuredQois, DataFrame or path, optional
        Measured QoIs observed beside the curves (:func:`read_measured`).

    Returns
    -------
    StudyResult
        ``.write(out)`` writes every file of the study and index.html.

    Examples
    --------
    >>> su.study().write("out/study")  # the bundled data, about a minute on 2 cores  # doctest: +SKIP
    """
    curves = read_curves(bundled_data_path() if curves is None else curves)
    described = Study(curves, _priors(priors), variant=variant, seed=seed, workers=workers,
                      scenes=None if scenes is None else tuple(_scenes(scenes)), measured=_measured(measured))
    options = workflow.StudyOptions(
        sobol=workflow.SobolOptions(n=min(1024, sobol_n_max), n_max=sobol_n_max, every_qoi=scenes is not None),
        sampler=SamplerOptions(max_steps, min_ess), propagation=workflow.PropagationOptions(draws=draws),
        variants=tuple(variants) if variants != "all" else "all", folds=check_folds(folds))
    return workflow.run_study(described, options, progress=progress)


def plot_curve(frame: pd.DataFrame, column: str = "mass_g", ax=None):
    """One column of :func:`simulate`'s frame against t, the surge marked.

    Parameters
    ----------
    frame : DataFrame
        :func:`simulate`'s frame.
    column : str
        The column to draw: ``mass_g`` [g], ``flow_rate_g_s`` [g/s], ``level_grains_cm`` or ``level_liquid_cm`` [cm].
    ax : matplotlib Axes, optional
        Where to draw (default: a new figure).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> frame = su.simulate("water:4.3", {"Cd": 0.9}, [0.0, 10.0, 20.0])
    >>> fig = su.plot_curve(frame, "flow_rate_g_s")
    >>> fig.axes[0].get_ylabel()
    'flow rate Q [g/s]'
    """
    from silo_uq.reports.curves import draw_curve

    return draw_curve(_axes(ax), frame, column).figure


def plot_fit(fit: Calibration, curve: str, ax=None, draws: int = 200):
    """One calibrated curve as the gauge read it, with the posterior median
    and 95% band of the model (its own t0, φ and tare).

    Parameters
    ----------
    fit : Calibration
    curve : str
        The id of a calibrated curve.
    ax : matplotlib Axes, optional
        Where to draw (default: a new figure).
    draws : int
        Posterior draws behind the band.

    Returns
    -------
    matplotlib.figure.Figure
        Masses in g against time in s.

    Examples
    --------
    >>> frame = su.curves_frame(su.read_curves(su.bundled_data_path()))
    >>> fit = su.calibrate(frame[frame.curve == "water-D4.3"], max_steps=2000, min_ess=200, progress=False)
    >>> su.plot_fit(fit, "water-D4.3").axes[0].get_ylabel()
    'mass in silo M [g]'
    """
    from silo_uq.reports.calibration import draw_fit, fit_panels
    from silo_uq.uq.propagation import draws_from

    curves = {c.id: c for c in fit.curves}
    if curve not in curves:
        near = difflib.get_close_matches(curve, curves, n=1)
        raise KeyError(f"no calibrated curve {curve!r}" + (f" (did you mean {near[0]!r}?)" if near else "")
                       + f"; the fit has {', '.join(curves)}")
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
