"""Generate the bundled SYNTHETIC lab-like dataset ``data/lablike_paper.csv``.

Curves as a force gauge records them, by a process that is *not* silo-uq's
observation model (issue 11): the test bed for the noise model, the opening
time and tare of each curve and the packing fraction of each fill.

* Physics: the paper's equations at the nominal values (C_d 0.885, C 0.58,
  k 1.5, K 180, β 5.9) but a packing fraction drawn for every fill,
  φ ~ N(0.635, 0.018) truncated to [0.59, 0.68] (the paper's Fig. 6 spread),
  computed by the independent references (closed forms for dry and water,
  ``solve_ivp`` DOP853 rtol 1e-10 for the mixture), not by ``model``.
* Recording: 5 Hz from the moment the recording starts, t0 ~ U(1, 4) s before
  the orifice opens (a flat start: the full silo, still), until 10 s after the
  silo is empty (readings around zero).
* Gauge: a tare ~ N(0, 3 g) added to every reading; Ornstein–Uhlenbeck noise
  with a correlation time of 2 s and a standard deviation of 3 g, exact on the
  5 Hz grid; the display rounds to 0.1 g, so the empty silo reads below zero.
* Digitizing: every k-th reading kept, k from 2 to 10 (0.4-2 s apart), chosen
  per curve so that it holds about 80 points where it can: the noise of
  neighbouring points is correlated on every curve (ρ = 0.82-0.37).

The truth of every curve (t0, tare, φ) is written in the header.

    python -m data.make_lablike [--seed 20181118] [--out data/lablike_paper.csv]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy import stats

from silo_uq import model
from silo_uq.model import reference

from .make_synthetic import scenes  # the same 35 curves: the paper's grid inside the domain

SEED = 20181118
TRUTH = {"Cd": 0.885, "C": 0.58, "k": 1.5, "kozeny": 180.0, "beta": 5.9}
PHI = {"mean": 0.635, "sd": 0.018, "lower": 0.59, "upper": 0.68}
OU_SIGMA_G, OU_TCORR_S, TARE_SD_G = 3.0, 2.0, 3.0
T0_RANGE_S = (1.0, 4.0)
RATE_HZ = 5.0
POINTS = 80
EVERY = (2, 10)  # keep every k-th reading, k in this range, aiming at POINTS points per curve
COLUMNS = ("curve", "scene", "aperture_mm", "grain_um", "time_s", "mass_g")


def true_mass(scene, p, t):
    """M [kg] at times ``t`` [s] since the opening (t ≥ 0), by the references."""
    s1 = np.pi * scene.silo_diameter**2 / 4
    if scene.kind == "dry":
        m0 = p["phi"] * scene.rho_grain * s1 * scene.fill_grains
        q = p["C"] * p["phi"] * scene.rho_grain * np.sqrt(scene.g) * (scene.aperture - p["k"] * scene.grain) ** 2.5
        return np.maximum(m0 - q * t, 0.0)
    if scene.kind == "water":
        s2 = p["Cd"] * np.pi * scene.aperture**2 / 4
        root = np.maximum(np.sqrt(scene.fill_liquid) - 0.5 * s2 * np.sqrt(2 * scene.g / (s1**2 - s2**2)) * t, 0.0)
        return scene.rho_liquid * s1 * root**2
    return reference.mixture_curve_ivp(scene, p, t, rtol=1e-10)[0]


def ou_noise(rng, n, dt):
    """n readings of a stationary OU process (sd OU_SIGMA_G, correlation time OU_TCORR_S) every dt [s], in g."""
    rho = np.exp(-dt / OU_TCORR_S)
    shocks = rng.standard_normal(n) * OU_SIGMA_G * np.sqrt(1 - rho**2)
    x = np.empty(n)
    x[0] = rng.standard_normal() * OU_SIGMA_G
    for i in range(1, n):  # generating data, not a likelihood: a loop over one record is fine
        x[i] = rho * x[i - 1] + shocks[i]
    return x


def curve(rng, curve_id, scene, physics=None):
    """(rows, truth) of one recorded curve; ``physics(scene, p)`` → (M(t) [kg]
    of times since the opening, t_empty [s]) replaces the paper's."""
    a, b = (PHI["lower"] - PHI["mean"]) / PHI["sd"], (PHI["upper"] - PHI["mean"]) / PHI["sd"]
    phi = float(stats.truncnorm.rvs(a, b, loc=PHI["mean"], scale=PHI["sd"], random_state=rng))
    p = {**TRUTH, "phi": phi}
    if physics is None:
        mass, t_empty = (lambda t: true_mass(scene, p, t)), float(model.qoi(scene, p)["t_empty"][0])
    else:
        mass, t_empty = physics(scene, p)
    t0 = float(rng.uniform(*T0_RANGE_S))
    tare = float(rng.normal(0.0, TARE_SD_G))
    n = int(np.ceil((t0 + t_empty + 10.0) * RATE_HZ))
    record = np.arange(n) / RATE_HZ  # data time: since the recording started
    opened = np.maximum(record - t0, 0.0)
    reading = 1e3 * mass(opened) + tare + ou_noise(rng, n, 1 / RATE_HZ)
    keep = int(np.clip(round(n / POINTS), *EVERY))
    pick = np.arange(int(rng.integers(0, keep)), n, keep)
    grain = "" if scene.grain is None else f"{scene.grain * 1e6:g}"
    rows = [[curve_id, scene.kind, f"{scene.aperture * 1e3:g}", grain, f"{record[i]:.1f}", f"{reading[i]:.1f}"]
            for i in pick]
    return rows, {"curve": curve_id, "t0": t0, "tare": tare, "phi": phi if scene.kind != "water" else None,
                  "every": keep}


