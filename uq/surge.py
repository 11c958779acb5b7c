"""Measured quantities of interest, from the data alone (docs/guide/surge.md).

Each curve is read as a continuous function of time made of pieces that meet
at changepoints, under the priors file's observation model (independent or
Ornstein–Uhlenbeck noise, a tare), and never through the paper's equations:

* before ``t_open`` the silo is full and still (a constant: the full mass
  plus the tare);
* then the discharge.  A dry or water curve: one quadratic in time.  A
  mixture's breaks at the surge ``t_open + t_surge``, where the flow rate
  jumps up: before it a cubic (a mixture drains for minutes before its
  surge, longer than a quadratic follows to the noise of a gauge) plus two terms in a time stretched near
  the break (the flow rate of a suspension may speed up steeply as its bed
  runs out), after it a drain whose flow rate falls to zero as a power of
  the time left to ``t_end`` (:meth:`SegmentedCurve.design`).  The break is
  found from the jump of the slope, not from the curvature of draining;
* after ``t_end`` the silo is empty (a constant: the residue and the tare).

With the changepoints θ = (t_open, t_break, t_end[, tcorr]) fixed the curve is
linear in its p coefficients β, so β and the noise σ are integrated out
exactly: under β ~ N(0, g s² (XᵀX)⁻¹) with g → ∞ (a flat prior that does not
depend on the units of the basis, nor on the noise) and p(σ) ∝ 1/σ the
marginal likelihood is Harville's restricted likelihood
|W| · (|XᵀX| / |X̃ᵀX̃|)^(1/2) · RSS(θ)^(−(n−p)/2), W the AR(1) whitening of
the noise (identity for iid), X̃ = WX and RSS the whitened residual sum of
squares of the least-squares fit (the factor (g s²)^(−p/2) is the same for
every θ and cancels).  The determinants matter: a prior scaled by the
whitened X̃ᵀX̃ (Zellner's g-prior under the noise model) drops them, and
then the correlation time comes out short as a maximum-likelihood estimate
does (the fitted curve takes up the slow part of the noise) and the
intervals too narrow.  The coefficients are those of a discharge whose flow
rate jumps *up*: dM/dt < 0 just before the break and lower still just after
it.  That multiplies the marginal likelihood by the probability of this
orthant under the two slopes' bivariate Student t (n − p degrees of
freedom) over its probability under the flat prior, which depends on θ
through the slopes' correlation (:meth:`SegmentedCurve.log_discharging`).
The posterior of θ is
sampled with emcee (differential evolution and stretch moves, and for a
break jumps of it anywhere between the opening and the end, every walker in
one vectorized evaluation) until converged (τ, R-hat, ESS); for each draw
the coefficients are drawn from their exact conditional given that
discharge (a multivariate t, by rejection), which gives q_before and
q_after as the mean flow rates over ``window`` seconds each side of the
break and their ratio, and the instantaneous ratio of the two slopes
(above 1).
Each piece needs three points.

The opening time has the priors file's ``t0`` prior (fixed at 0 without one:
the data time is then the time since the opening), the correlation time the
``tcorr_<kind>`` prior; the surge and the end are uniform.  A curve read as
M/M0 is measured in grams through the paper's nominal full mass.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import emcee
import numpy as np
from scipy import optimize, special, stats

from .curves import Curve
from . import noise as noise_models
from .priors import PriorSet

#: The measured QoIs (docs/guide/surge.md) and their units; a curve without a surge (dry, water) has ``t_open`` only.
QOIS = ("t_open", "t_surge", "q_before", "q_after", "flow_ratio_window", "flow_ratio")
UNITS = {"t_open": "s", "t_surge": "s", "q_before": "g/s", "q_after": "g/s", "flow_ratio_window": "",
         "flow_ratio": ""}  # "" for a ratio
#: The QoIs that are means over the windows either side of the break (their rows give the window, ``window_s``).
WINDOWED = ("q_before", "q_after", "flow_ratio_window")
#: Points each side of a changepoint needs inside the discharge.
MIN_POINTS = 3
#: Time scale [s] of the stretched time before the break (see :meth:`SegmentedCurve.design`).
NEAR_BREAK_S = 2.5
#: Width [s] of the windows over which q_before and q_after are the mean flow rates.
WINDOW = 5.0
#: Range of the drain exponent γ after the break (uniform prior): the flow rate falls as (time left)^γ.
EXPONENTS = (0.25, 3.0)
#: Kept draws of every curve's QoIs.
DRAWS = 4000


@dataclass
class SurgeResult:
    """The measured QoIs of one curve: draws of each, and how the chain went."""

    curve: Curve
    draws: dict[str, np.ndarray]
    converged: bool
    steps: int
    tau: float
    rhat: float
    #: The fitted curve at the posterior median of the changepoints: times [s] and mass [g] (for figures).
    fit_time: np.ndarray | None = None
    fit_mass: np.ndarray | None = None


#: Gauss–Hermite nodes of the expectation over the Student t's scale in :func:`student_orthant`.
ORTHANT_NODES = 32
#: Where one slope's sign is surer than 1 − ORTHANT_SURE, the probability of both signs is the other's alone.
ORTHANT_SURE = 1e-12


def normal_orthant(h, k, rho):
    """P(X < h, Y < k) of two standard normals of correlation ``rho`` (Owen's T function), elementwise."""
    h, k, rho = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (h, k, rho)))
    rho = np.clip(rho, -1 + 1e-12, 1 - 1e-12)
    h, k = np.where(h == 0, 1e-300, h), np.where(k == 0, 1e-300, k)  # the limit from above
    root = np.sqrt(1 - rho**2)
    crossed = np.where(np.sign(h) == np.sign(k), 0.0, 0.5)
    return (0.5 * (special.ndtr(h) + special.ndtr(k)) - special.owens_t(h, (k - rho * h) / (h * root))
            - special.owens_t(k, (h - rho * k) / (k * root)) - crossed)


