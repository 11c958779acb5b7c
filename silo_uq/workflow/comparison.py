"""The comparison of the mixture physics' variants: each calibrated on the
curves, ranked by how well it predicts a whole curve it has not seen
(PSIS-LOO by curve, or K-fold refits by scene where PSIS cannot weigh a
curve: :mod:`.crossval`), and judged curve by curve against the surge
measured from the data alone (compare.csv, elpd_by_curve.csv,
adequacy.csv, runs.csv, measured.csv, posterior_<variant>.nc, compare.png,
compare.html)."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from silo_uq import model
from silo_uq.uq.study import Study, StudyError

from .calibration import Calibration, SamplerOptions, run_calibration
from .crossval import FOLDS, CrossValidation, run_cross_validation

#: Posterior draws per variant for the predictions and the coverage.
DRAWS = 400
#: At most this many draws of each variant calibrated here enter its PSIS-LOO and posterior_<variant>.nc (a
#: longer chain is thinned further; a study's own variant keeps its posterior.nc whole).  The pointwise
#: log-likelihood of every draw of a long chain costs minutes and hundreds of MB for an elpd_loo that moves by
#: far less than its standard error.
LOO_DRAWS = 4000
#: Columns of measured.csv that a comparison reads (docs/guide/surge.md).
MEASURED_COLUMNS = ("curve", "qoi", "q2.5", "q50", "q97.5")


@dataclass(frozen=True)
class Comparison:
    """What :func:`run_comparison` computed.

    Attributes
    ----------
    study : Study
    table : DataFrame
        compare.csv: the variants ranked by their elpd (arviz.compare, stacking weights), and how it was estimated.
    adequacy : DataFrame
        adequacy.csv: per variant and curve, the measured against the predicted surge, with a verdict.
    measured : DataFrame
        measured.csv of the surge measurement used.
    measured_here : bool
        Whether the measurement was made here (then it is written too).
    calibrations : dict
        variant → :class:`~silo_uq.workflow.Calibration`.
    own : str or None
        The variant whose calibration was given (a study's own; its posterior is the study's posterior.nc).
    seconds : float
        Wall time [s].
    crossval : CrossValidation
        The elpd of each curve under each variant (elpd_by_curve.csv) and the refits behind it.

    Examples
    --------
    >>> comparison = su.compare("data/lablike_paper.csv", "priors/gauge.toml")  # doctest: +SKIP
    >>> comparison.preferred, comparison.misfits()  # doctest: +SKIP
    >>> comparison.write("out/compare")  # compare.csv, elpd_by_curve.csv, adequacy.csv, compare.html  # doctest: +SKIP
    """

    study: Study
    table: pd.DataFrame
    adequacy: pd.DataFrame
    measured: pd.DataFrame
    measured_here: bool
    calibrations: dict
    own: str | None
    seconds: float
    crossval: CrossValidation

    @property
    def runs(self) -> pd.DataFrame:
        """runs.csv: each variant's MCMC: its steps, whether it converged, the
        chain's whole sampling time [s] (over every run that resumed it), the
        step this run resumed it from (0: started here) and where its
        posterior lies against the edge of the model's domain ("" nowhere;
        :mod:`silo_uq.uq.domain_edge`)."""
        return pd.DataFrame([{"variant": v, "steps": c.result.steps, "converged": c.converged,
                              "seconds": round(c.result.seconds, 1), "resumed_from": c.result.resumed_from,
                              "domain_edge": c.domain_edge} for v, c in self.calibrations.items()])

    @property
    def posteriors(self) -> dict:
        """variant → its posterior (arviz.InferenceData)."""
        return {v: c.idata for v, c in self.calibrations.items()}

    @property
    def preferred(self) -> str:
        """The variant ranked first (compare.csv)."""
        return str(self.table.variant.iloc[0])

    def reported(self, own: str) -> str:
        """The variant whose posterior a study of variant ``own`` reports: its own, unless the comparison
        rejects it (ranks another first by more than two standard errors of their difference)."""
        rows = self.table.set_index("variant")
        if own not in rows.index:  # not among the variants compared: nothing rejects it
            return own
        return self.preferred if self.preferred != own and rows.loc[own, "elpd_diff"] > 2 * rows.loc[own, "dse"] else own

    @property
    def unconverged(self) -> list[str]:
        """The variants whose chain did not converge."""
        return [v for v, c in self.calibrations.items() if not c.converged]

    @property
    def next_step(self) -> str:
        """What to do next, as the last line of the page's verdict says."""
        from silo_uq.reports.verdict import next_step

        return next_step(self.table, self.adequacy, self.runs)

    def misfits(self) -> dict:
        """variant → how many curves it misfits."""
        return {v: int((rows.verdict == "misfit").sum()) for v, rows in self.adequacy.groupby("variant", sort=False)}

    def write(self, out, executor=None) -> list:
        """The files of the comparison into the folder ``out``; the figures drawn."""
        from silo_uq.files import atomic_path, write_csv, write_text
        from silo_uq.reports.figures import draw_figures
        from silo_uq.reports.pages import compare as page
        from silo_uq.uq import posterior as post_io

        out = Path(out)
        if self.measured_here:
            write_csv(out / "measured.csv", self.measured)
        for variant, calibration in self.calibrations.items():
            if variant != self.own:
                with atomic_path(out / f"posterior_{variant}.nc") as tmp:
                    post_io.save(calibration.idata, tmp)
        write_csv(out / "compare.csv", self.table)
        write_csv(out / "elpd_by_curve.csv", self.crossval.by_curve)
        write_csv(out / "adequacy.csv", self.adequacy)
        write_csv(out / "runs.csv", self.runs)
        drawn = draw_figures(page.figure_jobs(self), out, 1, executor)
        write_text(out / "compare.html", page.build(self, drawn))
        return drawn


