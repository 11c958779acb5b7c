"""Speed against error of the forward model: ``silo_uq.work_precision`` (also ``silo-uq bench``) run from a
checkout, writing into ``benchmarks/results/``::

    python -m benchmarks.work_precision [--out benchmarks/results] [--sets 10] [--variant NAME]
"""
from silo_uq.work_precision import main

if __name__ == "__main__":
    main()