def student_orthant(h, k, rho, dof: int):
    """P(X < h, Y < k) of a standard bivariate Student t of correlation ``rho`` and ``dof`` degrees of freedom,
    elementwise: the normal's orthant at (h·u, k·u) averaged over u = √(χ²_dof / dof), by Gauss–Hermite
    quadrature in the normal quantile of u (accurate to ~1e-12 relative down to probabilities of 1e-10; below
    ~1e-16 the normal's subtraction floors it)."""
    u, weights = _scale_nodes(dof)
    h, k, rho = (np.asarray(v, dtype=float)[..., None] for v in (h, k, rho))
    return np.sum(weights * normal_orthant(h * u, k * u, rho), axis=-1)


@functools.lru_cache(maxsize=64)
def _scale_nodes(dof: int):
    """The nodes u = √(χ²_dof / dof) and weights of :func:`student_orthant`'s quadrature."""
    z, weights = np.polynomial.hermite_e.hermegauss(ORTHANT_NODES)
    return stats.chi.isf(special.ndtr(-z), dof) / np.sqrt(dof), weights / weights.sum()


def _cholesky_or_nan(gram):
    """Cholesky factors of a batch (m, k, k), NaN for a matrix that is not positive definite."""
    try:
        return np.linalg.cholesky(gram)
    except np.linalg.LinAlgError:  # one degenerate matrix: factor them one by one
        out = np.full_like(gram, np.nan)
        for i, g in enumerate(gram):
            try:
                out[i] = np.linalg.cholesky(g)
            except np.linalg.LinAlgError:
                pass
        return out


def _log_det(gram):
    """log|G| of a batch (m, p, p) of Gram matrices, scaled to a unit diagonal
    first; NaN where one is singular on the data."""
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.sqrt(np.diagonal(gram, axis1=1, axis2=2))
        factor = _cholesky_or_nan(gram / scale[:, :, None] / scale[:, None, :])
        return 2 * np.sum(np.log(np.diagonal(factor, axis1=1, axis2=2)) + np.log(scale), axis=1)


