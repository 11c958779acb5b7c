"""Prior files shipped with silo-uq."""
from importlib.resources import files


def path(name: str = "paper.toml"):
    """Path of a bundled priors file."""
    return files(__name__) / name
