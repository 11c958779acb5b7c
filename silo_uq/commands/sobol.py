"""``silo-uq sobol``: Sobol indices of the QoIs and of M(t), Q(t), and the sensitivity report."""
from __future__ import annotations

from dataclasses import dataclass

from silo_uq import model

from .. import __version__
from ..common import (UsageError, add_study_arguments, draw_figures, load_study, opened_executor, power_of_two,
                      progress_bar, write_csv)
from ..files import Staging, write_text


QOI_DEFAULT = ",".join(model.QOI_NAMES)


@dataclass(frozen=True)
class SobolOptions:
    """How far the Sobol analysis goes (see ``uq.sensitivity.sobol_indices``)."""

    qois: tuple = model.QOI_NAMES
    n: int = 1024
    n_max: int = 2**16
    tol: float = 0.02
    second_order: bool = False
    time_n: int = 256
    times: int = 20
    time_resolved: bool = True


def add(sub):
    """Register the command."""
    p = sub.add_parser("sobol", help="Sobol sensitivity of the QoIs and of M(t), Q(t)",
                       description="Sobol indices (SALib) of each QoI on each scene, sampling only the parameters "
                                   "that reach it; writes OUT/sobol.csv and a sensitivity report. Scenes: --scenes, "
                                   "else those of --data, else the paper's grid.")
    add_study_arguments(p)
    p.add_argument("--qoi", default=QOI_DEFAULT,
                   help="comma-separated QoIs (default: t_surge and flow_ratio on mixture scenes, t_empty and "
                        "q_initial on dry and water scenes; with --qoi or --scenes, every QoI named on every scene)")
    p.add_argument("--n", type=power_of_two, default=1024, help="starting base sample N (default 1024)")
    p.add_argument("--n-max", type=power_of_two, default=2**16, help="cap on N (default 65536)")
    p.add_argument("--tol", type=float, default=0.02,
                   help="target widest 95%% half-width of any total index (default 0.02)")
    p.add_argument("--second-order", action="store_true", help="also second-order indices (OUT/sobol_s2.csv)")
    p.add_argument("--time-n", type=power_of_two, default=256,
                   help="base sample N of the time-resolved indices of M(t), Q(t) (default 256)")
    p.add_argument("--times", type=int, default=20, help="times per curve for the time-resolved indices (default 20)")
    p.add_argument("--no-time-resolved", action="store_true", help="skip the time-resolved indices")
    p.set_defaults(run=_run_sobol)


def options_from(args) -> SobolOptions:
    qois = tuple(q.strip() for q in args.qoi.split(",") if q.strip())
    unknown = [q for q in qois if q not in model.QOI_NAMES]
    if unknown or not qois:
        raise UsageError(f"--qoi {args.qoi!r}: unknown {', '.join(unknown) or 'empty list'}; "
                         f"expected some of {', '.join(model.QOI_NAMES)}")
    if not args.tol >= 0:
        raise UsageError(f"--tol must be >= 0, got {args.tol}")
    if args.n > args.n_max:
        raise UsageError(f"--n {args.n} exceeds --n-max {args.n_max}")
    if args.times < 2:
        raise UsageError("--times must be >= 2")
    return SobolOptions(qois=qois, n=args.n, n_max=args.n_max, tol=args.tol, second_order=args.second_order,
                        time_n=args.time_n, times=args.times, time_resolved=not args.no_time_resolved)


def tasks_of(study, options: SobolOptions, every_qoi: bool = False):
    """(scene, QoI) tasks on the study's scenes (those it names, else its
    data's, else the paper's grid): every QoI when ``every_qoi``, else each
    kind's default QoIs (``uq.sensitivity.default_tasks``)."""
    from silo_uq.uq import sensitivity

    tasks = sensitivity.default_tasks(options.qois, study.report_scenes, every_qoi=every_qoi)
    if not tasks:
        raise UsageError(f"no scene of the study defines {', '.join(options.qois)}")
    return tasks


def _run_sobol(args) -> None:
    options = options_from(args)
    study = load_study(args, need_data=False)
    tasks = tasks_of(study, options, every_qoi=bool(args.scenes) or args.qoi != QOI_DEFAULT)
    with opened_executor(args) as executor:
        staging = Staging(args.out, "sobol")
        report = sobol_stage(study, options, tasks, staging, executor)
    staging.publish()
    print(report["summary"].replace(str(staging.dir), str(args.out)))


