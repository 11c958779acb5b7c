"""Beyond one machine (issue 13, SPEC §8.6): --scheduler processes |
dask-local:N | tcp://host:port gives byte-identical results; a dask worker
that dies costs only its tasks; BLAS is pinned to one thread per worker."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("distributed")

from silo_uq.cli import main  # noqa: E402
from silo_uq.uq import executor  # noqa: E402
from silo_uq.uq.executor import open_executor, run_tasks  # noqa: E402


def _seeded_task(task):
    """A task that takes a while and whose result depends only on its own seed."""
    index, seconds = task
    time.sleep(seconds)
    return index, np.random.default_rng(1000 + index).standard_normal(3).tolist()


@pytest.fixture(scope="module")
def cluster():
    with open_executor(2, "dask-local:2") as executor:
        yield executor


def test_sobol_tables_are_byte_identical_on_a_dask_cluster(tmp_path):
    args = ["sobol", "--scenes", "mixture:4.3:250,water:5,dry:6.3:480", "--n", "256", "--n-max", "512",
            "--time-n", "128", "--times", "5", "--workers", "2"]
    assert main(args + ["--out", str(tmp_path / "processes")]) == 0
    assert main(args + ["--scheduler", "dask-local:2", "--out", str(tmp_path / "dask")]) == 0
    for name in ("sobol.csv", "sobol_runs.csv", "sobol_time.csv"):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / "processes" / name).read_bytes(), name


def test_the_pointwise_log_likelihood_is_the_same_when_the_posterior_is_shipped_once(cluster):
    from test_calibration import TRUTH, synthetic_curves

    from silo_uq.uq.sampler import Posterior
    from silo_uq.uq.likelihood import Likelihood
    from silo_uq.uq.posterior import pointwise_log_likelihood
    from silo_uq.uq.priors import load_priors

    priors = load_priors()
    posterior = Posterior(Likelihood(synthetic_curves(TRUTH, seed=4, points=10), priors), priors)
    samples = posterior.priors.sample(np.random.default_rng(0), 60).reshape(20, 3, -1)
    here, _ = pointwise_log_likelihood(posterior, samples)
    there, _ = pointwise_log_likelihood(posterior, samples, executor=cluster)
    np.testing.assert_array_equal(there, here)


def test_every_worker_runs_blas_on_one_thread(cluster):
    def blas_threads():
        from threadpoolctl import threadpool_info

        return sorted({lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"})

    threads = cluster.client.run(blas_threads)
    assert len(threads) == 2 and all(t == [1] for t in threads.values()), threads


def test_local_workers_keep_malloc_adaptive_and_their_housekeeping_quiet(cluster):
    """uq/dask.yaml reaches every worker: no MALLOC_TRIM_THRESHOLD_, no
    sampling profiler, the event loop's tick at 1 s (dask's defaults cost 0.2
    of a core when idle); and workers started by hand read the same file."""
    def settings():
        import dask

        return (os.environ.get("MALLOC_TRIM_THRESHOLD_"), dask.config.get("distributed.worker.profile.enabled"),
                dask.config.get("distributed.admin.tick.interval"))

    seen = cluster.client.run(settings)
    assert len(seen) == 2 and all(s == (None, False, "1s") for s in seen.values()), seen
    by_hand = subprocess.run([sys.executable, "-c", "import dask, distributed; print(dask.config.get("
                              "'distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_'))"],
                             env=os.environ | {"DASK_CONFIG": str(executor.WORKER_CONFIG)}, capture_output=True, text=True)
    assert by_hand.stdout.strip() == "None", by_hand.stderr


def test_a_worker_that_dies_costs_only_its_tasks(cluster):
    tasks = [(i, 0.4) for i in range(10)]
    expected = [_seeded_task((i, 0.0)) for i in range(10)]
    pids = cluster.client.run(os.getpid)
    victim = sorted(pids.values())[0]
    futures = [cluster.submit(_seeded_task, task) for task in tasks]
    time.sleep(1.0)  # both workers busy, some tasks done
    os.kill(victim, signal.SIGKILL)
    assert [f.result(timeout=120) for f in futures] == expected
    assert victim not in cluster.client.run(os.getpid).values()  # it did die; its tasks ran again elsewhere
    assert run_tasks(_seeded_task, [(i, 0.0) for i in range(10)], executor=cluster) == expected


@pytest.mark.parametrize("value, words", [("dask-remote", "expected processes"), ("dask-local:0", "expected"),
                                          ("tcp://127.0.0.1:9", "no dask scheduler answers")])
def test_a_bad_scheduler_exits_2_and_writes_nothing(tmp_path, value, words):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "sobol", "--scenes", "water:5", "--n", "256",
                           "--n-max", "256", "--scheduler", value, "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 2 and words in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()


def _plus(shared, task):
    return shared + task


@pytest.mark.parametrize("scheduler, workers", [("processes", 1), ("processes", 2), ("dask-local:2", 2)])
def test_tasks_travel_in_parcels_and_come_back_one_by_one_in_order(scheduler, workers):
    """With ``per_worker`` the tasks go in about that many parcels per worker,
    and every task's result, done() and progress() come back as without."""
    from silo_uq.uq.executor import parcelled

    assert [len(p) for p in parcelled(list(range(10)), 2, 2)] == [3, 3, 3, 1]
    assert [len(p) for p in parcelled(list(range(10)), None, 2)] == [1] * 10
    seen, ticks = [], []
    with open_executor(workers, scheduler) as executor:
        results = run_tasks(_plus, list(range(23)), executor=executor, shared=100, per_worker=3,
                            done=lambda i, r: seen.append((i, r)), progress=lambda: ticks.append(1))
    assert results == [100 + i for i in range(23)]
    assert seen == list(enumerate(results)) and len(ticks) == 23
