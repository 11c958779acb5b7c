"""Grains sedimented in water: Kozeny–Carman + Bernoulli + mass conservation
(paper eqs. 3–7, docs/physics.md).

The liquid level is tied to the grain level, ``h_l = a + (1 + b)·h_s`` with
``b = β·d/D``; Bernoulli across the bed with the Kozeny–Carman pressure drop
gives the grain-level speed ``v_s(h_s)``, so the discharge is the autonomous
ODE ``dh_s/dt = −v_s(h_s)`` and its time is the quadrature

    t(h_s) = ∫_{h_s}^{h_s0} dh / v_s(h).

Numerics.  With ``u = h + u0`` (``u0 = a/(1+b)``, so G ∝ u) the integrand is
``(w + √(w² + κu))/(2ρ_l g u)`` with ``w = β1·h``.  It has a pole and a branch
point just left of ``u = 0`` (within u0 of the lower end as a → 0⁺) and, for
fine grains, a thin inertial layer of width ≈ τ* = √(κ/u0)/β1 in τ = ln(u/u0)
near h = 0.  Two changes of variable remove both:

* ``u = u0·e^τ`` sends the pole to τ = −∞ and the branch points to Im τ = ±π;
* ``τ = c·(e^σ − 1)`` with ``c = τ*`` stretches the inertial layer to width
  ~1 (its branch points go to σ = ln(1 ± i)), and is linear where c ≫ τ;
  over a long τ range (a thin liquid column) c has a floor, so the growth
  ∝ e^τ does not become a double exponential in σ (``Coefficients._stretch``).

(``τ = c·sinh σ`` works as well but costs two more transcendentals per node.)
A variant whose bed has layers, or an orifice resistance that does not grow
with the bed, reuses all of this through :func:`qoi_of` and :func:`curve_of`.

In σ the integrand is analytic in a wide strip, and Gauss–Legendre converges
geometrically: 24 nodes reach ~1e-14 on the prior box and on every hard case
(benchmarks/work_precision.py).  The curve M(t) inverts t(h_s) on a table of
panels in σ: on each, t is the polynomial that integrates the interpolant of
the integrand at its Gauss–Legendre nodes (exact to the panel's quadrature at
its ends), and Newton's method on that polynomial needs no further integrand
evaluations (an earlier version integrated to each Newton iterate, twice as
slow and no more accurate: 4e-7·M0 worse for the viscous jet over a thin column).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from . import water

#: The registry protocol (model.registry): parameters, physical ranges,
#: nominal values and the scene fields read.
PARAMETERS = ("phi", "Cd", "kozeny", "beta")
LIMITS = {"phi": (0.0, 1.0), "Cd": (0.0, math.inf), "kozeny": (0.0, math.inf), "beta": (0.0, math.inf)}
NOMINAL = {"phi": 0.635, "Cd": 0.9, "kozeny": 180.0, "beta": 5.9}
SETUP = ("silo_diameter", "fill_liquid", "fill_grains", "rho_grain", "rho_liquid", "viscosity", "g")
#: Which parameters can change each quantity of interest.  flow_ratio does
#: not depend on the Kozeny constant: at h_s = 0 the bed has no height, so no
#: resistance, and Q_l/Q_m = ω·√(κ(1+b))/(2g·bulk) holds no K.
#: Why a parameter must stay within its scene limits (see scene_limits).
LIMIT_REASONS = {"beta": "a larger beta makes a <= 0: the liquid level reaches the grain bed first",
                 "Cd": "a larger Cd makes the orifice area S2 not smaller than the silo area S1"}
QOI_PARAMETERS = {
    "t_surge": PARAMETERS,
    "flow_ratio": ("phi", "Cd", "beta"),
    "t_empty": PARAMETERS,
    "q_initial": PARAMETERS,
}
#: Gauss–Legendre nodes for t_surge (see the module docstring).
PINNED_QOI = "t_surge"
#: Relative cost of one data point, a dry point being 1 (1.2 µs per point and parameter set).
POINT_COST = 4.5
QOI_NODES = 24
#: The stretch's floor (see Coefficients._stretch): beyond LONG_TAU in τ the
#: map may not spread over more than SIGMA_SPAN in σ.
SIGMA_SPAN = 4.5
LONG_TAU = 2.0
#: Panels and nodes per panel of the table the curve inversion brackets with
#: (the nodes also give the degree of the polynomial of t on each panel).
TABLE_PANELS = 16
TABLE_NODES = 10
_NEWTON_MAX_ITER = 50
#: Newton's method on a panel stops at a step in x ∈ [−1, 1] below this.
NEWTON_TOLERANCE = 1e-13


@lru_cache(maxsize=None)
def _gauss_legendre(n):
    x, w = np.polynomial.legendre.leggauss(n)
    return (x + 1) / 2, w / 2  # nodes and weights on [0, 1]


class Coefficients:
    """The scalars of the mixture ODE for a batch of parameter sets.

    Attributes are arrays broadcast to the batch: ``b`` (level slope), ``a``
    [m] (liquid column left when the grains run out), ``kappa`` [Pa²·m⁻¹]
    (inertial term), ``beta1`` [Pa·s/m²] (Kozeny–Carman resistance per unit
    bed height, times b/(1+b)), ``u0 = a/(1+b)`` [m], ``bulk`` [kg/m³] (mass
    per unit volume of bed and its liquid: (ρ_s−ρ_l)φ + ρ_l(1+b)), the
    stretching scale ``c`` and ``sigma_top`` (σ of h_s = h_s0).  ``p["phi"]``
    is the packing at the orifice (the inertia A); ``bed_phi``, by default
    the same, that of the bed the resistance and bulk describe (a layer of
    a variant's bed).
    """

    def __init__(self, scene, p, *, bed_phi=None):
        phi, Cd, kozeny = p["phi"], p["Cd"], p["kozeny"]
        bed_phi = phi if bed_phi is None else bed_phi
        rho_l, g, s1 = scene.rho_liquid, scene.g, scene.silo_area
        eps = 1.0 - phi
        s2 = water.orifice_area(scene, Cd)
        self.b = level_slope(scene, p)
        self.a = (scene.fill_liquid - scene.fill_grains) - self.b * scene.fill_grains
        # A = ½ρ_l((S1/(εS2))² − 1), with S1 − εS2 = (S1 − S2) + φS2 free of cancellation.
        inertia = 0.5 * rho_l * (water.area_gap(scene, Cd) + phi * s2) * (s1 + eps * s2) / (eps * s2) ** 2
        resistance = kozeny * scene.viscosity * bed_phi**2 / (scene.grain**2 * (1.0 - bed_phi) ** 3)
        self.beta1 = resistance * self.b / (1 + self.b)
        self.kappa = 4 * inertia * rho_l * g * (1 + self.b)
        self.u0 = self.a / (1 + self.b)
        self.bulk = (scene.rho_grain - rho_l) * bed_phi + rho_l * (1 + self.b)
        self.omega = water.drain_rate(scene, Cd)
        self.rho_g2 = 2 * rho_l * g
        self.s1 = s1
        self.rho_l = rho_l
        self.w0 = 0.0  # B's part that does not grow with the bed [Pa·s/m] (add_resistance)
        self.mass_below = 0.0  # mass of the layers below this bed's bottom, less its own bulk there [kg]
        with np.errstate(divide="ignore"):
            self.log_top = np.log1p(scene.fill_grains / self.u0)
        self._stretch()

    def _stretch(self):
        """The stretching scale c [–] in τ: the distance from h_s = 0 to the
        integrand's nearest branch point, √(w0²/u0² + κ/u0)/β1 (the width of
        the layer where B = β1·h + w0 and √(κu) trade places), but no less
        than makes σ_top = ln(1 + (τ_top − LONG_TAU)/c) ≤ SIGMA_SPAN: over a
        long τ range (a thin liquid column, τ_top = ln(1 + h_s0/u0) ≫ 1) a
        smaller c turns the integrand's growth ∝ e^τ into a double
        exponential in σ.  Capped where the map is the identity anyway."""
        with np.errstate(divide="ignore", invalid="ignore"):
            layer = np.sqrt(np.maximum(self.w0, 0.0) ** 2 / self.u0**2 + self.kappa / self.u0) / self.beta1
            layer = np.maximum(layer, np.maximum(self.log_top - LONG_TAU, 0.0) / np.expm1(SIGMA_SPAN))
            self.c = np.minimum(layer, 1e6 * self.log_top)
            self.sigma_top = np.log1p(self.log_top / self.c)

    def add_resistance(self, w0):
        """Add ``w0`` [Pa·s/m] to B, the linear term of the quadratic for v_l
        (a resistance that does not grow with the bed); returns self."""
        self.w0 = self.w0 + w0
        self._stretch()
        return self

    def sigma_at(self, h):
        """The stretched coordinate σ of grain level h [m] (inverse of :meth:`level`)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.log1p(np.log1p(h / self.u0) / self.c)

    def seconds_per_log_level(self, h, u):
        """dt/dτ = u/v_s [s] at grain level h [m] (u = h + u0)."""
        w = self.beta1 * h
        if np.ndim(self.w0) or self.w0:
            w += self.w0
        root = w * w
        root += self.kappa * u
        np.sqrt(root, out=root)
        root += w
        root /= self.rho_g2
        return root

    def grain_speed(self, h):
        """v_s = −dh_s/dt [m/s] at grain level h [m]."""
        u = h + self.u0
        return u / self.seconds_per_log_level(h, u)

    def level(self, sigma):
        """Grain level h_s [m] at stretched coordinate σ."""
        return self.u0 * np.expm1(self.c * np.expm1(sigma))

    def integrand(self, sigma):
        """dt/dσ [s]: the time integrand in the stretched coordinate."""
        tau = np.expm1(sigma)
        tau *= self.c
        h = np.expm1(tau)
        h *= self.u0
        rate = self.seconds_per_log_level(h, h + self.u0)
        tau += self.c  # dτ/dσ = c + τ
        rate *= tau
        return rate

    def time_between(self, s_lo, s_hi, nodes):
        """∫ dt from σ = s_lo to s_hi [s] by Gauss–Legendre; arrays broadcast,
        the coefficients' batch axis is the first."""
        x, w = _gauss_legendre(nodes)
        extra = (1,) * (np.ndim(s_hi) - 1)
        coef = self.reshaped((-1,) + extra + (1,))
        width = np.asarray(s_hi) - s_lo
        sigma = width[..., None] * x
        sigma += np.asarray(s_lo)[..., None]
        return (coef.integrand(sigma) @ w) * width

    def reshaped(self, shape):
        """The same coefficients reshaped (for broadcasting against curves);
        scalars (one scene's constants, a bed's unset offsets) stay scalars."""
        view = object.__new__(type(self))
        view.__dict__ = {k: np.reshape(v, shape) if np.ndim(v) else v for k, v in self.__dict__.items()}
        return view

    def mass(self, h):
        """Eq. 7: M = S1·h_s·bulk + ρ_l·S1·a [kg], plus ``mass_below`` (a layered bed)."""
        mass = self.s1 * (h * self.bulk + self.rho_l * self.a)
        if np.ndim(self.mass_below) or self.mass_below:
            mass += self.mass_below
        return mass


