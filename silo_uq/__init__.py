"""silo-uq: uncertainty quantification for silo discharge.

The command line is ``silo-uq`` (:mod:`silo_uq.cli`); the Python API for
notebooks is this package's namespace (:mod:`silo_uq.api`)::

    import silo_uq as su
    fit = su.calibrate(su.read_curves(su.bundled_data_path()))

The physics, statistics, priors, reports and bundled data are the
subpackages ``silo_uq.model``, ``silo_uq.uq``, ``silo_uq.priors``,
``silo_uq.reports`` and ``silo_uq.data`` (the folders model/, uq/, priors/,
reports/ and data/ of the repository).
"""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("silo-uq")
except PackageNotFoundError:  # running from a checkout without installing
    __version__ = "0+unknown"

from .api import *  # noqa: E402,F403  (the API: read_curves, simulate, calibrate, propagate, sobol, plots)
from .api import __all__  # noqa: E402
