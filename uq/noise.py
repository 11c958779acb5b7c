"""Observation models of a gauge's readings, registered by name like the
physics (``[noise] model = "<name>"`` in a priors file selects one).

A noise model says how the residuals r of one curve (data minus model, of
standard deviation σ per point) are whitened into e, independent with the
model's unit density.  It is a small object with:

``name``
    how a priors file names it;
``PARAMETERS``
    the base names of its own parameters, one per scene kind beside σ:
    ``tcorr`` is ``tcorr_dry``, ``tcorr_water``, ``tcorr_mixture`` in the
    priors file (:func:`parameter_names`);
``gaussian``
    whether e is N(0, 1) (then a Gaussian tare is integrated out exactly,
    and the surge measurement's coefficients are);
``check(curve)``
    ``ValueError`` if the model cannot describe the curve's readings;
``whiten(z, gaps, values)``
    z = r/σ (…, points), ``gaps`` [s] each point's time since its
    predecessor along its curve (inf at a curve's first point), ``values``
    base name → its per-point values (broadcasting with z): (e, log|de/dz|
    per point).  Linear in z, so that a constant offset (the tare) whitens
    by the same call;
``logpdf(e)``
    the unit density of the whitened residuals;
``draws(rng, shape)``
    draws of the unit marginal (each point alone), for predictive bands.

:data:`IID` and :data:`OU` (an Ornstein–Uhlenbeck process, correlation
exp(−Δt/tcorr), whitened by its AR(1) recursion in O(n)) are the built-in
entries; :func:`register` adds one.
"""
from __future__ import annotations

import numpy as np

_MODELS: dict[str, object] = {}
_REQUIRED = ("name", "PARAMETERS", "gaussian", "check", "whiten", "logpdf", "draws")
_LOG_2PI = float(np.log(2 * np.pi))


class IIDNoise:
    """Independent Gaussian residuals: e = r/σ."""

    name = "iid"
    PARAMETERS = ()
    gaussian = True

    def check(self, curve) -> None:
        """Any readings can be independent."""

    def whiten(self, z, gaps, values):
        return z, np.zeros(np.shape(z))

    def logpdf(self, e):
        return -0.5 * (e * e + _LOG_2PI)

    def draws(self, rng, shape):
        return rng.standard_normal(shape)


class OUNoise(IIDNoise):
    """Gaussian residuals correlated along each curve as an Ornstein–Uhlenbeck
    process of correlation time ``tcorr_<kind>`` [s]: ρ_i = exp(−Δt_i/tcorr),
    e_i = (z_i − ρ_i z_{i−1})/√(1 − ρ_i²) (the AR(1) recursion, never a dense
    covariance)."""

    name = "ou"
    PARAMETERS = ("tcorr",)

    def check(self, curve) -> None:
        repeated = np.flatnonzero(np.diff(curve.time) == 0)
        if repeated.size:
            raise ValueError(f"curve {curve.id!r} has two points at t = {curve.time[repeated[0]]:g} s; the OU noise "
                             "model (correlation exp(-dt/tcorr)) cannot describe two readings at one time")

    def whiten(self, z, gaps, values):
        ratio = np.divide(gaps, values["tcorr"])
        one_minus_rho2 = np.expm1(-2 * ratio)  # 1 − ρ², accurate when Δt ≪ tcorr
        np.negative(one_minus_rho2, out=one_minus_rho2)
        rho = np.exp(np.negative(ratio, out=ratio), out=ratio)
        shape = np.broadcast_shapes(np.shape(z), np.shape(rho))
        z = np.broadcast_to(z, shape)
        e = np.empty(shape)  # e_i = (z_i − ρ_i z_{i−1}) / √(1 − ρ_i²); ρ = 0 at a curve's first point
        e[..., 0] = z[..., 0]
        np.multiply(rho[..., 1:], z[..., :-1], out=e[..., 1:])
        np.subtract(z[..., 1:], e[..., 1:], out=e[..., 1:])
        e /= np.sqrt(one_minus_rho2)
        log_jacobian = np.log(one_minus_rho2, out=one_minus_rho2)
        log_jacobian *= -0.5
        return e, np.broadcast_to(log_jacobian, shape)


IID = IIDNoise()
OU = OUNoise()


def register(model) -> None:
    """Make ``model`` the noise model of its ``name`` (``ValueError`` if it misses part of the protocol)."""
    missing = [name for name in _REQUIRED if not hasattr(model, name)]
    if missing:
        raise ValueError(f"noise model {getattr(model, 'name', model)!r} lacks {', '.join(missing)}")
    _MODELS[model.name] = model


def unregister(name: str) -> None:
    """Remove a noise model (the built-in ones stay)."""
    if name in (IID.name, OU.name):
        raise ValueError(f"the built-in noise model {name!r} cannot be unregistered")
    _MODELS.pop(name, None)


def names() -> tuple[str, ...]:
    """The registered noise models, built-in first."""
    return tuple(_MODELS)


def get(name: str):
    """The noise model registered as ``name`` (``ValueError`` naming the known ones)."""
    try:
        return _MODELS[name]
    except KeyError:
        raise ValueError(f"unknown noise model {name!r}; one of {', '.join(names())}") from None


def parameter_names(model, kind: str) -> tuple[str, ...]:
    """The priors-file names of a noise model's own parameters for scenes of ``kind`` (``tcorr_mixture``, ...)."""
    return tuple(f"{base}_{kind}" for base in model.PARAMETERS)


register(IID)
register(OU)
