"""The ``silo-uq`` command line (SPEC §5).

Every command writes only under its ``--out`` directory, atomically; bad input
gets one line on stderr and exit code 2, with nothing written.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import model
import priors

from . import __version__
from uq.curves import REQUIRED, DataError, bundled_data_path, load_curves, parse_curves
from uq.priors import PriorsError, load_priors
from uq.wpd import WPDError, read_export

from .files import atomic_path, write_text


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage too)
        raise UsageError(message)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite positive number")
    return value


def _add_simulate(sub):
    p = sub.add_parser("simulate", help="one scene's discharge curve to CSV (and PNG with --plot)",
                       description="Compute M(t), Q(t), h_s(t), h_l(t) of one scene and write OUT/curve.csv.")
    p.add_argument("--scene", required=True, choices=model.KINDS, help="what is in the silo")
    p.add_argument("--aperture-mm", required=True, type=_positive, help="orifice diameter D [mm]")
    p.add_argument("--grain-um", type=_positive, help="grain diameter d [µm] (dry and mixture)")
    for name, value in priors.NOMINAL.items():
        p.add_argument(f"--{name}", type=float, default=value, help=f"parameter {name} (default {value:g})")
    p.add_argument("--silo-diameter-mm", type=_positive, default=44.0, help="inner silo diameter [mm] (default 44)")
    p.add_argument("--fill-liquid-cm", type=_positive, default=52.0, help="initial liquid level [cm] (default 52)")
    p.add_argument("--fill-grains-cm", type=_positive, default=26.0, help="initial grain-bed height [cm] (default 26)")
    p.add_argument("--points", type=int, default=400, help="number of output times (default 400)")
    p.add_argument("--t-max", type=_positive, help="last output time [s] (default: the emptying time)")
    p.add_argument("--seed", type=int, default=0, help="accepted for uniformity; the model is deterministic")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--plot", action="store_true", help="also write OUT/curve.png")
    p.set_defaults(run=_run_simulate)


def _scene_from_args(args) -> model.Scene:
    overrides = {}
    if args.scene != "water":
        overrides["fill_grains"] = args.fill_grains_cm / 100
        if args.grain_um is None:
            raise UsageError(f"--grain-um is required for a {args.scene} scene")
    elif args.grain_um is not None:
        raise UsageError("--grain-um does not apply to a water scene")
    if args.scene != "dry":
        overrides["fill_liquid"] = args.fill_liquid_cm / 100
    try:
        return model.Scene(
            args.scene,
            aperture=args.aperture_mm / 1000,
            grain=None if args.grain_um is None else args.grain_um * 1e-6,
            silo_diameter=args.silo_diameter_mm / 1000,
            **overrides,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _run_simulate(args) -> None:
    scene = _scene_from_args(args)
    params = {name: getattr(args, name) for name in scene.parameters}
    if args.points < 2:
        raise UsageError(f"--points must be at least 2, got {args.points}")
    q = model.qoi(scene, params)
    if not q.valid[0]:
        raise UsageError(f"parameters outside the model's domain: {q.reason[0]}")
    t_max = args.t_max or float(q["t_empty"][0])
    t = np.linspace(0.0, t_max, args.points)
    if np.isfinite(q["t_surge"][0]) and q["t_surge"][0] < t_max:
        t = np.unique(np.append(t, q["t_surge"][0]))  # the break itself is on the curve
    res = model.simulate(scene, params, t)
    header = [
        "# silo-uq simulate: MODEL OUTPUT (computed, not measured)",
        f"# silo-uq {__version__}; scene: {scene.label()}",
        "# parameters: " + ", ".join(f"{k}={v:g}" for k, v in params.items()),
        f"# t_surge_s={res.t_surge[0]:.10g}, t_empty_s={res.t_empty[0]:.10g}",
    ]
    columns = np.column_stack([
        t, 1e3 * res.mass[0], 1e3 * res.flow_rate[0], 1e2 * res.level_grains[0], 1e2 * res.level_liquid[0]
    ])
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "curve.csv") as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("\n".join(header) + "\n")
            fh.write("time_s,mass_g,flow_rate_g_s,level_grains_cm,level_liquid_cm\n")
            np.savetxt(fh, columns, delimiter=",", fmt="%.12g")
    written = [args.out / "curve.csv"]
    if args.plot:
        from reports.curves import plot_curve

        with atomic_path(args.out / "curve.png") as tmp:
            plot_curve(res, tmp)
        written.append(args.out / "curve.png")
    print(f"{scene.label()}: t_surge = {res.t_surge[0]:.4g} s, t_empty = {res.t_empty[0]:.4g} s; wrote "
          + ", ".join(str(w) for w in written))


def _add_bench(sub):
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
    from benchmarks.work_precision import run

    for line in run(args.out, n_sets=args.sets, seed=args.seed, progress=lambda m: print(m, file=sys.stderr)):
        print(line)


def _add_check_data(sub):
    p = sub.add_parser("check-data", help="validate a tidy CSV of digitized curves",
                       description="Validate a tidy CSV (SPEC section 4) and print one summary row per curve; "
                                   "exit 2 with the first problem found.")
    p.add_argument("file", type=Path, help="the tidy CSV")
    p.add_argument("--seed", type=int, default=0, help="accepted for uniformity; nothing is random here")
    p.set_defaults(run=_run_check_data)


def _run_check_data(args) -> None:
    curves = load_curves(args.file)
    print(f"{'curve':<22} {'scene':<8} {'D [mm]':>6} {'d [um]':>6} {'points':>6} {'t range [s]':>16} {'M range [g]':>17}")
    for c in curves:
        grain = "" if c.scene.grain is None else f"{c.scene.grain * 1e6:g}"
        print(f"{c.id:<22} {c.scene.kind:<8} {c.scene.aperture * 1e3:>6g} {grain:>6} {len(c):>6} "
              f"{c.time.min():>7.1f} - {c.time.max():<7.1f} {1e3 * c.mass.min():>7.1f} - {1e3 * c.mass.max():<7.1f}")
    note = " (SYNTHETIC data, says its header)" if curves.synthetic else ""
    print(f"{args.file}: {len(curves)} curves, {sum(len(c) for c in curves)} points, all valid{note}")


_TIME_UNITS = {"s": 1.0, "min": 60.0, "ms": 1e-3}
_MASS_UNITS = {"g": 1.0, "kg": 1e3, "mg": 1e-3}


def _add_import_wpd(sub):
    p = sub.add_parser("import-wpd", help="append a WebPlotDigitizer export to a tidy CSV",
                       description="Convert one dataset of a WebPlotDigitizer export (its CSV or JSON project "
                                   "file) into rows of the tidy CSV and append them to --to.")
    p.add_argument("export", type=Path, help="WebPlotDigitizer CSV ('export all data') or JSON project file")
    p.add_argument("--scene", required=True, choices=model.KINDS)
    p.add_argument("--aperture-mm", required=True, type=_positive, help="orifice diameter D [mm]")
    p.add_argument("--grain-um", type=_positive, help="grain diameter d [um] (dry and mixture)")
    p.add_argument("--curve", required=True, help="id of the new curve")
    p.add_argument("--dataset", help="which dataset of the export (required when it has several)")
    p.add_argument("--x-unit", choices=_TIME_UNITS, default="s", help="unit of the export's x axis (default s)")
    p.add_argument("--y-unit", choices=_MASS_UNITS, default="g", help="unit of the export's y axis (default g)")
    p.add_argument("--to", required=True, type=Path, help="tidy CSV to append to (created if missing)")
    p.add_argument("--seed", type=int, default=0, help="accepted for uniformity; nothing is random here")
    p.set_defaults(run=_run_import_wpd)


def _run_import_wpd(args) -> None:
    if not args.curve.strip() or "," in args.curve:
        raise UsageError(f"--curve {args.curve!r}: give a non-empty id without commas")
    datasets = read_export(args.export)
    if args.dataset is None:
        if len(datasets) > 1:
            names = ", ".join(repr(n) for n, _, _ in datasets)
            raise UsageError(f"{args.export} has {len(datasets)} datasets ({names}); choose one with --dataset")
        name, xs, ys = datasets[0]
    else:
        matches = [d for d in datasets if d[0] == args.dataset]
        if not matches:
            raise UsageError(f"{args.export} has no dataset {args.dataset!r}; it has "
                             + ", ".join(repr(n) for n, _, _ in datasets))
        name, xs, ys = matches[0]
    existing = args.to.read_bytes().decode("utf-8-sig") if args.to.exists() else ""
    header_line = next((ln for ln in existing.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), None)
    columns = [c.strip() for c in header_line.split(",")] if header_line else list(REQUIRED)
    grain = "" if args.grain_um is None else f"{args.grain_um:g}"
    new_rows = []
    for x, y in zip(xs, ys):
        row = {"curve": args.curve, "scene": args.scene, "aperture_mm": f"{args.aperture_mm:g}", "grain_um": grain,
               "time_s": f"{x * _TIME_UNITS[args.x_unit]:.12g}", "mass_g": f"{y * _MASS_UNITS[args.y_unit]:.12g}"}
        new_rows.append(",".join(row.get(c, "") for c in columns))
    provenance = f"# {args.curve}: imported by silo-uq import-wpd from {args.export.name}, dataset {name!r}"
    if existing:
        text = existing.rstrip("\n") + "\n" + provenance + "\n" + "\n".join(new_rows) + "\n"
    else:
        text = provenance + "\n" + ",".join(columns) + "\n" + "\n".join(new_rows) + "\n"
    # The new curve alone first, so its problems are reported against the export.
    parse_curves(provenance + "\n" + ",".join(columns) + "\n" + "\n".join(new_rows) + "\n",
                 f"{args.export} (dataset {name!r} as curve {args.curve!r})")
    parse_curves(text, args.to)
    write_text(args.to, text)
    print(f"appended {len(new_rows)} points of {args.export} (dataset {name!r}) as curve {args.curve!r} to {args.to}")


def _power_of_two(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 2 or value & (value - 1):
        raise argparse.ArgumentTypeError(f"{value} is not a power of two >= 2")
    return value


def _parse_scenes(text: str) -> list:
    """``mixture`` (the kind's paper grid) or ``mixture:4.3:250``, comma-separated."""
    scenes = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        kind, *sizes = item.split(":")
        if kind not in model.KINDS:
            raise UsageError(f"--scenes {item!r}: unknown kind {kind!r}; expected one of {', '.join(model.KINDS)}")
        if not sizes:
            scenes += model.paper_grid(kind)
            continue
        try:
            values = [float(s) for s in sizes]
            scenes.append(model.Scene(kind, values[0] * 1e-3, values[1] * 1e-6 if len(values) > 1 else None))
        except (ValueError, IndexError) as exc:
            raise UsageError(f"--scenes {item!r}: {exc}; write kind:D_mm[:d_um], e.g. mixture:4.3:250") from None
    if not scenes:
        raise UsageError("--scenes names no scene")
    return scenes


def _add_sobol(sub):
    p = sub.add_parser("sobol", help="Sobol sensitivity of the QoIs and of M(t), Q(t)",
                       description="Sobol indices (SALib) of each QoI on each scene, sampling only the parameters "
                                   "that reach it; writes OUT/sobol.csv and a sensitivity report.")
    p.add_argument("--priors", type=Path, help="priors file (default: the bundled priors/paper.toml)")
    p.add_argument("--qoi", default="t_surge,flow_ratio,t_empty,q_initial",
                   help="comma-separated QoIs (default: all four; t_surge and flow_ratio on the mixture grid, "
                        "t_empty and q_initial on the dry and water scenes)")
    p.add_argument("--scenes", help="comma-separated scenes: a kind (its paper grid) or kind:D_mm[:d_um]")
    p.add_argument("--n", type=_power_of_two, default=1024, help="starting base sample N (default 1024)")
    p.add_argument("--n-max", type=_power_of_two, default=2**16, help="cap on N (default 65536)")
    p.add_argument("--tol", type=float, default=0.02,
                   help="target widest 95%% half-width of any total index (default 0.02)")
    p.add_argument("--second-order", action="store_true", help="also second-order indices (OUT/sobol_s2.csv)")
    p.add_argument("--time-n", type=_power_of_two, default=256,
                   help="base sample N of the time-resolved indices of M(t), Q(t) (default 256)")
    p.add_argument("--times", type=int, default=20, help="times per curve for the time-resolved indices (default 20)")
    p.add_argument("--no-time-resolved", action="store_true", help="skip the time-resolved indices")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    p.add_argument("--seed", type=int, default=2018, help="seed of the Sobol sequence and bootstrap (default 2018)")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run_sobol)


