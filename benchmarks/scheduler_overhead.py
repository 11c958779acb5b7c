"""What dask.distributed costs on one machine (issue 13): the Sobol indices
of the paper's grid and an SBC, each on ``processes`` and on
``dask-local:N`` with the same number of workers, the same tasks and the
same results (checked), with the number of tasks and the bytes each ships.

    python -m benchmarks.scheduler_overhead [--workers 2] [--replications 100] [--out benchmarks/results]

The wall times exclude opening the executor (a LocalCluster takes a few
seconds to start, once per command), which is reported apart.
"""
from __future__ import annotations

import argparse
import json
import pickle
import tempfile
import time
from pathlib import Path

from silo_uq import model
from silo_uq.uq import sensitivity
from silo_uq.uq.executor import open_executor
from silo_uq.uq.priors import load_priors

from . import sbc
from .timing import machine, machine_line


def sobol(scheduler: str, workers: int, seed: int = 2018) -> dict:
    """Sobol of each kind's QoIs on the paper's grid (the QoI runs of ``silo-uq sobol``)."""
    priors, tasks = load_priors().for_new_fill(), sensitivity.default_tasks(model.QOI_NAMES)
    opened = time.perf_counter()
    with open_executor(workers, scheduler) as executor:
        started = time.perf_counter()
        results = sensitivity.run_many(priors, tasks, seed=seed, executor=executor)
        seconds = time.perf_counter() - started
    table = sensitivity.indices_table(results)
    shipped = [len(pickle.dumps((priors, *t[:2], seed, None, {}))) for t in tasks]
    return {"seconds": seconds, "open_seconds": started - opened, "tasks": len(tasks),
            "bytes_per_task": int(sum(shipped) / len(shipped)), "result": table.to_csv(index=False)}


def sbc_run(scheduler: str, workers: int, replications: int) -> dict:
    """The paper model's SBC (``benchmarks.sbc``), from scratch, in a scratch folder."""
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        summary = sbc.run(Path(out), replications, workers, progress=lambda *a, **k: None, scheduler=scheduler)
        seconds = time.perf_counter() - started
        ranks = (Path(out) / "sbc_ranks.csv").read_text()
    return {"seconds": seconds, "tasks": replications, "bytes_per_task": len(pickle.dumps((sbc.replication, 0))),
            "result": ranks, "converged": summary["converged"]}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--replications", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = parser.parse_args(argv)
    where = machine()
    print(machine_line(where), flush=True)
    report = {"workers": args.workers, "machine": where}
    for name, run in (("sobol", lambda s: sobol(s, args.workers)),
                      ("sbc", lambda s: sbc_run(s, args.workers, args.replications))):
        here = run("processes")
        there = run(f"dask-local:{args.workers}")
        report[name] = {
            "tasks": here["tasks"], "bytes_per_task": here["bytes_per_task"],
            "processes_seconds": here["seconds"], "dask_seconds": there["seconds"],
            "dask_cluster_start_seconds": there.get("open_seconds"),
            "overhead": there["seconds"] / here["seconds"] - 1, "identical": here["result"] == there["result"]}
        print(f"{name}: {json.dumps(report[name])}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scheduler_overhead.json").write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
