"""Mixture variant ``dilated_bed``: a looser layer of grains at the bottom of
the bed (docs/guide/variants.md).

The argument.  The paper measures the packing fraction of the immersed bed,
φ = 0.635 ± 0.018, only above 5 cm, and writes of the bottom (its Fig. 6):
"a sudden decrease of <φ> is expected".  Near the orifice the converging flow
shears and dilates the bed, as in dry silos (Reynolds dilatancy; the loose
zone above the orifice of Nedderman, *Statics and kinematics of granular
materials*, Cambridge (1992)), and a sedimented bed is looser near a wall.

The physics.  The bed is two layers: the bottom ``dilated_height`` ℓ [m]
packs at φ_b = φ − ``dilation`` Δφ, the rest at φ.  The orifice sees the
bottom layer, so its voidage sets the inertial term A of eq. 6; the
Kozeny–Carman resistance of the bed is each layer's R times its height,

    B = b/(1 + b)·(R(φ_b)·min(h_s, ℓ) + R(φ)·max(h_s − ℓ, 0)),

and eq. 7's bulk density is each layer's.  The grain level crosses the upper
layer, then the lower: t(h_s) is the paper's quadrature on each layer (the
upper one with the offset resistance (R(φ_b) − R(φ))·ℓ·b/(1 + b)), split at
h_s = ℓ where the integrand has a kink, so Gauss–Legendre stays geometric.
The level keeps its speed where it enters the looser layer (B is
continuous) and the mass flow steps down with the bulk density; the surge
follows as in the paper.  Δφ → 0 is the paper's
model.

Extra parameters: ``dilation`` Δφ [–] and ``dilated_height`` ℓ [m], ℓ below
the initial bed height.
"""
from __future__ import annotations

import math

from . import mixture

PARAMETERS = mixture.PARAMETERS + ("dilation", "dilated_height")
LIMITS = {**mixture.LIMITS, "dilation": (0.0, 1.0), "dilated_height": (0.0, math.inf)}
NOMINAL = {**mixture.NOMINAL, "dilation": 0.05, "dilated_height": 0.03}
SETUP = mixture.SETUP
LIMIT_REASONS = mixture.LIMIT_REASONS
#: flow_ratio is set at h_s = 0, inside the bottom layer: its packing, not its
#: height, and (as in the paper's model) not K.
QOI_PARAMETERS = {**{name: PARAMETERS for name in mixture.QOI_PARAMETERS},
                  "flow_ratio": mixture.QOI_PARAMETERS["flow_ratio"] + ("dilation",)}
scene_limits = mixture.scene_limits
level_slope = mixture.level_slope
PINNED_QOI = mixture.PINNED_QOI
POINT_COST = mixture.POINT_COST
#: With Δφ → 0 (no looser layer) ℓ no longer acts: the sampler draws it from its prior too.
PRIOR_DRAWN = ("dilated_height",)


def bottom_phi(p):
    return p["phi"] - p["dilation"]


def initial_mass(scene, p):
    """M0 [kg]: the paper's, less the grains missing from the looser layer."""
    missing = scene.silo_area * p["dilated_height"] * (scene.rho_grain - scene.rho_liquid) * p["dilation"]
    return mixture.initial_mass(scene, p) - missing


def check(scene, p, domain):
    """The paper's rules on the bottom layer's packing, a packing φ_b > 0,
    and a looser layer thinner than the bed."""
    mixture.check(scene, {**p, "phi": bottom_phi(p)}, domain)
    phi_b = bottom_phi(p)
    domain.refuse(phi_b <= 0, lambda i: f"dilation={p['dilation'][i]}: the bottom layer's packing "
                                        f"phi - dilation = {phi_b[i]:.3g} is not positive")
    domain.refuse(p["dilated_height"] >= scene.fill_grains,
                  lambda i: f"dilated_height={p['dilated_height'][i]} m: the looser layer must be thinner than "
                            f"the bed (fill_grains = {scene.fill_grains} m)")


def layers(scene, p):
    """[(coefficients, σ at the bottom, σ at the top)] of the lower and upper layer."""
    below = {**p, "phi": bottom_phi(p)}
    height = p["dilated_height"]
    lower = mixture.Coefficients(scene, below)
    upper = mixture.Coefficients(scene, below, bed_phi=p["phi"])
    upper.add_resistance((lower.beta1 - upper.beta1) * height)
    upper.mass_below = upper.s1 * (lower.bulk - upper.bulk) * height
    return [(lower, 0.0, lower.sigma_at(height)), (upper, upper.sigma_at(height), upper.sigma_top)]


def qoi(scene, p, nodes):
    return mixture.qoi_of(scene, layers(scene, p), nodes)


def curve(scene, p, t, nodes):
    return mixture.curve_of(scene, layers(scene, p), t, nodes)


def flow_at_level(scene, p, levels):
    return mixture.flow_at_level_of(layers(scene, p), [0.0, p["dilated_height"]], levels)
