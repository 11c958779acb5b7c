"""Where the work runs: one ``concurrent.futures.Executor`` for every stage.

``open_executor(workers)`` gives a serial executor for one worker (tasks run
in the caller, at ``submit``) or a pool of ``workers`` forked processes, each
with its BLAS pinned to one thread (the processes already fill the cores).
Callers submit whole tasks (a scene's Sobol run, a figure, an SBC
replication), never single samples, and collect the results in task order,
so the result does not depend on where a task ran.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing


class SerialExecutor(cf.Executor):
    """Runs each task at ``submit``, in the caller's process."""

    def submit(self, fn, /, *args, **kwargs):
        future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001  (delivered through the future, as a pool would)
            future.set_exception(exc)
        return future


def _worker_init():
    """Each worker: BLAS pinned to one thread (the processes already fill the
    cores), and on Linux a SIGTERM when the parent dies, so that a killed run
    leaves no idle workers behind (a pool's workers otherwise outlive it).
    The signal follows the thread that forked the worker: submit to a pool
    from the thread that keeps it (as every caller here does)."""
    from threadpoolctl import threadpool_limits

    global _blas_limit
    _blas_limit = threadpool_limits(limits=1)
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux / glibc: the workers end when their queue breaks, if ever
        pass


def open_executor(workers: int = 1) -> cf.Executor:
    """A context-managed executor of ``workers`` processes (serial for 1)."""
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if workers == 1:
        return SerialExecutor()
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"),
                                  initializer=_worker_init)


def run_tasks(fn, tasks, *, workers: int = 1, executor: cf.Executor | None = None, progress=None) -> list:
    """``[fn(task) for task in tasks]`` on an executor (``executor``, or one
    opened for ``workers`` and closed after), in task order; ``progress()``
    is called once per task done, in order."""
    tasks = list(tasks)
    if executor is None:
        with open_executor(workers if len(tasks) > 1 else 1) as own:
            return run_tasks(fn, tasks, executor=own, progress=progress)
    futures = [executor.submit(fn, task) for task in tasks]
    results = []
    for future in futures:
        results.append(future.result())
        if progress:
            progress()
    return results