#: The noise models' own parameters the measurement samples (as their logarithm): the correlation time.
MEASURED_NOISE_PARAMETERS = ("tcorr",)


def basis_columns(kind: str) -> int:
    """The columns of the basis of a curve of ``kind`` (:meth:`SegmentedCurve.design`)."""
    return 7 if kind == "mixture" else 3


def points_needed(kind: str) -> int:
    """How many points a curve of ``kind`` needs to be measured: one more than its basis has columns."""
    return basis_columns(kind) + 1


def check_priors(priors: PriorSet, kinds) -> None:
    """``ValueError`` if the noise model cannot serve the measurement (its
    coefficients are integrated out under Gaussian noise whose own
    parameters are a correlation time at most) or lacks a parameter of one of ``kinds``."""
    noise = noise_models.get(priors.noise_model)
    if not noise.gaussian or set(noise.PARAMETERS) - set(MEASURED_NOISE_PARAMETERS):
        raise ValueError(f"the surge measurement integrates its coefficients out under Gaussian noise with at most a "
                         f"correlation time; the noise model {noise.name!r} is not one")
    missing = [n for k in sorted(kinds) for n in noise_models.parameter_names(noise, k) if n not in priors]
    if missing:
        raise ValueError(f"the {noise.name.upper()} noise model needs the correlation time(s) {', '.join(missing)} "
                         "(in s; priors/gauge.toml has them)")


class Changepoints(NamedTuple):
    """The coordinates θ of a batch of rows, as physical arrays (m,)."""

    t_open: np.ndarray          # data time of the opening [s]
    t_break: np.ndarray         # data time of the surge [s] (t_end without a break)
    t_end: np.ndarray           # data time at which the silo is empty [s]
    exponent: np.ndarray        # drain exponent γ after the break
    tcorr: np.ndarray           # correlation time of the noise [s] (inf: iid)


