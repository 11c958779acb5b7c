"""``silo-uq compare``: which variant of the mixture physics the data prefer,
and, curve by curve, where each fails (docs/guide/variants.md)."""
from __future__ import annotations

from pathlib import Path

from ..common import (add_folds_argument, add_measured_argument, add_sampler_arguments, add_study_arguments,
                      check_folds, load_study, opened_executor, sampler_options, variant_names)
from ..files import Staging


def add(sub):
    """Register the command."""
    p = sub.add_parser("compare", help="which variant of the mixture physics the data prefer, and where each fails",
                       description="Calibrate each variant on the curves, rank them by how well each predicts a whole "
                                   "curve it has not seen (PSIS-LOO by curve, or K-fold refits by scene where PSIS "
                                   "cannot weigh a curve: OUT/compare.csv, OUT/elpd_by_curve.csv), "
                                   "and judge each curve's measured surge time and flow ratio against each "
                                   "variant's prediction (OUT/adequacy.csv, OUT/compare.html). The measurements "
                                   "are those of `silo-uq surge` (run here unless --surge-measured gives them).")
    add_study_arguments(p, scenes=False, variant=False)
    p.add_argument("--variants", default="all", help="comma-separated variants of the mixture physics, or all "
                                                     "(default: all registered)")
    p.add_argument("--surge-measured", type=Path, help="measured.csv of `silo-uq surge` on the same data (default: "
                                                       "measure the curves here)")
    add_measured_argument(p)
    add_sampler_arguments(p)
    add_folds_argument(p)
    p.set_defaults(run=_run)


def _run(args) -> None:
    from ..workflow import check_variants, read_surge, run_comparison
    from ..workflow.comparison import check_comparable

    variants = check_variants(variant_names(args.variants))
    options = sampler_options(args)
    folds = check_folds(args.folds)
    study = load_study(args)
    check_comparable(study, variants)
    surge = read_surge(args.surge_measured, study.curves) if args.surge_measured else None
    staging = Staging(args.out, "compare")
    with opened_executor(args) as executor:
        result = run_comparison(study, variants, options, surge=surge, stores=staging.resumable,
                                executor=executor, folds=folds)
        result.write(staging.dir, executor)
    staging.publish()
    misfits, unconverged = result.misfits(), result.unconverged
    print(f"compare: {result.crossval.estimate} prefers {result.preferred}; misfit curves: "
          + ", ".join(f"{v} {misfits.get(v, 0)}" for v in variants)
          + (f"; NOT converged: {', '.join(unconverged)} ({len(unconverged)} of {len(variants)} chains)"
             if unconverged else "; every chain converged") + f"; open {args.out / 'compare.html'}")
    print(f"compare: {result.next_step}")
