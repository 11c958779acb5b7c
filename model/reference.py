"""Slow, high-precision reference implementations, written straight from the
paper's equations and sharing no code with the fast path.

They exist to check the fast path (tests) and to measure its error
(benchmarks): ``mpmath`` quadrature of t(h_s) in the original variable h_s,
with the quadratic for v_l solved in extended precision, and ``solve_ivp``
integrations of the ODEs.  One parameter set at a time: never use them in a
hot path.  ``mpmath`` is imported lazily: only these need it.
"""
from __future__ import annotations

import numpy as np


def _mp_setup(scene, params, dps):
    import mpmath as mp

    mp.mp.dps = dps
    f = lambda x: mp.mpf(float(x))  # noqa: E731  (exact conversion of the float inputs)
    s = {k: f(getattr(scene, k)) for k in ("aperture", "silo_diameter", "fill_liquid", "fill_grains",
                                           "rho_grain", "rho_liquid", "viscosity", "g")}
    s["grain"] = f(scene.grain) if scene.grain is not None else None
    s["S1"] = mp.pi * s["silo_diameter"] ** 2 / 4
    p = {k: f(params[k]) for k in scene.parameters}
    if "Cd" in p:
        s["S2"] = p["Cd"] * mp.pi * s["aperture"] ** 2 / 4
    return mp, s, p


def _variant_terms(scene, p, S1, viscosity):
    """The variants' changes to eq. 6, from their docstrings (docs/guide/variants.md):
    φ at the orifice, φ of the bed above a height ℓ, ℓ, and the jet's extra
    linear term [Pa·s/m] (Sampson's 3η_j·S1/(D/2)³, η_j of the jet)."""
    phi, phi_top, ell, jet = p["phi"], p["phi"], 0 * p["phi"], 0 * p["phi"]
    if scene.variant == "dilated_bed":
        phi, ell = p["phi"] - p["dilation"], p["dilated_height"]
    elif scene.variant == "viscous_jet":
        share = lambda ratio: 1 / (1 + (p["jet_grains"] / ratio) ** 2)  # noqa: E731  grains across: ratio = D/d
        eta_j = viscosity + p["jet_viscosity"] * share(scene.aperture / scene.grain) / share(20)
        jet = 3 * eta_j * S1 / (scene.aperture / 2) ** 3
    return phi, phi_top, ell, jet


def mp_mixture(scene, params, dps):
    """mpmath, the scene's constants ``s`` and parameters ``p`` as mpf, b, a,
    v_l(h_s) [m/s] and the bulk density at h_s [kg/m³] of one mixture
    parameter set (the paper's or a variant's), at ``dps`` digits."""
    mp, s, p = _mp_setup(scene, params, dps)
    phi_b, phi, ell, jet = _variant_terms(scene, p, s["S1"], s["viscosity"])
    b = p["beta"] * s["grain"] / s["aperture"]
    a = (s["fill_liquid"] - s["fill_grains"]) - b * s["fill_grains"]
    A = s["rho_liquid"] / 2 * ((s["S1"] / ((1 - phi_b) * s["S2"])) ** 2 - 1)
    R = lambda f: p["kozeny"] * s["viscosity"] * f**2 / (s["grain"] ** 2 * (1 - f) ** 3)  # noqa: E731

    def v_liquid(h):  # positive root of A v² + B v − G = 0 (eq. 6 with continuity)
        B = (R(phi_b) * min(h, ell) + R(phi) * max(h - ell, 0)) * b / (1 + b) + jet
        G = s["rho_liquid"] * s["g"] * (a + (1 + b) * h)
        return (-B + mp.sqrt(B * B + 4 * A * G)) / (2 * A)

    def bulk(h):
        return (s["rho_grain"] - s["rho_liquid"]) * (phi_b if h < ell else phi) + s["rho_liquid"] * (1 + b)

    return mp, s, p, b, a, v_liquid, bulk


def _mp_omega(mp, s):
    return s["S2"] * mp.sqrt(2 * s["g"] / (s["S1"] ** 2 - s["S2"] ** 2))


