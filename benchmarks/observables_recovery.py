"""Recovery per observable: each kind of observation alone (video levels,
a flow-meter record, a dry table of Beverloo's Q, measured QoIs at scenes
without a curve) and the masses with and without the levels, on SYNTHETIC data made by the independent references of
``silo_uq.model.reference`` (the reference ODE by ``solve_ivp``, closed
forms), never by the model code.  Writes
``benchmarks/results/observables_recovery.csv``: per dataset and parameter,
the truth, the posterior mean, sd, 95% interval and whether it holds the
truth; with ``--seeds N``, ``observables_coverage.csv``: how often the 95%
intervals hold the truth over N datasets of each kind, and their median
width::

    python -m benchmarks.observables_recovery
    python -m benchmarks.observables_recovery --seeds 5
"""
from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

import silo_uq as su
from silo_uq import model
from silo_uq.model import reference

RESULTS = Path(__file__).resolve().parent / "results"
TRUTH = {"phi": 0.635, "Cd": 0.9, "kozeny": 180.0, "beta": 5.9, "C": 0.58, "k": 1.5}
HEADER = "# SYNTHETIC: made by silo_uq.model.reference for benchmarks/observables_recovery.py\n"


def _file(folder, name, columns, rows):
    path = Path(folder) / name
    path.write_text(HEADER + columns + "\n" + "\n".join(rows) + "\n")
    return path


