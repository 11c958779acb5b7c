"""Prior files shipped with silo-uq, and the paper's nominal parameter values."""
from importlib.resources import files

#: The paper's nominal values (SPEC §2; issue 3): used as simulate's defaults
#: and as the truth of the bundled synthetic data.
NOMINAL = {"phi": 0.635, "Cd": 0.9, "C": 0.58, "k": 1.5, "kozeny": 180.0, "beta": 5.9}


def path(name: str = "paper.toml"):
    """Path of a bundled priors file."""
    return files(__name__) / name