def qoi_mp(scene, params, dps: int = 30) -> dict[str, float]:
    """t_surge, flow_ratio, t_empty, q_initial of one parameter set by mpmath."""
    nan = float("nan")
    if scene.kind == "dry":
        mp, s, p = _mp_setup(scene, params, dps)
        width = s["aperture"] - p["k"] * s["grain"]
        q = p["C"] * p["phi"] * s["rho_grain"] * mp.sqrt(s["g"]) * width ** mp.mpf(2.5)
        m0 = p["phi"] * s["rho_grain"] * s["S1"] * s["fill_grains"]
        return {"t_surge": nan, "flow_ratio": nan, "t_empty": float(m0 / q), "q_initial": float(q)}
    if scene.kind == "water":
        mp, s, p = _mp_setup(scene, params, dps)
        omega = _mp_omega(mp, s)
        h0 = s["fill_liquid"]
        return {"t_surge": nan, "flow_ratio": nan, "t_empty": float(2 * mp.sqrt(h0) / omega),
                "q_initial": float(s["rho_liquid"] * s["S1"] * omega * mp.sqrt(h0))}
    mp, s, p, b, a, v_liquid, bulk = mp_mixture(scene, params, dps)
    hs0 = s["fill_grains"]
    # Split where the integrand changes character (the end layer near h_s = 0,
    # and the kink at the top of a dilated layer).
    cuts = [mp.mpf(0)] + [hs0 * mp.mpf(10) ** -k for k in (9, 7, 5, 4, 3, 2, 1)] + [hs0]
    if scene.variant == "dilated_bed":
        cuts = sorted(cuts + [p["dilated_height"]])
    t_surge = mp.quad(lambda h: (1 + b) / v_liquid(h), cuts)
    omega = _mp_omega(mp, s)
    q_mix = lambda h: s["S1"] * bulk(h) * v_liquid(h) / (1 + b)  # noqa: E731  Q = −dM/dt from eq. 7
    q_liquid = s["rho_liquid"] * s["S1"] * omega * mp.sqrt(a)
    return {
        "t_surge": float(t_surge),
        "flow_ratio": float(q_liquid / q_mix(0)),
        "t_empty": float(t_surge + 2 * mp.sqrt(a) / omega),
        "q_initial": float(q_mix(hs0)),
    }


def _mixture_ode(scene, params):
    """Right-hand side dh_s/dt = −v_l/(1+b) from the raw eq. 6, b, a, and the
    mass M(h_s) [kg] of eq. 7 (of the paper or a variant)."""
    s1 = np.pi * scene.silo_diameter**2 / 4
    s2 = params["Cd"] * np.pi * scene.aperture**2 / 4
    phi_b, phi, ell, jet = _variant_terms(scene, params, s1, scene.viscosity)
    b = params["beta"] * scene.grain / scene.aperture
    a = (scene.fill_liquid - scene.fill_grains) - b * scene.fill_grains
    A = scene.rho_liquid / 2 * ((s1 / ((1 - phi_b) * s2)) ** 2 - 1)
    R = lambda f: params["kozeny"] * scene.viscosity * f**2 / (scene.grain**2 * (1 - f) ** 3)  # noqa: E731
    rho_g = scene.rho_liquid * scene.g
    bulk = lambda f: (scene.rho_grain - scene.rho_liquid) * f + scene.rho_liquid * (1 + b)  # noqa: E731

    def grains(_, y):
        h = max(y[0], 0.0)
        B = (R(phi_b) * min(h, ell) + R(phi) * max(h - ell, 0.0)) * b / (1 + b) + jet
        G = rho_g * (a + (1 + b) * h)
        return [-2 * G / (B + np.sqrt(B * B + 4 * A * G)) / (1 + b)]

    def mass(h):
        return s1 * (bulk(phi_b) * np.minimum(h, ell) + bulk(phi) * np.maximum(h - ell, 0.0) + scene.rho_liquid * a)

    return grains, b, a, mass


def _grains_gone(_, y):
    return y[0]


_grains_gone.terminal, _grains_gone.direction = True, -1


def mixture_t_surge_ivp(scene, params, rtol: float = 1e-6, method: str = "RK45", atol: float | None = None):
    """t_surge [s] of one parameter set by ``solve_ivp`` with a terminal event
    at h_s = 0: the way such a model is usually integrated."""
    from scipy.integrate import solve_ivp

    grains, _, _, _ = _mixture_ode(scene, params)
    atol = rtol * 1e-3 * scene.fill_grains if atol is None else atol
    sol = solve_ivp(grains, (0, 1e7), [scene.fill_grains], method=method, rtol=rtol, atol=atol, events=_grains_gone)
    return sol.t_events[0][0] if sol.t_events[0].size else float("nan")


