"""``silo-uq propagate``: posterior QoIs on every scene, credible bands, coverage and the paper's claims."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from silo_uq import model

from ..common import (SCENES_HELP, UsageError, add_scheduler_argument, draw_figures, opened_executor, parse_scenes,
                      positive_int, write_csv)
from ..files import Staging


@dataclass(frozen=True)
class PropagationOptions:
    """How many posterior (and prior) draws are propagated, and how many draw the bands."""

    draws: int = 1000
    band_draws: int = 400

    def __post_init__(self):
        if self.draws < 10 or self.band_draws < 10:
            raise UsageError("--draws and --band-draws must be at least 10")


def add(sub):
    """Register the command."""
    p = sub.add_parser("propagate", help="posterior QoIs on every scene, credible bands and the paper's claims",
                       description="Push posterior (and prior) draws through the model: OUT/qoi.csv, credible bands "
                                   "of M(t), Q(t), Q(h_s), posterior-predictive coverage and the paper's claims.")
    p.add_argument("--posterior", required=True, type=Path, help="posterior.nc written by silo-uq calibrate")
    p.add_argument("--draws", type=int, default=1000, help="posterior and prior draws (default 1000)")
    p.add_argument("--band-draws", type=int, default=400, help="draws for the curve bands (default 400)")
    p.add_argument("--scenes", help=SCENES_HELP.replace("the data's own scenes", "the calibration's scenes"))
    p.add_argument("--seed", type=int, help="seed of the draws (default: the calibration's)")
    p.add_argument("--workers", type=positive_int, default=2, help="processes for the figures (default 2)")
    add_scheduler_argument(p)
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run_propagate)


def _run_propagate(args) -> None:
    from silo_uq.uq import posterior as post_io

    options = PropagationOptions(draws=args.draws, band_draws=args.band_draws)
    try:
        idata = post_io.load(args.posterior)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    study = post_io.study_of(idata)
    changes = {"workers": args.workers}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.scenes:
        changes["scenes"] = tuple(parse_scenes(args.scenes, study))
    study = study.replace(**changes)
    check_evaluable(study, idata)
    with opened_executor(args) as executor:
        staging = Staging(args.out, "propagate")
        summary = propagation_stage(study, idata, options)
        write_propagation(staging, summary, study.workers, executor)
    staging.publish()
    print(f"propagate: wrote {args.out / 'qoi.csv'}, {args.out / 'claims.csv'}, {args.out / 'coverage.csv'} and "
          f"{len(summary['images'])} figures")


def check_evaluable(study, idata) -> None:
    """Every scene to report needs only parameters the posterior holds."""
    import json

    held = set(idata.posterior.data_vars) | set(json.loads(idata.attrs["fixed_parameters"]))
    for scene in study.report_scenes:
        lacking = [n for n in scene.parameters if n not in held]
        if lacking:
            raise UsageError(f"{scene.label()} needs {', '.join(lacking)}, which the posterior does not hold "
                             f"(its curves are {', '.join(sorted({c.scene.kind for c in study.curves}))}); "
                             "choose other --scenes")


def propagation_stage(study, idata, options: PropagationOptions):
    """Tables and figure jobs of the propagation (nothing written yet)."""
    import time

    import pandas as pd

    from silo_uq.reports import propagation as report
    from silo_uq.uq import propagation
    from silo_uq.uq.curves import setup_difference

    started = time.perf_counter()
    per_curve = propagation.draws_from(idata, "posterior", options.draws, study.seed)
    post = propagation.with_new_fill(per_curve, study.priors, study.seed + 2)  # scenes: a new fill's φ
    prior = propagation.with_new_fill(propagation.draws_from(idata, "prior", options.draws, study.seed + 1),
                                      study.priors, study.seed + 3)
    curves = [c for c in study.curves if f"mass_{c.id}" in idata.observed_data]
    scenes = list(study.report_scenes)
    qoi = propagation.qoi_table(scenes, post, prior)
    fills = propagation.fill_table(curves, post)
    needed = propagation.claim_parameters(study.variant)
    if all(n in post for n in needed):
        claims = pd.DataFrame([{**c, "prior_probability": p["probability"], "posterior_probability": c["probability"]}
                               for c, p in zip(propagation.claims(post, study.variant),
                                               propagation.claims(prior, study.variant))])
        claims = claims[["claim", "prior_probability", "posterior_probability", "median"]]
    else:
        lacking = ", ".join(n for n in needed if n not in post)
        claims = pd.DataFrame([{"claim": f"not evaluated: the paper's claims compare dry, water and mixture "
                                         f"scenes, and the posterior has no {lacking}",
                                "prior_probability": None, "posterior_probability": None, "median": None}])
    noise = {n: post[n] for n in post if n.startswith("sigma_")}
    coverage = propagation.predictive_coverage(curves, post, noise, study.seed)
    band_params = {k: v[: options.band_draws] for k, v in post.items()}
    data_by_scene = {c.scene: _model_frame(c, post) for c in curves}
    jobs = [(f"{report.QOI_LABELS[q]} across the grid", report.qoi_grid, (qoi, q)) for q in ("t_surge", "flow_ratio")
            if (qoi.qoi == q).any()]
    for kind in model.KINDS:
        panels = []
        for scene in [s for s in scenes if s.kind == kind]:
            bands = propagation.curve_bands(scene, band_params, seed=study.seed)
            if bands is not None:
                other = setup_difference(kind, propagation.setup_columns(scene))
                title = scene.label().split(" ", 1)[1] + (f"\n{other}" if other else "")
                panels.append((title, bands, data_by_scene.get(scene)))
        for what in ("mass", "flow_rate") + (("flow_at_level",) if kind == "mixture" else ()):
            if panels:
                jobs.append((f"Bands of {what}, {kind}", report.band_plot, (kind, what, panels)))
    return {"qoi": qoi, "claims": claims, "coverage": coverage, "fills": fills, "jobs": jobs, "images": [],
            "scenes": scenes, "seconds": time.perf_counter() - started}


def _model_frame(curve, draws):
    """A curve's points in the model's frame, to show against the bands of
    its scene: time since the opening and mass without the tare, at the
    posterior medians of its own t0 and tare where it has them."""
    from silo_uq.uq.likelihood import mass_as_read

    t0 = np.median(draws.get(f"t0[{curve.id}]", 0.0))
    tare = 1e-3 * np.median(draws.get(f"tare[{curve.id}]", 0.0))
    if curve.measured == "discharged_g":  # a tare on the discharged reading lowers the mass it means
        tare = -tare
    return curve.time - t0, mass_as_read(curve, draws) - tare


def write_propagation(staging, summary, workers, executor=None) -> None:
    write_csv(staging.path("qoi.csv"), summary["qoi"])
    write_csv(staging.path("claims.csv"), summary["claims"])
    write_csv(staging.path("coverage.csv"), summary["coverage"])
    if not summary["fills"].empty:
        write_csv(staging.path("qoi_fills.csv"), summary["fills"])
    summary["images"] = draw_figures(summary["jobs"], staging.dir, workers, executor)
