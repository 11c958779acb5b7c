"""The prediction stage: the QoIs at scenes nobody measured, from a
comparison of variants, by one of three methods (prediction.csv,
prediction.png, prediction.html; docs/guide/predict.md)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from silo_uq.uq.study import Study, StudyError

#: The method ``predict`` uses unless told: the one the validation supports (docs/validation.md).
DEFAULT_METHOD = "discrepancy"
#: Posterior draws behind each prediction.
DRAWS = 2000


@dataclass(frozen=True)
class ComparisonFiles:
    """A comparison read back from its folder (``compare`` or ``study --variants``): what a prediction needs.

    Attributes
    ----------
    study : Study
        The compared study (its curves, priors and seed).
    table : DataFrame
        compare.csv.
    adequacy : DataFrame
        adequacy.csv.
    measured : DataFrame
        measured.csv (the surge measurement of the curves).
    posteriors : dict
        variant → its posterior (arviz.InferenceData).
    folder : str
    """

    study: Study
    table: pd.DataFrame
    adequacy: pd.DataFrame
    measured: pd.DataFrame
    posteriors: dict
    folder: str = ""


def read_comparison(folder) -> ComparisonFiles:
    """The comparison of ``folder`` (``StudyError`` naming what is missing)."""
    from silo_uq.uq import posterior as post_io

    folder = Path(folder)
    missing = [name for name in ("compare.csv", "adequacy.csv", "measured.csv") if not (folder / name).is_file()]
    if missing:
        raise StudyError(f"--from {folder}: no {missing[0]}; give the folder of `silo-uq compare` or "
                         "`silo-uq study --variants`")
    table = pd.read_csv(folder / "compare.csv")
    posteriors = {}
    for variant in table.variant:
        path = folder / f"posterior_{variant}.nc"
        if not path.is_file():  # a study's own variant: its posterior is posterior.nc
            path = folder / "posterior.nc"
        try:
            idata = post_io.load(path)
        except ValueError as exc:
            raise StudyError(f"--from {folder}: the posterior of {variant}: {exc}") from None
        if post_io.study_of(idata).variant != variant:
            raise StudyError(f"--from {folder}: no posterior_{variant}.nc")
        posteriors[variant] = idata
    study = post_io.study_of(posteriors[table.variant.iloc[0]]).replace(variant="paper")
    measured = pd.read_csv(folder / "measured.csv")
    measured["curve"] = measured["curve"].astype(str)
    return ComparisonFiles(study, table, pd.read_csv(folder / "adequacy.csv"), measured, posteriors, str(folder))


@dataclass(frozen=True)
class Prediction:
    """What :func:`run_prediction` computed.

    Attributes
    ----------
    comparison : ComparisonFiles or Comparison
        What the prediction builds on.
    table : DataFrame
        prediction.csv: per scene and QoI, the method's mean, sd and 95% interval.
    method : str
    scenes : tuple of Scene
    seconds : float
        Wall time [s].
    variants : tuple of str
        The variants whose posterior draws entered the prediction (the preferred one, or with ``stacked`` each
        that its weights give draws to).

    Examples
    --------
    >>> prediction = su.predict("out/compare", "mixture:8:300")  # doctest: +SKIP
    >>> prediction.table[["qoi", "q2.5", "q50", "q97.5"]]  # doctest: +SKIP
    >>> prediction.write("out/predict")  # prediction.csv, prediction.png, prediction.html  # doctest: +SKIP
    """

    comparison: object
    table: pd.DataFrame
    method: str
    scenes: tuple
    seconds: float
    variants: tuple = ()

    def write(self, out) -> list:
        """prediction.csv, prediction.png and prediction.html into the folder ``out``; the figures drawn."""
        from silo_uq.files import write_csv, write_text
        from silo_uq.reports.figures import draw_figures
        from silo_uq.reports.pages import prediction as page

        out = Path(out)
        write_csv(out / "prediction.csv", self.table)
        drawn = draw_figures(page.figure_jobs(self), out)
        write_text(out / "prediction.html", page.build(self, drawn))
        return drawn


def run_prediction(study: Study, comparison, scenes=None, method: str = DEFAULT_METHOD, *, draws: int = DRAWS,
                   window: float | None = None) -> Prediction:
    """Predict the QoIs of ``scenes`` from a comparison of variants.

    Parameters
    ----------
    study : Study
        The compared study (its priors give a new fill's packing fraction, its seed seeds the draws).
    comparison : Comparison or ComparisonFiles
        The comparison (:func:`run_comparison`, or :func:`read_comparison` of its folder): compare.csv's
        ranking and stacking weights, adequacy.csv, measured.csv and each variant's posterior.
    scenes : sequence of Scene, optional
        Where to predict (default: the study's scenes to report).
    method : {"model", "stacked", "discrepancy"}
        See :mod:`silo_uq.uq.prediction`.
    draws : int
        Posterior draws behind each prediction.
    window : float, optional
        The window [s] of ``flow_ratio_window`` (default: that of ``surge``, 5 s).

    Returns
    -------
    Prediction
    """
    from silo_uq.uq import prediction as stats
    from silo_uq.uq.curves import scene_columns, setup_columns
    from silo_uq.uq.measured import DEFAULT_WINDOW, UNITS
    from silo_uq.uq.propagation import draws_from, with_new_fill

    if method not in stats.METHODS:
        raise StudyError(f"--method: unknown method {method!r}; known: {', '.join(stats.METHODS)}")
    window = DEFAULT_WINDOW if window is None else window
    started = time.perf_counter()
    scenes = tuple(study.report_scenes if scenes is None else scenes)
    table = comparison.table
    preferred = str(table.variant.iloc[0])
    posteriors = comparison.posteriors
    weights = dict(zip(table.variant, table.weight))
    share = {preferred: draws} if method != "stacked" else dict(zip(table.variant, stats.stacked_counts(
        table.weight, draws)))
    source = preferred if method != "stacked" else "; ".join(f"{v} {weights[v]:.2f}" for v in table.variant
                                                                if share[v])
    sets = {v: with_new_fill(draws_from(posteriors[v], "posterior", n, study.seed), study.priors, study.seed + 1)
            for v, n in share.items() if n}
    for variant, params in sets.items():
        for scene in scenes:
            missing = [name for name in _computed_by(scene, variant).parameters if name not in params]
            if missing:
                raise StudyError(f"--scenes: {scene.label()} needs {', '.join(missing)}, which the comparison's "
                                 f"posterior of {variant} lacks (it calibrated no {scene.kind} curve); leave "
                                 f"{scene.kind} scenes out")
    learned = {}
    if method == "discrepancy":
        own = draws_from(posteriors[preferred], "posterior", stats.LEARN_DRAWS, study.seed + 3)
        learned = stats.learn(comparison.study.curves, comparison.measured, own, preferred, window, study.seed)
    ratios = np.log([c.scene.aperture / c.scene.grain for c in study.curves if c.scene.kind == "mixture"])
    rng = np.random.default_rng(study.seed + 2)
    rows = []
    for scene in scenes:
        values = {}
        for variant, params in sets.items():
            for name, x in stats.scene_qois(_computed_by(scene, variant), params, window).items():
                values.setdefault(name, []).append(x)
        x_new = np.log(scene.aperture / scene.grain) if scene.grain else np.nan
        for name, parts in values.items():
            x, note = np.concatenate(parts), ""
            extrapolates = bool(scene.kind == "mixture" and ratios.size
                                and not ratios.min() - 1e-9 <= x_new <= ratios.max() + 1e-9)
            if method == "discrepancy":
                if name in learned:
                    x = x * np.exp(learned[name].draw(x_new, x.size, rng))
                    low, high = learned[name].span
                    extrapolates = not low - 1e-9 <= x_new <= high + 1e-9
                else:
                    note = "no measured values to learn a discrepancy from: the model's prediction"
            rows.append({**scene_columns(scene), **setup_columns(scene), "qoi": name, "method": method,
                         **stats.summary(x), "unit": UNITS[name][0],
                         "window_s": window if name == "flow_ratio_window" else None, "source": source,
                         "extrapolates": extrapolates if scene.kind == "mixture" else None,
                         "p_no_discrepancy": learned[name].none if name in learned else None, "note": note})
    frame = pd.DataFrame(rows)
    head = ["kind", "aperture_mm", "grain_um", *setup_columns(scenes[0])]
    return Prediction(comparison, frame[head + stats.COLUMNS], method, scenes, time.perf_counter() - started,
                      tuple(sets))


def _computed_by(scene, variant: str):
    """``scene`` computed by ``variant`` where its kind has that variant (the mixture's), else as it is."""
    from silo_uq import model

    return scene.with_variant(variant) if model.registry.has(scene.kind, variant) else scene