class SegmentedCurve:
    """log p(θ | one curve's data), vectorized over rows of θ.

    The coordinates are ``names``: ``t_open`` [s] (if free), ``t_break`` [s]
    (mixtures only: the data time of the surge), ``t_end`` [s],
    ``drain_exponent`` (mixtures only: γ, see :meth:`design`) and
    ``log_tcorr`` (ln of the correlation time in s; OU noise only)."""

    def __init__(self, curve: Curve, priors: PriorSet):
        self.curve = curve
        self.t = curve.time
        self.y = curve.mass * 1e3  # g
        self.span = float(self.t[-1] - self.t[0])
        self.breaks = curve.scene.kind == "mixture"
        self.open_prior = priors.per_curve.get("t0")
        check_priors(priors, {curve.scene.kind})
        self.noise = noise_models.get(priors.noise_model)
        tcorr = noise_models.parameter_names(self.noise, curve.scene.kind)
        self.tcorr_prior = priors.free.get(tcorr[0]) if tcorr else None
        self.tcorr_fixed = priors.fixed.get(tcorr[0]) if tcorr else None
        needed = points_needed(curve.scene.kind)
        if self.t.size < needed:
            raise ValueError(f"curve {curve.id!r} has {self.t.size} points; a {curve.scene.kind} curve needs at "
                             f"least {needed} to be measured")
        self.noise.check(curve)
        self.gaps = np.concatenate([[np.inf], np.diff(self.t)])
        self.names = tuple(n for n, used in (("t_open", self.open_prior is not None), ("t_break", self.breaks),
                                             ("t_end", True), ("drain_exponent", self.breaks),
                                             ("log_tcorr", self.tcorr_prior is not None)) if used)
        self.dof = self.t.size - basis_columns(curve.scene.kind)  # n − p
        self.end_upper = float(self.t[-1] + 0.1 * self.span)  # a record may stop a little before the silo is empty

    def changepoints(self, theta) -> Changepoints:
        theta = np.atleast_2d(theta)
        get = {n: theta[:, i] for i, n in enumerate(self.names)}
        t_open = get.get("t_open", np.zeros(theta.shape[0]))
        t_end = get["t_end"]
        t_break = get.get("t_break", t_end)
        if "log_tcorr" in get:
            with np.errstate(over="ignore"):
                tcorr = np.exp(get["log_tcorr"])
        else:
            tcorr = np.full(theta.shape[0], np.inf if self.tcorr_fixed is None else self.tcorr_fixed)
        return Changepoints(t_open, t_break, t_end, get.get("drain_exponent", np.ones(theta.shape[0])), tcorr)

    def log_prior(self, cp: Changepoints):
        """The prior of θ (with the log-Jacobian of ln tcorr), −inf where
        the changepoints are out of order or have too few points between."""
        t_open, t_break, t_end, exponent, tcorr = cp
        out = np.zeros(t_open.size)
        if self.open_prior is not None:
            with np.errstate(divide="ignore"):
                out += self.open_prior.logpdf(t_open)
        if self.tcorr_prior is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                out += self.tcorr_prior.logpdf(tcorr) + np.log(tcorr)
        t = self.t
        before = np.sum((t > t_open[:, None]) & (t <= t_break[:, None]), axis=1)
        after = np.sum((t > t_break[:, None]) & (t <= t_end[:, None]), axis=1)
        ok = (t_open < t_break) & (t_break <= t_end) & (t_end <= self.end_upper) & (before >= MIN_POINTS)
        if self.breaks:
            ok &= (after >= MIN_POINTS) & (t_break < t[-1]) & (exponent >= EXPONENTS[0]) & (exponent <= EXPONENTS[1])
        return np.where(ok & np.isfinite(out), out, -np.inf)

    def design(self, cp: Changepoints, times=None):
        """The basis (m, n, p) at the data's times (or ``times``), with s the
        time since the opening clipped to the discharge, in units of the
        data's span.  Without a break: 1, s, s².  With one, before it (held
        at its value at the break after it): 1, s, s², s³, x and x², where
        x = ln(1 + (t_b − t)/NEAR_BREAK_S) stretches the last seconds before
        the break (the flow rate may speed up or slow down steeply there, as
        a suspension's does when its bed runs out); after it,
        L^(γ+1) − r^(γ+1) with r the time left to t_end, L its value at the
        break and γ the drain exponent (a drain whose flow rate falls to zero
        as a power of the time left, γ = 1 for Torricelli's cylinder; never a
        hump)."""
        t_open, t_break, t_end = cp.t_open, cp.t_break, cp.t_end
        u = np.clip(self.t if times is None else times, t_open[:, None], t_end[:, None])
        if not self.breaks:
            s = (u - t_open[:, None]) / self.span
            return np.stack([np.ones_like(s), s, s**2], axis=-1)
        before = np.minimum(u, t_break[:, None])
        s = (before - t_open[:, None]) / self.span
        x = np.log1p((t_break[:, None] - before) / NEAR_BREAK_S)
        left = ((t_end - t_break) / self.span)[:, None]
        r = (t_end[:, None] - np.maximum(u, t_break[:, None])) / self.span
        power = (cp.exponent + 1)[:, None]
        return np.stack([np.ones_like(s), s, s**2, s**3, x, x**2, left**power - r**power], axis=-1)

    def slopes(self, cp: Changepoints):
        """(before, after), each (m, p): the weights of the coefficients in
        dM/dt [g/s] just before and just after the break."""
        s_break = (cp.t_break - cp.t_open) / self.span
        left = (cp.t_end - cp.t_break) / self.span
        zero, one = np.zeros_like(s_break), np.ones_like(s_break)
        before = np.column_stack([zero, one / self.span, 2 * s_break / self.span, 3 * s_break**2 / self.span,
                                  -one / NEAR_BREAK_S, zero, zero])
        after = np.column_stack([zero] * 6 + [(cp.exponent + 1) * left**cp.exponent / self.span])
        return before, after

    def fit(self, cp: Changepoints):
        """Generalized least squares at each row of θ: (β̂ (m, p), L (m, p, p)
        the Cholesky factor of X̃ᵀX̃, RSS (m,), log|W| + ½ log(|XᵀX| / |X̃ᵀX̃|)
        (m,): the marginal likelihood's factors but RSS's, XᵀX (m, p, p)), by the Cholesky
        factor of the whitened [X y]'s Gram matrix (whose last pivot² is the
        RSS); RSS is NaN where the basis is degenerate on the data."""
        tcorr = cp.tcorr
        X = self.design(cp)
        A = np.concatenate([X, np.broadcast_to(self.y, X.shape[:2])[..., None]], axis=-1)
        log_factor = np.zeros(A.shape[0])
        whiten = not np.all(np.isinf(tcorr))
        raw = np.matmul(np.swapaxes(X, 1, 2), X)
        if whiten:  # the noise model's whitening of a unit process on the curve's times, column by column
            columns, log_jacobian = self.noise.whiten(np.swapaxes(A, 1, 2), self.gaps, {"tcorr": tcorr[:, None, None]})
            A = np.swapaxes(columns, 1, 2)
            log_factor = log_jacobian[:, 0].sum(axis=1) + 0.5 * _log_det(raw)
        gram = np.matmul(np.swapaxes(A, 1, 2), A)
        p = X.shape[-1]
        scale = np.sqrt(np.diagonal(gram, axis1=1, axis2=2))[:, :p]
        degenerate = np.any(scale == 0, axis=1)
        scale[degenerate] = 1.0
        full = np.concatenate([scale, np.ones((scale.shape[0], 1))], axis=1)
        gram = gram / full[:, :, None] / full[:, None, :]  # unit diagonal: well scaled
        gram[degenerate] = np.eye(p + 1)
        factor = _cholesky_or_nan(gram)
        rss = factor[:, p, p] ** 2
        chol = factor[:, :p, :p] * scale[:, :, None]  # of X̃ᵀX̃
        beta = np.linalg.solve(np.swapaxes(factor[:, :p, :p], 1, 2), factor[:, p, :p, None])[..., 0] / scale
        if whiten:
            with np.errstate(divide="ignore", invalid="ignore"):
                log_factor -= np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
        bad = degenerate | ~np.isfinite(rss) | ~np.isfinite(log_factor)
        return beta, chol, np.where(bad, np.nan, rss), log_factor, raw

    def log_discharging(self, cp: Changepoints, beta, chol, rss, raw):
        """log P(the flow rate jumps up at the break and the mass falls just before it | θ, data) minus its log
        probability under the coefficients' prior: the log factor by which restricting the coefficients to a
        discharge that jumps up (dM/dt < 0 before the break, and more so after it) changes the marginal
        likelihood.  Under the data the two slopes are a bivariate Student t with n − p degrees of freedom
        (:func:`student_orthant`); under the flat prior, a Gaussian of covariance ∝ (XᵀX)⁻¹ centred at zero,
        whose orthant probability is 1/4 + arcsin(ρ₀)/(2π)."""
        before, after = self.slopes(cp)
        jump = after - before
        centre = np.sum(jump * beta, axis=1), np.sum(before * beta, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):  # a degenerate row: NaN, and −inf at the end
            spread = [np.linalg.solve(chol, w[..., None])[..., 0] for w in (jump, before)]  # L⁻¹w: cov ∝ its dots
            scale = [np.sqrt(rss / self.dof * np.sum(v**2, axis=1)) for v in spread]
            rho = np.sum(spread[0] * spread[1], axis=1) / np.sqrt(np.sum(spread[0]**2, axis=1)
                                                                 * np.sum(spread[1]**2, axis=1))
            unit = np.sqrt(np.diagonal(raw, axis1=1, axis2=2))
            prior = _cholesky_or_nan(raw / unit[:, :, None] / unit[:, None, :])
            a, b = (np.linalg.solve(prior, (w / unit)[..., None])[..., 0] for w in (jump, before))
            rho_prior = np.sum(a * b, axis=1) / np.sqrt(np.sum(a**2, axis=1) * np.sum(b**2, axis=1))
            h, k = -centre[0] / scale[0], -centre[1] / scale[1]
            each = special.stdtr(self.dof, h), special.stdtr(self.dof, k)
            # each event's probability bounds both's, and is it to 1e-12 where the other is as sure as that
            both = np.minimum(*each)
            unsure = (1 - each[0] > ORTHANT_SURE) & (1 - each[1] > ORTHANT_SURE)
            both[unsure] = np.minimum(both[unsure], student_orthant(h[unsure], k[unsure], rho[unsure], self.dof))
            return np.log(both) - np.log(0.25 + np.arcsin(np.clip(rho_prior, -1, 1)) / (2 * np.pi))

    def __call__(self, theta):
        theta = np.atleast_2d(theta)
        out = self.log_prior(self.changepoints(theta))
        ok = np.isfinite(out)
        if ok.any():
            cp = self.changepoints(theta[ok])
            beta, chol, rss, log_factor, raw = self.fit(cp)
            out[ok] += log_factor - 0.5 * self.dof * np.log(rss)
            if self.breaks:  # a discharge whose flow rate jumps up
                out[ok] += self.log_discharging(cp, beta, chol, rss, raw)
        return np.where(np.isfinite(out), out, -np.inf)

    def quantities(self, theta, rng, window=None):
        """The QoIs of each row of θ, with the coefficients drawn from their
        conditional given a jump up: {name: (m,)} (``t_open`` only without a
        break).  q_before and q_after are the mean flow rates over
        ``window`` [s] (default :data:`WINDOW`) before and after the break,
        or over the whole discharge before it and half the time after it
        where those are shorter."""
        window = WINDOW if window is None else window
        cp = self.changepoints(theta)
        t_open, t_break, t_end = cp.t_open, cp.t_break, cp.t_end
        out = {"t_open": t_open}
        if not self.breaks:
            return out
        beta_hat, chol, rss, _, _ = self.fit(cp)
        r_inv = np.linalg.inv(np.swapaxes(chol, 1, 2))  # β̂ + σ L⁻ᵀz has covariance σ²(X̃ᵀX̃)⁻¹
        before, after = self.slopes(cp)
        beta, todo = np.empty_like(beta_hat), np.arange(rss.size)
        for _ in range(100):  # rejection: the coefficients' conditional given a discharge that jumps up
            sigma = np.sqrt(rss[todo] / rng.chisquare(self.dof, todo.size))  # p(σ) ∝ 1/σ, β flat
            z = rng.standard_normal((todo.size, beta.shape[1]))
            beta[todo] = beta_hat[todo] + sigma[:, None] * np.einsum("mij,mj->mi", r_inv[todo], z)
            slope_before, slope_after = (np.sum(w[todo] * beta[todo], axis=1) for w in (before, after))
            todo = todo[(slope_after >= slope_before) | (slope_before >= 0)]
            if todo.size == 0:
                break
        before, after = np.minimum(window, t_break - t_open), np.minimum(window, (t_end - t_break) / 2)
        times = np.column_stack([t_break - before, t_break, t_break + after])
        mass = np.einsum("mkp,mp->mk", self.design(cp, times), beta)
        q_before, q_after = (mass[:, 0] - mass[:, 1]) / before, (mass[:, 1] - mass[:, 2]) / after
        slope_before, slope_after = (np.sum(w * beta, axis=1) for w in self.slopes(cp))
        return out | {"t_surge": t_break - t_open, "q_before": q_before, "q_after": q_after,
                      "flow_ratio_window": q_after / q_before, "flow_ratio": slope_after / slope_before}

    def candidates(self, rng, size):
        """``size`` rows of θ spread over the data (a start for the search)."""
        t0, t1 = self.t[0], self.t[-1]
        columns = {}
        if self.open_prior is not None:
            lo, hi = self.open_prior.support
            columns["t_open"] = rng.uniform(max(lo, t0 - 0.1 * self.span), min(hi, t1), size)
        start = columns.get("t_open", np.zeros(size))
        columns["t_end"] = rng.uniform(start, self.end_upper)
        if self.breaks:
            columns["t_break"] = rng.uniform(start, columns["t_end"])
        columns["drain_exponent"] = rng.uniform(*EXPONENTS, size)  # drawn for every kind: one random stream
        if self.tcorr_prior is not None:
            columns["log_tcorr"] = np.log(self.tcorr_prior.sample(rng, size))
        return np.column_stack([columns[n] for n in self.names])


