"""``silo-uq study``: sobol, calibrate and propagate, summarized in OUT/index.html."""
from __future__ import annotations

import time
from pathlib import Path

from ..common import (add_folds_argument, add_measured_argument, add_sampler_arguments, add_study_arguments,
                      check_folds, load_study, opened_executor, power_of_two, sampler_options, variant_names)
from ..files import Staging


def add(sub):
    """Register the command."""
    p = sub.add_parser("study", help="sobol + calibrate + propagate, and OUT/index.html: the page to read first",
                       description="The whole study: Sobol sensitivity, MCMC calibration (resumed if interrupted) and "
                                   "posterior propagation, summarized in OUT/index.html. Every input is checked "
                                   "before anything is written, and OUT keeps the previous study whole until this "
                                   "one is complete.")
    add_study_arguments(p)
    add_sampler_arguments(p)
    add_measured_argument(p)
    p.add_argument("--sobol-n-max", type=power_of_two, default=2**16, help="cap on the Sobol N (default 65536)")
    p.add_argument("--draws", type=int, default=1000, help="posterior and prior draws propagated (default 1000)")
    p.add_argument("--variants", help="also compare these variants of the mixture physics (comma-separated, or all; "
                                      "docs/guide/variants.md): compare.csv, adequacy.csv, measured.csv, compare.html, and "
                                      "index.html opens with the verdict")
    add_folds_argument(p)
    p.set_defaults(run=_run)


def _run(args) -> None:
    from ..workflow import PropagationOptions, SobolOptions, StudyOptions, run_study
    from ..workflow.study import REPLACES

    study = load_study(args)
    options = StudyOptions(sobol=SobolOptions(n=min(1024, args.sobol_n_max), n_max=args.sobol_n_max,
                                              every_qoi=bool(args.scenes)),
                           sampler=sampler_options(args), propagation=PropagationOptions(draws=args.draws),
                           variants=variant_names(args.variants) if args.variants else (),
                           folds=check_folds(args.folds))
    staging = Staging(args.out, "study", replaces=REPLACES)
    with opened_executor(args) as executor:
        result = run_study(study, options, stores=staging.resumable, executor=executor)
        started = time.perf_counter()
        result.write(staging.dir, executor, progress=True)
    staging.publish()
    times = result.times
    print(f"study: computed in {times['total']:.1f} s ("
          + ", ".join(f"{k} {v:.1f} s" for k, v in times.items() if k != "total")
          + f"), figures and files written in {time.perf_counter() - started:.1f} s; "
            f"open {Path(args.out) / 'index.html'}")
