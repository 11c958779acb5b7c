"""Where the work runs: one ``concurrent.futures.Executor`` for every stage.

``open_executor(workers, scheduler)`` gives, for ``scheduler`` (docs/guide/dask.md):

* ``processes`` (the default): a serial executor for one worker (tasks run
  in the caller, at ``submit``) or a pool of ``workers`` forked processes;
* ``dask-local:N``: a ``dask.distributed.LocalCluster`` of N single-threaded
  worker processes;
* ``tcp://host:port``: the workers of an existing dask scheduler.

Every worker has its BLAS pinned to one thread (the workers already fill the
cores).  Callers submit whole tasks (a scene's Sobol run, a figure, a block
of the pointwise log-likelihood, an SBC replication), never single samples;
what every task of a stage shares (the posterior, say) goes to each worker
once (:meth:`share`); every task carries its own seed, and the results are
collected in task order, so the result does not depend on where a task ran,
nor on a dask worker that died and whose tasks ran again elsewhere.

Within one calibration the evaluations are too small for an executor (tens
of milliseconds, thousands of them): :class:`ForkedWorker` is one forked
process fed through a pipe, for a caller that keeps each share of the work
in the same process (``Posterior.parallel``).
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
from pathlib import Path


#: The values of ``--scheduler`` (docs/guide/dask.md), for help texts.
SCHEDULERS = "processes (this machine; default), dask-local:N (a dask LocalCluster of N workers), tcp://host:port"


class SerialExecutor(cf.Executor):
    """Runs each task at ``submit``, in the caller's process."""

    workers = 1

    def share(self, value):
        """``value`` as tasks receive it (here: itself)."""
        return value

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


class ProcessExecutor(cf.ProcessPoolExecutor):
    """A pool of forked processes, each through :func:`_worker_init`."""

    def __init__(self, workers: int):
        super().__init__(max_workers=workers, mp_context=multiprocessing.get_context("fork"), initializer=_worker_init)
        self.workers = workers

    def share(self, value):
        """``value`` as tasks receive it (pickled with each parcel of tasks: a pool here is cheap to feed)."""
        return value


class ForkedWorker:
    """One forked process (through :func:`_worker_init`) that runs
    ``fn(task)`` for each task sent to it, in order, over a pipe: for one
    caller's many small tasks (milliseconds each) that must always reach
    the same process.  No helper thread stands between (a pool's does, and
    waits for the interpreter lock while the caller computes: ~5 ms a round
    trip).  ``send(task)``, then ``receive()`` its result (an exception in
    the worker is raised here)."""

    def __init__(self, fn):
        context = multiprocessing.get_context("fork")
        self._connection, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(fn, child, self._connection), daemon=True)
        self._process.start()
        child.close()

    def send(self, task):
        self._connection.send(task)

    def receive(self):
        try:
            ok, value = self._connection.recv()
        except EOFError:
            raise RuntimeError(f"a worker process ended (exit code {self._process.exitcode})") from None
        if not ok:
            raise value
        return value

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._connection.close()  # the worker's recv ends, and so does it
        self._process.join(timeout=10)
        if self._process.is_alive():
            self._process.terminate()


def _serve(fn, connection, callers_end):
    callers_end.close()  # the worker's copy: the pipe then ends when the caller closes its own
    _worker_init()
    while True:
        try:
            task = connection.recv()
        except EOFError:
            return
        try:
            connection.send((True, fn(task)))
        except Exception as exc:  # noqa: BLE001  (delivered to the caller, as a future would)
            connection.send((False, exc))


#: The dask settings of silo-uq's workers, applied to every ``dask-local:N``
#: cluster (whose scheduler and nannies run in the caller's process, its
#: workers beside them): why each, in the file.  Workers started by hand read
#: it with ``DASK_CONFIG=<this path>`` (README).
WORKER_CONFIG = Path(__file__).with_name("dask.yaml")