def check_variants(names) -> tuple[str, ...]:
    """``names`` as registered variants of the mixture physics ("all": every
    one); ``StudyError`` for an unknown one or fewer than two."""
    known = model.registry.variants("mixture")
    names = known if names == "all" else tuple(dict.fromkeys(names))
    unknown = [v for v in names if v not in known]
    if unknown:
        raise StudyError(f"--variants: unknown variant {unknown[0]!r} of the mixture physics; known: "
                         f"{', '.join(known)} (or all)")
    if len(names) < 2:
        raise StudyError(f"--variants: a comparison needs at least two variants, got {', '.join(names) or 'none'}")
    return names


def check_comparable(study: Study, variants) -> None:
    """A comparison needs mixture curves and every variant's priors (checked before anything runs)."""
    if study.curves is None or not any(c.scene.kind == "mixture" for c in study.curves):
        where = study.curves.path if study.curves is not None else "the study"
        raise StudyError(f"{where}: no mixture curve; the variants differ only in the mixture physics")
    for variant in variants:
        study.replace(variant=variant).check_priors()


def read_surge(path, curves) -> pd.DataFrame:
    """measured.csv of ``silo-uq surge`` (docs/guide/surge.md), checked against the curves (``StudyError`` if it does not fit)."""
    try:
        frame = pd.read_csv(path, comment="#")
    except (OSError, ValueError) as exc:
        raise StudyError(f"--surge-measured {path}: cannot read ({exc})") from None
    missing = [c for c in MEASURED_COLUMNS if c not in frame.columns]
    if missing:
        raise StudyError(f"--surge-measured {path}: not a measured.csv of `silo-uq surge` (no column {missing[0]})")
    frame["curve"] = frame["curve"].astype(str)
    absent = [c.id for c in curves if c.scene.kind == "mixture" and c.id not in set(frame.curve)]
    if absent:
        raise StudyError(f"--surge-measured {path}: no measurement of curve {absent[0]}; run `silo-uq surge` on this data")
    return frame


