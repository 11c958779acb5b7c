"""How the benchmarks time, and what they say about the machine.

A busy machine only ever makes code slower, so the fastest of several
repeats (after a warm-up call, which pays for imports, caches and page
faults) is the estimate of what the code costs; the median says how busy the
machine was.  Every benchmark's output begins with :func:`machine_line`:
the CPUs and their load, and which BLAS library and kernel ran (threadpoolctl;
these machines set OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE, which choose the
kernel).
"""
from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass

import numpy as np

#: Environment variables that change which BLAS kernel runs, or on how many threads.
BLAS_ENVIRONMENT = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                    "MKL_NUM_THREADS")


@dataclass(frozen=True)
class Timing:
    """Seconds per call of a timed function over ``repeats`` repeats: the
    fastest (the estimate), the median and the slowest."""

    best: float
    median: float
    worst: float
    repeats: int

    @property
    def spread(self) -> float:
        """Median over fastest: 1.0 on a quiet machine."""
        return self.median / self.best


def time_calls(fn, repeats: int = 7, min_seconds: float = 0.02) -> Timing:
    """Time ``fn()`` after one warm-up call: ``repeats`` repeats, each
    calling it as often as fits in ``min_seconds`` (at least once)."""
    fn()
    per_call = []
    for _ in range(repeats):
        calls, start = 0, time.perf_counter()
        while True:
            fn()
            calls += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_seconds:
                break
        per_call.append(elapsed / calls)
    return Timing(float(np.min(per_call)), float(np.median(per_call)), float(np.max(per_call)), repeats)


def _busy(_=None) -> float:
    """Seconds of a fixed single-threaded numpy workload."""
    x = np.linspace(1.0, 2.0, 100_000)
    began = time.perf_counter()
    for _ in range(600):
        np.exp(x, out=x)
        np.log(x, out=x)
    return time.perf_counter() - began


def effective_cores(processes: int = 2) -> float:
    """How many cores a run of ``processes`` processes really gets now:
    ``processes`` × the workload's time alone / its slowest time with all
    of them at once (a virtual machine's cores may be shared: the CPU count
    does not say it).  About 2 s."""
    import multiprocessing

    alone = min(_busy() for _ in range(2))
    with multiprocessing.get_context("fork").Pool(processes) as pool:
        together = max(pool.map(_busy, range(processes)))
    return processes * alone / together


def machine() -> dict:
    """CPUs (and how many of them 2 processes get now), load, Python and
    numpy, the BLAS libraries loaded (library, version, kernel, threads) and
    the BLAS environment variables set."""
    from threadpoolctl import threadpool_info

    blas = [{key: lib.get(key) for key in ("internal_api", "version", "architecture", "num_threads")}
            for lib in threadpool_info() if lib.get("user_api") == "blas"]
    return {"cpus": os.cpu_count(), "effective_cores_of_2": round(effective_cores(2), 2),
            "load_average": list(os.getloadavg()), "python": platform.python_version(),
            "numpy": np.__version__, "blas": blas,
            "environment": {name: os.environ[name] for name in BLAS_ENVIRONMENT if name in os.environ}}


def machine_line(info: dict | None = None) -> str:
    """:func:`machine` in one line, for the head of a benchmark's output."""
    info = info or machine()
    blas = "; ".join(f"{b['internal_api']} {b['version']}, kernel {b['architecture']}, {b['num_threads']} threads"
                     for b in info["blas"]) or "none loaded"
    settings = ", ".join(f"{k}={v}" for k, v in info["environment"].items()) or "none"
    load = "/".join(f"{x:.2f}" for x in info["load_average"])
    cores = f" ({info['effective_cores_of_2']:.2f} effective for 2 processes)" if "effective_cores_of_2" in info else ""
    return (f"machine: {info['cpus']} CPUs{cores}, load average {load} (1/5/15 min); Python {info['python']}, "
            f"numpy {info['numpy']}; BLAS: {blas}; BLAS environment: {settings}")