class BreakJump(emcee.moves.MHMove):
    """Each walker's break drawn anew, uniform between its own opening and
    end (its prior given them; the other coordinates stay): a symmetric
    proposal, so the posterior ratio alone decides.  Where the break is weak
    its posterior has several modes, which differential evolution crosses
    only slowly (τ of hundreds of steps); this jumps between them."""

    def __init__(self, names):
        column, end = names.index("t_break"), names.index("t_end")
        opening = names.index("t_open") if "t_open" in names else None

        def proposal(coords, random):
            low = coords[:, opening] if opening is not None else np.zeros(coords.shape[0])
            trial = coords.copy()
            trial[:, column] = random.uniform(low, coords[:, end])
            return trial, np.zeros(coords.shape[0])

        super().__init__(proposal)


def _search(target: SegmentedCurve, rng, candidates=4096):
    """A high-posterior θ: the best of ``candidates`` spread draws, refined by Nelder–Mead."""
    theta = target.candidates(rng, candidates)
    best = theta[int(np.argmax(target(theta)))]
    found = optimize.minimize(lambda x: -target(x)[0], best, method="Nelder-Mead",
                              options={"xatol": 1e-3, "fatol": 1e-3, "maxiter": 800})
    return found.x if target(found.x)[0] >= target(best)[0] else best


