"""Coverage of the full observation model on lab-like data of several seeds
(issue 11): how often the 95% intervals hold the truth, and how wide they are.

Each replication generates a new lab-like dataset (``data/make_lablike.py``
with another seed: 35 SYNTHETIC curves by the independent reference physics,
a flat start of 1-4 s, a tare, 5 Hz OU gauge noise, rounding, subsampling;
not the likelihood's process), calibrates it with ``priors/gauge.toml`` (OU
noise, t0, tare and φ per fill) and the default sampler on 2 workers, and
checks the central 95% posterior interval of every quantity whose truth the
generator knows, grouped in families: the physics (C_d, C, k, K, β), the
noise (σ and tcorr of each kind), φ's population (the generator's
truncated normal has location 0.635 and scale 0.018: ``phi_mu``,
``phi_sd``; it truncates at 0.59-0.68, the priors at 0.55-0.70, so the
scale's truth is approximate), and per curve φ, t0 and the tare (its draws
from the exact conditional).

    python -m benchmarks.lablike_coverage [--seeds 5] [--out benchmarks/results]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from silo_uq import priors as bundled_priors
from silo_uq.data import make_lablike
from silo_uq.uq.sampler import Posterior, calibrate
from silo_uq.uq.sampler.convergence import diagnostics
from silo_uq.uq.curves import load_curves
from silo_uq.uq.executor import open_executor
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.posterior import pointwise_log_likelihood
from silo_uq.uq.priors import load_priors, split_per_curve

#: Curves whose t0 posterior sd is below this [s] count as pinned by their data (the slow dry curves are not: their
#: opening hides in the correlated noise, and t0 trades off against the tare along their linear discharge).
PINNED_T0_SD = 0.5
FAMILIES = {"physics": ("Cd", "C", "k", "kozeny", "beta"), "noise": ("sigma", "tcorr"),
            "phi population": ("phi_mu", "phi_sd"), "phi per fill": ("phi",), "t0": ("t0",), "tare": ("tare",)}
SHARED_TRUTH = (dict(make_lablike.TRUTH) | {"phi_mu": make_lablike.PHI["mean"], "phi_sd": make_lablike.PHI["sd"]}
                | {f"sigma_{k}": make_lablike.OU_SIGMA_G for k in ("dry", "water", "mixture")}
                | {f"tcorr_{k}": make_lablike.OU_TCORR_S for k in ("dry", "water", "mixture")})


def family(name: str) -> str | None:
    base = split_per_curve(name)[0] if split_per_curve(name) else name
    if base.startswith(("sigma_", "tcorr_")):
        base = base.split("_")[0]
    return next((f for f, members in FAMILIES.items() if base in members), None)


def truth(name: str, per_curve: dict):
    """The generator's value of a coordinate (None where it has none)."""
    split = split_per_curve(name)
    return per_curve[split[1]].get(split[0]) if split else SHARED_TRUTH.get(name)


def checks(names, draws, per_curve) -> list[dict]:
    """One row per quantity with a truth: its family, whether the central 95%
    interval of ``draws`` (samples, quantities) holds it, the interval's
    width, the absolute error of the median, the posterior sd, and the
    error the posterior expects of its median, E|x − median| (the least
    expected absolute error of any estimate: the median minimizes it), to
    tell a target below what the data allow from a poor fit."""
    rows = []
    for j, name in enumerate(names):
        value = truth(name, per_curve)
        if value is None or family(name) is None:
            continue
        lo, mid, hi = np.quantile(draws[:, j], [0.025, 0.5, 0.975])
        rows.append({"quantity": name, "family": family(name), "truth": value, "inside": bool(lo <= value <= hi),
                     "width": float(hi - lo), "abs_error": float(abs(mid - value)), "sd": float(np.std(draws[:, j])),
                     "expected_abs_error": float(np.mean(np.abs(draws[:, j] - mid)))})
    return rows


