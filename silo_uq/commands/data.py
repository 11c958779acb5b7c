"""``silo-uq check-data`` and ``silo-uq import-wpd``: validating and importing digitized curves."""
from __future__ import annotations

from pathlib import Path

from silo_uq import model
from silo_uq.uq.curves import load_curves, parse_curves, setup_columns, setup_difference
from silo_uq.uq.wpd import read_export, with_curve

from ..common import UsageError, add_setup_arguments, positive_number, setup_from_args
from ..files import write_text


def _add_check_data(sub):
    p = sub.add_parser("check-data", help="validate a tidy CSV of digitized curves",
                       description="Validate a tidy CSV (docs/guide/curves.md) and print one summary row per curve; "
                                   "exit 2 with the first problem found.")
    p.add_argument("file", type=Path, help="the tidy CSV")
    p.add_argument("--seed", type=int, default=0, help="accepted for uniformity; nothing is random here")
    p.set_defaults(run=_run_check_data)


def _run_check_data(args) -> None:
    curves = load_curves(args.file)
    print(f"{'curve':<22} {'scene':<8} {'D [mm]':>6} {'d [um]':>6} {'points':>6} {'t range [s]':>16} "
          f"{'M range [g]':>17}  set-up")
    for c in curves:
        grain = "" if c.scene.grain is None else f"{c.scene.grain * 1e6:g}"
        setup = setup_difference(c.scene.kind, setup_columns(c.scene)) or "the paper's"
        print(f"{c.id:<22} {c.scene.kind:<8} {c.scene.aperture * 1e3:>6g} {grain:>6} {len(c):>6} "
              f"{c.time.min():>7.1f} - {c.time.max():<7.1f} {1e3 * c.mass.min():>7.1f} - {1e3 * c.mass.max():<7.1f}"
              f"  {setup}" + ("" if c.reading is None else f"; read as {c.measured} (M at the nominal M0)"))
    note = " (SYNTHETIC data, says its header)" if curves.synthetic else ""
    print(f"{args.file}: {len(curves)} curves, {sum(len(c) for c in curves)} points, all valid{note}")


_TIME_UNITS = {"s": 1.0, "min": 60.0, "ms": 1e-3}


_MASS_UNITS = {"g": 1.0, "kg": 1e3, "mg": 1e-3, "frac": 1.0}  # frac: M/M0, written as mass_frac


def _add_import_wpd(sub):
    p = sub.add_parser("import-wpd", help="append a WebPlotDigitizer export to a tidy CSV",
                       description="Convert one dataset of a WebPlotDigitizer export (its CSV or JSON project "
                                   "file) into rows of the tidy CSV and append them to --to.")
    p.add_argument("export", type=Path, help="WebPlotDigitizer CSV ('export all data') or JSON project file")
    p.add_argument("--scene", required=True, choices=model.KINDS)
    p.add_argument("--aperture-mm", required=True, type=positive_number, help="orifice diameter D [mm]")
    p.add_argument("--grain-um", type=positive_number, help="grain diameter d [um] (dry and mixture)")
    p.add_argument("--curve", required=True, help="id of the new curve")
    p.add_argument("--dataset", help="which dataset of the export (required when it has several)")
    p.add_argument("--x-unit", choices=_TIME_UNITS, default="s", help="unit of the export's x axis (default s)")
    p.add_argument("--y-unit", choices=_MASS_UNITS, default="g",
                   help="unit of the export's y axis (default g; frac: M/M0, a normalized curve, kept as mass_frac)")
    p.add_argument("--replace", action="store_true", help="replace the points of a curve --to already has")
    add_setup_arguments(p)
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
    setup = {col: f"{value:g}" for col, value in setup_from_args(args, args.scene).items()}
    existing = args.to.read_bytes().decode("utf-8-sig") if args.to.exists() else ""
    rows = {"curve": args.curve, "scene": args.scene, "aperture_mm": f"{args.aperture_mm:g}",
            "grain_um": "" if args.grain_um is None else f"{args.grain_um:g}", **setup}
    mass_column = "mass_frac" if args.y_unit == "frac" else "mass_g"
    times = [f"{x * _TIME_UNITS[args.x_unit]:.12g}" for x in xs]
    values = [f"{y * _MASS_UNITS[args.y_unit]:.12g}" for y in ys]
    note = f"# {args.curve}: imported by silo-uq import-wpd from {args.export.name}, dataset {name!r}"
    text, alone = with_curve(existing, rows, times, {mass_column: values}, note, replace=args.replace,
                             where=args.to)
    # The new curve alone first, so its problems are reported against the export.
    parse_curves(alone, f"{args.export} (dataset {name!r} as curve {args.curve!r})")
    parse_curves(text, args.to)
    write_text(args.to, text)
    print(f"appended {len(times)} points of {args.export} (dataset {name!r}) as curve {args.curve!r} to {args.to}")


def add(sub):
    """Register the command(s) of this module."""
    _add_check_data(sub)
    _add_import_wpd(sub)
