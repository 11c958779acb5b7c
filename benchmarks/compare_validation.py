"""Does ``silo-uq compare`` tell the physics apart, and say where a model fails?
(issue 12)

Runs ``compare`` with every registered variant on SYNTHETIC lab-like
recordings (``data/make_lablike``: flat start, tare, OU gauge noise,
digitizing) of the water and mixture curves of the paper's grid, made by one
of these processes:

* ``paper``: the paper's equations (``data/lablike_paper.csv``'s physics);
* ``slow-jet``: a process that no variant contains, with the paper's rising
  flow ratio: during the mixture phase the orifice's discharge coefficient is
  C_d/(1 + (D/d)/33) (a grain-laden jet that loses more the more grains it
  holds across), after the surge the water drains with C_d.  Its windowed
  flow ratio (mean flows 5 s either side of the break) rises with D/d from
  1.5 to 3.6 at D = 6.3 mm, d = 100 µm (the paper measured almost 4), where
  the paper's model gives about 2.

For each it writes ``compare_validation_<process>/`` (the compare output),
and ``compare_validation.json``: the LOO ranking, the misfit curves of each
variant, and the measured against predicted flow ratio at D = 6.3 mm,
d = 100 µm.

    python -m benchmarks.compare_validation [--process paper slow-jet] [--max-steps 3000] [--out benchmarks/results]

Each variant's chain stops at ``--max-steps`` (``compare``'s own default is
20,000): on the slow-jet process the paper variant's chain does not mix
(τ grows with the chain), and the comparison is to say so in minutes.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from data import make_lablike
from data.make_synthetic import scenes
from silo_uq.model import reference

SEED = 20261216
#: The slow-jet process: C_d of the mixture phase is C_d/(1 + (D/d)/JET_SCALE).
JET_SCALE = 33.0


def slow_jet(scene, p):
    """(M(t) [kg] since the opening, t_empty [s]) of the slow-jet process, by
    the references: the paper's mixture ODE with the jet's C_d (solve_ivp),
    then Torricelli with the liquid's C_d for the column a."""
    if scene.kind != "mixture":
        return (lambda t: make_lablike.true_mass(scene, p, t)), _water_empty(scene, p, scene.fill_liquid)
    jet = {**p, "Cd": p["Cd"] / (1 + scene.aperture / scene.grain / JET_SCALE)}
    t_surge = reference.mixture_t_surge_ivp(scene, jet, rtol=1e-10)
    _, b, a, _ = reference._mixture_ode(scene, p)
    water = type(scene)("water", scene.aperture, fill_liquid=a, silo_diameter=scene.silo_diameter)

    def mass(t):
        t = np.asarray(t, dtype=float)
        before = reference.mixture_curve_ivp(scene, jet, np.minimum(t, t_surge), rtol=1e-10)[0]
        after = make_lablike.true_mass(water, p, np.maximum(t - t_surge, 0.0))
        return np.where(t < t_surge, before, after)

    return mass, t_surge + _water_empty(water, p, a)


def _water_empty(scene, p, h0):
    s1 = np.pi * scene.silo_diameter**2 / 4
    s2 = p["Cd"] * np.pi * scene.aperture**2 / 4
    return 2 * np.sqrt(h0) / (s2 * np.sqrt(2 * scene.g / (s1**2 - s2**2)))


PROCESSES = {"paper": None, "slow-jet": slow_jet}


def _runs(page: Path) -> dict:
    """Each variant's chain as compare.html states it: {variant: {steps, converged, seconds}}."""
    import re

    text = page.read_text(encoding="utf-8")
    return {v: {"steps": int(steps.replace(",", "")), "converged": state == "converged", "seconds": int(secs)}
            for v, steps, state, secs in re.findall(r"(\w+): ([\d,]+) steps, (converged|NOT converged), (\d+) s", text)}


def dataset(process: str, seed: int = SEED) -> str:
    """The CSV text of the water and mixture curves of ``process``, labelled SYNTHETIC."""
    rng = np.random.default_rng(seed)
    rows = []
    for cid, scene in scenes():
        if scene.kind == "dry":
            continue
        rows += make_lablike.curve(rng, cid, scene, PROCESSES[process])[0]
    header = [f"# SYNTHETIC DATA (lab-like, process {process}): not measured. Made by benchmarks/compare_validation.py",
              "# with data/make_lablike.py's recording (flat start, tare, OU gauge noise, digitizing), seed "
              f"{seed}; physics: {process} (see the script)"]
    return "\n".join(header + [",".join(make_lablike.COLUMNS)] + [",".join(r) for r in rows]) + "\n"


def run(process: str, out: Path, workers: int = 2, max_steps: int = 3000) -> dict:
    import pandas as pd

    from silo_uq import priors as bundled
    from silo_uq.cli import main

    folder = out / f"compare_validation_{process}"
    folder.mkdir(parents=True, exist_ok=True)
    data = folder / "data.csv"
    data.write_text(dataset(process), encoding="utf-8")
    gauge = Path(str(bundled.path())).with_name("gauge.toml")
    started = time.perf_counter()
    code = main(["compare", "--data", str(data), "--priors", str(gauge), "--variants", "all", "--workers",
                 str(workers), "--max-steps", str(max_steps), "--out", str(folder)])
    seconds = time.perf_counter() - started
    if code != 0:
        raise SystemExit(f"compare failed on {process}")
    table = pd.read_csv(folder / "compare.csv")
    adequacy = pd.read_csv(folder / "adequacy.csv")
    fine = adequacy[(adequacy.aperture_mm == 6.3) & (adequacy.grain_um == 100)]
    return {
        "process": process, "seconds": round(seconds, 1), "curves": int(adequacy.curve.nunique()),
        "max_steps": max_steps, "runs": _runs(folder / "compare.html"),
        "loo": table.to_dict(orient="records"),
        "misfits": {v: sorted(rows.curve[rows.verdict == "misfit"]) for v, rows in adequacy.groupby("variant")},
        "flow_ratio_D6.3_d100": {row.variant: {"measured": row.flow_ratio_measured,
                                               "predicted": row.flow_ratio_predicted,
                                               "predicted_95": [row["flow_ratio_predicted_q2.5"],
                                                                row["flow_ratio_predicted_q97.5"]],
                                               "z": row.flow_ratio_z} for _, row in fine.iterrows()},
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--process", nargs="+", choices=tuple(PROCESSES), default=list(PROCESSES))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=3000)
    args = parser.parse_args()
    path = args.out / "compare_validation.json"
    results = json.loads(path.read_text()) if path.is_file() else {}
    for process in args.process:
        results[process] = run(process, args.out, args.workers, args.max_steps)
        path.write_text(json.dumps(results, indent=1, default=float) + "\n")
        print(json.dumps(results[process], indent=1, default=float))
