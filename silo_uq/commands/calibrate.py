"""``silo-uq calibrate``: the MCMC posterior and the posterior-fit report."""
from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..common import UsageError, add_study_arguments, draw_figures, load_study, opened_executor, write_csv
from ..files import Staging, atomic_path, write_text


@dataclass(frozen=True)
class SamplerOptions:
    """When the MCMC stops (see ``uq.calibration.calibrate``); the settings that
    change the chain itself live in ``Study.sampler``."""

    max_steps: int = 20000
    min_ess: float = 1000.0


def add(sub):
    """Register the command."""
    p = sub.add_parser("calibrate", help="MCMC posterior of the parameters given digitized curves",
                       description="Sample the joint posterior (emcee) of the physical and noise parameters given "
                                   "the curves; writes OUT/posterior.nc, OUT/summary.csv and a posterior-fit report. "
                                   "An interrupted run resumes its chain (OUT/.staging-calibrate/chain.h5).")
    add_study_arguments(p, scenes=False)
    add_sampler_arguments(p)
    p.add_argument("--walkers", type=int, help="walkers (default max(32, 4 x parameters))")
    p.add_argument("--start", choices=("map", "prior"), default="map", help="start at the MAP (default) or the prior")
    p.add_argument("--errors-in-variables", action="store_true",
                   help="inflate each point's variance by (Q * time_sd_s)^2 where the data give time_sd_s")
    p.set_defaults(run=_run_calibrate)


def add_sampler_arguments(p) -> None:
    p.add_argument("--max-steps", type=int, default=20000, help="MCMC step budget (default 20000)")
    p.add_argument("--min-ess", type=float, default=1000.0, help="bulk ESS every parameter must reach (default 1000)")


def sampler_options(args) -> SamplerOptions:
    if args.max_steps < 100:
        raise UsageError(f"--max-steps must be at least 100, got {args.max_steps}")
    if not args.min_ess > 0:
        raise UsageError(f"--min-ess must be positive, got {args.min_ess}")
    return SamplerOptions(max_steps=args.max_steps, min_ess=args.min_ess)


def _run_calibrate(args) -> None:
    if args.walkers is not None and args.walkers < 4:
        raise UsageError(f"--walkers must be at least 4, got {args.walkers}")
    options = sampler_options(args)
    sampler = {"walkers": args.walkers, "start": args.start, "errors_in_variables": args.errors_in_variables}
    study = load_study(args, sampler={k: v for k, v in sampler.items() if v})
    with opened_executor(args) as executor:
        staging = Staging(args.out, "calibrate")
        result, posterior, idata, seconds = calibration_stage(study, options, staging, executor=executor)
        write_calibration(study, staging, result, posterior, idata, seconds, executor)
    staging.publish()
    print(f"calibrate: {result.steps} steps, {'converged' if result.converged else 'NOT converged'}, "
          f"{seconds:.1f} s; wrote {args.out / 'posterior.nc'}, {args.out / 'summary.csv'} and "
          f"{args.out / 'calibration.html'}")


def _likelihood(study):
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            likelihood = study.likelihood()
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    for w in caught:
        print(f"silo-uq: warning: {w.message}", file=sys.stderr)
    return likelihood


def prepare_posterior(study):
    """The posterior of the study (bad input raises before anything is written)."""
    from silo_uq.uq.calibration import Posterior

    posterior = Posterior(_likelihood(study), study.priors)
    walkers = study.sampler.get("walkers")
    if walkers is not None and walkers < 2 * len(posterior.names):
        raise UsageError(f"--walkers must be at least twice the {len(posterior.names)} parameters")
    return posterior


def calibration_stage(study, options: SamplerOptions, staging, posterior=None, executor=None, chain="chain.h5",
                      max_draws=None):
    """Run the calibration and build the InferenceData (of at most
    ``max_draws`` draws: :func:`~uq.posterior.inference_data`).  The chain is stored in
    the staging folder (file ``chain``); an interrupted run of the same study
    resumes it, as does a rerun of a finished one (its published chain); a
    chain of another study is set aside (the published results stay until
    this run publishes)."""
    import time

    from silo_uq.uq import posterior as post_io
    from silo_uq.uq.calibration import calibrate
    from silo_uq.uq.chainstore import ChainMismatch

    posterior = posterior or prepare_posterior(study)
    store = staging.path(chain)
    published = staging.published(chain)
    if not store.exists() and published.is_file():
        shutil.copyfile(published, store)
    from ..progress import mcmc_progress

    progress, close_progress = mcmc_progress(options.max_steps, options.min_ess)

    def run():
        return calibrate(posterior, seed=study.seed, walkers=study.sampler.get("walkers"),
                         max_steps=options.max_steps, start=study.sampler.get("start", "map"),
                         min_ess=options.min_ess, store=store, identity=study.fingerprint(), progress=progress,
                         workers=study.workers)

    started = time.perf_counter()
    try:
        try:
            result = run()
        except ChainMismatch as exc:
            print(f"silo-uq: note: {exc}; starting a new chain".replace("; remove it or write to another --out", ""),
                  file=sys.stderr)
            store.unlink()
            result = run()
    except ValueError as exc:  # a store that is not a chain, or no finite start
        raise UsageError(str(exc)) from None
    finally:
        close_progress()
    seconds = time.perf_counter() - started
    attrs = {"data": str(study.curves.path), "synthetic": int(study.curves.synthetic), "priors": str(study.priors.path),
             "seed": study.seed, "silo_uq_version": __version__, "seconds": seconds}
    idata = post_io.inference_data(result, posterior, study, attrs=attrs, executor=executor, max_draws=max_draws)
    if not result.converged:
        print(f"silo-uq: warning: {'; '.join(result.notes)}", file=sys.stderr)
    return result, posterior, idata, seconds