def beta_limit(scene) -> float:
    """The β at which a = 0 [–]: larger β puts the scene outside the domain."""
    return (scene.fill_liquid - scene.fill_grains) / scene.fill_grains * scene.aperture / scene.grain


def scene_limits(scene):
    """β below :func:`beta_limit` (a > 0) and C_d below the orifice limit."""
    return {**water.scene_limits(scene), "beta": (0.0, beta_limit(scene))}


def initial_mass(scene, p):
    """M0 [kg] (eq. 7 at t = 0): set by the fill and φ alone, so it is defined
    even where the discharge itself is outside the domain."""
    return scene.silo_area * (scene.fill_grains * (scene.rho_grain - scene.rho_liquid) * p["phi"]
                              + scene.rho_liquid * scene.fill_liquid)


def level_slope(scene, p):
    """b = β·d/D of the level coupling h_l = a + (1 + b)·h_s (eq. 5; dimensionless)."""
    return p["beta"] * scene.grain / scene.aperture


def check(scene, p, domain):
    """Refuse S2 ≥ S1, and a ≤ 0 (the liquid meets the bed first)."""
    water.check(scene, p, domain)
    b = level_slope(scene, p)
    a = (scene.fill_liquid - scene.fill_grains) - b * scene.fill_grains
    domain.refuse(
        a <= 0,
        lambda i: (
            f"beta={p['beta'][i]}: a = {a[i]:.3g} m <= 0, the liquid level reaches the grain bed first "
            f"(before the grains run out), which this model does not describe"
        ),
    )