def measure(curve: Curve, priors: PriorSet, seed: int, *, window: float | None = None, walkers: int = 32,
            max_steps: int = 20000, check_every: int = 250, tau_multiple: float = 50.0, rhat_max: float = 1.01,
            min_ess: float = 1000.0) -> SurgeResult:
    """The measured QoIs of ``curve`` (see the module docstring): the posterior
    of its changepoints sampled until the chain is ``tau_multiple`` τ long,
    τ has settled, and after burn-in (5τ) and thinning (τ/2) the split R-hat
    (four groups of walkers) is at most ``rhat_max`` and the bulk ESS at
    least ``min_ess`` for every coordinate; or ``max_steps``."""
    from .sampler.convergence import burn_and_thin, diagnostics

    target = SegmentedCurve(curve, priors)
    rng = np.random.default_rng(seed)
    center = _search(target, rng)
    k = len(target.names)
    start = center + 1e-3 * target.span * rng.standard_normal((walkers, k))
    for shrink in 0.1 ** np.arange(1, 8):  # distinct walkers, each with a finite posterior
        bad = ~np.isfinite(target(start))
        if not bad.any():
            break
        start[bad] = center + shrink * 1e-3 * target.span * rng.standard_normal((bad.sum(), k))
    moves = [(emcee.moves.DEMove(), 0.8), (emcee.moves.StretchMove(), 0.2)]
    if target.breaks:
        moves = [(emcee.moves.DEMove(), 0.7), (emcee.moves.StretchMove(), 0.2), (BreakJump(target.names), 0.1)]
    sampler = emcee.EnsembleSampler(walkers, k, target, vectorize=True, moves=moves)
    sampler.random_state = np.random.RandomState(seed).get_state()
    state, previous, converged, tau, rhat = start, None, False, np.full(k, np.inf), np.inf
    while sampler.iteration < max_steps and not converged:
        state = sampler.run_mcmc(state, check_every, progress=False, skip_initial_state_check=True)
        tau = emcee.autocorr.integrated_time(sampler.get_chain(), tol=0)
        settled = previous is not None and np.all(np.abs(previous - tau) <= 0.05 * tau)
        previous = tau
        if np.all(np.isfinite(tau)) and np.all(tau_multiple * tau < sampler.iteration) and settled:
            burn, thin = burn_and_thin(tau, sampler.iteration)
            rhat, ess = diagnostics(sampler.get_chain(discard=burn, thin=thin))
            converged = rhat <= rhat_max and ess >= min_ess
    burn, thin = burn_and_thin(tau, sampler.iteration)
    chain = sampler.get_chain(discard=burn, thin=thin)
    if not converged:
        rhat, _ = diagnostics(chain)
    flat = chain.reshape(-1, k)
    flat = flat[np.linspace(0, flat.shape[0] - 1, min(DRAWS, flat.shape[0])).round().astype(int)]
    draws = target.quantities(flat, np.random.default_rng(seed + 1), window)
    median = np.median(flat, axis=0)[None]
    fit_time = np.linspace(curve.time[0], curve.time[-1], 400)
    at_median = target.changepoints(median)
    fit_mass = target.design(at_median, fit_time[None])[0] @ target.fit(at_median)[0][0]
    return SurgeResult(curve, draws, converged, sampler.iteration, float(np.max(tau)), rhat,
                       fit_time, fit_mass)