def _progress(total, what):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=what, unit="run", disable=None, file=sys.stderr, leave=False)
    return bar.update, bar.close


def _figure_saver(out):
    import matplotlib.pyplot as plt

    def save(fig, name):
        with atomic_path(out / name) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
        plt.close(fig)
        return name

    return save


def _draw_one(job):
    caption, draw, arguments, out = job
    return caption, draw(*arguments, _figure_saver(out))


def _draw(jobs, out, workers):
    """Draw the report's figures (each job one figure) on ``workers``
    processes; [(caption, file name)] in job order."""
    jobs = [(*job, out) for job in jobs]
    if workers <= 1 or len(jobs) <= 1:
        return [_draw_one(job) for job in jobs]
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(workers) as pool:
        return pool.map(_draw_one, jobs, chunksize=1)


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
    scenes = _parse_scenes(args.scenes) if args.scenes else None
    prior_set = load_priors(args.priors)
    tasks = sensitivity.default_tasks(qois, scenes)
    if not tasks:
        raise UsageError(f"no scene defines {', '.join(qois)}")
    started = time.perf_counter()
    step, close = _progress(len(tasks), "Sobol QoIs")
    results = sensitivity.run_many(prior_set, tasks, seed=args.seed, workers=args.workers, progress=step,
                                   n_start=args.n, n_max=args.n_max, tol=args.tol, second_order=args.second_order)
    close()
    qoi_seconds = time.perf_counter() - started
    timed_tasks, timed = [], None
    if not args.no_time_resolved:
        chosen = list(dict.fromkeys(scene for scene, _ in tasks))
        timed_tasks = sensitivity.time_resolved_tasks(chosen, prior_set, n_times=args.times)
        step, close = _progress(len(timed_tasks), "Sobol M(t), Q(t)")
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
    _write_csv(out / "sobol.csv", indices)
    _write_csv(out / "sobol_runs.csv", runs)
    if args.second_order:
        _write_csv(out / "sobol_s2.csv", sensitivity.second_order_table(results))
    time_df = None
    if timed is not None:
        time_df = sensitivity.time_table(timed, timed_tasks)
        _write_csv(out / "sobol_time.csv", time_df)
    images = _draw(report.figure_jobs(indices, time_df), out, args.workers)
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