def comparison_plan(variants, options: SamplerOptions, folds: int) -> str:
    """What ``compare`` will run and which flag trades what, one paragraph for stderr before it starts."""
    refits = (f"then, where PSIS-LOO cannot weigh a curve, up to {folds} refits by scene (--folds 0: none, and the "
              "ranking rests on PSIS-LOO alone)" if folds else "no refits (--folds 0)")
    return (f"compare: {len(variants)} variants ({', '.join(variants)}), one after another: each an MCMC of at most "
            f"{options.max_steps:,} steps (--max-steps) until R-hat <= 1.01 and bulk ESS >= {options.min_ess:g} "
            f"(--min-ess; a converged chain's steps after burn-in grow in proportion to it, and 400 puts the Monte "
            f"Carlo error at 5% of a posterior sd instead of 1000's 3%), {refits}. Each chain's progress "
            "line gives its ETA.")


def run_comparison(study: Study, variants="all", options: SamplerOptions = SamplerOptions(), *, surge=None,
                   calibrated: Calibration | None = None, stores=None, executor=None, folds: int = FOLDS,
                   progress: bool = True) -> Comparison:
    """Calibrate each variant of the mixture physics on the study's curves
    and compare them.

    Parameters
    ----------
    study : Study
        The curves, priors (of every variant's parameters), seed and workers.
    variants : sequence of str or "all"
        At least two variants of the mixture physics.
    options : SamplerOptions
        When each chain stops.
    surge : DataFrame, optional
        measured.csv of the surge measurement of the curves (:func:`read_surge`); default: measured here.
    calibrated : Calibration, optional
        The study's own calibration, used for its variant instead of a new one.
    stores : callable, optional
        ``stores(file name)`` → the path of a variant's chain store (``chain_<variant>.h5``), resumed if it exists.
    executor : optional
        Where the surge measurement, the pointwise log-likelihoods and the cross-validation's refits run.
    folds : int
        Folds of scenes refitted where PSIS-LOO by curve is unreliable (0: never refit; see :mod:`.crossval`).
    progress : bool
        Report progress on stderr.

    Returns
    -------
    Comparison
    """
    from silo_uq.uq import compare
    from silo_uq.uq.propagation import draws_from, predictive_coverage
    from silo_uq.uq import noise as noise_models

    from .surge import run_surge

    variants = check_variants(variants)
    check_comparable(study, variants)
    if progress:
        print(comparison_plan(variants, options, folds), file=sys.stderr, flush=True)
    started = time.perf_counter()
    measured_here, measured = surge is None, surge
    if measured_here:
        measured = run_surge(study, executor=executor, progress=progress).measured
    calibrations, rows = {}, []
    for variant in variants:
        if calibrated is not None and variant == calibrated.study.variant:
            calibration = calibrated
        else:
            calibration = run_calibration(study.replace(variant=variant), options, executor=executor,
                                          store=stores(f"chain_{variant}.h5") if stores else None,
                                          max_draws=LOO_DRAWS, progress=progress, label=f"MCMC {variant}")
        params = draws_from(calibration.idata, "posterior", DRAWS, seed=study.seed)
        coverage = predictive_coverage(calibration.curves, params, seed=study.seed,
                                       observation=noise_models.get(study.noise))
        rows.append(compare.adequacy(variant, calibration.curves, measured, params, coverage,
                                     compare.pareto_k_by_curve(calibration.idata)))
        calibrations[variant] = calibration
    cv = run_cross_validation(study, calibrations, options, folds, executor=executor, progress=progress)
    table = compare.loo_table(cv.elpd)
    table = table.join(pd.DataFrame([cv.summary(v) for v in table.variant], index=table.index))
    return Comparison(study, table, pd.concat(rows, ignore_index=True), measured, measured_here, calibrations,
                      calibrated.study.variant if calibrated is not None else None, time.perf_counter() - started, cv)
