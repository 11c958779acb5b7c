"""``silo-uq bench``: the work-precision report of the forward model."""
from __future__ import annotations

import sys
from pathlib import Path

from ..common import UsageError


def add(sub):
    """Register the command."""
    p = sub.add_parser("bench", help="the speed-against-error report of the forward model",
                       description="Work-precision of model.qoi against solve_ivp on the normal scene and the "
                                   "hard cases; writes OUT/work_precision.csv, .png and .txt.")
    p.add_argument("--sets", type=int, default=10, help="parameter sets per case (default 10)")
    p.add_argument("--seed", type=int, default=2018, help="seed of the parameter draws (default 2018)")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run_bench)


def _run_bench(args) -> None:
    if args.sets < 1:
        raise UsageError(f"--sets must be at least 1, got {args.sets}")
    from silo_uq.work_precision import run

    for line in run(args.out, n_sets=args.sets, seed=args.seed, progress=lambda m: print(m, file=sys.stderr)):
        print(line)