def synthetic_banner(curves) -> list[str]:
    """The warning line of a page whose data say they are synthetic."""
    if not curves.synthetic:
        return []
    lines = [c.lstrip("# ").strip() for c in curves.comments]
    first = next(i for i, c in enumerate(lines) if "synthetic" in c.lower())
    sentence = lines[first]
    for more in lines[first + 1:]:  # the sentence may run on over the next header lines
        if sentence.endswith((".", ")", ";")) or not more:
            break
        sentence += " " + more
    return [f"SYNTHETIC data: {curves.path} says of itself \"{sentence}\"; every result is a test of the method, "
            "not of the physics"]


def write_calibration(study, staging, result, posterior, idata, seconds, executor=None) -> list:
    """posterior.nc, summary.csv, the figures and calibration.html, into the
    staging folder; the figures as [(caption, file name)]."""
    from silo_uq.reports import verdict
    from silo_uq.reports.page import SETUP_CAPTION, page, priors_fact, priors_table, setup_table
    from silo_uq.uq import posterior as post_io

    with atomic_path(staging.path("posterior.nc")) as tmp:
        idata.to_netcdf(str(tmp))
    table = post_io.summary(idata)
    write_csv(staging.path("summary.csv"), table)
    images = draw_figures(calibration_figure_jobs(result, posterior, idata), staging.dir, study.workers, executor)
    likelihood = posterior.likelihood
    facts = synthetic_banner(study.curves) + [
        f"silo-uq {__version__} calibrate; data: {study.curves.path} ({len(likelihood.curves)} curves, "
        f"{likelihood.n_points} points); variant {study.variant}; noise {study.noise}",
        priors_fact(study.priors_in_use()),
        f"emcee: {result.samples.shape[1]} walkers, {result.steps} steps (resumed from {result.resumed_from}), "
        f"burn-in {result.burn}, thin {result.thin}, acceptance {result.acceptance:.2f}, "
        f"max tau {np.max(result.tau):.1f} steps; {'converged' if result.converged else 'NOT converged'}; "
        f"{seconds:.1f} s",
    ] + [f"left out: {cid}: {why}" for cid, why in likelihood.excluded]
    write_text(staging.path("calibration.html"), page(
        "silo-uq posterior fit", facts, [], images,
        [("Posterior summary (94% HDI)", table, "a fixed parameter: not sampled, so no ESS or R-hat"),
         ("Posterior correlations (|r| > 0.5: what the data cannot tell apart)", _correlations(result)),
         ("Priors", priors_table(study.priors_in_use())),
         (SETUP_CAPTION, setup_table([c.scene for c in likelihood.curves]))],
        verdict=[verdict.convergence(table, result.converged, result.steps)]
        + [(False, f"Left out of the fit: {cid}: {why}") for cid, why in likelihood.excluded]))
    return images


def _correlations(result):
    """Posterior correlations of the shared parameters (each curve's own are in the per-curve figure)."""
    import pandas as pd

    from silo_uq.uq.priors import split_per_curve

    shared = [j for j, n in enumerate(result.names) if split_per_curve(n) is None]
    names = [result.names[j] for j in shared]
    flat = result.samples[:, :, shared].reshape(-1, len(shared))
    frame = pd.DataFrame(np.corrcoef(flat.T), columns=names)
    frame.insert(0, "parameter", names)
    return frame


def calibration_figure_jobs(result, posterior, idata, draws: int = 200):
    """(caption, function, arguments) for the posterior-fit figures: the
    shared parameters' traces, pairs and priors, each curve's own
    parameters as intervals, and every curve against its band as the gauge
    reads it (its own t0, φ and tare included)."""
    from silo_uq.reports import calibration as report
    from silo_uq.uq.priors import noise_name, split_per_curve
    from silo_uq.uq.propagation import draws_from, mass_bands

    shared = [j for j, n in enumerate(result.names) if split_per_curve(n) is None]
    names, samples = tuple(result.names[j] for j in shared), result.samples[:, :, shared]
    jobs = [("Traces", report.trace_plot, (names, samples)),
            ("Pairs of the physical parameters", report.corner_plot, (names, samples)),
            ("Prior against posterior", report.prior_posterior_plot, (names, samples, posterior.priors))]
    if len(shared) < len(result.names):
        jobs.append(("Each curve's own parameters", report.per_curve_plot, (result.names, result.samples)))
    curves = posterior.likelihood.curves
    params = draws_from(idata, "posterior", draws, seed=0)
    panels = report.fit_panels(curves, params)
    at_data = mass_bands(curves, params, [c.time for c in curves], (0.5,))
    for kind in dict.fromkeys(c.scene.kind for c in curves):
        fits, residuals = [], []
        noise = noise_name(kind)
        for c, panel, median in zip(curves, panels, at_data):
            if c.scene.kind != kind:
                continue
            fits.append(panel)
            sigma = float(np.median(params[noise])) if noise in params else np.nan
            residuals.append((c.id, c.time, 1e3 * (panel[2] - median[0]), sigma))
        jobs.append((f"Posterior fits, {kind}", report.fit_plot, (kind, fits)))
        jobs.append((f"Residuals, {kind}", report.residual_plot, (kind, residuals)))
    return jobs
