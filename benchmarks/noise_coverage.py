"""Coverage of the observation models on data from another process (issue 11).

Each replication records the four water curves of the lab-like generator
(``data/make_lablike.py``: OU gauge noise of 3 g over 2 s at 5 Hz, a tare of a
few grams, a 0.1 g display, every k-th reading kept; a new seed each time),
with the opening time of each curve known (the opening time is not yet a
parameter of silo-uq's model), and calibrates it twice:

* ``iid``: independent Gaussian noise, no tare (the model before issue 11);
* ``ou+tare``: OU noise (tcorr_water) and a Gaussian tare per curve,
  integrated out of the likelihood, its draws from the exact conditional.

It reports, per model and quantity, how often the central 95% posterior
interval holds the truth and the median width of that interval.

    python -m benchmarks.noise_coverage [--replications 20] [--workers 2] [--out benchmarks/results]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from silo_uq.data import make_lablike
from silo_uq.uq.sampler import Posterior, calibrate
from silo_uq.uq.curves import Curve
from silo_uq.uq.executor import run_tasks
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.posterior import pointwise_log_likelihood
from silo_uq.uq.priors import parse_priors

OU_AND_TARE = '''
[noise]
model = "ou"
[tcorr_water]
dist = "lognormal"
median = 1.0
sigma = 1.5
source = "correlation time of a force gauge, weakly informative"
[tare]
per = "curve"
dist = "normal"
mean = 0.0
sd = 5.0
source = "a tared gauge is off by a few grams"
'''
TRUTH = {"Cd": make_lablike.TRUTH["Cd"], "sigma_water": make_lablike.OU_SIGMA_G,
         "tcorr_water": make_lablike.OU_TCORR_S}


def lablike_water(seed):
    """The four water curves of one lab-like recording, in times since the
    opening (the flat start at t < 0 kept), and each curve's true tare [g]."""
    rng = np.random.default_rng(seed)
    curves, tares = [], {}
    for cid, scene in make_lablike.scenes():
        if scene.kind == "water":
            rows, truth = make_lablike.curve(rng, cid, scene)
            time_s = np.array([float(r[4]) for r in rows]) - truth["t0"]
            mass = np.array([float(r[5]) for r in rows]) * 1e-3
            curves.append(Curve(id=cid, scene=scene, time=time_s, mass=mass))
            tares[cid] = truth["tare"]
    return curves, tares


def replication(seed):
    """{model: {quantity: (lo, hi, truth)}} of one replication."""
    from silo_uq import priors as bundled

    curves, tares = lablike_water(seed)
    base = Path(str(bundled.path())).read_text()
    out = {}
    for name, extra in (("iid", ""), ("ou+tare", OU_AND_TARE)):
        prior_set = parse_priors(base + extra, name)
        posterior = Posterior(Likelihood(curves, prior_set), prior_set)
        result = calibrate(posterior, seed=seed, max_steps=4000, min_ess=400)
        flat = result.samples.reshape(-1, result.samples.shape[-1])
        rows = {}
        for j, quantity in enumerate(result.names):
            lo, hi = np.quantile(flat[:, j], [0.025, 0.975])
            rows[quantity] = (float(lo), float(hi), TRUTH[quantity])
        _, tare = pointwise_log_likelihood(posterior, result.samples, seed=seed)
        if tare is not None:
            flat_tare = tare.reshape(-1, tare.shape[-1])
            for i, c in enumerate(posterior.likelihood.curves):
                lo, hi = np.quantile(flat_tare[:, i], [0.025, 0.975])
                rows[f"tare[{c.id}]"] = (float(lo), float(hi), tares[c.id])
        rows["_converged"] = bool(result.converged)
        out[name] = rows
    return out


def run(out: Path, replications: int = 20, workers: int = 2):
    import pandas as pd

    from silo_uq.files import atomic_path, write_text

    started = time.perf_counter()
    results = run_tasks(replication, range(7000, 7000 + replications), workers=workers)
    rows = []
    for name in ("iid", "ou+tare"):
        quantities = sorted({q for r in results for q in r[name] if not q.startswith("_")},
                            key=lambda q: (q.startswith("tare"), q))
        groups = {q: q for q in quantities if not q.startswith("tare")} | {"tare (every curve)": "tare["}
        for label, prefix in groups.items():
            hits, widths = [], []
            for r in results:
                for q, value in r[name].items():
                    if q.startswith("_") or not (q == prefix or (prefix == "tare[" and q.startswith(prefix))):
                        continue
                    lo, hi, truth = value
                    hits.append(lo <= truth <= hi)
                    widths.append(hi - lo)
            if hits:
                rows.append({"model": name, "quantity": label, "intervals": len(hits),
                             "coverage_95": float(np.mean(hits)), "median_width": float(np.median(widths))})
    table = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "noise_coverage.csv") as tmp:
        table.to_csv(tmp, index=False, float_format="%.4g")
    summary = {"replications": replications, "wall_seconds": time.perf_counter() - started,
               "converged": {n: int(sum(r[n]["_converged"] for r in results)) for n in ("iid", "ou+tare")},
               "table": rows}
    write_text(out / "noise_coverage.json", json.dumps(summary, indent=2) + "\n")
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replications", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    print(json.dumps(run(args.out, args.replications, args.workers), indent=2))
