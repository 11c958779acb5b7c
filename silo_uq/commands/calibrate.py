"""``silo-uq calibrate``: the MCMC posterior and the posterior-fit report."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .. import __version__
from ..common import UsageError, draw_figures, load_inputs, write_csv
from ..files import atomic_path, write_text


def add(sub):
    """Register the command."""
    p = sub.add_parser("calibrate", help="MCMC posterior of the parameters given digitized curves",
                       description="Sample the joint posterior (emcee) of the physical and noise parameters given "
                                   "the curves; writes OUT/posterior.nc, OUT/summary.csv and a posterior-fit report. "
                                   "An interrupted run resumes from OUT/chain.h5.")
    p.add_argument("--data", type=Path, help="tidy CSV of curves (default: the bundled SYNTHETIC dataset)")
    p.add_argument("--priors", type=Path, help="priors file (default: the bundled priors/paper.toml)")
    p.add_argument("--seed", type=int, default=2018, help="seed of the MAP ball, the moves and the draws (default 2018)")
    p.add_argument("--max-steps", type=int, default=20000, help="step budget (default 20000)")
    p.add_argument("--walkers", type=int, help="walkers (default max(32, 4 x parameters))")
    p.add_argument("--start", choices=("map", "prior"), default="map", help="start at the MAP (default) or the prior")
    p.add_argument("--min-ess", type=float, default=1000.0, help="bulk ESS every parameter must reach (default 1000)")
    p.add_argument("--errors-in-variables", action="store_true",
                   help="inflate each point's variance by (Q * time_sd_s)^2 where the data give time_sd_s")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run_calibrate)


def _run_calibrate(args) -> None:
    if args.max_steps < 100:
        raise UsageError(f"--max-steps must be at least 100, got {args.max_steps}")
    if args.walkers is not None and args.walkers < 4:
        raise UsageError(f"--walkers must be at least 4, got {args.walkers}")
    curves, prior_set = load_inputs(args)
    result, posterior, idata, seconds = calibration_stage(curves, prior_set, args)
    _write_calibration(args.out, curves, prior_set, result, posterior, idata, seconds, workers=2)
    return result, posterior, idata, seconds


def calibration_stage(curves, prior_set, args):
    """Run the calibration (resuming OUT/chain.h5) and build the InferenceData."""
    import time
    import warnings

    from uq import posterior as post_io
    from uq.calibration import Posterior, calibrate
    from uq.likelihood import Likelihood

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            likelihood = Likelihood(curves.curves, prior_set, errors_in_variables=args.errors_in_variables)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    for w in caught:
        print(f"silo-uq: warning: {w.message}", file=sys.stderr)
    posterior = Posterior(likelihood, prior_set)
    if args.walkers is not None and args.walkers < 2 * len(posterior.names):
        raise UsageError(f"--walkers must be at least twice the {len(posterior.names)} parameters")
    args.out.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    bar = tqdm(total=args.max_steps, desc="MCMC", unit="step", disable=None, file=sys.stderr, leave=False)

    def progress(done, total, tau):
        bar.update(done - bar.n)
        bar.set_postfix(tau=f"{tau:.1f}")

    started = time.perf_counter()
    try:
        result = calibrate(posterior, seed=args.seed, walkers=args.walkers, max_steps=args.max_steps,
                           start=args.start, min_ess=args.min_ess, store=args.out / "chain.h5", progress=progress)
    except ValueError as exc:  # a stored chain of another run, or no finite start
        raise UsageError(str(exc)) from None
    finally:
        bar.close()
    seconds = time.perf_counter() - started
    attrs = {"data": str(curves.path), "synthetic": int(curves.synthetic), "priors": str(prior_set.path),
             "seed": args.seed, "silo_uq_version": __version__, "seconds": seconds}
    idata = post_io.inference_data(result, posterior, seed=args.seed, attrs=attrs)
    if not result.converged:
        print(f"silo-uq: warning: {'; '.join(result.notes)}", file=sys.stderr)
    return result, posterior, idata, seconds


calibration_images: list = []  # the last calibration's figures, for the study page


def _write_calibration(out, curves, prior_set, result, posterior, idata, seconds, workers) -> None:
    from reports.page import page
    from uq import posterior as post_io

    with atomic_path(out / "posterior.nc") as tmp:
        idata.to_netcdf(str(tmp))
    table = post_io.summary(idata)
    write_csv(out / "summary.csv", table)
    images = draw_figures(calibration_figure_jobs(result, posterior), out, workers)
    facts = [f"SYNTHETIC data: {curves.path} was generated by data/make_synthetic.py, not measured"] \
        if curves.synthetic else []
    facts += [
        f"silo-uq {__version__} calibrate; data: {curves.path} ({len(posterior.likelihood.curves)} curves, "
        f"{posterior.likelihood.n_points} points); priors: {prior_set.path}",
        f"emcee: {result.samples.shape[1]} walkers, {result.steps} steps (resumed from {result.resumed_from}), "
        f"burn-in {result.burn}, thin {result.thin}, acceptance {result.acceptance:.2f}, "
        f"max tau {np.max(result.tau):.1f} steps; {'converged' if result.converged else 'NOT converged'}; "
        f"{seconds:.1f} s",
    ] + [f"left out: {cid}: {why}" for cid, why in posterior.likelihood.excluded]
    write_text(out / "calibration.html", page(
        "silo-uq posterior fit", facts, [], images,
        [("Posterior summary (94% HDI)", table),
         ("Posterior correlations (|r| > 0.5: what the data cannot tell apart)", _correlations(result))]))
    calibration_images[:] = images
    print(f"calibrate: {result.steps} steps, {'converged' if result.converged else 'NOT converged'}, "
          f"{seconds:.1f} s; wrote {out / 'posterior.nc'}, {out / 'summary.csv'} and {out / 'calibration.html'}")


def _correlations(result):
    import pandas as pd

    flat = result.samples.reshape(-1, result.samples.shape[-1])
    corr = np.corrcoef(flat.T)
    frame = pd.DataFrame(corr, columns=result.names)
    frame.insert(0, "parameter", result.names)
    return frame


def calibration_figure_jobs(result, posterior, draws: int = 200):
    """(caption, function, arguments) for the posterior-fit figures."""
    from reports import calibration as report
    from uq.propagation import mass_bands, thinned_draws

    names, samples = result.names, result.samples
    jobs = [("Traces", report.trace_plot, (names, samples)),
            ("Pairs of the physical parameters", report.corner_plot, (names, samples)),
            ("Prior against posterior", report.prior_posterior_plot, (names, samples, posterior.priors))]
    curves = posterior.likelihood.curves
    params = thinned_draws(samples, names, posterior.priors.fixed, draws, seed=0)
    grids = [np.linspace(0.0, 1.05 * c.time.max(), 120) for c in curves]
    bands = mass_bands([c.scene for c in curves], params, grids)
    at_data = mass_bands([c.scene for c in curves], params, [c.time for c in curves], (0.5,))
    for kind in dict.fromkeys(c.scene.kind for c in curves):
        fits, residuals = [], []
        for c, grid, band, median in zip(curves, grids, bands, at_data):
            if c.scene.kind != kind:
                continue
            fits.append((c.id, c.time, c.mass, grid, band[1], band[0], band[2]))
            sigma = float(np.median(params[f"sigma_{kind}"])) if f"sigma_{kind}" in params else np.nan
            residuals.append((c.id, c.time, 1e3 * (c.mass - median[0]), sigma))
        jobs.append((f"Posterior fits, {kind}", report.fit_plot, (kind, fits)))
        jobs.append((f"Residuals, {kind}", report.residual_plot, (kind, residuals)))
    return jobs
