"""silo-uq: uncertainty quantification for silo discharge (command line)."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("silo-uq")
except PackageNotFoundError:  # running from a checkout without installing
    __version__ = "0+unknown"
