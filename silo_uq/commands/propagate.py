"""``silo-uq propagate``: posterior QoIs on every scene, credible bands, coverage and the paper's claims."""
from __future__ import annotations

from pathlib import Path

import model

from ..common import UsageError, draw_figures, parse_scenes_argument, write_csv


def add(sub):
    """Register the command."""
    p = sub.add_parser("propagate", help="posterior QoIs on every scene, credible bands and the paper's claims",
                       description="Push posterior (and prior) draws through the model: OUT/qoi.csv, credible bands "
                                   "of M(t), Q(t), Q(h_s), posterior-predictive coverage and the paper's claims.")
    p.add_argument("--posterior", required=True, type=Path, help="posterior.nc written by silo-uq calibrate")
    p.add_argument("--draws", type=int, default=1000, help="posterior and prior draws (default 1000)")
    p.add_argument("--band-draws", type=int, default=400, help="draws for the curve bands (default 400)")
    p.add_argument("--scenes", type=parse_scenes_argument,
                   help="more scenes to propagate into besides the paper's grid and the data's: a kind or "
                        "kind:D_mm[:d_um], comma-separated (e.g. mixture:8:300)")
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
    extra = getattr(args, "scenes", None) or []
    scenes = propagation.unique_scenes(propagation.paper_scenes() + [c.scene for c in curves] + extra)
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
    write_csv(out / "qoi.csv", summary["qoi"])
    write_csv(out / "claims.csv", summary["claims"])
    write_csv(out / "coverage.csv", summary["coverage"])
    summary["images"] = draw_figures(summary["jobs"], out, workers)
