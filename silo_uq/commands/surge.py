"""``silo-uq surge``: the opening, the surge and the flow rates on each side of it, from the data alone (docs/guide/surge.md)."""
from __future__ import annotations

from pathlib import Path

from ..common import add_scheduler_argument, load_study, opened_executor, positive_int, positive_number
from ..files import Staging


def add(sub):
    """Register the command."""
    p = sub.add_parser("surge", help="model-free t_open, t_surge, q_before, q_after and flow_ratio of each curve",
                       description="Measure from each curve alone, without the paper's equations, when the orifice "
                                   "opened (t_open) and, for mixtures, when the grains ran out (t_surge, from the "
                                   "opening) and the mean flow rates just before and after (q_before, q_after, "
                                   "flow_ratio), with 95% intervals: OUT/measured.csv and OUT/surge.png.")
    p.add_argument("--data", type=Path, help="tidy CSV of curves (default: the bundled SYNTHETIC dataset)")
    p.add_argument("--priors", type=Path, help="priors file for the observation model: noise model, t0 and "
                                               "tcorr_<kind> priors (default: the bundled priors/paper.toml)")
    p.add_argument("--window", type=positive_number, default=None,
                   help="window [s] of the mean flow rates before and after the surge (default 5)")
    p.add_argument("--seed", type=int, default=2018, help="seed of every random step (default 2018)")
    p.add_argument("--workers", type=positive_int, default=2, help="processes (default 2)")
    add_scheduler_argument(p)
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run)


def _run(args) -> None:
    from ..workflow import run_surge

    study = load_study(args, physics=False)
    staging = Staging(args.out, "surge")
    with opened_executor(args) as executor:
        result = run_surge(study, window=args.window, executor=executor)
        result.write(staging.dir, executor)
    staging.publish()
    noted = result.noted
    print(f"surge: wrote {args.out / 'measured.csv'} ({len(study.curves)} curves"
          + (f"; see the note of {', '.join(noted)}" if noted else "") + f") and {args.out / 'surge.png'}")