def mixture_curve_ivp(scene, params, t, rtol: float = 1e-12, method: str = "DOP853"):
    """M(t) [kg] of one mixture parameter set by ``solve_ivp``: dh_s/dt = −v_l/(1+b)
    until the grains run out, then dh_l/dt = −v_1 (Torricelli) for the column a."""
    from scipy.integrate import solve_ivp

    grains, b, a, mass_at = _mixture_ode(scene, params)
    s1 = np.pi * scene.silo_diameter**2 / 4
    s2 = params["Cd"] * np.pi * scene.aperture**2 / 4
    rho_l = scene.rho_liquid
    t = np.asarray(t, dtype=float)
    first = solve_ivp(grains, (0, 1e7), [scene.fill_grains], method=method, rtol=rtol, atol=1e-14,
                      events=_grains_gone, dense_output=True)
    t_surge = first.t_events[0][0]
    mass = np.empty_like(t)
    before = t < t_surge
    mass[before] = mass_at(first.sol(t[before])[0])
    # The liquid column a drains by Torricelli: dh/dt = −S2·√(2gh/(S1² − S2²)).
    k = s2 * np.sqrt(2 * scene.g / (s1**2 - s2**2))
    after = ~before
    if after.any():
        second = solve_ivp(lambda _, y: [-k * np.sqrt(max(y[0], 0.0))], (t_surge, max(t[after].max(), t_surge)),
                           [a], method=method, rtol=rtol, atol=1e-14, dense_output=True)
        mass[after] = rho_l * s1 * np.maximum(second.sol(t[after])[0], 0.0)
    return mass, t_surge


def mixture_levels_ivp(scene, params, t, rtol: float = 1e-10):
    """h_s(t), h_l(t) [m] of one mixture parameter set by ``solve_ivp`` on the
    raw eq. 6 (before the surge; h_s is 0 after it, h_l is not computed there)."""
    from scipy.integrate import solve_ivp

    grains, b, a, _ = _mixture_ode(scene, params)
    t = np.asarray(t, dtype=float)
    solution = solve_ivp(grains, (0.0, max(t.max(), 1e-9)), [scene.fill_grains], method="DOP853", rtol=rtol,
                         atol=1e-14, dense_output=True)
    h_s = np.maximum(solution.sol(t)[0], 0.0)
    return h_s, a + (1 + b) * h_s


def beverloo_flow(scene, params):
    """Beverloo's Q [kg/s] in closed form, with the bulk density φρ_s (the paper's eq. 1)."""
    return (params["C"] * params["phi"] * scene.rho_grain * np.sqrt(scene.g)
            * (scene.aperture - params["k"] * scene.grain) ** 2.5)


def _torricelli(scene, params, t):
    """S1 [m²], κ = ½S2√(2g/(S1² − S2²)) [m^½/s] and √h(t) [m^½] of a water silo (0 once empty)."""
    s1 = np.pi * scene.silo_diameter**2 / 4
    s2 = params["Cd"] * np.pi * scene.aperture**2 / 4
    kappa = 0.5 * s2 * np.sqrt(2 * scene.g / (s1**2 - s2**2))
    return s1, kappa, np.maximum(np.sqrt(scene.fill_liquid) - kappa * np.asarray(t, dtype=float), 0.0)


def torricelli_mass(scene, params, t):
    """M(t) [kg] of a water silo in closed form: M = ρS1(√h0 − κt)² until empty."""
    s1, _, root = _torricelli(scene, params, t)
    return scene.rho_liquid * s1 * root**2


def torricelli_flow(scene, params, t):
    """Q(t) = −dM/dt [kg/s] of a water silo in closed form (:func:`torricelli_mass`)."""
    s1, kappa, root = _torricelli(scene, params, t)
    return 2 * scene.rho_liquid * s1 * kappa * root

def mixture_flow_ratio(scene, params):
    """Q_l(t_surge⁺)/Q_m(t_surge⁻) of a mixture in closed form: as h_s → 0 the bed's resistance
    vanishes, so both sides are Bernoulli flows from the liquid column a (which cancels), the
    suspension through ε·S2 before the surge and water through S2 after it."""
    s1 = np.pi * scene.silo_diameter**2 / 4
    s2 = params["Cd"] * np.pi * scene.aperture**2 / 4
    phi = params["phi"]
    eps, b = 1 - phi, params["beta"] * scene.grain / scene.aperture
    q_liquid = scene.rho_liquid * s1 * np.sqrt(2 * scene.g / ((s1 / s2) ** 2 - 1))
    v_liquid = np.sqrt(2 * scene.g / ((s1 / (eps * s2)) ** 2 - 1))
    q_mixture = s1 * v_liquid / (1 + b) * ((scene.rho_grain - scene.rho_liquid) * phi + scene.rho_liquid * (1 + b))
    return q_liquid / q_mixture
