"""What dask.distributed costs on one machine (issue 13): the Sobol indices
of the paper's grid and an SBC, each on ``processes`` and on
``dask-local:N`` with the same number of workers, the same tasks and the
same results (checked), with the number of tasks and the bytes each ships.

    python -m benchmarks.scheduler_overhead [--workers 2] [--replications 100] [--repeats 7]
        [--stages idle,sobol,sbc] [--out benchmarks/results]

The wall times exclude opening the executor (a LocalCluster takes a few
seconds to start, once per command), which is reported apart.  The Sobol
runs (a few seconds each) are repeated, the schedulers taking turns, and
the overhead is that of the medians.  ``idle``: the cores an idle
LocalCluster uses (its scheduler and nannies in this process, its workers),
with dask's default settings and with ``uq/dask.yaml``.
"""
from __future__ import annotations

import argparse
import json
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np

from silo_uq import model
from silo_uq.uq import sensitivity
from silo_uq.uq.executor import open_executor, parcelled
from silo_uq.uq.priors import load_priors

from . import sbc
from silo_uq.timing import machine, machine_line


def sobol(scheduler: str, workers: int, seed: int = 2018) -> dict:
    """Sobol of each kind's QoIs on the paper's grid (the QoI runs of ``silo-uq sobol``): a scene-QoI run
    per job, the jobs in parcels (``sensitivity.PARCELS_PER_WORKER`` per worker), the priors sent once."""
    priors, tasks = load_priors().for_new_fill(), sensitivity.default_tasks(model.QOI_NAMES)
    opened = time.perf_counter()
    with open_executor(workers, scheduler) as executor:
        started = time.perf_counter()
        results = sensitivity.run_many(priors, tasks, seed=seed, executor=executor)
        seconds = time.perf_counter() - started
        parcels = parcelled(sensitivity.sobol_jobs(tasks, seed), sensitivity.PARCELS_PER_WORKER, executor.workers)
    table = sensitivity.indices_table(results)
    shipped = [len(pickle.dumps(parcel)) for parcel in parcels]
    return {"seconds": seconds, "open_seconds": started - opened, "jobs": len(tasks), "tasks": len(parcels),
            "bytes_per_task": int(sum(shipped) / len(shipped)),
            "priors_bytes_once_per_worker": len(pickle.dumps(priors)),
            "result": table.to_csv(index=False)}


def sbc_run(scheduler: str, workers: int, replications: int) -> dict:
    """The paper model's SBC (``benchmarks.sbc``), from scratch, in a scratch folder."""
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        summary = sbc.run(Path(out), replications, workers, progress=lambda *a, **k: None, scheduler=scheduler)
        seconds = time.perf_counter() - started
        ranks = (Path(out) / "sbc_ranks.csv").read_text()
    return {"seconds": seconds, "tasks": replications, "bytes_per_task": len(pickle.dumps((sbc.replication, 0))),
            "result": ranks, "converged": summary["converged"]}


def idle(workers: int, seconds: float = 10.0) -> dict:
    """Cores used by an idle ``dask-local:workers`` cluster over ``seconds``: by this process (the scheduler
    and the nannies) and by the workers, with dask's defaults and with silo-uq's settings."""
    import logging

    import psutil
    from distributed import Client, LocalCluster

    def measure():
        time.sleep(2.0)  # past the start
        processes = [psutil.Process(), *psutil.Process().children(recursive=True)]
        before = [p.cpu_times() for p in processes]
        time.sleep(seconds)
        used = [(a.user + a.system - b.user - b.system) / seconds
                for a, b in zip((p.cpu_times() for p in processes), before)]
        return {"caller": round(used[0], 4), "workers": round(sum(used[1:]), 4)}

    with LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster):
        defaults = measure()
    with open_executor(workers, f"dask-local:{workers}"):
        ours = measure()
    return {"seconds": seconds, "dask_defaults_cores": defaults, "silo_uq_cores": ours}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--replications", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=7,
                        help="Sobol runs on each scheduler, interleaved (this machine's speed drifts by tens of %%)")
    parser.add_argument("--stages", default="idle,sobol,sbc", help="which of idle,sobol,sbc to measure")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = parser.parse_args(argv)
    where = machine()
    print(machine_line(where), flush=True)
    report = {"workers": args.workers, "machine": where}
    stages = {"sobol": (lambda s: sobol(s, args.workers), args.repeats),
              "sbc": (lambda s: sbc_run(s, args.workers, args.replications), 1)}
    for name in args.stages.split(","):
        if name == "idle":
            report[name] = idle(args.workers)
            print(f"idle: {json.dumps(report[name])}", flush=True)
            continue
        run, repeats = stages[name]
        pairs = [(run("processes"), run(f"dask-local:{args.workers}")) for _ in range(repeats)]
        here, there = pairs[0]
        mine, theirs = np.median([h["seconds"] for h, _ in pairs]), np.median([t["seconds"] for _, t in pairs])
        report[name] = {key: here[key] for key in ("jobs", "tasks", "bytes_per_task", "priors_bytes_once_per_worker")
                        if key in here} | {
            "processes_seconds": float(mine), "dask_seconds": float(theirs),
            "dask_cluster_start_seconds": there.get("open_seconds"), "overhead": float(theirs / mine - 1),
            "pairs_seconds": [[h["seconds"], t["seconds"]] for h, t in pairs],
            "identical": all(h["result"] == here["result"] and t["result"] == here["result"] for h, t in pairs)}
        print(f"{name}: {json.dumps(report[name])}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "scheduler_overhead.json"
    earlier = json.loads(path.read_text()) if path.is_file() else {}
    for entry in earlier.values():  # an entry of a run that measured every stage: its machine is the run's
        if isinstance(entry, dict) and "overhead" in entry:
            entry.setdefault("machine", earlier.get("machine"))
    for name in args.stages.split(","):  # the stages not measured now keep their earlier entry
        report[name]["machine"] = where
    path.write_text(json.dumps({key: value for key, value in earlier.items() if key != "machine"} | report,
                               indent=1) + "\n")


if __name__ == "__main__":
    main()
