"""What the cross-validation of ``compare`` costs: every variant calibrated
once (``run_comparison`` without refits), then the K-fold refits by scene
(``workflow.run_cross_validation``) on each scheduler, with the same folds,
the same seeds and the same numbers (checked), against the comparison's own
time.

    python -m benchmarks.crossval_cost [--data FILE] [--priors FILE] [--folds 5]
        [--schedulers processes,dask-local:2,dask-local:4] [--min-ess 400] [--max-steps 6000]

Writes ``benchmarks/results/crossval_cost.json``: the comparison's time, each
scheduler's time of the cross-validation and its ratio to the comparison's,
and the estimate, elpd and refits of each variant.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from silo_uq import bundled_data_path
from silo_uq.timing import machine, machine_line
from silo_uq.uq.curves import load_curves
from silo_uq.uq.executor import open_executor
from silo_uq.uq.priors import load_priors
from silo_uq.uq.study import Study
from silo_uq.workflow import SamplerOptions, run_comparison, run_cross_validation

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path(str(bundled_data_path())))
    parser.add_argument("--priors", type=Path)
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--schedulers", default="processes,dask-local:2,dask-local:4")
    parser.add_argument("--min-ess", type=float, default=400.0)
    parser.add_argument("--max-steps", type=int, default=6000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    study = Study(load_curves(args.data), load_priors(args.priors), workers=args.workers)
    options = SamplerOptions(args.max_steps, args.min_ess)
    with open_executor(args.workers) as executor:
        started = time.perf_counter()
        comparison = run_comparison(study, "all", options, executor=executor, folds=0)
        compare_seconds = time.perf_counter() - started
    runs, first = {}, None
    for scheduler in args.schedulers.split(","):
        with open_executor(args.workers, scheduler) as executor:
            started = time.perf_counter()
            cv = run_cross_validation(study, comparison.calibrations, options, args.folds, executor=executor)
            seconds = time.perf_counter() - started
        elpd = cv.by_curve.elpd.to_numpy()
        if first is None:
            first = elpd
        runs[scheduler] = {"seconds": round(seconds, 1), "ratio_to_compare": round(seconds / compare_seconds, 2),
                           "same_numbers_as_first": bool(np.array_equal(elpd, first))}
        print(f"{scheduler}: cross-validation {seconds:.0f} s, {seconds / compare_seconds:.2f} x the comparison's "
              f"{compare_seconds:.0f} s", flush=True)
    variants = {v: {"elpd": round(float(e["elpd_loo"]), 2), "se": round(float(e["se"]), 2),
                    "warning": bool(e["warning"]),
                    "psis_by_curve_max_k": round(float(comparison.crossval.elpd[v]["pareto_k"].max()), 2)}
                for v, e in cv.elpd.items()}
    refits = cv.refits.groupby("variant").agg(steps=("steps", "median"), converged=("converged", "sum"),
                                              seconds=("seconds", "median"))
    for v in variants:
        variants[v] |= {"refits_converged": int(refits.loc[v, "converged"]),
                        "median_refit_steps": int(refits.loc[v, "steps"]),
                        "median_refit_seconds": float(refits.loc[v, "seconds"]),
                        "full_chain_steps": int(comparison.calibrations[v].result.steps)}
    summary = {"data": str(args.data), "curves": len(study.curves), "folds": args.folds, "estimate": cv.estimate,
               "min_ess": args.min_ess, "max_steps": args.max_steps, "workers": args.workers,
               "compare_seconds_without_refits": round(compare_seconds, 1), "cross_validation": runs,
               "variants": variants, "machine": machine(), "machine_line": machine_line()}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "crossval_cost.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


if __name__ == "__main__":
    main()
