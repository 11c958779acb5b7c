"""The full observation model on the lab-like curves (issue 11): how the
sampler options compare, and what the calibration recovers.

Data: ``data/lablike_paper.csv`` (SYNTHETIC, 35 curves made by a process that
is not the model's observation process: flat start, tare, OU gauge noise on a
5 Hz grid, rounding, subsampling; see data/make_lablike.py).  Priors:
``priors/gauge.toml`` (OU noise, t0, tare and φ per fill: 79 coordinates).

* ``blocks``: ``uq.sampler.calibrate`` with its defaults (the
  Metropolis-within-Gibbs moves of uq.sampler.moves), 2 workers; time to convergence,
  R-hat, ESS, and recovery: t0 errors, σ and tcorr against the generator's
  3 g and 2 s, and the share of the truths (physics, noise, φ's population
  and every fill's φ, every curve's t0) inside the 95% intervals.
* ``stretch``: emcee's default stretch move on the same posterior (2·79
  walkers from the same MAP ball), run for the wall time the blocks sampler
  took; ESS/s from its second half.
* ``iid``: the same priors with independent noise (what the OU model
  replaces), blocks sampler; ESS/s and recovery.
* ``bundled``: in the same run, the bundled SYNTHETIC data under
  ``priors/paper.toml`` with ``calibrate``'s defaults and the seed of
  ``benchmarks/mcmc_ess.py`` (one process), so the two sets' speeds are
  measured side by side on one machine state.

ESS/s = the smallest bulk ESS over all coordinates divided by the wall time:
of the whole calibration for ``blocks``, ``iid`` and ``bundled`` (MAP search
included), of the sampling alone for ``stretch`` (its MAP search not counted,
to its advantage).  The wall time of ``blocks`` and ``bundled`` is the median
of 3 and 5 runs of the same seeded chain (each run's in
``seconds_of_each_run``): one run's varies by a third on a shared machine.
The time to convergence varies as much with the seed (the step at which
R-hat falls below 1.01): ``blocks_seeds`` and ``bundled_seeds`` run each set
once for each of :data:`SEEDS` and report the medians over them, each
seed's run beside them.

    python -m benchmarks.lablike_sampler [--out benchmarks/results] [--max-steps 3000]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import emcee
import numpy as np
import pandas as pd

from silo_uq.timing import machine, machine_line
from silo_uq import priors as bundled_priors
from .lablike_coverage import PINNED_T0_SD, checks
from silo_uq.data import make_lablike
from silo_uq.uq.sampler import Posterior, calibrate, initial_walkers
from silo_uq.uq.sampler.convergence import diagnostics
from silo_uq.uq.curves import bundled_data_path, load_curves
from silo_uq.uq.sampler.laplace import map_and_laplace
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.priors import load_priors, priors_from_tables

DATA = Path(__file__).resolve().parents[1] / "data" / "lablike_paper.csv"

#: The seeds of ``blocks_seeds`` (the first is ``blocks``' own); ``bundled_seeds`` takes as many from
#: :data:`BUNDLED_SEED` on.
SEEDS = (1, 2, 3, 4, 5)

#: The seed of ``bundled``: that of ``benchmarks/mcmc_ess.py``.
BUNDLED_SEED = 2018


def _recovery(names, samples):
    """σ and tcorr posterior medians, the t0 errors [s] of the posterior
    medians (all curves, and those whose t0 the data pin), and the share of
    the truths inside the 95% intervals (benchmarks/lablike_coverage.py)."""
    flat = samples.reshape(-1, samples.shape[-1])
    rows = pd.DataFrame(checks(names, flat, make_lablike.truths(DATA.read_text())))
    t0 = rows[rows.family == "t0"]
    pinned = t0[t0.sd < PINNED_T0_SD]
    medians = {name: float(np.median(flat[:, j])) for j, name in enumerate(names)
               if name.startswith(("sigma_", "tcorr_"))}
    return medians | {"t0_mae_s": float(t0.abs_error.mean()), "t0_median_abs_error_s": float(t0.abs_error.median()),
                      "t0_mae_expected_s": float(t0.expected_abs_error.mean()),
                      "t0_pinned_curves": len(pinned), "t0_mae_pinned_s": float(pinned.abs_error.mean()),
                      "t0_within_2sd": int((t0.abs_error <= 2 * t0.sd).sum()), "truths_checked": len(rows),
                      "coverage_95": float(rows.inside.mean())}


def _timed_calibration(posterior, repeat: int = 1, **options):
    """``calibrate(posterior, **options)``, its wall time (the median of ``repeat`` runs of the same seeded chain:
    the wall time of one run varies by a third on a shared machine), convergence and ESS per second."""
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        result = calibrate(posterior, **options)
        times.append(time.perf_counter() - started)
    seconds = float(np.median(times))
    rhat, ess = diagnostics(result.samples)
    return result, {"seconds": seconds, "seconds_of_each_run": times, "steps": result.steps,
                    "converged": result.converged, "max_rhat": rhat, "min_ess_bulk": ess,
                    "max_tau_steps": float(np.max(result.tau)), "walkers": result.samples.shape[1],
                    "ess_per_s": ess / seconds}


def _run_blocks(posterior, max_steps, repeat=1, seed=SEEDS[0]):
    return _timed_calibration(posterior, repeat, seed=seed, max_steps=max_steps, min_ess=400, workers=2)


def _over_seeds(run, seeds):
    """``run(seed)``'s figures (a dict, as :func:`_timed_calibration` gives) for each of ``seeds``, and the
    medians over them of the wall time, steps and ESS per second."""
    runs = [{"seed": seed} | run(seed) for seed in seeds]
    return {"median_seconds": float(np.median([r["seconds"] for r in runs])),
            "median_steps": float(np.median([r["steps"] for r in runs])),
            "median_ess_per_s": float(np.median([r["ess_per_s"] for r in runs])),
            "all_converged": all(r["converged"] for r in runs), "runs": runs}


def _run_stretch(posterior, seconds, seed=1):
    z_map, cov = map_and_laplace(posterior)
    k = z_map.size
    rng = np.random.default_rng(seed)
    walkers = 2 * k
    start = initial_walkers(posterior, walkers, rng, "map", z_map, cov)
    with posterior.parallel(2):
        sampler = emcee.EnsembleSampler(walkers, k, posterior, vectorize=True)
        began, state = time.perf_counter(), start
        while time.perf_counter() - began < seconds:
            state = sampler.run_mcmc(state, 50, progress=False)
        spent = time.perf_counter() - began
    chain = sampler.get_chain()
    half = chain[chain.shape[0] // 2:]
    rhat, ess = diagnostics(half)
    return {"seconds": spent, "steps": sampler.iteration, "walkers": walkers, "max_rhat": rhat,
            "min_ess_bulk_second_half": ess, "ess_per_s": ess / spent,
            "acceptance": float(np.mean(sampler.acceptance_fraction))}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    parser.add_argument("--max-steps", type=int, default=3000)
    args = parser.parse_args(argv)
    curves = list(load_curves(DATA))
    gauge = load_priors(bundled_priors.path("gauge.toml"))
    report = {"data": str(DATA.name), "curves": len(curves), "points": int(sum(len(c) for c in curves)),
              "machine": machine()}
    print(machine_line(report["machine"]), flush=True)

    posterior = Posterior(Likelihood(curves, gauge), gauge)
    report["coordinates"] = len(posterior.names)
    map_started = time.perf_counter()
    map_and_laplace(posterior)
    report["map_and_laplace_seconds_serial"] = time.perf_counter() - map_started
    result, blocks = _run_blocks(posterior, args.max_steps, repeat=3)
    report["blocks"] = blocks | _recovery(result.names, result.samples)
    print("blocks:", json.dumps(report["blocks"]), flush=True)
    report["blocks_seeds"] = _over_seeds(lambda seed: _run_blocks(posterior, args.max_steps, seed=seed)[1], SEEDS)
    print("blocks_seeds:", json.dumps(report["blocks_seeds"]), flush=True)

    report["stretch"] = _run_stretch(posterior, blocks["seconds"])
    print("stretch:", json.dumps(report["stretch"]), flush=True)

    tables = gauge.to_tables()
    tables["noise"] = {"model": "iid"}
    for kind in ("dry", "water", "mixture"):
        tables.pop(f"tcorr_{kind}")
    iid = priors_from_tables(tables, "gauge.toml with iid noise")
    iid_posterior = Posterior(Likelihood(curves, iid), iid)
    result, iid_run = _run_blocks(iid_posterior, args.max_steps)
    report["iid"] = iid_run | _recovery(result.names, result.samples)
    print("iid:", json.dumps(report["iid"]), flush=True)

    paper = load_priors(None)
    bundled = Posterior(Likelihood(list(load_curves(bundled_data_path())), paper), paper)
    report["bundled"] = _timed_calibration(bundled, 5, seed=BUNDLED_SEED)[1]
    print("bundled:", json.dumps(report["bundled"]), flush=True)
    report["bundled_seeds"] = _over_seeds(lambda seed: _timed_calibration(bundled, seed=seed)[1],
                                          range(BUNDLED_SEED, BUNDLED_SEED + len(SEEDS)))
    print("bundled_seeds:", json.dumps(report["bundled_seeds"]), flush=True)

    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "lablike_sampler.json").write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {args.out / 'lablike_sampler.json'}")


if __name__ == "__main__":
    main()
