"""``silo-uq sobol``: Sobol indices of the QoIs and of M(t), Q(t), and the sensitivity report."""
from __future__ import annotations

from pathlib import Path

import model
from uq.priors import load_priors

from .. import __version__
from ..common import UsageError, draw_figures, parse_scenes, power_of_two, progress_bar, write_csv
from ..files import write_text


def add(sub):
    """Register the command."""
    p = sub.add_parser("sobol", help="Sobol sensitivity of the QoIs and of M(t), Q(t)",
                       description="Sobol indices (SALib) of each QoI on each scene, sampling only the parameters "
                                   "that reach it; writes OUT/sobol.csv and a sensitivity report.")
    p.add_argument("--priors", type=Path, help="priors file (default: the bundled priors/paper.toml)")
    p.add_argument("--qoi", default="t_surge,flow_ratio,t_empty,q_initial",
                   help="comma-separated QoIs (default: all four; t_surge and flow_ratio on the mixture grid, "
                        "t_empty and q_initial on the dry and water scenes)")
    p.add_argument("--scenes", help="comma-separated scenes: a kind (its paper grid) or kind:D_mm[:d_um]")
    p.add_argument("--n", type=power_of_two, default=1024, help="starting base sample N (default 1024)")
    p.add_argument("--n-max", type=power_of_two, default=2**16, help="cap on N (default 65536)")
    p.add_argument("--tol", type=float, default=0.02,
                   help="target widest 95%% half-width of any total index (default 0.02)")
    p.add_argument("--second-order", action="store_true", help="also second-order indices (OUT/sobol_s2.csv)")
    p.add_argument("--time-n", type=power_of_two, default=256,
                   help="base sample N of the time-resolved indices of M(t), Q(t) (default 256)")
    p.add_argument("--times", type=int, default=20, help="times per curve for the time-resolved indices (default 20)")
    p.add_argument("--no-time-resolved", action="store_true", help="skip the time-resolved indices")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    p.add_argument("--seed", type=int, default=2018, help="seed of the Sobol sequence and bootstrap (default 2018)")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run_sobol)


def _run_sobol(args) -> None:
    import time

    from uq import sensitivity

    qois = [q.strip() for q in args.qoi.split(",") if q.strip()]
    unknown = [q for q in qois if q not in model.QOI_NAMES]
    if unknown or not qois:
        raise UsageError(f"--qoi {args.qoi!r}: unknown {', '.join(unknown) or 'empty list'}; "
                         f"expected some of {', '.join(model.QOI_NAMES)}")
    if not args.tol >= 0:
        raise UsageError(f"--tol must be >= 0, got {args.tol}")
    if args.n > args.n_max:
        raise UsageError(f"--n {args.n} exceeds --n-max {args.n_max}")
    if args.times < 2 or args.workers < 1:
        raise UsageError("--times must be >= 2 and --workers >= 1")
    scenes = parse_scenes(args.scenes) if args.scenes else None
    prior_set = load_priors(args.priors)
    tasks = sensitivity.default_tasks(qois, scenes)
    if not tasks:
        raise UsageError(f"no scene defines {', '.join(qois)}")
    started = time.perf_counter()
    step, close = progress_bar(len(tasks), "Sobol QoIs")
    results = sensitivity.run_many(prior_set, tasks, seed=args.seed, workers=args.workers, progress=step,
                                   n_start=args.n, n_max=args.n_max, tol=args.tol, second_order=args.second_order)
    close()
    qoi_seconds = time.perf_counter() - started
    timed_tasks, timed = [], None
    if not args.no_time_resolved:
        chosen = list(dict.fromkeys(scene for scene, _ in tasks))
        timed_tasks = sensitivity.time_resolved_tasks(chosen, prior_set, n_times=args.times)
        step, close = progress_bar(len(timed_tasks), "Sobol M(t), Q(t)")
        timed = sensitivity.run_many(prior_set, timed_tasks, seed=args.seed, workers=args.workers, progress=step,
                                     n_start=args.time_n, n_max=args.time_n)
        close()
    seconds = time.perf_counter() - started
    return _write_sobol(args, prior_set, results, timed, timed_tasks, qoi_seconds, seconds)


def _write_sobol(args, prior_set, results, timed, timed_tasks, qoi_seconds, seconds):
    from reports import sensitivity as report
    from reports.page import page
    from uq import sensitivity

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    indices, runs = sensitivity.indices_table(results), sensitivity.runs_table(results)
    write_csv(out / "sobol.csv", indices)
    write_csv(out / "sobol_runs.csv", runs)
    if args.second_order:
        write_csv(out / "sobol_s2.csv", sensitivity.second_order_table(results))
    time_df = None
    if timed is not None:
        time_df = sensitivity.time_table(timed, timed_tasks)
        write_csv(out / "sobol_time.csv", time_df)
    images = draw_figures(report.figure_jobs(indices, time_df), out, args.workers)
    done = runs[runs.evaluations > 0]
    facts = [
        f"silo-uq {__version__} sobol; priors: {prior_set.path}; seed {args.seed}",
        f"tolerance: widest 95% half-width of any total index <= {args.tol}; N from {args.n}, cap {args.n_max}; "
        f"N reached {done.n_base.min() if len(done) else 0}-{done.n_base.max() if len(done) else 0}; "
        f"{int(runs.evaluations.sum()):,} model evaluations for the QoIs",
        f"time: {qoi_seconds:.1f} s for the QoIs, {seconds:.1f} s in all (before the report)",
        "beta is conditioned on the scene's domain (a > 0); p_domain in the runs table is its prior probability",
    ]
    write_text(out / "sensitivity.html", page("silo-uq sensitivity report", facts, report.summary_sentences(indices, runs),
                                              images, [("Runs: active parameters, N reached, evaluations", runs)]))
    print(f"sobol: {len(results)} scene-QoI runs, N reached {done.n_base.max() if len(done) else 0}, "
          f"{int(runs.evaluations.sum()):,} evaluations, {seconds:.1f} s; wrote {out / 'sobol.csv'} and "
          f"{out / 'sensitivity.html'}")
    return {"sentences": report.summary_sentences(indices, runs), "images": images, "facts": facts}