def one_bed(coef):
    """The layers of a uniform bed: [(coefficients, σ at its bottom, σ at its top)]."""
    return [(coef, 0.0, coef.sigma_top)]


def layer_times(layers, nodes=None):
    """The time [s] the grain level takes to cross each layer (bottom first).
    A layer above the bottom one is far from the integrand's singularities
    near h_s = 0, so half the nodes reach the same accuracy there."""
    nodes = nodes or QOI_NODES
    return [coef.time_between(lo, hi, nodes if k == 0 else max(nodes // 2, 3))
            for k, (coef, lo, hi) in enumerate(layers)]


def qoi_of(scene, layers, nodes):
    """The QoIs of a bed given as layers, bottom first (see :func:`one_bed`);
    a variant with its own bed reuses it.  t_surge is the sum of the layer
    times, and curve takes it from here too, so a curve evaluated at qoi's
    t_surge is exactly at the surge."""
    bottom, top = layers[0][0], layers[-1][0]
    t_surge = sum(layer_times(layers, nodes))
    q_mixture_end = bottom.s1 * bottom.bulk * bottom.grain_speed(0.0)
    _, q_liquid_start, _ = water.column(bottom.s1 * bottom.rho_l, bottom.omega, bottom.a, 0.0)
    return {
        "t_surge": t_surge,
        "flow_ratio": q_liquid_start / q_mixture_end,
        "t_empty": t_surge + water.drain_time(bottom.omega, bottom.a),
        "q_initial": top.s1 * top.bulk * top.grain_speed(scene.fill_grains),
    }


def qoi(scene, p, nodes):
    return qoi_of(scene, one_bed(Coefficients(scene, p)), nodes)


def flow_at_level_of(layers, heights, levels):
    """Q(h_s) [kg/s] at grain levels ``levels`` [m] (n, L) of a layered bed
    whose layers start at ``heights`` [m] (each (n,), bottom first)."""
    q = None
    for (coef, _, _), start in zip(layers, heights):
        col = coef.reshaped((-1, 1))
        here = col.s1 * col.bulk * col.grain_speed(levels)
        q = here if q is None else np.where(levels >= np.reshape(start, (-1, 1)), here, q)
    return q


def flow_at_level(scene, p, levels):
    """Q(h_s) [kg/s] of the mixture at grain levels ``levels`` [m] (n, L),
    0 ≤ h_s ≤ h_s0: the paper's Fig. 7c, implicit in t."""
    return flow_at_level_of(one_bed(Coefficients(scene, p)), [0.0], levels)


@lru_cache(maxsize=None)
def _antiderivative_matrix(n):
    """B (n + 1, n): the monomial coefficients (in x ∈ [−1, 1]) of
    F(x) = ∫_{−1}^x p, p the polynomial through values at the n
    Gauss–Legendre nodes, are B @ values."""
    x = 2 * _gauss_legendre(n)[0] - 1
    to_p = np.linalg.inv(np.vander(x, n, increasing=True))  # values → coefficients a_k of p
    k = np.arange(n)
    out = np.zeros((n + 1, n))
    out[1:] = to_p / (k + 1)[:, None]  # b_{k+1} = a_k/(k+1)
    out[0] = -((-1.0) ** (k + 1) / (k + 1)) @ to_p  # F(−1) = 0
    return out


def _time_table(coef, lo, hi, nodes):
    """The time table of a layer from σ = lo to hi (each (n,)) in
    TABLE_PANELS equal panels: σ at the edges and the time [s] it takes to
    fall from each edge to lo, both (n, TABLE_PANELS + 1), and on each panel
    the time from its lower edge as a polynomial F(x) in x ∈ [−1, 1] across
    the panel, (nodes + 1, n, TABLE_PANELS) monomial coefficients (the
    coefficient first: :func:`_invert` gathers and evaluates them over a
    whole batch of roots at once): the integral of the polynomial through
    dt/dx at ``nodes`` Gauss–Legendre nodes, so that F(1) is the panel's
    Gauss–Legendre time."""
    edges = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, TABLE_PANELS + 1)
    x = _gauss_legendre(nodes)[0][:, None, None]
    half = (edges[:, 1:] - edges[:, :-1]) / 2  # dσ/dx
    rate = coef.reshaped((1, -1, 1)).integrand(edges[:, :-1] + (2 * half) * x) * half  # (nodes, n, panels)
    panels = _combine(rate, _antiderivative_matrix(nodes).T)
    # F(1): the panel's Gauss–Legendre time, its coefficients summed as numpy sums a contiguous row
    panel_time = np.ascontiguousarray(np.moveaxis(panels, 0, -1)).sum(axis=-1)
    cumulative = np.concatenate([np.zeros_like(edges[:, :1]), np.cumsum(panel_time, axis=1)], axis=1)
    return edges, cumulative, panels


def _combine(terms, matrix):
    """Σ_i terms[i]·matrix[i, j] for each column j of ``matrix``, terms on
    the first axis and the result's columns too, summed term by term in a
    fixed order: each entry's number does not depend on the batch around it
    (a matrix product's blocking may round a row differently by its shape),
    and each product runs over the whole batch at once."""
    column = (matrix.shape[1],) + (1,) * (terms.ndim - 1)
    out = terms[0] * matrix[0].reshape(column)
    for i in range(1, matrix.shape[0]):
        out += terms[i] * matrix[i].reshape(column)
    return out


def _horner(coefficients, x):
    """p(x) and p'(x) of polynomials with monomial ``coefficients`` on the first axis."""
    value, slope = coefficients[-1].copy(), np.zeros_like(x)
    for k in range(coefficients.shape[0] - 2, -1, -1):
        slope *= x
        slope += value
        value *= x
        value += coefficients[k]
    return value, slope


def _invert(edges, cumulative, panels, rows, remaining):
    """σ at which the time left before the surge equals ``remaining`` [s]
    (flat, with the table ``rows`` each entry belongs to).

    The table brackets each root in one panel, where the time from its
    lower edge is the polynomial F(x) of :func:`_time_table`: cubic Hermite
    interpolation of x(t) (slopes 1/F' at the edges) gives a start within
    ~1e-3, and Newton's method on F (no integrand evaluations) converges
    quadratically, clipped to the panel, until its step is below
    :data:`NEWTON_TOLERANCE` or the next would be: δ_{k+1} ≈ δ_k³/δ_{k−1}²
    once the steps shrink quadratically (two steps on the prior box).
    """
    j = np.count_nonzero(cumulative[rows, 1:-1] <= remaining[:, None], axis=-1)  # the panel of each root
    lo, hi = edges[rows, j], edges[rows, j + 1]
    t_lo = cumulative[rows, j]
    width = cumulative[rows, j + 1] - t_lo
    poly = panels[:, rows, j]  # (coefficients, roots)
    degree = np.arange(panels.shape[0])
    ends = _combine(panels, np.stack([degree * (-1.0) ** (degree + 1), degree], axis=1))  # F'(∓1) of each panel
    slope_lo, slope_hi = ends[0, rows, j], ends[1, rows, j]
    target = np.clip(remaining - t_lo, 0.0, width)
    s = target / width
    s2, s3 = s * s, s * s * s
    # x(t) on the panel as a cubic Hermite in s = (t − t_lo)/width: dx/ds = width/F' at the ends
    x = (3 * s2 - 2 * s3) * 2 - 1 + (s3 - 2 * s2 + s) * width / slope_lo + (s3 - s2) * width / slope_hi
    x = np.clip(x, -1.0, 1.0)
    # the entries still moving (each stops on its own, whatever the batch around it), with their last step
    index, moving, last = np.arange(x.size), x, np.full(x.shape, np.nan)
    for _ in range(_NEWTON_MAX_ITER):
        value, rate = _horner(poly, moving)
        new = np.clip(moving - (value - target) / rate, -1.0, 1.0)
        step = np.abs(new - moving)
        x[index] = new
        going = (step >= NEWTON_TOLERANCE) & ~((step < last) & (step**3 < NEWTON_TOLERANCE * last**2))
        if not going.any():
            break
        if not going.all():
            index, poly, target, new, step = index[going], poly[:, going], target[going], new[going], step[going]
        moving, last = new, step
    return lo + (x + 1) / 2 * (hi - lo)


def curve_of(scene, layers, t, nodes):
    """M(t), Q(t) and the levels of a bed given as layers, bottom first (see
    :func:`qoi_of`); the column a left at the surge drains as water."""
    nodes = nodes or TABLE_NODES
    bottom = layers[0][0]
    col = bottom.reshaped((-1, 1))
    spans = layer_times(layers)
    t_surge = sum(spans)
    remaining = np.maximum(t_surge[:, None] - t, 0.0)  # time left before the surge [s]
    before = t < t_surge[:, None]
    start = 0.0  # time from the bottom of the layer to the surge [s]
    for k, ((coef, lo, hi), span) in enumerate(zip(layers, spans)):
        lo, hi = np.broadcast_to(lo, span.shape), np.broadcast_to(hi, span.shape)
        edges, cumulative, panels = _time_table(coef, lo, hi, nodes)
        scale = span / cumulative[:, -1]  # the table ends exactly at the layer's top
        cumulative *= scale[:, None]
        panels *= scale[:, None]
        into = np.clip(remaining - np.reshape(start, (-1, 1)), 0.0, span[:, None])
        # the layer's bottom and top need no inversion: only the times inside it
        sigma = np.where(into <= 0.0, lo[:, None], hi[:, None])
        inside = (into > 0.0) & (into < span[:, None])
        rows = np.nonzero(inside)[0]
        sigma[inside] = _invert(edges, cumulative, panels, rows, into[inside])
        layer = coef.reshaped((-1, 1))
        h_here = layer.level(sigma)
        mass_here, flow_here = layer.mass(h_here), layer.s1 * layer.bulk * layer.grain_speed(h_here)
        if k == 0:
            h_s, mass, flow = h_here, mass_here, flow_here
        else:
            inside = remaining > np.reshape(start, (-1, 1))
            h_s, mass, flow = (np.where(inside, new, old) for new, old in
                               ((h_here, h_s), (mass_here, mass), (flow_here, flow)))
        start = start + span
    h_s = np.where(before, h_s, 0.0)
    m_liq, q_liq, h_liq = water.column(col.s1 * col.rho_l, col.omega, col.a, np.maximum(t - t_surge[:, None], 0.0))
    t_empty = t_surge + water.drain_time(bottom.omega, bottom.a)
    running = t < t_empty[:, None]
    return {
        "mass": np.where(before, mass, m_liq),
        "flow_rate": np.where(before, flow, np.where(running, q_liq, 0.0)),
        "level_grains": h_s,
        "level_liquid": np.where(before, col.a + (1 + col.b) * h_s, h_liq),
        "t_surge": t_surge,
        "t_empty": t_empty,
    }


def curve(scene, p, t, nodes):
    return curve_of(scene, one_bed(Coefficients(scene, p)), t, nodes)
