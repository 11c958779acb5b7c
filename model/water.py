"""Water: Torricelli–Bernoulli draining of a liquid column (paper eq. 2).

Continuity ``S1·v1 = S2·v2`` and Bernoulli ``g·h = ½(v2² − v1²)`` give
``d√h/dt = −ω/2`` with ``ω = S2·√(2g/(S1² − S2²))`` [m^½/s], so the column is a
parabola in time: ``√h(t) = √h0 − ω·t/2`` until it is empty.  The mixture
scene drains its last liquid column (height a) with the same law.
"""
import numpy as np

from .batch import as_column
from .compensated import square_minus_scaled_square


import math

#: The registry protocol (model.registry).
PARAMETERS = ("Cd",)
LIMITS = {"Cd": (0.0, math.inf)}
NOMINAL = {"Cd": 0.9}
SETUP = ("silo_diameter", "fill_liquid", "rho_liquid", "g")
#: Why a parameter must stay within its scene limits (see scene_limits).
LIMIT_REASONS = {"Cd": "a larger Cd makes the orifice area S2 not smaller than the silo area S1"}
QOI_PARAMETERS = {"t_empty": ("Cd",), "q_initial": ("Cd",)}
PINNED_QOI = "t_empty"
#: Relative cost of one data point, a dry point being 1 (0.22 µs per point and parameter set).
POINT_COST = 1.0


def orifice_area(scene, Cd):
    """Effective orifice area S2 = C_d·πD²/4 [m²]."""
    return Cd * np.pi * scene.aperture**2 / 4


def area_gap(scene, Cd):
    """S1 − S2 [m²], computed without cancellation when S2 → S1."""
    return np.pi / 4 * square_minus_scaled_square(scene.silo_diameter, Cd, scene.aperture)


def drain_rate(scene, Cd):
    """ω = S2·√(2g/(S1² − S2²)) [m^½/s]; the level obeys d√h/dt = −ω/2."""
    s2 = orifice_area(scene, Cd)
    gap = area_gap(scene, Cd)
    return s2 * np.sqrt(2 * scene.g / (gap * (scene.silo_area + s2)))


def drain_time(omega, h0):
    """Time [s] for a column of height h0 [m] to empty."""
    return 2 * np.sqrt(h0) / omega


def column(mass_per_level, omega, h0, t):
    """Mass [kg], flow rate [kg/s] and level [m] of a column draining from h0.

    ``mass_per_level`` = ρ_l·S1 [kg/m]; it, ``omega`` and ``h0`` broadcast
    against ``t`` (seconds since the column started draining, t ≥ 0); the
    column stays empty once it has drained.
    """
    root = np.maximum(np.sqrt(h0) - 0.5 * omega * t, 0.0)
    level = root * root
    return mass_per_level * level, mass_per_level * omega * root, level


def scene_limits(scene):
    """C_d below (silo diameter / D)²: a larger one makes S2 ≥ S1."""
    return {"Cd": (0.0, (scene.silo_diameter / scene.aperture) ** 2)}


def initial_mass(scene, p):
    """M0 = ρ_l·S1·h_l0 [kg], the same for every entry of the batch."""
    return np.full(np.size(p["Cd"]), scene.rho_liquid * scene.silo_area * scene.fill_liquid)


def check(scene, p, domain):
    """Refuse orifices at least as large as the silo (S2 ≥ S1)."""
    gap = area_gap(scene, p["Cd"])
    domain.refuse(
        gap <= 0,
        lambda i: f"Cd={p['Cd'][i]}: orifice area S2 = Cd*pi*D^2/4 is not smaller than the silo area S1",
    )


def qoi(scene, p, nodes):
    omega = drain_rate(scene, p["Cd"])
    h0 = scene.fill_liquid
    _, q0, _ = column(scene.rho_liquid * scene.silo_area, omega, h0, 0.0)
    return {"t_empty": drain_time(omega, h0), "q_initial": q0}


def curve(scene, p, t, nodes):
    omega = drain_rate(scene, p["Cd"])
    h0 = as_column(scene.fill_liquid)
    mass, flow, level = column(as_column(scene.rho_liquid * scene.silo_area), omega[:, None], h0, t)
    t_empty = drain_time(omega, scene.fill_liquid)
    flow = np.where(t < t_empty[:, None], flow, 0.0)
    return {
        "mass": mass,
        "flow_rate": flow,
        "level_grains": np.full_like(mass, np.nan),
        "level_liquid": level,
        "t_surge": np.full(t_empty.shape, np.nan),
        "t_empty": t_empty,
    }
