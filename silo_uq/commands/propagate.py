"""``silo-uq propagate``: posterior QoIs on every scene, credible bands, coverage and the paper's claims."""
from __future__ import annotations

from pathlib import Path

from silo_uq.uq.study import parse_scenes

from ..common import SCENES_HELP, UsageError, add_scheduler_argument, opened_executor, positive_int
from ..files import Staging


def add(sub):
    """Register the command."""
    p = sub.add_parser("propagate", help="posterior QoIs on every scene, credible bands and the paper's claims",
                       description="Push posterior (and prior) draws through the model: OUT/qoi.csv, credible bands "
                                   "of M(t), Q(t), Q(h_s), posterior-predictive coverage and the paper's claims.")
    p.add_argument("--posterior", required=True, type=Path, help="posterior.nc written by silo-uq calibrate")
    p.add_argument("--draws", type=int, default=1000, help="posterior and prior draws (default 1000)")
    p.add_argument("--band-draws", type=int, default=400, help="draws for the curve bands (default 400)")
    p.add_argument("--scenes", help=SCENES_HELP.replace("the data's own scenes", "the calibration's scenes"))
    p.add_argument("--seed", type=int, help="seed of the draws (default: the calibration's)")
    p.add_argument("--workers", type=positive_int, default=2, help="processes for the figures (default 2)")
    add_scheduler_argument(p)
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run)


def _run(args) -> None:
    from silo_uq.uq import posterior as post_io

    from ..workflow import PropagationOptions, run_propagation
    from ..workflow.propagation import check_evaluable

    options = PropagationOptions(draws=args.draws, band_draws=args.band_draws)
    try:
        idata = post_io.load(args.posterior)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    study = post_io.study_of(idata)
    changes = {"workers": args.workers}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.scenes:
        changes["scenes"] = tuple(parse_scenes(args.scenes, study))
    study = study.replace(**changes)
    check_evaluable(study, idata)
    staging = Staging(args.out, "propagate")
    with opened_executor(args) as executor:
        result = run_propagation(study, idata, options)
        drawn = result.write(staging.dir, executor)
    staging.publish()
    print(f"propagate: wrote {args.out / 'qoi.csv'}, {args.out / 'claims.csv'}, {args.out / 'coverage.csv'} and "
          f"{len(drawn)} figures")
