"""silo-uq physics: dry grains (Beverloo), water (Torricelli–Bernoulli) and
grains sedimented in water (Kozeny–Carman + Bernoulli), SPEC §2–3.

numpy in, numpy out: no files, statistics or plots live here.
"""
from .discharge import QOI_NAMES, flow_at_level, initial_mass, QoIResult, SimulationResult, qoi, qoi_parameters, simulate, simulate_many
from .scene import APERTURES, GRAINS, KINDS, PARAMETERS, Scene, paper_grid

__all__ = [
    "APERTURES",
    "GRAINS",
    "KINDS",
    "PARAMETERS",
    "QOI_NAMES",
    "QoIResult",
    "Scene",
    "flow_at_level",
    "initial_mass",
    "SimulationResult",
    "paper_grid",
    "qoi",
    "qoi_parameters",
    "simulate",
    "simulate_many",
]
