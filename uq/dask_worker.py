"""What every dask worker of silo-uq runs at start (imported only with ``--scheduler dask-...``)."""
from __future__ import annotations

from distributed import WorkerPlugin


class PinBLAS(WorkerPlugin):
    """BLAS pinned to one thread on each worker (the workers are single-threaded processes)."""

    name = "silo-uq-pin-blas"

    def setup(self, worker):
        from threadpoolctl import threadpool_limits

        global _blas_limit
        _blas_limit = threadpool_limits(limits=1)
