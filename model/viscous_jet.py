"""Mixture variant ``viscous_jet``: the effective viscosity of the grain-laden
jet (docs/guide/variants.md), the paper's own explanation of Q_l/Q_m ≈ 4 (its Fig. 4a).

The argument.  While grains flow, the filament leaving the orifice is a dense
suspension, and a dense suspension behaves as a liquid of much higher
viscosity (Furbank & Morris, Phys. Fluids 16, 1777 (2004); its viscosity
diverges towards random close packing: Zarraga, Hill & Leighton, J. Rheol.
44, 185 (2000)).  When the grains run out the jet is water again and the flow
rate jumps (the paper: "the flow rate augments abruptly up to the expected
value for inviscid water").  The effective-fluid picture holds only while the
jet is many grains across: for a thread a few tens of grains thick the grains
act one by one and the liquid's viscosity returns (Bonnoit, Bertrand, Clément
& Lindner, Phys. Fluids 24, 043304 (2012), cited by the paper; only its
d = 100 µm grains fall in their range).

The physics.  The orifice adds a viscous pressure drop to Bernoulli's:
Sampson's creeping flow through a circular hole in a thin wall,
Δp = 3·η_j·Q_v/r³ (Sampson, Phil. Trans. R. Soc. A 182, 449 (1891)), with
Q_v = S1·v_l the volume flow through the orifice (grains and liquid) and
r = D/2; the sum of the creeping and the inertial drop is the usual bridge
between the two limits.  The jet's viscosity exceeds the liquid's by the
effective fluid's excess times the share χ = 1/(1 + (n_c·d/D)²) of the
effective-fluid regime, written through its value A at D/d = JET_REFERENCE:

    η_j = η + A·χ(D/d)/χ(JET_REFERENCE),

so eq. 6 keeps its form with

    B = R·h_s·b/(1 + b) + 24·η_j·S1/D³,

and the mixture is the paper's quadrature with an offset resistance
(:meth:`model.mixture.Coefficients.add_resistance`).  After the surge the
liquid column drains as water, with the liquid's C_d.

Extra parameters: ``jet_viscosity`` A [Pa·s], the jet's excess viscosity
over the liquid's at D/d = 20 (the middle of the paper's grid); ``jet_grains``
n_c [–], the number of grains across the jet at which the regimes cross:
small n_c, an excess the same at every D/d; large n_c, an excess growing
as (D/d)².  Written through A rather than the effective fluid's own
viscosity, "no jet" is the one direction A → 0 whatever n_c, which keeps
the posterior of curves without a jet effect easy to sample (as η_s and n_c
both ways of removing it formed a curved ridge).  A → 0 is the paper's
model (up to Sampson's drop of water, ~1e-4 of the bed's resistance).
"""
from __future__ import annotations

import math

from . import mixture

PARAMETERS = mixture.PARAMETERS + ("jet_viscosity", "jet_grains")
LIMITS = {**mixture.LIMITS, "jet_viscosity": (0.0, math.inf), "jet_grains": (0.0, math.inf)}
NOMINAL = {**mixture.NOMINAL, "jet_viscosity": 0.5, "jet_grains": 20.0}
SETUP = mixture.SETUP
LIMIT_REASONS = mixture.LIMIT_REASONS
#: Every QoI feels the jet: at h_s = 0 the bed has no resistance, but the jet
#: keeps its viscosity, so flow_ratio depends on it (and still not on K).
QOI_PARAMETERS = {name: names + ("jet_viscosity", "jet_grains") for name, names in mixture.QOI_PARAMETERS.items()}
scene_limits = mixture.scene_limits
level_slope = mixture.level_slope
PINNED_QOI = mixture.PINNED_QOI
POINT_COST = mixture.POINT_COST
initial_mass = mixture.initial_mass
check = mixture.check
#: With A → 0 (no jet) n_c no longer acts: the sampler draws it from its prior too.
PRIOR_DRAWN = ("jet_grains",)


#: D/d at which ``jet_viscosity`` is the jet's excess viscosity.
JET_REFERENCE = 20.0


def jet_viscosity(scene, p):
    """η_j [Pa·s]: the jet's viscosity, the liquid's plus the excess A·χ(D/d)/χ(20)."""
    n_c = p["jet_grains"]
    shape = (1.0 + (n_c / JET_REFERENCE) ** 2) / (1.0 + (n_c * scene.grain / scene.aperture) ** 2)
    return scene.viscosity + p["jet_viscosity"] * shape


def jet_resistance(scene, p):
    """Sampson's orifice term in B [Pa·s/m]: Δp = 3η_j·S1·v_l/(D/2)³."""
    return 24.0 * jet_viscosity(scene, p) * scene.silo_area / scene.aperture**3


def layers(scene, p):
    return mixture.one_bed(mixture.Coefficients(scene, p).add_resistance(jet_resistance(scene, p)))


def qoi(scene, p, nodes):
    return mixture.qoi_of(scene, layers(scene, p), nodes)


def curve(scene, p, t, nodes):
    return mixture.curve_of(scene, layers(scene, p), t, nodes)


def flow_at_level(scene, p, levels):
    return mixture.flow_at_level_of(layers(scene, p), [0.0], levels)