def summary_rows(result: SurgeResult, window: float | None = None) -> list[dict]:
    """The rows of measured.csv for one curve (docs/guide/surge.md's columns, then the
    unit, the window [s] of a windowed QoI, the curve's set-up, whether the
    chain converged and a note where it did not)."""
    from .curves import scene_columns

    note = "" if result.converged else (f"not converged: R-hat {result.rhat:.3f}, tau {result.tau:.0f} steps in "
                                        f"{result.steps}")
    rows = []
    for name in QOIS:
        if name not in result.draws:
            continue
        x = result.draws[name]
        q = np.quantile(x, [0.025, 0.5, 0.975])
        rows.append({"curve": result.curve.id, **scene_columns(result.curve.scene), "qoi": name,
                     "mean": float(np.mean(x)), "sd": float(np.std(x, ddof=1)), "q2.5": q[0], "q50": q[1],
                     "q97.5": q[2], **_details(result.curve, name, window), "converged": result.converged,
                     "note": note})
    return rows


def _details(curve: Curve, name: str, window: float | None) -> dict:
    """A measured.csv row's unit, window [s] (windowed QoIs only) and set-up columns."""
    from .curves import setup_columns

    return {"unit": UNITS[name], "window_s": (WINDOW if window is None else window) if name in WINDOWED else None,
            **setup_columns(curve.scene)}


