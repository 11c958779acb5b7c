"""A toy variant of the water physics, registered by the tests to show that
a variant is one module plus one ``model.registry.register`` line.

Torricelli draining through an orifice with an extra loss factor λ ∈ (0, 1]
on the discharge coefficient: the effective area is λ·C_d·πD²/4.  Everything
else is the paper's water physics, reused.
"""
import numpy as np

from silo_uq.model import water

PARAMETERS = ("Cd", "toy_loss")
LIMITS = {"Cd": water.LIMITS["Cd"], "toy_loss": (0.0, 1.0)}
NOMINAL = {"Cd": 0.9, "toy_loss": 0.8}
SETUP = water.SETUP
LIMIT_REASONS = {**water.LIMIT_REASONS, "toy_loss": "a loss factor cannot create flow"}
QOI_PARAMETERS = {"t_empty": PARAMETERS, "q_initial": PARAMETERS}
PINNED_QOI = water.PINNED_QOI
POINT_COST = water.POINT_COST


def _effective(p):
    return {"Cd": np.asarray(p["Cd"]) * np.asarray(p["toy_loss"])}


def scene_limits(scene):
    return {}


def initial_mass(scene, p):
    return water.initial_mass(scene, _effective(p))


def check(scene, p, domain):
    water.check(scene, _effective(p), domain)


def qoi(scene, p, nodes):
    return water.qoi(scene, _effective(p), nodes)


def curve(scene, p, t, nodes):
    return water.curve(scene, _effective(p), t, nodes)