def _write_csv(path, frame) -> None:
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")


def _add_calibrate(sub):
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


def _load_inputs(args):
    curves = load_curves(args.data or bundled_data_path())
    prior_set = load_priors(args.priors)
    return curves, prior_set


def _run_calibrate(args) -> None:
    if args.max_steps < 100:
        raise UsageError(f"--max-steps must be at least 100, got {args.max_steps}")
    if args.walkers is not None and args.walkers < 4:
        raise UsageError(f"--walkers must be at least 4, got {args.walkers}")
    curves, prior_set = _load_inputs(args)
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
    _write_csv(out / "summary.csv", table)
    images = _draw(calibration_figure_jobs(result, posterior), out, workers)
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


def _add_propagate(sub):
    p = sub.add_parser("propagate", help="posterior QoIs on every scene, credible bands and the paper's claims",
                       description="Push posterior (and prior) draws through the model: OUT/qoi.csv, credible bands "
                                   "of M(t), Q(t), Q(h_s), posterior-predictive coverage and the paper's claims.")
    p.add_argument("--posterior", required=True, type=Path, help="posterior.nc written by silo-uq calibrate")
    p.add_argument("--draws", type=int, default=1000, help="posterior and prior draws (default 1000)")
    p.add_argument("--band-draws", type=int, default=400, help="draws for the curve bands (default 400)")
    p.add_argument("--seed", type=int, default=2018, help="seed of the draws (default 2018)")
    p.add_argument("--workers", type=int, default=2, help="processes for the figures (default 2)")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run_propagate)