def replication(seed: int, workers: int = 2, max_steps: int = 3000, chains: Path | None = None) -> dict:
    """Generate, calibrate and check lab-like dataset ``seed`` (its chain kept
    in ``chains``/lablike_<seed>.h5 if given, for a closer look)."""
    text = make_lablike.generate(seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"lablike_{seed}.csv"
        path.write_text(text, encoding="utf-8")
        curves = list(load_curves(path))
    gauge = load_priors(bundled_priors.path("gauge.toml"))
    posterior = Posterior(Likelihood(curves, gauge), gauge)
    started = time.perf_counter()
    store = None if chains is None else chains / f"lablike_{seed}.h5"
    if store is not None:
        store.unlink(missing_ok=True)
    result = calibrate(posterior, seed=seed, min_ess=400, workers=workers, max_steps=max_steps, store=store,
                       progress=lambda c: print(f"  seed {seed}: step {c.step}, tau {c.tau:.1f}", flush=True))
    seconds = time.perf_counter() - started
    flat = result.samples.reshape(-1, result.samples.shape[-1])
    with open_executor(workers) as pool:
        _, tare = pointwise_log_likelihood(posterior, result.samples, seed=seed, executor=pool)
    tare_names = [f"tare[{c.id}]" for c in posterior.likelihood.curves]
    names = list(result.names) + tare_names
    draws = np.hstack([flat, np.moveaxis(tare, 0, 1).reshape(-1, len(tare_names))])
    rhat, ess = diagnostics(result.samples)
    return {"seed": seed, "seconds": seconds, "steps": result.steps, "converged": result.converged,
            "max_rhat": rhat, "min_ess_bulk": ess, "checks": checks(names, draws, make_lablike.truths(text))}


def _rows(replications) -> pd.DataFrame:
    return pd.DataFrame([c | {"seed": r["seed"]} for r in replications for c in r["checks"]])


def _summary(family: str, part: pd.DataFrame) -> dict:
    return {"family": family, "checked": int(len(part)), "coverage_95": float(part.inside.mean()),
            "median_width": float(part.width.median()), "median_abs_error": float(part.abs_error.median()),
            "mean_abs_error": float(part.abs_error.mean()),
            "mean_expected_abs_error": float(part.expected_abs_error.mean())}


def table(replications) -> list[dict]:
    """One row per family (and one for the t0 of the curves whose data pin it)."""
    rows = _rows(replications)
    t0 = rows[rows.family == "t0"]
    return ([_summary(name, rows[rows.family == name]) for name in FAMILIES]
            + [_summary(f"t0, posterior sd < {PINNED_T0_SD:g} s", t0[t0.sd < PINNED_T0_SD])])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="lab-like datasets (seeds 1..N)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=3000)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    parser.add_argument("--chains", type=Path, help="keep each calibration's chain (HDF5) in this folder")
    args = parser.parse_args(argv)
    done = []
    for seed in range(1, args.seeds + 1):
        done.append(replication(seed, args.workers, args.max_steps, args.chains))
        r = done[-1]
        print(f"seed {seed}: {r['seconds']:.0f} s, {r['steps']} steps, converged {r['converged']}, "
              f"R-hat {r['max_rhat']:.4f}, coverage {np.mean([c['inside'] for c in r['checks']]):.2f}", flush=True)
    families = table(done)
    for row in families:
        print(f"{row['family']:>15}: {row['checked']:4d} checked, {100 * row['coverage_95']:5.1f}% inside, "
              f"median width {row['median_width']:.4g}, mean |error| {row['mean_abs_error']:.3g} "
              f"(the posterior expects {row['mean_expected_abs_error']:.3g})")
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"seeds": args.seeds, "families": families,
              "runs": [{k: v for k, v in r.items() if k != "checks"} for r in done]}
    (args.out / "lablike_coverage.json").write_text(json.dumps(report, indent=1) + "\n")
    _rows(done).to_csv(args.out / "lablike_coverage_checks.csv", index=False, float_format="%.5g")
    print(f"wrote {args.out / 'lablike_coverage.json'}")


if __name__ == "__main__":
    main()