def generate(seed: int = SEED) -> str:
    """The CSV text of the lab-like dataset."""
    rng = np.random.default_rng(seed)
    rows, truths = [], []
    for cid, scene in scenes():
        r, truth = curve(rng, cid, scene)
        rows += r
        truths.append(truth)
    header = [
        "# SYNTHETIC DATA (lab-like): not measured. Made by data/make_lablike.py to test silo-uq on curves",
        "# recorded as a tared force gauge records them, by a process that is not silo-uq's observation model.",
        f"# generator: data/make_lablike.py, seed {seed}; physics by the independent references (model.reference)",
        "# truth: " + ", ".join(f"{k}={v:g}" for k, v in TRUTH.items())
        + f"; phi per fill ~ N({PHI['mean']}, {PHI['sd']}) in [{PHI['lower']}, {PHI['upper']}]",
        f"# gauge: {RATE_HZ:g} Hz from t0 ~ U{T0_RANGE_S} s before the opening; tare ~ N(0, {TARE_SD_G:g} g); "
        f"OU noise sd {OU_SIGMA_G:g} g, correlation time {OU_TCORR_S:g} s; display 0.1 g; every k-th reading kept",
    ]
    for t in truths:
        phi = "" if t["phi"] is None else f", phi={t['phi']:.4f}"
        header.append(f"# truth {t['curve']}: t0={t['t0']:.3f} s, tare={t['tare']:.2f} g{phi}, every {t['every']}")
    lines = [",".join(row) for row in rows]
    return "\n".join(header + [",".join(COLUMNS)] + lines) + "\n"


def truths(text: str) -> dict:
    """curve id → {t0, tare, phi} from the header of a generated file."""
    out = {}
    for line in text.splitlines():
        if line.startswith("# truth ") and ":" in line and not line.startswith("# truth: "):
            cid, rest = line[len("# truth "):].split(": ", 1)
            fields = dict(item.split("=") for item in rest.replace(" s", "").replace(" g", "").split(", ")
                          if "=" in item)
            out[cid] = {k: float(v) for k, v in fields.items() if k in ("t0", "tare", "phi")}
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("lablike_paper.csv"))
    args = parser.parse_args()
    args.out.write_text(generate(args.seed), encoding="utf-8")
    print(f"wrote {args.out}")