def datasets(folder, seed: int):
    """name → (curve file, its parameters of interest) of every dataset."""
    rng = np.random.default_rng(seed)
    levels = []
    for D, d in ((4.3, 250.0), (6.3, 100.0)):
        scene = model.Scene("mixture", D * 1e-3, d * 1e-6)
        t = np.arange(0.0, 0.95 * reference.mixture_t_surge_ivp(scene, TRUTH, rtol=1e-10), 5.0)
        h_s, h_l = reference.mixture_levels_ivp(scene, TRUTH, t)
        levels += [f"video-{D}-{d:g},mixture,{D},{d:g},{ti:g},{100 * l:.3f},{100 * s:.3f}"
                   for ti, s, l in zip(t, h_s + rng.normal(0, 0.002, t.size), h_l + rng.normal(0, 0.002, t.size))]
    table = [f"tab-D{D}-d{d:g},dry,{D},{d:g},,"
             f"{1e3 * reference.beverloo_flow(model.Scene('dry', D * 1e-3, d * 1e-6), TRUTH) + rng.normal(0, 0.05):.4f}"
             for D in (3.1, 4.3, 5.4, 6.3) for d in (100.0, 250.0, 480.0)]
    dry = model.Scene("dry", 4.3e-3, 250e-6)
    q, m0 = reference.beverloo_flow(dry, TRUTH), float(model.initial_mass(dry, TRUTH)[0])
    t = np.arange(0.0, 0.9 * m0 / q, 2.0)
    one_dry = [f"dry-one,dry,4.3,250,{ti:g},{1e3 * (m0 - q * ti) + rng.normal(0, 3.0):.2f}" for ti in t]
    water = model.Scene("water", 5.4e-3)
    t = np.arange(0.0, 21.0, 0.5)
    meter = [f"meter,water,5.4,,{ti:g},{1e3 * qi + rng.normal(0, 0.3):.3f}"
             for ti, qi in zip(t, reference.torricelli_flow(water, TRUTH, t))]
    mixture = ("mixture-D4.3-d250,", "mixture-D6.3-d100,")
    lines = su.bundled_data_path().read_text(encoding="utf-8").splitlines()
    both = Path(folder) / "masses_and_levels.csv"
    both.write_text("\n".join(x for x in lines if x.startswith(("#", "curve", *mixture))) + "\n", encoding="utf-8")
    frame = su.curves_frame(su.read_curves(both)).drop(columns=["level_liquid_cm", "level_grains_cm"])
    masses = Path(folder) / "masses.csv"
    masses.write_text(HEADER + frame.to_csv(index=False))
    physics = ("phi", "Cd", "kozeny", "beta")
    t = np.linspace(0.0, 120.0, 60)
    water = [f"water,water,4.3,,{ti:g},{mi:.2f}" for ti, mi in
             zip(t, 1e3 * reference.torricelli_mass(model.Scene("water", 4.3e-3), TRUTH, t) + rng.normal(0, 2.0, t.size))]
    measured = []
    for D, d in ((5.4, 480.0), (6.3, 690.0), (4.3, 480.0)):  # scenes with no curve: a digitized Fig. 4a
        scene = model.Scene("mixture", D * 1e-3, d * 1e-6)
        ratio, t_surge = reference.mixture_flow_ratio(scene, TRUTH), reference.mixture_t_surge_ivp(scene, TRUTH, 1e-10)
        measured += [f"mixture,{D},{d:g},flow_ratio,{ratio * (1 + 0.01 * rng.standard_normal()):.5f},{0.01 * ratio:.5f}",
                     f"mixture,{D},{d:g},t_surge,{t_surge * (1 + 0.02 * rng.standard_normal()):.3f},{0.02 * t_surge:.3f}"]
    return {
        "levels alone (2 mixture curves, video)": (_file(folder, "levels.csv", "curve,scene,aperture_mm,grain_um,"
                                                           "time_s,level_liquid_cm,level_grains_cm", levels), physics),
        "dry flow-rate table (4 D x 3 d)": (_file(folder, "table.csv", "curve,scene,aperture_mm,grain_um,time_s,"
                                                  "flow_rate_g_s", table), ("C", "k")),
        "one dry M(t) curve": (_file(folder, "one_dry.csv", "curve,scene,aperture_mm,grain_um,time_s,mass_g",
                                     one_dry), ("C", "k")),
        "Q(t) alone (water, flow meter)": (_file(folder, "meter.csv", "curve,scene,aperture_mm,grain_um,time_s,"
                                                 "flow_rate_g_s", meter), ("Cd",)),
        "masses (bundled mixture curves D4.3-d250, D6.3-d100)": (masses, physics),
        "masses and levels (the same curves)": (both, physics),
        "measured QoIs (flow ratio 1%, t_surge 2% at 3 scenes without a curve) and one water curve": (
            _file(folder, "water.csv", "curve,scene,aperture_mm,grain_um,time_s,mass_g", water), physics,
            _file(folder, "measured.csv", "kind,aperture_mm,grain_um,qoi,mean,sd", measured)),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=1, help="the first dataset's seed")
    parser.add_argument("--seeds", type=int, default=1, help="datasets per kind; above 1, also the coverage table")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as folder, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in range(args.seed, args.seed + args.seeds):
            for name, (path, parameters, *measured) in datasets(folder, seed).items():
                if args.seeds > 1 and name.startswith("masses"):
                    continue  # the bundled curves are one dataset: their widths, not a coverage
                started = time.perf_counter()
                fit = su.calibrate(path, max_steps=8000, min_ess=400, workers=1, seed=seed, progress=False,
                                   measured=measured[0] if measured else None)
                draws = fit.draws(4000)
                for p in parameters:
                    low, high = np.quantile(draws[p], [0.025, 0.975])
                    rows.append({"dataset": name, "seed": seed, "parameter": p, "truth": TRUTH[p],
                                 "mean": draws[p].mean(), "sd": draws[p].std(), "q2.5": low, "q97.5": high,
                                 "holds": bool(low <= TRUTH[p] <= high), "converged": fit.converged,
                                 "seconds": round(time.perf_counter() - started, 1)})
                print(f"seed {seed}, {name}: {time.perf_counter() - started:.0f} s, converged {fit.converged}",
                      flush=True)
    table = pd.DataFrame(rows)
    RESULTS.mkdir(exist_ok=True)
    if args.seeds == 1:
        table.to_csv(RESULTS / "observables_recovery.csv", index=False, float_format="%.6g")
        print(table.to_string(index=False))
        return
    coverage = (table.assign(width=table["q97.5"] - table["q2.5"]).groupby(["dataset", "parameter"], sort=False)
                .agg(datasets=("holds", "size"), coverage=("holds", "mean"), median_width=("width", "median"),
                     converged=("converged", "mean")).reset_index())
    coverage.to_csv(RESULTS / "observables_coverage.csv", index=False, float_format="%.4g")
    print(coverage.to_string(index=False))


if __name__ == "__main__":
    main()
