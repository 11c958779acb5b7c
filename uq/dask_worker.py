"""What every dask worker of silo-uq runs at start (imported only with ``--scheduler dask-...``)."""
from __future__ import annotations

from distributed import WorkerPlugin


class WorkerSetup(WorkerPlugin):
    """On each worker as it joins: BLAS pinned to one thread (the workers are
    single-threaded processes), and silo-uq's modules imported, so that the
    first task does not pay for them (a forked pool inherits them)."""

    name = "silo-uq-worker-setup"

    def setup(self, worker):
        from threadpoolctl import threadpool_limits

        import silo_uq.uq.sampler  # noqa: F401  (the physics, the likelihood and the sampler)
        import silo_uq.uq.sensitivity  # noqa: F401

        global _blas_limit
        _blas_limit = threadpool_limits(limits=1)