def _run_propagate(args) -> None:
    from uq import posterior as post_io

    if args.draws < 10 or args.band_draws < 10:
        raise UsageError("--draws and --band-draws must be at least 10")
    try:
        idata = post_io.load(args.posterior)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    summary = propagation_stage(idata, args)
    write_propagation(args.out, summary, args.workers)
    print(f"propagate: wrote {args.out / 'qoi.csv'}, {args.out / 'claims.csv'}, {args.out / 'coverage.csv'} and "
          f"{len(summary['images'])} figures")


def _curves_of(idata):
    """The calibration's curves, rebuilt from the InferenceData."""
    import json

    from uq.curves import Curve

    curves = []
    for meta in json.loads(idata.attrs["curves"]):
        scene = model.Scene(meta["kind"], meta["aperture"], meta["grain"])
        mass = idata.observed_data[f"mass_{meta['id']}"].values
        time_s = idata.constant_data[f"time_{meta['id']}"].values
        sd_name = f"mass_sd_{meta['id']}"
        sd = idata.constant_data[sd_name].values if sd_name in idata.constant_data else None
        curves.append(Curve(id=meta["id"], scene=scene, time=time_s, mass=mass, mass_sd=sd))
    return curves


def propagation_stage(idata, args):
    """Tables and figure jobs of the propagation (nothing written yet)."""
    import time

    import pandas as pd

    from reports import propagation as report
    from uq import propagation

    started = time.perf_counter()
    post = propagation.draws_from(idata, "posterior", args.draws, args.seed)
    prior = propagation.draws_from(idata, "prior", args.draws, args.seed + 1)
    curves = _curves_of(idata)
    scenes = propagation.unique_scenes(propagation.paper_scenes() + [c.scene for c in curves])
    qoi = propagation.qoi_table(scenes, post, prior)
    claims = pd.DataFrame([{**c, "prior_probability": p["probability"], "posterior_probability": c["probability"]}
                           for c, p in zip(propagation.claims(post), propagation.claims(prior))])
    claims = claims[["claim", "prior_probability", "posterior_probability"] + (["median"] if "median" in claims else [])]
    noise = {n: post[n] for n in post if n.startswith("sigma_")}
    coverage = propagation.predictive_coverage(curves, post, noise, args.seed)
    band_params = {k: v[: args.band_draws] for k, v in post.items()}
    data_by_scene = {propagation.scene_key(c.scene): (c.time, c.mass) for c in curves}
    jobs = [(f"{report.QOI_LABELS[q]} across the grid", report.qoi_grid, (qoi, q)) for q in ("t_surge", "flow_ratio")]
    for kind in model.KINDS:
        panels = []
        for scene in [s for s in scenes if s.kind == kind]:
            bands = propagation.curve_bands(scene, band_params)
            if bands is not None:
                panels.append((scene.label().split(" ", 1)[1], bands, data_by_scene.get(propagation.scene_key(scene))))
        for what in ("mass", "flow_rate") + (("flow_at_level",) if kind == "mixture" else ()):
            if panels:
                jobs.append((f"Bands of {what}, {kind}", report.band_plot, (kind, what, panels)))
    return {"qoi": qoi, "claims": claims, "coverage": coverage, "jobs": jobs, "images": [],
            "seconds": time.perf_counter() - started}