def invalid_rows(curve: Curve, why: str, window: float | None = None) -> list[dict]:
    """measured.csv rows of a curve that could not be measured: NaN, and why."""
    from .curves import scene_columns

    names = QOIS if curve.scene.kind == "mixture" else QOIS[:1]
    return [{"curve": curve.id, **scene_columns(curve.scene), "qoi": name, "mean": np.nan, "sd": np.nan,
             "q2.5": np.nan, "q50": np.nan, "q97.5": np.nan, **_details(curve, name, window), "converged": False,
             "note": why} for name in names]


def _measure_task(task):
    """measured.csv rows and the fitted curve of one curve (a task: it runs wherever the executor puts it)."""
    curve, priors, seed, window = task
    try:
        result = measure(curve, priors, seed, window=window)
    except ValueError as exc:  # this curve cannot be measured: its rows say why, the others go on
        return invalid_rows(curve, str(exc), window), None
    return summary_rows(result, window), (result.fit_time, result.fit_mass)


def measure_all(curves, priors: PriorSet, seed: int, *, window: float | None = None, workers: int = 1,
                executor=None, progress=None):
    """measured.csv of ``curves`` as a DataFrame, and each curve's fitted
    curve (curve id → (times, mass [g]) or None), one task per curve on
    ``executor`` (or ``workers`` processes), curve i seeded by ``seed + i``."""
    import pandas as pd

    from .executor import run_tasks

    check_priors(priors, {c.scene.kind for c in curves})
    tasks = [(c, priors, seed + i, window) for i, c in enumerate(curves)]
    done = run_tasks(_measure_task, tasks, workers=workers, executor=executor, progress=progress)
    rows = pd.DataFrame([row for part, _ in done for row in part])
    return rows, {c.id: fit for c, (_, fit) in zip(curves, done)}
