"""silo-uq physics: dry grains (Beverloo), water (Torricelli–Bernoulli) and
grains sedimented in water (Kozeny–Carman + Bernoulli), docs/physics.md.

numpy in, numpy out: no files, statistics or plots live here.  Each (kind,
variant) is one entry of :mod:`model.registry`.
"""
from . import dilated_bed, dry, mixture, registry, viscous_jet, water

registry.register("dry", "paper", dry)
registry.register("water", "paper", water)
registry.register("mixture", "paper", mixture)
registry.register("mixture", "viscous_jet", viscous_jet)
registry.register("mixture", "dilated_bed", dilated_bed)

from .discharge import QOI_NAMES, QOI_UNITS, QoIResult, SimulationResult, flow_at_level, initial_mass, qoi, qoi_many, qoi_parameters, simulate, simulate_many  # noqa: E402
from .scene import APERTURES, GRAINS, Scene, paper_grid  # noqa: E402

#: The scene kinds (docs/physics.md).
KINDS = registry.kinds()
#: Every parameter's nominal value (the paper's; docs/physics.md): simulate's defaults
#: and the truth of the bundled synthetic data.
NOMINAL = registry.nominal()

__all__ = [
    "APERTURES",
    "GRAINS",
    "KINDS",
    "NOMINAL",
    "QOI_NAMES",
    "QoIResult",
    "Scene",
    "SimulationResult",
    "flow_at_level",
    "initial_mass",
    "paper_grid",
    "qoi",
    "qoi_many",
    "qoi_parameters",
    "registry",
    "simulate",
    "simulate_many",
]