def write_propagation(out, summary, workers) -> None:
    out.mkdir(parents=True, exist_ok=True)
    _write_csv(out / "qoi.csv", summary["qoi"])
    _write_csv(out / "claims.csv", summary["claims"])
    _write_csv(out / "coverage.csv", summary["coverage"])
    summary["images"] = _draw(summary["jobs"], out, workers)


def _add_study(sub):
    p = sub.add_parser("study", help="sobol + calibrate + propagate, and OUT/index.html: the page to read first",
                       description="The whole study: Sobol sensitivity, MCMC calibration (resumed if interrupted) and "
                                   "posterior propagation, summarized in OUT/index.html.")
    p.add_argument("--data", type=Path, help="tidy CSV of curves (default: the bundled SYNTHETIC dataset)")
    p.add_argument("--priors", type=Path, help="priors file (default: the bundled priors/paper.toml)")
    p.add_argument("--seed", type=int, default=2018, help="seed of every random step (default 2018)")
    p.add_argument("--max-steps", type=int, default=20000, help="MCMC step budget (default 20000)")
    p.add_argument("--min-ess", type=float, default=1000.0, help="bulk ESS every parameter must reach (default 1000)")
    p.add_argument("--sobol-n-max", type=_power_of_two, default=2**16, help="cap on the Sobol N (default 65536)")
    p.add_argument("--draws", type=int, default=1000, help="posterior and prior draws propagated (default 1000)")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run_study)


