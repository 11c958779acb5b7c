"""The calibration stage: the MCMC posterior of a study, and its files
(posterior.nc, summary.csv, the posterior-fit figures and calibration.html)."""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import pandas as pd

from silo_uq.uq.study import Study, StudyError

from .notes import Note


@dataclass(frozen=True)
class SamplerOptions:
    """When the MCMC stops (see :func:`silo_uq.uq.sampler.calibrate`).

    Parameters
    ----------
    max_steps : int
        Step budget of the chain [steps], at least 100.
    min_ess : float
        Bulk effective sample size every parameter must reach [draws], > 0.

    The settings that change the chain itself (walkers, start, errors in
    variables) are the study's (``Study.sampler``).
    """

    max_steps: int = 20000
    min_ess: float = 1000.0

    def __post_init__(self):
        if not self.max_steps >= 100:
            raise StudyError(f"--max-steps must be at least 100, got {self.max_steps}")
        if not self.min_ess > 0:
            raise StudyError(f"--min-ess must be positive, got {self.min_ess}")


@dataclass(frozen=True)
class Calibration:
    """A calibrated study: what :func:`run_calibration` computed.

    Attributes
    ----------
    study : Study
        What was calibrated.
    posterior : silo_uq.uq.sampler.Posterior
        The log-density sampled (its ``likelihood.curves`` are the curves kept).
    result : silo_uq.uq.sampler.CalibrationResult
        The chain after burn-in and thinning, with its diagnostics.
    idata : arviz.InferenceData
        What ``posterior.nc`` holds (posterior, prior, observed data,
        pointwise log-likelihood, the study as JSON).
    seconds : float
        Wall time of the MCMC [s] (the InferenceData's pointwise log-likelihood comes after).

    Examples
    --------
    >>> fit = su.calibrate(su.bundled_data_path())  # doctest: +SKIP
    >>> fit.converged, fit.summary.set_index("parameter").loc["phi", "mean"]  # doctest: +SKIP
    >>> fit.write("out/calibrate")  # posterior.nc, summary.csv, figures, calibration.html  # doctest: +SKIP
    """

    study: Study
    posterior: object
    result: object
    idata: object
    seconds: float

    @property
    def converged(self) -> bool:
        """Whether the chain met its convergence criteria."""
        return bool(self.result.converged)

    @property
    def curves(self) -> list:
        """The curves calibrated against (those inside the model's domain)."""
        return list(self.posterior.likelihood.curves)

    @property
    def summary(self) -> pd.DataFrame:
        """summary.csv: mean, sd, 94% HDI, ESS and R-hat of every parameter (fixed ones with their value)."""
        from silo_uq.uq import posterior

        return posterior.summary(self.idata)

    @cached_property
    def measured_fit(self) -> pd.DataFrame | None:
        """measured_fit.csv: each measured QoI (``--measured``) against the
        model's posterior (:func:`silo_uq.uq.measured.fit_table`); None without any."""
        from silo_uq.uq.measured import fit_table
        from silo_uq.uq.propagation import draws_from

        likelihood = self.posterior.likelihood
        if likelihood.measured is None:
            return None
        params = draws_from(self.idata, "posterior", MEASURED_FIT_DRAWS, self.study.seed)
        predicted = likelihood.measured.predict(likelihood.measured_params(params))
        return fit_table(likelihood.measured, predicted, self.study.seed)

    @cached_property
    def domain_edge(self) -> str:
        """Where the posterior lies against the edge of the model's domain, in one clause ("" nowhere;
        :mod:`silo_uq.uq.domain_edge`)."""
        from silo_uq.uq.domain_edge import describe, domain_edges

        return describe(domain_edges(self.idata, self.curves))

    def draws(self, n: int = 1000, seed: int = 0) -> pd.DataFrame:
        """``n`` posterior draws (seeded), one column per parameter (a curve's own as ``t0[<curve>]``)."""
        from silo_uq.uq.propagation import draws_from

        return pd.DataFrame(draws_from(self.idata, "posterior", n, seed))

    def write(self, out, executor=None, progress: bool = False) -> list:
        """posterior.nc, summary.csv (and measured_fit.csv with measured QoIs), the figures and calibration.html
        into the folder ``out``; the figures drawn (:class:`~silo_uq.reports.figures.Drawn`).
        With ``progress``, a long record's writing is reported on stderr, file by file."""
        from silo_uq.files import atomic_path, write_csv, write_text
        from silo_uq.progress import count_progress
        from silo_uq.reports.figures import draw_figures
        from silo_uq.reports.pages import calibration as page
        from silo_uq.uq import posterior as post_io

        out = Path(out)
        jobs = page.figure_jobs(self)
        shown = progress and self.posterior.likelihood.n_points >= LONG_RECORD_POINTS
        with count_progress(1 + len(jobs), f"writing posterior.nc and {len(jobs)} figures", "file", shown) as step:
            with atomic_path(out / "posterior.nc") as tmp:
                post_io.save(self.idata, tmp)
            if step:
                step()
            write_csv(out / "summary.csv", self.summary)
            measured_fit = self.measured_fit
            if measured_fit is not None:
                write_csv(out / "measured_fit.csv", measured_fit)
            drawn = draw_figures(jobs, out, self.study.workers, executor, progress=step)
        write_text(out / "calibration.html", page.build(self, drawn, measured_fit))
        return drawn


