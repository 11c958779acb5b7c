"""Generate the bundled SYNTHETIC dataset ``data/synthetic_paper.csv``.

The paper's figure data are not published, so silo-uq ships a stand-in made
with its own model at the paper's nominal values (model.NOMINAL: φ 0.635,
C_d 0.9, C 0.58, k 1.5, K 180, β 5.9) on the paper's grid: dry for all 16
(D, d), water for the 4 apertures, mixture for every (D, d) inside the model's
domain (15; D = 3.1 mm, d = 690 µm is not).  Points look like a 5 Hz force-gauge
record read off a figure: some tens of irregular times on the 0.2 s grid,
Gaussian mass noise of a few grams, masses to 0.1 g, only while the silo holds
more than 15 g; mixture curves also carry h_l and h_s levels read from video
(noise 0.2 cm) while h_s > 5 cm, as in the paper's Fig. 5.

    python -m data.make_synthetic [--seed 20180405] [--out data/synthetic_paper.csv]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from silo_uq import model

SEED = 20180405
MASS_NOISE_G = 3.0
LEVEL_NOISE_CM = 0.2
SAMPLE_PERIOD_S = 0.2  # the force gauge's 5 Hz
COLUMNS = ("curve", "scene", "aperture_mm", "grain_um", "time_s", "mass_g", "level_liquid_cm", "level_grains_cm")


def scenes():
    """(curve id, scene) for every curve of the bundled dataset."""
    out = [(f"dry-D{s.aperture * 1e3:g}-d{s.grain * 1e6:g}", s) for s in model.paper_grid("dry")]
    out += [(f"water-D{s.aperture * 1e3:g}", s) for s in model.paper_grid("water")]
    for s in model.paper_grid("mixture"):
        if model.qoi(s, model.NOMINAL).valid[0]:
            out.append((f"mixture-D{s.aperture * 1e3:g}-d{s.grain * 1e6:g}", s))
    return out


def digitized_times(rng, t_end):
    """Some tens of irregular times in [0, t_end] on the 5 Hz grid, as a person
    clicking along a curve would pick them."""
    n = int(rng.integers(25, 46))
    grid = np.linspace(0.0, t_end, n)
    jitter = rng.uniform(-0.35, 0.35, n) * (t_end / (n - 1))
    t = np.clip(grid + jitter, 0.0, t_end)
    t[0] = 0.0
    return np.unique(np.round(t / SAMPLE_PERIOD_S) * SAMPLE_PERIOD_S)


def curve_rows(rng, curve_id, scene):
    q = model.qoi(scene, model.NOMINAL)
    fine = np.linspace(0.0, q["t_empty"][0], 4001)
    last_full = fine[model.simulate(scene, model.NOMINAL, fine).mass[0] > 0.015][-1]  # M > 15 g, 5 noise sd
    t = digitized_times(rng, last_full)
    res = model.simulate(scene, model.NOMINAL, t)
    mass_g = np.round(1e3 * res.mass[0] + rng.normal(0.0, MASS_NOISE_G, t.size), 1)
    rows = []
    for i, ti in enumerate(t):
        levels = ["", ""]
        if scene.kind == "mixture" and res.level_grains[0, i] > 0.05:
            noisy = 100 * np.array([res.level_liquid[0, i], res.level_grains[0, i]])
            levels = [f"{v:.1f}" for v in noisy + rng.normal(0.0, LEVEL_NOISE_CM, 2)]
        grain = "" if scene.grain is None else f"{scene.grain * 1e6:g}"
        rows.append([curve_id, scene.kind, f"{scene.aperture * 1e3:g}", grain, f"{ti:.1f}", f"{mass_g[i]:.1f}", *levels])
    return rows


def generate(seed: int = SEED) -> str:
    """The CSV text of the synthetic dataset."""
    rng = np.random.default_rng(seed)
    paper = dict.fromkeys(n for kind in model.KINDS for n in model.registry.physics(kind).PARAMETERS)
    truth = ", ".join(f"{k}={model.NOMINAL[k]:g}" for k in paper)  # the paper's physics: no variant's parameters
    header = [
        "# SYNTHETIC DATA: not measured. Made by silo-uq's own model to stand in for the",
        "# unpublished figure data of Cervantes-Alvarez et al., Phys. Fluids 30, 043302 (2018).",
        f"# generator: data/make_synthetic.py, seed {seed}",
        f"# truth: {truth}",
        f"# noise: Gaussian mass noise sd {MASS_NOISE_G:g} g (truth sigma_dry = sigma_water = sigma_mixture = "
        f"{MASS_NOISE_G:g} g); levels sd {LEVEL_NOISE_CM:g} cm; times on the {SAMPLE_PERIOD_S:g} s grid",
        "# scenes: dry 16 (D, d), water 4 D, mixture 15 (D = 3.1 mm, d = 690 µm is outside the model's domain)",
        ",".join(COLUMNS),
    ]
    lines = [",".join(row) for cid, scene in scenes() for row in curve_rows(rng, cid, scene)]
    return "\n".join(header + lines) + "\n"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("synthetic_paper.csv"))
    args = parser.parse_args()
    args.out.write_text(generate(args.seed), encoding="utf-8")
    print(f"wrote {args.out}")
