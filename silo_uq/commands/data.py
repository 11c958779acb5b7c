"""``silo-uq check-data`` and ``silo-uq import-wpd``: validating and importing digitized curves."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from silo_uq import model
from silo_uq.uq.curves import DataError, load_curves, parse_curves, scene_from_columns, setup_columns, setup_difference
from silo_uq.uq.wpd import read_export, with_curve

from ..common import UsageError, add_setup_arguments, positive_number, setup_from_args
from ..files import write_text


def _add_check_data(sub):
    p = sub.add_parser("check-data", help="validate a tidy CSV of digitized curves",
                       description="Validate a tidy CSV (docs/guide/curves.md) and print one summary row per curve; "
                                   "exit 2 with the first problem found.")
    p.add_argument("file", type=Path, help="the tidy CSV")
    p.add_argument("--priors", type=Path, help="also check the curves under this priors file's observation model, "
                                               "as calibrate would (default: the bundled priors/paper.toml)")
    p.add_argument("--seed", type=int, default=0, help="accepted for uniformity; nothing is random here")
    p.set_defaults(run=_run_check_data)


def _run_check_data(args) -> None:
    import warnings

    from silo_uq.uq.priors import load_priors
    from silo_uq.uq.study import Study, StudyError
    from silo_uq.uq.surge import points_needed

    curves = load_curves(args.file)
    priors = load_priors(args.priors)
    try:  # what calibrate checks of the data under the observation model (two readings at one time under OU, ...)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a curve outside the model's domain is the calibration's to report
            Study(curves, priors, physics=False).likelihood()
    except (StudyError, ValueError) as exc:
        raise UsageError(f"{args.file}: under the {priors.noise_model} noise model of {priors.path}: {exc}") from None
    print(f"{'curve':<22} {'scene':<8} {'D [mm]':>6} {'d [µm]':>6} {'points':>6} {'t range [s]':>16} "
          f"{'M range [g]':>17}  observes; set-up")
    for c in curves:
        grain = "" if c.scene.grain is None else f"{c.scene.grain * 1e6:g}"
        setup = setup_difference(c.scene.kind, setup_columns(c.scene)) or "the paper's"
        times = "steady (no time)" if c.steady else f"{c.time.min():>7.1f} - {c.time.max():<7.1f}"
        masses = (f"{1e3 * c.mass.min():>7.1f} - {1e3 * c.mass.max():<7.1f}" if c.mass is not None else "—")
        observes = ", ".join(f"{name} ({c.observed(name)[0].size})" for name in c.observables)
        print(f"{c.id:<22} {c.scene.kind:<8} {c.scene.aperture * 1e3:>6g} {grain:>6} {len(c):>6} {times:>16} "
              f"{masses:>17}  {observes}; {setup}"
              + ("" if c.reading is None else f"; read as {c.measured} (M at the nominal M0)"))
    short = [c for c in curves if c.mass is not None and len(c) < points_needed(c.scene.kind)]
    for c in short:
        print(f"note: {c.id}: {len(c)} points; `silo-uq surge` needs {points_needed(c.scene.kind)} to measure a "
              f"{c.scene.kind} curve (calibrate can use it)")
    note = " (SYNTHETIC data, says its header)" if curves.synthetic else ""
    print(f"{args.file}: {len(curves)} curves, {sum(len(c) for c in curves)} points, all valid under the "
          f"{priors.noise_model} noise model of {priors.path}{note}")


_TIME_UNITS = {"s": 1.0, "min": 60.0, "ms": 1e-3}


#: --y-unit → (the curve file's column, the factor to its unit).
_MASS_UNITS = {"g": ("mass_g", 1.0), "kg": ("mass_g", 1e3), "mg": ("mass_g", 1e-3), "frac": ("mass_frac", 1.0),
               "discharged-g": ("discharged_g", 1.0), "discharged-kg": ("discharged_g", 1e3)}

#: A curve file's hints (which name its columns) as the flags of import-wpd.
_FLAG_HINTS = {"is the column in kg?": "give --y-unit kg", "is the column in mg, or includes the container?":
               "give --y-unit mg (or digitize the curve without the container)",
               "give it as discharged_g": "give --y-unit discharged-g", "give it as mass_g": "give --y-unit g",
               "is it in percent? (M/M0 is 1 for a full silo)": "the values look like percent: divide the axis by 100 "
                                                                "for --y-unit frac",
               "is the column in ms?": "give --x-unit ms"}


def _add_import_wpd(sub):
    p = sub.add_parser("import-wpd", help="append a WebPlotDigitizer export to a tidy CSV",
                       description="Convert one dataset of a WebPlotDigitizer export (its CSV or JSON project "
                                   "file) into rows of the tidy CSV and append them to --to.")
    p.add_argument("export", type=Path, help="WebPlotDigitizer CSV ('export all data') or JSON project file")
    p.add_argument("--scene", required=True, choices=model.KINDS)
    p.add_argument("--aperture-mm", required=True, type=positive_number, help="orifice diameter D [mm]")
    p.add_argument("--grain-um", type=positive_number, help="grain diameter d [µm] (dry and mixture)")
    p.add_argument("--curve", required=True, help="id of the new curve")
    p.add_argument("--dataset", help="which dataset of the export (required when it has several)")
    p.add_argument("--x-unit", choices=_TIME_UNITS, default="s", help="unit of the export's x axis (default s)")
    p.add_argument("--y-unit", choices=_MASS_UNITS, default="g",
                   help="unit of the export's y axis (default g; frac: M/M0, a normalized curve, kept as mass_frac; "
                        "discharged-g, discharged-kg: the mass that has left the silo, kept as discharged_g)")
    p.add_argument("--replace", action="store_true", help="replace the points of a curve --to already has")
    p.add_argument("--allow-duplicate", action="store_true",
                   help="import points that --to already has under another curve id")
    add_setup_arguments(p)
    p.add_argument("--to", required=True, type=Path, help="tidy CSV to append to (created if missing)")
    p.add_argument("--seed", type=int, default=0, help="accepted for uniformity; nothing is random here")
    p.set_defaults(run=_run_import_wpd)


def _run_import_wpd(args) -> None:
    if not args.curve.strip() or "," in args.curve:
        raise UsageError(f"--curve {args.curve!r}: give a non-empty id without commas")
    if args.scene != "water" and args.grain_um is None:
        raise UsageError(f"give --grain-um (the grain diameter in µm) for a {args.scene} curve")
    if args.scene == "water" and args.grain_um is not None:
        raise UsageError("--grain-um does not apply to a water scene")
    existing = args.to.read_bytes().decode("utf-8", "replace").lstrip("\ufeff") if args.to.exists() else ""
    has_rows = any(ln.strip() and not ln.lstrip().startswith("#") for ln in existing.splitlines())
    before = parse_curves(existing, args.to) if has_rows else None  # a --to that is not a curve file says so
    name, xs, ys = _dataset(args)
    column, factor = _MASS_UNITS[args.y_unit]
    _check_not_normalized(args, name, ys)
    setup = {col: f"{value:g}" for col, value in setup_from_args(args, args.scene).items()}
    rows = {"curve": args.curve, "scene": args.scene, "aperture_mm": f"{args.aperture_mm:g}",
            "grain_um": "" if args.grain_um is None else f"{args.grain_um:g}", **setup}
    times = [f"{x * _TIME_UNITS[args.x_unit]:.12g}" for x in xs]
    values = [f"{y * factor:.12g}" for y in ys]
    note = f"# {args.curve}: imported by silo-uq import-wpd from {args.export.name}, dataset {name!r}"
    text, alone = with_curve(existing, rows, times, {column: values}, note, replace=args.replace, where=args.to)
    # The new curve alone first, so its problems are reported against the export, in the flags a user gives.
    try:
        new, = parse_curves(alone, f"{args.export} (dataset {name!r} as curve {args.curve!r})")
    except DataError as exc:
        message = str(exc)
        for hint, flag in _FLAG_HINTS.items():
            message = message.replace(hint, flag)
        raise UsageError(message) from None
    replaced = before is not None and any(c.id == args.curve for c in before)
    if not args.allow_duplicate and before is not None:
        twin = next((c for c in before if c.id != args.curve and _same_points(c, new)), None)
        if twin is not None:
            raise UsageError(f"{args.to} already has these {len(new)} points as curve {twin.id!r}; importing them "
                             "again would enter them into the fit twice (give --allow-duplicate if they are another "
                             "measurement)")
    parse_curves(text, args.to)
    write_text(args.to, text)
    verb = "replaced the points of" if replaced else "appended"
    print(f"{verb} curve {args.curve!r} with {len(times)} points of {args.export} (dataset {name!r}) in {args.to}"
          if replaced else f"{verb} {len(times)} points of {args.export} (dataset {name!r}) as curve {args.curve!r} "
                           f"to {args.to}")


def _dataset(args):
    """(name, xs, ys) of the dataset ``--dataset`` names (the only one, if it does not)."""
    datasets = read_export(args.export)
    if args.dataset is None:
        if len(datasets) > 1:
            names = ", ".join(repr(n) for n, _, _ in datasets)
            raise UsageError(f"{args.export} has {len(datasets)} datasets ({names}); choose one with --dataset")
        return datasets[0]
    matches = [d for d in datasets if d[0] == args.dataset]
    if not matches:
        raise UsageError(f"{args.export} has no dataset {args.dataset!r}; it has "
                         + ", ".join(repr(n) for n, _, _ in datasets))
    return matches[0]


def _check_not_normalized(args, name, ys):
    """Refuse an M/M0 curve given in a mass unit: values from about 0 to 1
    where a full silo of the set-up holds a mass that 1 of that unit is not."""
    column, factor = _MASS_UNITS[args.y_unit]
    if column == "mass_frac" or not ys:
        return
    low, high = min(ys), max(ys)
    if not (-0.05 <= low and 0.9 <= high <= 1.02):
        return
    try:
        scene = scene_from_columns(args.scene, args.aperture_mm, args.grain_um, setup_from_args(args, args.scene))
    except ValueError:  # the curve's own check names what is wrong with the scene
        return
    full = float(model.initial_mass(scene, model.NOMINAL)[0]) * 1e3  # g
    if abs(high * factor - full) > 0.1 * full:
        raise UsageError(f"{args.export} (dataset {name!r}): every value lies between {low:.3g} and {high:.3g}, as "
                         f"M/M0 does, but in {args.y_unit} that is {high * factor:.4g} g for a silo that holds about "
                         f"{full:.0f} g: give --y-unit frac")


def _same_points(a, b) -> bool:
    """Whether two curves of one scene (set-up included) hold the same readings at the same times."""
    read_a = a.mass if a.reading is None else a.reading
    read_b = b.mass if b.reading is None else b.reading
    return (a.scene == b.scene and len(a) == len(b) and a.measured == b.measured and np.allclose(a.time, b.time, rtol=1e-9, atol=0)
            and np.allclose(read_a, read_b, rtol=1e-9, atol=0))


def add(sub):
    """Register the command(s) of this module."""
    _add_check_data(sub)
    _add_import_wpd(sub)