def _run_study(args) -> None:
    import time

    from importlib.metadata import version

    from reports.page import page
    from uq import posterior as post_io

    curves, prior_set = _load_inputs(args)  # bad input: exit 2 before anything is written
    parser = build_parser()
    common = ["--seed", str(args.seed), "--out", str(args.out), "--workers", str(args.workers)]
    if args.priors:
        common += ["--priors", str(args.priors)]
    times = {}
    started = time.perf_counter()
    sobol_args = parser.parse_args(["sobol", *common, "--n-max", str(args.sobol_n_max)])
    if sobol_args.n > sobol_args.n_max:
        sobol_args.n = sobol_args.n_max
    sensitivity = sobol_args.run(sobol_args)
    times["sensitivity (sobol)"] = time.perf_counter() - started
    cal_args = parser.parse_args(["calibrate", *common[:4], *(["--priors", str(args.priors)] if args.priors else []),
                                  "--max-steps", str(args.max_steps), "--min-ess", str(args.min_ess)]
                                 + (["--data", str(args.data)] if args.data else []))
    mark = time.perf_counter()
    result, posterior, idata, _ = cal_args.run(cal_args)
    times["calibration (MCMC + report)"] = time.perf_counter() - mark
    mark = time.perf_counter()
    prop_args = parser.parse_args(["propagate", "--posterior", str(args.out / "posterior.nc"), "--draws",
                                   str(args.draws), *common])
    summary = propagation_stage(idata, prop_args)
    write_propagation(args.out, summary, args.workers)
    times["propagation (QoIs, bands, claims)"] = time.perf_counter() - mark
    times["total"] = time.perf_counter() - started
    table = post_io.summary(idata)
    qoi = summary["qoi"]
    headline = qoi[(qoi.kind == "mixture") & qoi.qoi.isin(["t_surge", "flow_ratio"])]
    coverage = summary["coverage"]
    mean_coverage = coverage.drop(columns=["aperture_mm", "grain_um", "points"]).groupby("kind").mean(numeric_only=True)
    facts = ([f"SYNTHETIC data: {curves.path} was generated by silo-uq's own model (data/make_synthetic.py), "
              "not measured; every result below is a test of the method, not of the physics"]
             if curves.synthetic else [])
    facts += [f"data: {curves.path}: {len(curves)} curves, {sum(len(c) for c in curves)} points"]
    facts += [f"data header: {line.lstrip('# ')}" for line in curves.comments[:6]]
    facts += [f"priors: {prior_set.path}",
              "versions: " + ", ".join(f"{name} {version(name)}" for name in
                                       ("silo-uq", "numpy", "scipy", "SALib", "emcee", "arviz", "pandas")),
              f"seed {args.seed} for every stage; MCMC {result.steps} steps x {result.samples.shape[1]} walkers "
              f"(resumed from step {result.resumed_from}), {'converged' if result.converged else 'NOT converged'}",
              "stage times: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()),
              "details: sensitivity.html (Sobol), calibration.html (posterior fit); tables: sobol.csv, summary.csv, "
              "qoi.csv, claims.csv, coverage.csv"]
    claims = summary["claims"]
    findings = sensitivity["sentences"] + [
        f"{row.claim}: probability {row.prior_probability:.2f} under the prior, {row.posterior_probability:.2f} "
        f"under the posterior" + (" - the model cannot reproduce this claim" if row.posterior_probability < 0.05
                                   else "") for row in claims.itertuples()]
    images = (summary["images"][:2] + [img for img in sensitivity["images"] if "heatmap_mixture" in img[1]]
              + [img for img in calibration_images if "fit_mixture" in img[1] or "corner" in img[1]]
              + summary["images"][2:])
    prior_table = _priors_table(prior_set)
    write_text(args.out / "index.html", page(
        "silo-uq study: surge timing and flow-rate ratio of a silo discharging grains and water", facts, findings,
        images, [("The paper's claims: probability under prior and posterior", claims),
                 ("Posterior summary (94% HDI)", table),
                 ("Posterior t_surge [s] and flow_ratio across the grid", headline),
                 ("Posterior-predictive coverage (share of data points inside each band), mean per kind",
                  mean_coverage.reset_index()),
                 ("Priors", prior_table)]))
    print(f"study: {times['total']:.1f} s ({', '.join(f'{k} {v:.1f} s' for k, v in times.items() if k != 'total')});"
          f" open {args.out / 'index.html'}")


def _priors_table(prior_set):
    import pandas as pd

    rows = [{"parameter": n, "dist": p.dist, "arguments": ", ".join(f"{k}={v:g}" for k, v in p.args.items()),
             "source": p.source} for n, p in prior_set.free.items()]
    rows += [{"parameter": n, "dist": "fixed", "arguments": f"value={v:g}", "source": prior_set.sources[n]}
             for n, v in prior_set.fixed.items()]
    return pd.DataFrame(rows)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="silo-uq", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"silo-uq {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_simulate(sub)
    _add_bench(sub)
    _add_check_data(sub)
    _add_import_wpd(sub)
    _add_sobol(sub)
    _add_calibrate(sub)
    _add_propagate(sub)
    _add_study(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        args.run(args)
    except (UsageError, DataError, PriorsError, WPDError) as exc:
        print(f"silo-uq: error: {exc}", file=sys.stderr)
        return 2
    return 0