#: Posterior draws that give each measured QoI's predicted interval (measured_fit.csv).
MEASURED_FIT_DRAWS = 2000

#: From this many data points on, a record is long: computing its pointwise log-likelihood and
#: writing its files take long enough to be reported as they go.
LONG_RECORD_POINTS = 5000


def prepare_posterior(study: Study):
    """The log-posterior of ``study`` (:class:`silo_uq.uq.sampler.Posterior`),
    built and checked before anything runs: ``StudyError`` if the curves,
    priors or sampler settings cannot be calibrated; a curve outside the
    model's domain is left out with a warning."""
    from silo_uq.uq.sampler import Posterior

    try:
        posterior = Posterior(study.likelihood(), study.priors)
    except ValueError as exc:  # the likelihood's refusals (a StudyError among them), as one StudyError
        raise StudyError(str(exc)) from None
    walkers = study.sampler.get("walkers")
    if walkers is not None and walkers < 2 * len(posterior.names):
        raise StudyError(f"--walkers must be at least twice the {len(posterior.names)} parameters")
    return posterior


def run_calibration(study: Study, options: SamplerOptions = SamplerOptions(), *, store=None, posterior=None,
                    moves=None, executor=None, max_draws: int | None = None, progress: bool = True,
                    label: str = "MCMC") -> Calibration:
    """Sample the posterior of ``study`` and build its InferenceData.

    Parameters
    ----------
    study : Study
        Curves, priors, variant, seed, workers and sampler settings.
    options : SamplerOptions
        When the chain stops.
    store : path, optional
        HDF5 chain store: an interrupted run of the same study resumes it;
        a chain of another study (or another move schedule) is set aside
        with a note and a new chain started.
    posterior : Posterior, optional
        The log-posterior, if :func:`prepare_posterior` already built it.
    moves : list of (emcee.moves.Move, float), optional
        The move schedule (emcee's ``moves=``); default
        :func:`silo_uq.uq.sampler.default_moves`.
    executor : optional
        Where the pointwise log-likelihood is computed (``uq.executor``).
    max_draws : int, optional
        At most this many draws in the InferenceData (thinned further).
    progress : bool
        Report the chain's progress on stderr.
    label : str
        How the progress lines name the chain.

    Returns
    -------
    Calibration
    """
    from silo_uq import __version__
    from silo_uq.progress import count_progress, mcmc_progress
    from silo_uq.uq import posterior as post_io
    from silo_uq.uq.sampler import calibrate
    from silo_uq.uq.sampler.chainstore import ChainMismatch

    posterior = posterior or prepare_posterior(study)
    report, close = mcmc_progress(options.max_steps, options.min_ess, what=label) if progress else (None, lambda: None)

    def run():
        return calibrate(posterior, seed=study.seed, walkers=study.sampler.get("walkers"),
                         max_steps=options.max_steps, start=study.sampler.get("start", "map"),
                         min_ess=options.min_ess, store=store, identity=study.fingerprint(), progress=report,
                         workers=study.workers, moves=moves)

    started = time.perf_counter()
    try:
        try:
            result = run()
        except ChainMismatch as exc:
            warnings.warn(Note(f"{exc}; starting a new chain".replace("; remove it or write to another --out", "")))
            Path(store).unlink()
            result = run()
    except ValueError as exc:  # a store that is not a chain, or no finite start
        raise StudyError(str(exc)) from None
    finally:
        close()
    seconds = time.perf_counter() - started
    attrs = {"data": str(study.curves.path), "synthetic": int(study.curves.synthetic), "priors": str(study.priors.path),
             "seed": study.seed, "silo_uq_version": __version__, "seconds": seconds}
    long = progress and posterior.likelihood.n_points >= LONG_RECORD_POINTS
    blocks = max(8, posterior.likelihood.n_points // 1000) if long else 8  # a long record's progress in steps
    with count_progress(blocks, f"pointwise log-likelihood of {posterior.likelihood.n_points:,} points", "block",
                        long) as step:
        idata = post_io.inference_data(result, posterior, study, attrs=attrs, executor=executor,
                                       max_draws=max_draws, blocks=blocks, progress=step)
    if not result.converged:
        warnings.warn("; ".join(result.notes))
    return Calibration(study, posterior, result, idata, seconds)

