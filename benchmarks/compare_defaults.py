"""``silo-uq compare`` (every variant) with its default settings, as a new
user runs it on a few curves: the whole command's wall time, how long each
variant's chain takes and whether it converged, and the cross-validation's
refits.

Data: subsets of ``data/lablike_paper.csv`` (SYNTHETIC, made by a process
that is not the model's observation process; see data/make_lablike.py),
with the bundled priors (``priors/paper.toml``): ``five`` is the water curve
D 4.3 mm and the mixtures D 4.3 mm d 100/250 µm and D 6.3 mm d 100/480 µm;
``all`` is the whole set of 35 curves.  Writes
``benchmarks/results/compare_defaults.json`` (a set not run keeps its last
entry there; each entry has the machine it ran on)::

    python -m benchmarks.compare_defaults [--sets five all]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from silo_uq.timing import machine, machine_line

DATA = Path(__file__).resolve().parents[1] / "data" / "lablike_paper.csv"
RESULTS = Path(__file__).resolve().parent / "results"
SETS = {"five": ("water-D4.3", "mixture-D4.3-d100", "mixture-D4.3-d250", "mixture-D6.3-d100", "mixture-D6.3-d480"),
        "all": None}


def subset(curves) -> str:
    """The CSV text of ``data/lablike_paper.csv`` with the curves ``curves`` only (all if None), its header kept."""
    lines = DATA.read_text().splitlines(keepends=True)
    return "".join(line for line in lines if line.startswith(("#", "curve,")) or curves is None
                   or line.split(",", 1)[0] in curves)


def run(name: str) -> dict:
    import pandas as pd

    import silo_uq as su
    from silo_uq.cli import main

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"{name}.csv"
        path.write_text(subset(SETS[name]))
        curves = len(su.read_curves(path))
        out = Path(folder) / "out"
        started = time.perf_counter()
        code = main(["compare", "--data", str(path), "--out", str(out)])
        seconds = time.perf_counter() - started
        if code:
            raise SystemExit(f"compare exited {code}")
        runs = pd.read_csv(out / "runs.csv")
        table = pd.read_csv(out / "compare.csv")
    chains = {row.variant: {"seconds": float(row.seconds), "steps": int(row.steps), "converged": bool(row.converged)}
              for row in runs.itertuples()}
    return {"curves": curves, "seconds": round(seconds, 1), "chains": chains,
            "chains_seconds": round(sum(c["seconds"] for c in chains.values()), 1),
            "every_chain_converged": all(c["converged"] for c in chains.values()),
            "estimate": str(table.estimate.iloc[0]), "refits": int(table.refits.sum()),
            "refits_converged": int(table.refits_converged.sum())}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sets", nargs="+", choices=sorted(SETS), default=["five"])
    args = parser.parse_args(argv)
    path = RESULTS / "compare_defaults.json"
    # the sets not run now keep their last measurement, each with the machine it ran on
    report = json.loads(path.read_text()) if path.is_file() else {}
    report["defaults"] = "max_steps 20000, min_ess 1000, folds 5, workers 2"
    for name in args.sets:
        state = machine()
        print(machine_line(state), flush=True)
        report[name] = run(name) | {"machine": state}
        print(name, json.dumps(report[name]), flush=True)
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
