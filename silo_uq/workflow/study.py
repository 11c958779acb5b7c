"""The whole study: sensitivity, calibration, propagation and (with
variants) their comparison, summarized in index.html."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from silo_uq.uq.study import Study

from .calibration import Calibration, SamplerOptions, prepare_posterior, run_calibration
from .comparison import Comparison, check_comparable, check_variants, run_comparison
from .crossval import FOLDS
from .prediction import DEFAULT_METHOD, Prediction, run_prediction
from .propagation import Propagation, PropagationOptions, run_propagation
from .sensitivity import Sensitivity, SobolOptions, run_sobol, sobol_tasks

#: The commands whose files a study replaces when it publishes.
REPLACES = ("sobol", "calibrate", "propagate", "compare", "surge", "predict")


@dataclass(frozen=True)
class StudyOptions:
    """The options of every stage of a study.

    Parameters
    ----------
    sobol : SobolOptions
    sampler : SamplerOptions
    propagation : PropagationOptions
    variants : tuple of str
        Variants of the mixture physics to compare (none: no comparison).
    folds : int
        The comparison's folds of scenes refitted where PSIS-LOO by curve is unreliable (0: never refit).
    """

    sobol: SobolOptions = field(default_factory=SobolOptions)
    sampler: SamplerOptions = field(default_factory=SamplerOptions)
    propagation: PropagationOptions = field(default_factory=PropagationOptions)
    variants: tuple = ()
    folds: int = FOLDS


@dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` computed: each stage's result and the stage times [s].

    Attributes
    ----------
    study : Study
    sensitivity : Sensitivity
    calibration : Calibration
    propagation : Propagation
        Of the study's own variant, or of the one its comparison prefers where it rejects the study's
        (:meth:`Comparison.reported`; ``propagation.study.variant`` says which).
    comparison : Comparison or None
        With variants to compare.
    prediction : Prediction or None
        With variants: the report scenes' QoIs by the default method of ``predict``.
    times : dict
        Stage → wall time [s], and ``total``.

    Examples
    --------
    >>> result = su.study()  # the bundled SYNTHETIC data  # doctest: +SKIP
    >>> result.times["total"], result.calibration.converged  # doctest: +SKIP
    >>> result.write("out/study")  # every stage's files and index.html  # doctest: +SKIP
    """

    study: Study
    sensitivity: Sensitivity
    calibration: Calibration
    propagation: Propagation
    comparison: Comparison | None
    prediction: Prediction | None
    times: dict

    def write(self, out, executor=None, progress: bool = False) -> dict:
        """Every stage's files and index.html into the folder ``out``; the figures drawn, by stage
        (``progress``: a long record's writing reported on stderr)."""
        from silo_uq.files import write_text
        from silo_uq.reports.pages import index

        out = Path(out)
        drawn = {"sensitivity": self.sensitivity.write(out, executor),
                 "calibration": self.calibration.write(out, executor, progress),
                 "propagation": self.propagation.write(out, executor)}
        if self.comparison is not None:
            drawn["comparison"] = self.comparison.write(out, executor)
            drawn["prediction"] = self.prediction.write(out)
        write_text(out / "index.html", index.build(self, drawn, out))
        return drawn


def run_study(study: Study, options: StudyOptions = StudyOptions(), *, stores=None, executor=None,
              progress: bool = True) -> StudyResult:
    """Run every stage of a study; every input is checked before the first stage starts.

    Parameters
    ----------
    study : Study
    options : StudyOptions
    stores : callable, optional
        ``stores(file name)`` → the path of a chain store (chain.h5, chain_<variant>.h5), resumed if it exists.
    executor : optional
        Where the stages' tasks run (default: ``study.workers`` processes).
    progress : bool
        Report progress on stderr.

    Returns
    -------
    StudyResult
    """
    sobol_tasks(study, options.sobol)
    posterior = prepare_posterior(study)
    variants = check_variants(options.variants) if options.variants else ()
    if variants:
        check_comparable(study, variants)
    times = {}
    started = mark = time.perf_counter()
    sensitivity = run_sobol(study, options.sobol, executor=executor, progress=progress)
    times["sensitivity (sobol)"] = time.perf_counter() - mark
    mark = time.perf_counter()
    calibration = run_calibration(study, options.sampler, posterior=posterior, executor=executor,
                                  store=stores("chain.h5") if stores else None, progress=progress)
    times["calibration (MCMC)"] = time.perf_counter() - mark
    comparison = prediction = None
    reported, idata = study, calibration.idata
    if variants:
        mark = time.perf_counter()
        comparison = run_comparison(study, variants, options.sampler, calibrated=calibration, stores=stores,
                                    executor=executor, folds=options.folds, progress=progress)
        prediction = run_prediction(study, comparison, study.report_scenes, DEFAULT_METHOD)
        times["comparison of the variants (surge, MCMC of each, cross-validation) and prediction"] = (
            time.perf_counter() - mark)
        chosen = comparison.reported(study.variant)
        reported, idata = study.replace(variant=chosen), comparison.calibrations[chosen].idata
    mark = time.perf_counter()
    propagation = run_propagation(reported, idata, options.propagation)
    times["propagation (QoIs, bands, claims)"] = time.perf_counter() - mark
    times["total"] = time.perf_counter() - started
    return StudyResult(study, sensitivity, calibration, propagation, comparison, prediction, times)
