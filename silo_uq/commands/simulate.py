"""``silo-uq simulate``: one scene's discharge curve to CSV (and PNG)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from silo_uq import model

from .. import __version__
from ..common import UsageError, add_setup_arguments, positive_number, setup_from_args
from ..files import atomic_path


def add(sub):
    """Register the command."""
    p = sub.add_parser("simulate", help="one scene's discharge curve to CSV (and PNG with --plot)",
                       description="Compute M(t), Q(t), h_s(t), h_l(t) of one scene and write OUT/curve.csv.")
    p.add_argument("--scene", required=True, choices=model.KINDS, help="what is in the silo")
    p.add_argument("--aperture-mm", required=True, type=positive_number, help="orifice diameter D [mm]")
    p.add_argument("--grain-um", type=positive_number, help="grain diameter d [µm] (dry and mixture)")
    for name, value in model.NOMINAL.items():
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, default=value,
                       help=f"parameter {name} (default {value:g})")
    add_setup_arguments(p)
    p.add_argument("--variant", default="paper", help="model variant of the physics (default: paper)")
    p.add_argument("--points", type=int, default=400, help="number of output times (default 400)")
    p.add_argument("--t-max", type=positive_number, help="last output time [s] (default: the emptying time)")
    p.add_argument("--seed", type=int, default=0, help="accepted for uniformity; the model is deterministic")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--plot", action="store_true", help="also write OUT/curve.png")
    p.set_defaults(run=_run_simulate)


def _scene_from_args(args) -> model.Scene:
    from silo_uq.uq.curves import scene_from_columns

    if args.scene != "water" and args.grain_um is None:
        raise UsageError(f"--grain-um is required for a {args.scene} scene")
    if args.scene == "water" and args.grain_um is not None:
        raise UsageError("--grain-um does not apply to a water scene")
    try:
        return scene_from_columns(args.scene, args.aperture_mm, args.grain_um, setup_from_args(args, args.scene),
                                  variant=args.variant)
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
    from silo_uq.api import simulate

    frame = simulate(scene, params, t)
    header = [
        "# silo-uq simulate: MODEL OUTPUT (computed, not measured)",
        f"# silo-uq {__version__}; scene: {scene.label()}",
        f"# set-up: {scene.setup_label()}",
        "# parameters: " + ", ".join(f"{k}={v:g}" for k, v in params.items()),
        f"# t_surge_s={frame.attrs['t_surge_s']:.10g}, t_empty_s={frame.attrs['t_empty_s']:.10g}",
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "curve.csv") as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("\n".join(header) + "\n")
            frame.to_csv(fh, index=False, float_format="%.12g", lineterminator="\n")
    written = [args.out / "curve.csv"]
    if args.plot:
        from silo_uq.reports.curves import curve_figure

        with atomic_path(args.out / "curve.png") as tmp:
            curve_figure(frame, scene.label()).savefig(tmp, dpi=120, format="png")
        written.append(args.out / "curve.png")
    surge = frame.attrs["t_surge_s"]
    times = (f"t_surge = {surge:.4g} s, " if np.isfinite(surge) else "") + f"t_empty = {frame.attrs['t_empty_s']:.4g} s"
    print(f"{scene.label()}: {times}; wrote " + ", ".join(str(w) for w in written))
