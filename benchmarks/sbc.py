"""Simulation-based calibration (Talts et al. 2018, arXiv:1804.06788) of the
MCMC calibration: are its posteriors honest?

Each replication draws parameters from the prior (restricted, as the
likelihood is, to the model's domain for the scenes used), generates a reduced
dataset with the model and Gaussian noise of the drawn σ, calibrates with the
default sampler, and records the rank of each true value among L = 99 posterior
draws spread evenly over the kept samples.  If the posteriors are calibrated,
every parameter's ranks are uniform on 0..L: the figure shows their
histograms against the 99% band of a uniform histogram, the table the
chi-square uniformity p-values.

    python -m benchmarks.sbc [--replications 100] [--workers 2] [--out benchmarks/results]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import model
from uq.calibration import Posterior, calibrate
from uq.curves import Curve
from uq.executor import run_tasks
from uq.likelihood import Likelihood
from uq.priors import load_priors, noise_name

SCENES = [model.Scene("dry", 3.1e-3, 250e-6), model.Scene("dry", 6.3e-3, 690e-6), model.Scene("water", 4.3e-3),
          model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("mixture", 6.3e-3, 100e-6)]
POINTS = 15
RANK_DRAWS = 99
BINS = 10


def replication(r: int):
    """(names, ranks, seconds, converged) of replication ``r`` (seeded by r)."""
    priors = load_priors()
    rng = np.random.default_rng(1000 + r)
    while True:  # a prior draw inside the domain of every scene
        draw = dict(zip(priors.names, priors.sample(rng, 1)[0]))
        if all(model.qoi(s, draw).valid[0] for s in SCENES):
            break
    curves = []
    for i, scene in enumerate(SCENES):
        t = np.sort(rng.uniform(0, 0.9 * model.qoi(scene, draw)["t_empty"][0], POINTS))
        sigma = draw[noise_name(scene.kind)] * 1e-3
        mass = model.simulate(scene, draw, t).mass[0] + rng.normal(0, sigma, POINTS)
        curves.append(Curve(id=f"c{i}", scene=scene, time=t, mass=mass))
    posterior = Posterior(Likelihood(curves, priors), priors)
    start = time.perf_counter()
    # 99 nearly independent draws are needed, not a publication-grade chain.
    result = calibrate(posterior, seed=r, max_steps=3000, min_ess=150, rhat_max=1.05)
    flat = result.samples.reshape(-1, result.samples.shape[-1])
    pick = np.linspace(0, flat.shape[0] - 1, RANK_DRAWS).round().astype(int)
    chosen = flat[np.random.default_rng(r).permutation(flat.shape[0])][pick]
    ranks = [int(np.sum(chosen[:, j] < draw[name])) for j, name in enumerate(result.names)]
    return result.names, ranks, time.perf_counter() - start, result.converged


def uniformity(ranks):
    """Chi-square p-value of rank counts in BINS equal bins of 0..RANK_DRAWS."""
    from scipy import stats

    counts = np.histogram(ranks, bins=BINS, range=(0, RANK_DRAWS + 1))[0]
    return float(stats.chisquare(counts).pvalue), counts


def plot(names, ranks, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    n = ranks.shape[0]
    lo, hi = stats.binom.ppf([0.005, 0.995], n, 1 / BINS)
    cols = 3
    rows = int(np.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.6 * rows + 0.6), squeeze=False)
    for ax, j in zip(axes.flat, range(len(names))):
        p, counts = uniformity(ranks[:, j])
        ax.axhspan(lo, hi, color="0.85", lw=0)
        ax.bar(np.arange(BINS) + 0.5, counts, width=0.9, color="C0")
        ax.set_title(f"{names[j]}: chi-square p = {p:.2f}", fontsize=9)
        ax.set_xticks([])
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    fig.suptitle(f"SBC rank histograms, {n} replications (grey: 99% band of a uniform histogram)")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def run(out: Path, replications: int = 100, workers: int = 2, progress=print):
    import pandas as pd

    from silo_uq.files import atomic_path, write_text

    started = time.perf_counter()
    done = 0

    def tick():
        nonlocal done
        done += 1
        if done % 10 == 0:
            progress(f"{done}/{replications} replications, {time.perf_counter() - started:.0f} s", flush=True)

    results = run_tasks(replication, range(replications), workers=workers, progress=tick)
    names = results[0][0]
    ranks = np.array([r[1] for r in results])
    table = pd.DataFrame([{"parameter": n, "chi2_p_value": uniformity(ranks[:, j])[0],
                           "mean_rank": ranks[:, j].mean(), "expected_mean_rank": RANK_DRAWS / 2}
                          for j, n in enumerate(names)])
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "sbc_ranks.csv") as tmp:
        pd.DataFrame(ranks, columns=names).to_csv(tmp, index=False)
    with atomic_path(out / "sbc_uniformity.csv") as tmp:
        table.to_csv(tmp, index=False, float_format="%.4g")
    with atomic_path(out / "sbc_ranks.png") as tmp:
        plot(names, ranks, tmp)
    summary = {"replications": replications, "converged": int(sum(r[3] for r in results)),
               "mean_seconds_per_calibration": float(np.mean([r[2] for r in results])),
               "wall_seconds": time.perf_counter() - started,
               "p_values": dict(zip(table.parameter, table.chi2_p_value.round(4)))}
    write_text(out / "sbc.json", json.dumps(summary, indent=2) + "\n")
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replications", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    print(json.dumps(run(args.out, args.replications, args.workers), indent=2))
