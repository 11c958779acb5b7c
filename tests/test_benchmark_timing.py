"""Benchmark claims that hold on a busy machine (issue 14, item 9): the
fastest of several repeats after a warm-up, the spread beside it, and the
BLAS kernel that ran."""
import time

import numpy as np

from silo_uq import work_precision
from silo_uq.timing import machine, machine_line, time_calls


def test_the_warm_up_and_the_slow_repeats_do_not_count():
    calls = []

    def fn():  # a slow first call (imports, caches), then every other call held up by a busy machine
        calls.append(None)
        time.sleep(0.2 if len(calls) == 1 else (0.012 if len(calls) % 2 else 0.002))

    timing = time_calls(fn, repeats=6, min_seconds=0.0)
    assert len(calls) == 7 and timing.repeats == 6
    assert 0.002 <= timing.best < 0.005 and timing.worst >= 0.012 and timing.spread > 1.5


def test_the_output_says_which_blas_kernel_ran_and_what_set_it(monkeypatch):
    from silo_uq.timing import BLAS_ENVIRONMENT

    for name in BLAS_ENVIRONMENT:  # a dask LocalCluster's nanny sets some in the process that started it
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")
    monkeypatch.setenv("OPENBLAS_L2_SIZE", "262144")
    np.ones((50, 50)) @ np.ones((50, 50))  # numpy's BLAS is loaded
    info = machine()
    assert info["blas"] and all(b["internal_api"] and b["num_threads"] >= 1 for b in info["blas"])
    assert info["environment"] == {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "262144"}
    line = machine_line(info)
    assert f"kernel {info['blas'][0]['architecture']}" in line and "OPENBLAS_CORETYPE=Haswell" in line
    cores = info["effective_cores_of_2"]
    assert 0.0 < cores <= 2.5  # two processes get at most about two cores
    assert f"{info['cpus']} CPUs ({cores:.2f} effective for 2 processes), load average" in line


def test_the_work_precision_summary_gives_the_ratio_of_fastest_and_of_median_repeats():
    rows = [{"case": "c", "method": "silo-uq qoi", "setting": f"nodes={work_precision.model.mixture.QOI_NODES}",
             "max_rel_error": 1e-15, "seconds_per_set": 1e-6, "median_seconds_per_set": 2e-6},
            {"case": "c", "method": "solve_ivp RK45", "setting": "rtol=1e-06", "max_rel_error": 1e-7,
             "seconds_per_set": 3e-3, "median_seconds_per_set": 4e-3},
            {"case": "c", "method": "silo-uq simulate (200 times)", "setting": "default", "max_rel_error": 1e-12,
             "seconds_per_set": 1e-4, "median_seconds_per_set": 1e-4}]
    line, = work_precision.summary(rows)
    assert "1.00 us/set (median of repeats 2.00)" in line and "RK45 3,000x (2,000x)" in line
