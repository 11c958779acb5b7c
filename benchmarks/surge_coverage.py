"""Coverage of the model-free surge measurements (``silo-uq surge``, docs/guide/surge.md)
on mixture curves from two generating processes that are not the
measurement's own piecewise model, and one that is:

* ``lablike``: the paper's physics by the independent references, each
  curve as ``data/make_lablike.py`` records it (a flat start of 1-4 s, a
  tare, 5 Hz Ornstein–Uhlenbeck gauge noise of 3 g over 2 s, rounding, every
  k-th reading kept), on the mixture scenes of the paper's grid, φ per fill.
  Its flow rate speeds up towards the surge (for fine grains it doubles in
  the last few seconds) and its ratio Q_l/Q_m is 1.4-1.9.
* ``two-regime``: not the paper's physics at all: a mixture flow rate with a
  linear trend (−30% to +50% over the mixture phase), a jump up by a ratio
  drawn in 1.3-5 (the paper measured up to ~4) smoothed over 0.3 s, then a
  draining whose flow rate falls as (1 − s/τ)^γ with γ in 0.5-1.5 (another
  vessel than a straight cylinder), 600-1,500 g of which 10-35% drains after
  the surge; the gauge adds a drift of up to ±2 g over the record, white
  noise of 1 g and OU noise of 1-4 g with a correlation time of 0.5-3 s;
  readings at 5 Hz, each kept with probability 1/k (irregular times, about
  100 points).
* ``own-noise``: the two-regime curves with the measurement's own
  observation model: the same draws, without the drift and the white noise
  (OU noise and a tare only).  Its mean is in the measurement's family too
  (a quadratic, a jump, a power-law drain; the jump smoothed over 0.3 s), so
  this process checks the inference itself, not the model.

Each curve's truth is the process's own: the opening time, the time from
it to the surge, and the mean flow rates over the windows of
:data:`silo_uq.uq.surge.WINDOW` before and after the surge (as measured).
The table gives, per process and QoI, how often the central 95% interval
holds the truth and its median width.

    python -m benchmarks.surge_coverage [--curves 40] [--processes lablike,...] [--workers 2] [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import special

from silo_uq.timing import machine
from silo_uq import model, priors as bundled_priors
from silo_uq.data import make_lablike, make_synthetic
from silo_uq.uq import surge
from silo_uq.uq.curves import Curve
from silo_uq.uq.executor import open_executor, run_tasks
from silo_uq.uq.priors import load_priors

PROCESSES = ("lablike", "two-regime", "own-noise")
RATE_HZ = 5.0
#: The two-regime process's flow rate rises over this time [s] around the surge (a logistic of this width).
TRANSITION_S = 0.3


def windowed(mass, t_surge, t_empty, window):
    """The truth of q_before, q_after [g/s] and flow_ratio_window from a mass function ``mass(t)`` [g]
    (t since the opening), over the windows the measurement uses."""
    before, after = min(window, t_surge), min(window, (t_empty - t_surge) / 2)
    m = mass(np.array([t_surge - before, t_surge, t_surge + after]))
    q_before, q_after = (m[0] - m[1]) / before, (m[1] - m[2]) / after
    return {"q_before": q_before, "q_after": q_after, "flow_ratio_window": q_after / q_before}


def lablike_curve(index: int):
    """(curve, truth) of the lab-like process."""
    rng = np.random.default_rng(7000 + index)
    scenes = [(cid, s) for cid, s in make_synthetic.scenes() if s.kind == "mixture"]
    cid, scene = scenes[index % len(scenes)]
    rows, truth = make_lablike.curve(rng, f"{cid}-{index}", scene)
    p = make_lablike.TRUTH | {"phi": truth["phi"]}
    q = model.qoi(scene, p)
    t_surge, t_empty = float(q["t_surge"][0]), float(q["t_empty"][0])
    values = {"t_open": truth["t0"], "t_surge": t_surge, "flow_ratio": float(q["flow_ratio"][0])}
    values |= windowed(lambda t: 1e3 * model.simulate(scene, p, t).mass[0], t_surge, t_empty, surge.WINDOW)
    time_s = np.array([float(r[4]) for r in rows])
    mass = 1e-3 * np.array([float(r[5]) for r in rows])
    return Curve(id=f"{cid}-{index}", scene=scene, time=time_s, mass=mass), values


def _ou(rng, n, dt, sd, tcorr):
    rho = np.exp(-dt / tcorr)
    x = np.empty(n)
    x[0] = rng.normal(0, sd)
    shocks = rng.normal(0, sd * np.sqrt(1 - rho**2), n)
    for i in range(1, n):  # generating data: a loop over one record is fine
        x[i] = rho * x[i - 1] + shocks[i]
    return x


def two_regime_curve(index: int, own_noise: bool = False):
    """(curve, truth) of the two-regime process, or with ``own_noise`` of the
    own-noise process: the same draws, the gauge's drift and white noise left
    out (see the module docstring)."""
    rng = np.random.default_rng(9000 + index)
    m0 = rng.uniform(600, 1500)
    t_surge = rng.uniform(30, 200)
    share_after = rng.uniform(0.10, 0.35)
    trend, ratio, gamma = rng.uniform(-0.3, 0.5), rng.uniform(1.3, 5.0), rng.uniform(0.5, 1.5)
    # mixture phase: q1 (1 + trend s/t_surge) drains m0 (1 - share_after) by t_surge
    q1 = m0 * (1 - share_after) / (t_surge * (1 + trend / 2))
    q2 = ratio * q1 * (1 + trend)
    tau = m0 * share_after * (gamma + 1) / q2  # ∫ q2 (1 - s/τ)^γ ds = q2 τ / (γ + 1)
    t_empty = t_surge + tau
    fine = np.linspace(0, t_empty + 1, 200001)
    step = special.expit((fine - t_surge) / (TRANSITION_S / 8))  # 0 → 1 over about TRANSITION_S
    before = q1 * (1 + trend * np.minimum(fine, t_surge) / t_surge)  # held after the surge
    after = q2 * np.clip(1 - np.maximum(fine - t_surge, 0) / tau, 0, None) ** gamma  # q2 before it
    flow = (1 - step) * before + step * after
    drained = np.concatenate([[0], np.cumsum(0.5 * (flow[1:] + flow[:-1]) * np.diff(fine))])
    drained *= m0 / drained[-1]  # the smoothing moves a fraction of a gram: the silo empties exactly

    def mass(t):
        return np.interp(t, fine, m0 - drained)

    t0 = rng.uniform(0.5, 5.0)
    n = int(np.ceil((t0 + t_empty + 10) * RATE_HZ))
    record = np.arange(n) / RATE_HZ
    drift, white = rng.uniform(-2, 2) * record / record[-1], rng.normal(0, 1.0, n)
    gauge = _ou(rng, n, 1 / RATE_HZ, rng.uniform(1, 4), rng.uniform(0.5, 3.0)) + rng.normal(0, 3)
    if not own_noise:
        gauge += drift + white
    reading = np.round(mass(np.maximum(record - t0, 0)) + gauge, 1)
    keep = rng.random(n) < min(1.0, 100 / n)
    keep[0] = True
    scene = model.Scene("mixture", 6.3e-3, 100e-6)  # a label only: the measurement reads no physics
    truth = {"t_open": t0, "t_surge": t_surge, "flow_ratio": ratio} | windowed(mass, t_surge, t_empty, surge.WINDOW)
    name = "own-noise" if own_noise else "two-regime"
    return Curve(id=f"{name}-{index}", scene=scene, time=record[keep], mass=1e-3 * reading[keep]), truth


def replication(task):
    """The checks of one curve: (process, index) → rows of the coverage table."""
    process, index = task
    curve, truth = lablike_curve(index) if process == "lablike" else two_regime_curve(index, process == "own-noise")
    priors = load_priors(bundled_priors.path("gauge.toml"))
    start = time.perf_counter()
    result = surge.measure(curve, priors, seed=index)
    seconds = time.perf_counter() - start
    rows = []
    for name in surge.QOIS:
        lo, mid, hi = np.quantile(result.draws[name], [0.025, 0.5, 0.975])
        rows.append({"process": process, "curve": index, "qoi": name, "truth": truth[name], "q2.5": lo, "q50": mid,
                     "q97.5": hi, "inside": bool(lo <= truth[name] <= hi), "width": hi - lo,
                     "converged": result.converged, "seconds": seconds, "points": len(curve)})
    return rows


def table(rows: pd.DataFrame) -> pd.DataFrame:
    """Per process and QoI: curves, coverage of the 95% intervals, their median width."""
    grouped = rows.groupby(["process", "qoi"], sort=False)
    return pd.DataFrame({"curves": grouped.size(), "coverage_95": grouped.inside.mean(),
                         "median_width": grouped.width.median(),
                         "converged": grouped.converged.mean()}).reset_index()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--curves", type=int, default=40, help="curves per process (default 40)")
    parser.add_argument("--processes", default=",".join(PROCESSES),
                        help=f"comma-separated, of {', '.join(PROCESSES)} (default all)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args(argv)
    processes = args.processes.split(",")
    unknown = sorted(set(processes) - set(PROCESSES))
    if unknown:
        parser.error(f"unknown process(es) {', '.join(unknown)}; choose from {', '.join(PROCESSES)}")
    tasks = [(process, i) for process in processes for i in range(args.curves)]
    started = time.perf_counter()
    with open_executor(args.workers) as executor:
        rows = pd.DataFrame([row for part in run_tasks(replication, tasks, executor=executor) for row in part])
    summary = table(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    rows.to_csv(args.out / "surge_coverage_checks.csv", index=False, float_format="%.6g")
    summary.to_csv(args.out / "surge_coverage.csv", index=False, float_format="%.4g")
    seconds = rows.groupby(["process", "curve"]).seconds.first()
    report = {"machine": machine(), "curves_per_process": args.curves, "window_s": surge.WINDOW,
              "wall_seconds": time.perf_counter() - started, "mean_seconds_per_curve": float(seconds.mean()),
              "table": summary.to_dict(orient="records")}
    (args.out / "surge_coverage.json").write_text(json.dumps(report, indent=2) + "\n")
    print(summary.to_string(index=False))


if __name__ == "__main__":
    main()