def sobol_stage(study, options: SobolOptions, tasks, staging, executor=None) -> dict:
    """Run the Sobol analysis and write its tables, figures and page into the
    staging folder; the page's sentences, images and facts."""
    import time

    from silo_uq.uq import sensitivity

    started = time.perf_counter()
    priors = study.priors.for_new_fill()  # a packing fraction per fill: Sobol sees a new fill's
    step, close = progress_bar(len(tasks), "Sobol QoIs")
    results = sensitivity.run_many(priors, tasks, seed=study.seed, workers=study.workers, executor=executor,
                                   progress=step, n_start=options.n, n_max=options.n_max, tol=options.tol,
                                   second_order=options.second_order)
    close()
    qoi_seconds = time.perf_counter() - started
    timed_tasks, timed = [], None
    if options.time_resolved:
        chosen = list(dict.fromkeys(scene for scene, _ in tasks))
        timed_tasks = sensitivity.time_resolved_tasks(chosen, priors, n_times=options.times)
        step, close = progress_bar(len(timed_tasks), "Sobol M(t), Q(t)")
        timed = sensitivity.run_many(priors, timed_tasks, seed=study.seed, workers=study.workers,
                                     executor=executor, progress=step, n_start=options.time_n, n_max=options.time_n)
        close()
    seconds = time.perf_counter() - started
    return _write_sobol(study, options, tasks, staging, results, timed, timed_tasks, qoi_seconds, seconds, executor)


def _write_sobol(study, options, tasks, staging, results, timed, timed_tasks, qoi_seconds, seconds, executor):
    from silo_uq.reports import sensitivity as report
    from silo_uq.reports.page import SETUP_CAPTION, page, priors_fact, setup_table
    from silo_uq.uq import sensitivity

    indices, runs = sensitivity.indices_table(results), sensitivity.runs_table(results)
    write_csv(staging.path("sobol.csv"), indices)
    write_csv(staging.path("sobol_runs.csv"), runs)
    if options.second_order:
        write_csv(staging.path("sobol_s2.csv"), sensitivity.second_order_table(results))
    time_df = None
    if timed is not None:
        time_df = sensitivity.time_table(timed, timed_tasks)
        write_csv(staging.path("sobol_time.csv"), time_df)
    images = draw_figures(report.figure_jobs(indices, time_df), staging.dir, study.workers, executor)
    done = runs[runs.evaluations > 0]
    n_range = f"{done.n_base.min()}-{done.n_base.max()}" if len(done) else "0 (no scene could be analysed)"
    facts = [
        f"silo-uq {__version__} sobol; variant {study.variant}; seed {study.seed}",
        priors_fact(study.priors_in_use()),
        f"tolerance: widest 95% half-width of any total index <= {options.tol}; N from {options.n}, cap "
        f"{options.n_max}; N reached {n_range}; {int(runs.evaluations.sum()):,} model evaluations for the QoIs",
        f"time: {qoi_seconds:.1f} s for the QoIs, {seconds:.1f} s in all (before the report)",
        "parameters whose range depends on the scene (beta: a > 0; k: D - k d > 0) are conditioned on the "
        "scene's domain; p_domain in the runs table is its prior probability",
    ]
    sentences = report.summary_sentences(indices, runs)
    scenes = list(dict.fromkeys(scene for scene, _ in tasks))
    write_text(staging.path("sensitivity.html"), page(
        "silo-uq sensitivity report", facts, sentences, images,
        [("Runs: active parameters, N reached, evaluations", runs), (SETUP_CAPTION, setup_table(scenes))]))
    summary = (f"sobol: {len(results)} scene-QoI runs, N reached {done.n_base.max() if len(done) else 0}, "
               f"{int(runs.evaluations.sum()):,} evaluations, {seconds:.1f} s; wrote "
               f"{staging.dir / 'sobol.csv'} and {staging.dir / 'sensitivity.html'}")
    return {"sentences": sentences, "images": images, "facts": facts, "summary": summary}