class DaskExecutor(cf.Executor):
    """Tasks on dask.distributed workers: a ``LocalCluster`` of ``n_workers``
    single-threaded processes, or the cluster of the scheduler at ``address``.
    A task whose worker dies is run again on another (dask's own retry)."""

    def __init__(self, *, n_workers: int | None = None, address: str | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ValueError("--scheduler dask-...: dask.distributed is not installed "
                             "(pip install 'silo-uq[dask]')") from None
        import logging

        self.cluster = None
        if address is None:
            import dask
            import yaml

            # merged into the whole configuration (set() would replace the "distributed" tree, not update it)
            with dask.config.set(dask.config.merge(dask.config.config, yaml.safe_load(WORKER_CONFIG.read_text()))):
                self.cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                            dashboard_address=None, silence_logs=logging.ERROR)
            address = self.cluster
        try:
            self.client = Client(address, timeout="5s")
        except OSError as exc:
            raise ValueError(f"--scheduler {address}: no dask scheduler answers there ({exc})") from None
        from .dask_worker import WorkerSetup

        self.client.register_plugin(WorkerSetup(), name=WorkerSetup.name)

    @property
    def workers(self) -> int:
        """The worker threads of the cluster now (at least 1)."""
        return max(1, sum(self.client.nthreads().values()))

    def submit(self, fn, /, *args, **kwargs):
        return self.client.submit(fn, *args, pure=False, **kwargs)

    def share(self, value):
        """``value`` sent once to every worker; tasks given the handle receive the value."""
        return self.client.scatter(value, broadcast=True, hash=False)

    def shutdown(self, wait=True, *, cancel_futures=False):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def check_scheduler(text: str) -> str:
    """``text`` if it is a ``--scheduler`` value (else ``ValueError`` saying what is)."""
    if text == "processes" or text.startswith("tcp://") and ":" in text[6:]:
        return text
    kind, _, count = text.partition(":")
    if kind == "dask-local" and count.isdigit() and int(count) >= 1:
        return text
    raise ValueError(f"--scheduler {text!r}: expected {SCHEDULERS}")


def open_executor(workers: int = 1, scheduler: str = "processes") -> cf.Executor:
    """A context-managed executor: of ``workers`` processes (serial for 1),
    or of the dask cluster ``scheduler`` names (see the module docstring)."""
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    check_scheduler(scheduler)
    if scheduler.startswith("dask-local:"):
        return DaskExecutor(n_workers=int(scheduler.partition(":")[2]))
    if scheduler.startswith("tcp://"):
        return DaskExecutor(address=scheduler)
    if workers == 1:
        return SerialExecutor()
    return ProcessExecutor(workers)


def parcelled(tasks: list, per_worker: int | None, workers: int) -> list[list]:
    """``tasks`` in consecutive parcels, about ``per_worker`` per worker (one task each without)."""
    size = 1 if per_worker is None else max(1, -(-len(tasks) // (per_worker * workers)))
    return [tasks[i:i + size] for i in range(0, len(tasks), size)]


def _each(fn, tasks, *shared):
    return [fn(*shared, task) for task in tasks]


def run_tasks(fn, tasks, *, workers: int = 1, executor: cf.Executor | None = None, progress=None,
              shared=None, done=None, per_worker: int | None = None) -> list:
    """``[fn(task) for task in tasks]`` (``fn(shared, task)`` with
    ``shared``, sent to each worker once) on an executor (``executor``, or
    one opened for ``workers`` and closed after), in task order;
    ``progress()`` and ``done(i, result)`` are called once per task done, in
    order, in the caller's process.  With ``per_worker``, consecutive tasks
    travel together, about ``per_worker`` parcels per worker of the
    executor: for tasks of tens of milliseconds, whose round trips through a
    dask scheduler would otherwise cost a tenth of the run."""
    tasks = list(tasks)
    if executor is None:
        with open_executor(workers if len(tasks) > 1 else 1) as own:
            return run_tasks(fn, tasks, executor=own, progress=progress, shared=shared, done=done,
                             per_worker=per_worker)
    parcels = parcelled(tasks, per_worker, getattr(executor, "workers", 1))
    extra = () if shared is None else (executor.share(shared),)
    futures = [executor.submit(_each, fn, parcel, *extra) for parcel in parcels]
    results = []
    for future in futures:
        for result in future.result():
            results.append(result)
            if done:
                done(len(results) - 1, result)
            if progress:
                progress()
    return results
