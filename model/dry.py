"""Dry grains: Beverloo's law (paper eq. 1).

``Q_g = C·φρ_s·√g·(D − k·d)^{5/2}`` with the bulk density φρ_s, the classic
convention under which C ≈ 0.58 (the paper's "material density" is ambiguous;
docs/physics.md fixes this choice).  The flow does not depend on the bed height, so the
mass falls linearly: ``M(t) = max(M0 − Q_g·t, 0)`` with ``M0 = φρ_s·S1·h_s0``.
"""
import numpy as np

from .batch import as_column
from .compensated import difference_of_products


import math

#: The registry protocol (model.registry): parameters, their physical ranges
#: and nominal values, the scene fields read, and which parameters can change
#: each quantity of interest (t_empty = M0/Q_g does not depend on φ, which
#: scales both).
PARAMETERS = ("phi", "C", "k")
LIMITS = {"phi": (0.0, 1.0), "C": (0.0, math.inf), "k": (0.0, math.inf)}
NOMINAL = {"phi": 0.635, "C": 0.58, "k": 1.5}
SETUP = ("silo_diameter", "fill_grains", "rho_grain", "g")
#: Why a parameter must stay within its scene limits (see scene_limits).
LIMIT_REASONS = {"k": "a larger k makes D - k*d <= 0: the orifice is clogged"}
QOI_PARAMETERS = {"t_empty": ("C", "k"), "q_initial": ("phi", "C", "k")}
PINNED_QOI = "t_empty"
#: Relative cost of one data point (measured on lab-like curves: 0.27 µs per point and parameter set).
POINT_COST = 1.0


def free_width(scene, k):
    """D − k·d [m], the orifice width left to the flowing grains."""
    return difference_of_products(scene.aperture, 1.0, k, scene.grain)


def flow_rate(scene, p):
    """Beverloo's Q_g [kg/s]."""
    width = free_width(scene, p["k"])
    return p["C"] * p["phi"] * scene.rho_grain * np.sqrt(scene.g) * width**2.5


def initial_mass(scene, p):
    """M0 = φρ_s·S1·h_s0 [kg]."""
    return p["phi"] * scene.rho_grain * scene.silo_area * scene.fill_grains


def empty_time(scene, p):
    """t_empty = M0/Q_g [s], written without φρ_s so it stays finite as Q_g → 0."""
    width = free_width(scene, p["k"])
    with np.errstate(over="ignore"):
        return scene.silo_area * scene.fill_grains / (p["C"] * np.sqrt(scene.g)) * width**-2.5


def scene_limits(scene):
    """k below D/d: a larger k clogs the orifice."""
    return {"k": (0.0, scene.aperture / scene.grain)}


def check(scene, p, domain):
    """Refuse clogged orifices (D − k·d ≤ 0)."""
    width = free_width(scene, p["k"])
    domain.refuse(
        width <= 0,
        lambda i: f"k={p['k'][i]}: D - k*d = {width[i]:.3g} m <= 0, the orifice is clogged (Q = 0 forever)",
    )


def qoi(scene, p, nodes):
    return {"t_empty": empty_time(scene, p), "q_initial": flow_rate(scene, p)}


def curve(scene, p, t, nodes):
    q = flow_rate(scene, p)[:, None]
    m0 = initial_mass(scene, p)[:, None]
    t_empty = empty_time(scene, p)
    running = t < t_empty[:, None]
    mass = np.where(running, np.maximum(m0 - q * t, 0.0), 0.0)
    return {
        "mass": mass,
        "flow_rate": np.where(running, q, 0.0),
        "level_grains": mass / as_column(p["phi"] * scene.rho_grain * scene.silo_area),
        "level_liquid": np.full_like(mass, np.nan),
        "t_surge": np.full(t_empty.shape, np.nan),
        "t_empty": t_empty,
    }
