# The dask settings of silo-uq's workers (uq/executor.py applies them to every
# dask-local:N cluster; for workers started by hand: DASK_CONFIG=<this file>).
#
# No MALLOC_TRIM_THRESHOLD_=65536 in the workers' environment: it returns every
# freed block to the system at once and made the array-heavy Sobol tasks 40%
# slower (glibc's adaptive threshold stays on; dask's BLAS settings stay).
#
# The housekeeping of a cluster with a dashboard (there is none here) less
# often: the event loops' tick (20 ms) and system monitor (500 ms), the
# nannies' memory check (100 ms) and the workers' sampling profiler (every
# 10 ms) cost 0.2 of a core when idle, 9% of 2 cores: the whole overhead the
# Sobol runs measured (benchmarks/scheduler_overhead.py); 0.02 after.
distributed:
  nanny:
    pre-spawn-environ:
      MALLOC_TRIM_THRESHOLD_: null
  admin:
    tick:
      interval: 1s
    system-monitor:
      interval: 5s
  worker:
    memory:
      monitor-interval: 1s
    profile:
      enabled: false
