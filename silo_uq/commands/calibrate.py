"""``silo-uq calibrate``: the MCMC posterior and the posterior-fit report."""
from __future__ import annotations

from ..common import (UsageError, add_measured_argument, add_sampler_arguments, add_study_arguments, load_study,
                      opened_executor, sampler_options)
from ..files import Staging


def add(sub):
    """Register the command."""
    p = sub.add_parser("calibrate", help="MCMC posterior of the parameters given digitized curves",
                       description="Sample the joint posterior (emcee) of the physical and noise parameters given "
                                   "the curves; writes OUT/posterior.nc, OUT/summary.csv and a posterior-fit report. "
                                   "An interrupted run resumes its chain (OUT/.staging-calibrate/chain.h5).")
    add_study_arguments(p, scenes=False)
    add_sampler_arguments(p)
    add_measured_argument(p)
    p.add_argument("--walkers", type=int, help="walkers (default max(32, 4 x parameters))")
    p.add_argument("--start", choices=("map", "prior"), default="map", help="start at the MAP (default) or the prior")
    p.add_argument("--errors-in-variables", action="store_true",
                   help="inflate each point's variance by (Q * time_sd_s)^2 where the data give time_sd_s")
    p.set_defaults(run=_run)


def _run(args) -> None:
    from ..workflow import prepare_posterior, run_calibration

    if args.walkers is not None and args.walkers < 4:
        raise UsageError(f"--walkers must be at least 4, got {args.walkers}")
    options = sampler_options(args)
    sampler = {"walkers": args.walkers, "start": args.start, "errors_in_variables": args.errors_in_variables}
    study = load_study(args, sampler={k: v for k, v in sampler.items() if v})
    posterior = prepare_posterior(study)
    staging = Staging(args.out, "calibrate")
    with opened_executor(args) as executor:
        fit = run_calibration(study, options, posterior=posterior, store=staging.resumable("chain.h5"),
                              executor=executor)
        fit.write(staging.dir, executor, progress=True)
    staging.publish()
    print(f"calibrate: {fit.result.steps} steps, {'converged' if fit.converged else 'NOT converged'}, "
          f"{fit.seconds:.1f} s; wrote {args.out / 'posterior.nc'}, {args.out / 'summary.csv'} and "
          f"{args.out / 'calibration.html'}")
