"""Priors files (TOML, docs/guide/curves.md) and the distribution objects built from them.

Each table names a parameter and its distribution::

    [phi]
    dist = "truncnorm"; mean = 0.635; sd = 0.018; lower = 0.55; upper = 0.70
    source = "paper, Fig. 6"

A :class:`Prior` gives log-density, sampling, the inverse CDF (for Sobol) and
a bijection to the unconstrained real line (for MCMC) with its log-Jacobian;
a :class:`PriorSet` does the same for a vector of the free parameters, and
holds the ``fixed`` ones aside.  A bad file raises :class:`PriorsError`
naming the file, the table and the field.
"""
from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy import special, stats

from silo_uq import model

from . import noise as noise_models

#: Observation models of the likelihood (docs/guide/priors.md): independent Gaussian
#: residuals, or an Ornstein–Uhlenbeck process along each curve.

def correlation_name(kind: str) -> str:
    """The OU noise's correlation time [s] of a scene kind (docs/guide/priors.md)."""
    return f"tcorr_{kind}"


def noise_name(kind: str) -> str:
    """The noise parameter of a scene kind: the standard deviation of its mass
    residuals [g], used where a point carries no mass_sd_g of its own."""
    return f"sigma_{kind}"


def known_parameters() -> dict[str, tuple[float, float]]:
    """Every parameter a priors file may name, with its open physical range:
    the registered physics' parameters (``model.registry``), then the noise
    (σ of each observable and kind, and every registered noise model's own
    parameters)."""
    from .observables import OBSERVABLES

    noise = {o.noise_name(kind): (0.0, math.inf) for kind in model.KINDS for o in OBSERVABLES} | {
        name: (0.0, math.inf) for kind in model.KINDS for m in noise_models.names()
        for name in noise_models.parameter_names(noise_models.get(m), kind)}
    per_curve = {name: (-math.inf, math.inf) for name in ALWAYS_PER_CURVE}
    return model.registry.parameter_limits() | noise | per_curve | HYPERPARAMETERS


#: Parameters that may have one value per curve (docs/guide/priors.md, ``per = "curve"``),
#: and the distributions each supports: a Gaussian tare [g] is integrated out of
#: the likelihood exactly (it is linear), so it adds no dimension to the sampler;
#: the opening time t0 [s] and the packing fraction of each fill are sampled,
#: one coordinate ``t0[<curve id>]``, ``phi[<curve id>]`` per curve.
PER_CURVE = {"tare": ("normal",), "t0": ("uniform", "normal", "truncnorm"), "phi": ("truncnorm",)}
#: Those that only exist per curve (phi may be one value for all curves).
ALWAYS_PER_CURVE = ("tare", "t0")
#: The per-curve parameters integrated out of the likelihood (never sampled).
INTEGRATED = ("tare",)
#: Hyperparameters a per-curve prior may name as its mean and sd (docs/guide/priors.md:
#: phi per fill ~ truncnorm(phi_mu, phi_sd)), with their physical ranges.
HYPERPARAMETERS = {"phi_mu": (0.0, 1.0), "phi_sd": (0.0, math.inf)}


def per_curve_name(name: str, curve_id: str) -> str:
    """The coordinate of a per-curve parameter for one curve, ArviZ's own
    naming (docs/guide/priors.md): ``t0[<curve id>]``."""
    return f"{name}[{curve_id}]"


def split_per_curve(name: str) -> tuple[str, str] | None:
    """``("t0", "<curve id>")`` of ``t0[<curve id>]``; None for a parameter
    with one value for all curves."""
    base, bracket, rest = name.partition("[")
    if not bracket or not rest.endswith("]") or base not in PER_CURVE:
        return None
    return base, rest[:-1]

DIST_ARGS = {
    "uniform": ("lower", "upper"),
    "normal": ("mean", "sd"),
    "truncnorm": ("mean", "sd", "lower", "upper"),
    "lognormal": ("median", "sigma"),
    "halfnormal": ("scale",),
    "fixed": ("value",),
}
_DESCRIPTIVE = ("source", "unit", "description")


class PriorsError(ValueError):
    """A priors file that cannot be used, with where and why in one line."""


@dataclass(frozen=True)
class Prior:
    """The prior of one free parameter (``dist`` any of DIST_ARGS but fixed)."""

    name: str
    dist: str
    args: dict
    source: str
    unit: str = ""

    @property
    def hyper(self) -> dict[str, str]:
        """Arguments given by other parameters (argument → parameter name),
        e.g. ``{"mean": "phi_mu", "sd": "phi_sd"}`` of a hierarchical prior."""
        return {key: value for key, value in self.args.items() if isinstance(value, str)}

    @cached_property
    def frozen(self):
        """The scipy.stats distribution (of a prior without hyperparameters)."""
        a = self.args
        if self.hyper:
            raise ValueError(f"the prior of {self.name} depends on {', '.join(self.hyper.values())}")
        if self.dist == "uniform":
            return stats.uniform(loc=a["lower"], scale=a["upper"] - a["lower"])
        if self.dist == "normal":
            return stats.norm(loc=a["mean"], scale=a["sd"])
        if self.dist == "truncnorm":
            lo, hi = (a["lower"] - a["mean"]) / a["sd"], (a["upper"] - a["mean"]) / a["sd"]
            return stats.truncnorm(lo, hi, loc=a["mean"], scale=a["sd"])
        if self.dist == "lognormal":
            return stats.lognorm(s=a["sigma"], scale=a["median"])
        return stats.halfnorm(scale=a["scale"])

    @cached_property
    def support(self) -> tuple[float, float]:
        if "lower" in self.args:
            return float(self.args["lower"]), float(self.args["upper"])
        lo, hi = self.frozen.support()
        return float(lo), float(hi)

    def logpdf_given(self, x, hyper: dict):
        """Log-density at ``x`` with the hyperparameters' values (argument →
        array, row-wise; see :attr:`hyper`)."""
        if not self.hyper:
            return self.logpdf(x)
        return _truncnorm_logpdf(x, **(self.args | hyper))

    def ppf_given(self, q, hyper: dict):
        """Inverse CDF with the hyperparameters' values (row-wise)."""
        if not self.hyper:
            return self.ppf(q)
        return _truncnorm_ppf(np.asarray(q, dtype=float), **(self.args | hyper))

    def logpdf(self, x):
        """Log-density at ``x`` (−inf outside the support), in closed form
        (:func:`_logpdf`): scipy's generic ``logpdf`` costs ~0.2 ms a call in the hot path."""
        return _logpdf(self.dist, np.asarray(x, dtype=float), self.args)

    def ppf(self, q):
        """Inverse CDF: maps uniform [0, 1] draws onto this prior."""
        if self.dist == "truncnorm":  # scipy's generic truncnorm.ppf is ~50x slower
            return _truncnorm_ppf(np.asarray(q, dtype=float), **self.args)
        return self.frozen.ppf(q)

    def sample(self, rng: np.random.Generator, size):
        return self.frozen.rvs(size=size, random_state=rng)

    def to_unconstrained(self, x):
        """The bijection's inverse: support → ℝ (logit, log or identity)."""
        lo, hi = self.support
        x = np.asarray(x, dtype=float)
        if math.isfinite(lo) and math.isfinite(hi):
            return _to_logit(x, lo, hi)
        if math.isfinite(lo):
            return _to_log(x, lo)
        return x

    def from_unconstrained(self, z):
        """``(x, log|dx/dz|)``: ℝ → support, with the log-Jacobian."""
        lo, hi = self.support
        z = np.asarray(z, dtype=float)
        if math.isfinite(lo) and math.isfinite(hi):
            return _from_logit(z, lo, hi, math.log(hi - lo))
        if math.isfinite(lo):
            return _from_log(z, lo)
        return z, np.zeros_like(z)


def _to_logit(x, lower, upper):
    """The logit bijection's inverse, (lower, upper) → ℝ; the bounds numbers or arrays (per column)."""
    return special.logit((x - lower) / (upper - lower))


def _to_log(x, lower):
    """The log bijection's inverse, (lower, ∞) → ℝ."""
    return np.log(x - lower)


def _from_logit(z, lower, upper, log_width):
    """``(x, log|dx/dz|)`` of the logit bijection onto (lower, upper); the bounds numbers or arrays (per column)."""
    return lower + (upper - lower) * special.expit(z), log_width - np.logaddexp(0.0, z) - np.logaddexp(0.0, -z)


def _from_log(z, lower):
    """``(x, log|dx/dz|)`` of the log bijection onto (lower, ∞)."""
    with np.errstate(over="ignore"):  # a proposal far out: x = inf, whose prior density is 0
        return lower + np.exp(z), z


def _logpdf(dist, x, a):
    """Log-density of the law ``dist`` with arguments ``a`` at ``x`` (−inf outside the support); each argument a
    number or an array that broadcasts against ``x`` (one column per prior: :meth:`PriorSet.logpdf_columns`)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if dist == "uniform":
            inside = (x >= a["lower"]) & (x <= a["upper"])
            return np.where(inside, -np.log(np.subtract(a["upper"], a["lower"])), -np.inf)
        if dist == "normal":
            z = (x - a["mean"]) / a["sd"]
            return -0.5 * z * z - np.log(np.multiply(a["sd"], math.sqrt(2 * math.pi)))
        if dist == "truncnorm":
            return _truncnorm_logpdf(x, **a)
        if dist == "lognormal":
            z = (np.log(x) - np.log(a["median"])) / a["sigma"]
            return np.where(x > 0, -0.5 * z * z - np.log(x * a["sigma"] * math.sqrt(2 * math.pi)), -np.inf)
        z = x / a["scale"]  # halfnormal
        return np.where(x >= 0, -0.5 * z * z + np.log(math.sqrt(2 / math.pi) / np.asarray(a["scale"])), -np.inf)


#: Below this share of Φ(hi) (the mass up to the interval's upper end, on the tail side; near the centre, about
#: the interval's width in sd) the interval is narrow against the sd, and its mass and quantiles are taken from
#: erf/erfc directly: differences of Φ's cancel there.
NARROW_INTERVAL = 1e-3
_ROOT2 = math.sqrt(2.0)


def _truncnorm_ppf(q, mean, sd, lower, upper):
    """Inverse CDF of N(mean, sd²) truncated to [lower, upper], through the
    normal quantile on the tail side of the interval (no loss of precision
    when the interval lies far in one tail), and through erf⁻¹ where the
    interval lies near the centre and is narrow against sd (Φ(β) and Φ(α)
    agree there to the last digits); any argument may be an array."""
    alpha, beta = (lower - mean) / sd, (upper - mean) / sd
    right = alpha > 0  # right tail: work with survival probabilities
    with np.errstate(invalid="ignore", divide="ignore"):
        qa, qb = special.ndtr(-alpha), special.ndtr(-beta)
        pa, pb = special.ndtr(alpha), special.ndtr(beta)
        z = np.where(right, -special.ndtri(qa - q * (qa - qb)), special.ndtri(pa + q * (pb - pa)))
        narrow = (np.maximum(np.abs(alpha), np.abs(beta)) < 1) & (beta - alpha < NARROW_INTERVAL)
        if np.any(narrow):
            ea, eb = special.erf(alpha / _ROOT2), special.erf(beta / _ROOT2)
            z = np.where(narrow, _ROOT2 * special.erfinv(ea + q * (eb - ea)), z)
    return mean + sd * np.clip(z, alpha, beta)


def _truncnorm_normalizer(mean, sd, lower, upper):
    """(log sd, log(Φ(β) − Φ(α))) of N(mean, sd²) truncated to [lower, upper], the mass on the tail side,
    accurate far in either tail and where the interval is narrow against sd (sd → ∞: a uniform density, where
    Φ(β) and Φ(α) agree to the last digit); any argument an array."""
    mean, sd = np.asarray(mean, dtype=float), np.asarray(sd, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha, beta = (lower - mean) / sd, (upper - mean) / sd
        lo, hi = np.where(alpha > 0, -beta, alpha), np.where(alpha > 0, -alpha, beta)
        log_ratio = special.log_ndtr(lo) - special.log_ndtr(hi)
        log_mass = special.log_ndtr(hi) + np.log1p(-np.exp(log_ratio))
        narrow = log_ratio > math.log1p(-NARROW_INTERVAL)
        if np.any(narrow):  # Φ(hi) − Φ(lo) from erf near the centre, from erfc in the tail, both exact there
            mass = 0.5 * np.where(hi > -1, special.erf(hi / _ROOT2) - special.erf(lo / _ROOT2),
                                  special.erfc(-hi / _ROOT2) - special.erfc(-lo / _ROOT2))
            log_mass = np.where(narrow, np.log(mass), log_mass)
        return np.log(sd), log_mass


def _truncnorm_logpdf(x, mean, sd, lower, upper, normalizer=None):
    """log-density of N(mean, sd²) truncated to [lower, upper] (−inf
    outside), any argument an array; ``normalizer`` is
    :func:`_truncnorm_normalizer` of the same arguments, if known."""
    x, mean, sd = (np.asarray(v, dtype=float) for v in (x, mean, sd))
    log_sd, log_mass = _truncnorm_normalizer(mean, sd, lower, upper) if normalizer is None else normalizer
    with np.errstate(invalid="ignore", divide="ignore"):
        z = (x - mean) / sd
        out = -0.5 * z * z - log_sd - 0.5 * math.log(2 * math.pi) - log_mass
    return np.where((x >= lower) & (x <= upper) & (sd > 0), out, -np.inf)


class PriorSet:
    """The priors of one file: ``free`` (ordered, name → :class:`Prior`) and
    ``fixed`` (name → value).  Vectors are arrays (n, len(names)) in the order
    of ``names``."""

    def __init__(self, free: dict[str, Prior], fixed: dict[str, float], sources: dict[str, str], path: str = "",
                 noise_model: str = "iid", per_curve: dict[str, Prior] | None = None,
                 origins: dict[str, str] | None = None):
        self.free = dict(free)
        #: Priors of the parameters with one value per curve (``PER_CURVE``): those
        #: integrated out (tare) and those sampled, until written out by :meth:`sampled_per_curve`.
        self.per_curve = dict(per_curve or {})
        self.fixed = dict(fixed)
        self.sources = dict(sources)
        self.path = path
        #: The observation model of the likelihood (the file's [noise] table; docs/guide/priors.md).
        self.noise_model = noise_model
        #: The file each table came from, where it is not ``path`` (a partial
        #: file's defaults from ``priors/paper.toml``; docs/guide/priors.md).
        self.origins = {k: v for k, v in (origins or {}).items() if v != path}

    def origin(self, name: str) -> str:
        """The file the prior of ``name`` (``t0[<curve>]`` included) came from."""
        base = split_per_curve(name)
        return self.origins.get(name if base is None else base[0], self.path)

    def _like(self, free, fixed, per_curve) -> PriorSet:
        """Priors of the same file(s) with other tables."""
        return PriorSet(free, fixed, self.sources, self.path, self.noise_model, per_curve, self.origins)

    @cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(self.free)

    def __contains__(self, name):
        return name in self.free or name in self.fixed or name in self.per_curve

    def sampled_per_curve(self, curve_ids) -> PriorSet:
        """The same priors with each sampled per-curve parameter (t0) written
        out as one free parameter ``t0[<curve id>]`` per curve, after the
        shared ones; the integrated ones (tare) stay in ``per_curve``."""
        free = dict(self.free)
        for name, prior in self.per_curve.items():
            if name not in INTEGRATED:
                free |= {per_curve_name(name, cid): Prior(per_curve_name(name, cid), prior.dist, prior.args,
                                                          prior.source, prior.unit) for cid in curve_ids}
        return self._like(free, self.fixed, {k: v for k, v in self.per_curve.items() if k in INTEGRATED})

    def for_new_fill(self, draws: int = 20000, seed: int = 0) -> PriorSet:
        """The same priors with a per-curve φ replaced by one shared φ, the
        packing fraction of a *new* fill (for Sobol, which needs independent
        inputs): the per-curve prior itself where its arguments are numbers,
        else the truncated normal with the mean and sd of the hierarchical
        prior's predictive for a new fill (``draws`` seeded draws)."""
        prior = self.per_curve.get("phi")
        if prior is None:
            return self
        args = dict(prior.args)
        if prior.hyper:
            hyper = self.subset(prior.hyper.values())
            X = hyper.sample(np.random.default_rng(seed), draws)
            phi = prior.ppf_given(np.random.default_rng(seed + 1).random(draws), hyper._hyper_values(prior, X))
            args |= {"mean": float(np.mean(phi)), "sd": float(np.std(phi))}
        source = (f"a new fill, from the per-curve prior ({prior.source})" if not prior.hyper else
                  f"a new fill: truncnorm matching the predictive of phi ~ truncnorm({prior.args['mean']}, "
                  f"{prior.args['sd']}) ({prior.source})")
        free = {"phi": Prior("phi", prior.dist, args, source, prior.unit)} | self.free
        new = self._like(free, self.fixed, {k: v for k, v in self.per_curve.items() if k != "phi"})
        new.sources["phi"] = source
        return new

    def subset(self, names) -> PriorSet:
        """The same priors restricted to ``names`` (free or fixed)."""
        names = set(names)
        return self._like({k: v for k, v in self.free.items() if k in names},
                          {k: v for k, v in self.fixed.items() if k in names}, self.per_curve)

    def scene_bounds(self, scene) -> dict[str, tuple[float, float, float]]:
        """name → (lo, hi, p) for each parameter whose scene-dependent limits
        (``scene.physics.scene_limits``, e.g. β below the value at which the
        liquid meets the bed) apply: p is its prior probability inside them
        (0 or 1 for a fixed value)."""
        out = {}
        for name, (lo, hi) in scene.physics.scene_limits(scene).items():
            if name in self.fixed:
                out[name] = (lo, hi, float(lo < self.fixed[name] < hi))
            elif name in self.free:
                dist = self.free[name].frozen
                out[name] = (lo, hi, float(dist.cdf(hi) - dist.cdf(lo)))
        return out

    def outside_reason(self, scene) -> str:
        """Why ``scene`` is outside the model's domain for every prior draw, or ""."""
        for name, (lo, hi, p) in self.scene_bounds(scene).items():
            if p == 0.0:
                return (f"{scene.label()} is outside the model's domain for every prior draw: {name} must lie "
                        f"in ({lo:.3g}, {hi:.3g}) for this scene; {scene.physics.LIMIT_REASONS[name]}")
        return ""

    def to_tables(self) -> dict:
        """The priors as the tables of a priors file (TOML-ready; see :func:`priors_from_tables`)."""
        tables = {name: {"dist": p.dist, **p.args, "source": p.source} | ({"unit": p.unit} if p.unit else {})
                  for name, p in self.free.items()}
        tables |= {name: {"dist": "fixed", "value": v, "source": self.sources[name]} for name, v in self.fixed.items()}
        for name, p in self.per_curve.items():
            tables[name] = {"dist": p.dist, "per": "curve", **p.args, "source": p.source} | ({"unit": p.unit} if p.unit
                                                                                            else {})
        if self.noise_model != "iid":
            tables["noise"] = {"model": self.noise_model}
        return tables

    def _columns(self, X):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[-1] != len(self.free):
            raise ValueError(f"expected {len(self.free)} columns ({', '.join(self.names)}), got {X.shape[-1]}")
        return X

    def _hyper_columns(self, prior):
        """(key → column of each free hyperparameter of ``prior``, key → value of each fixed one)."""
        free = {key: self.names.index(name) for key, name in prior.hyper.items() if name in self.free}
        fixed = {key: self.fixed[name] for key, name in prior.hyper.items() if name not in self.free}
        return free, fixed

    def _hyper_values(self, prior, X):
        """The values of ``prior``'s hyperparameters in the rows ``X``."""
        free, fixed = self._hyper_columns(prior)
        return {key: X[:, j] for key, j in free.items()} | fixed

    @cached_property
    def _alike(self) -> list[tuple[Prior, np.ndarray]]:
        """The columns grouped by identical priors (every curve's t0 is one
        group), each group evaluated in one vectorized call."""
        groups = {}
        for j, p in enumerate(self.free.values()):
            key = (p.dist, tuple(sorted(p.args.items())))
            groups.setdefault(key, (p, []))[1].append(j)
        return [(p, np.array(columns)) for p, columns in groups.values()]

    @cached_property
    def _by_law(self) -> list[tuple[str, np.ndarray, dict]]:
        """The columns of the priors without hyperparameters grouped by law, each with its arguments as rows
        (1, columns) (a truncated normal's with its normalizer): every law's columns in one vectorized call of
        :func:`_logpdf`."""
        groups = {}
        for j, p in enumerate(self.free.values()):
            if not p.hyper:
                groups.setdefault((p.dist, tuple(sorted(p.args))), []).append((j, p))
        laws = [(dist, np.array([j for j, _ in members]),
                 {key: np.array([[p.args[key] for _, p in members]]) for key in keys})
                for (dist, keys), members in groups.items()]
        for dist, _, args in laws:  # the truncated normals' normalizers, computed once
            if dist == "truncnorm":
                args["normalizer"] = _truncnorm_normalizer(**args)
        return laws

    def logpdf_columns(self, X):
        """Log prior density of each coordinate of each row, (n, k): a
        hierarchical prior's with its row's hyperparameters."""
        X = self._columns(X)
        out = np.empty_like(X)
        for dist, columns, args in self._by_law:
            out[:, columns] = _logpdf(dist, X[:, columns], args)
        for p, columns, hyper_columns, fixed in self._hierarchical:
            hyper = {k: X[:, [j]] for k, j in hyper_columns.items()} | fixed
            out[:, columns] = p.logpdf_given(X[:, columns], hyper)
        return out

    @cached_property
    def _hierarchical(self):
        """The groups of :attr:`_alike` with hyperparameters, each with the columns of its free hyperparameters
        and the values (1, 1) of its fixed ones."""
        groups = []
        for p, columns in self._alike:
            if p.hyper:
                free, fixed = self._hyper_columns(p)
                groups.append((p, columns, free, {key: np.reshape(value, (1, 1)) for key, value in fixed.items()}))
        return groups

    @cached_property
    def _bijections(self):
        """The columns by bijection, with their bounds: (bounded, lower, upper, log(upper − lower)) of the logit
        ones and (columns, lower) of the log ones (those of :meth:`Prior.from_unconstrained`, all columns at once)."""
        supports = [p.support for p in self.free.values()]
        bounded = np.array([j for j, (lo, hi) in enumerate(supports) if math.isfinite(lo) and math.isfinite(hi)],
                           dtype=int)
        positive = np.array([j for j, (lo, hi) in enumerate(supports) if math.isfinite(lo) and not math.isfinite(hi)],
                            dtype=int)
        lo, hi = (np.array([supports[j][i] for j in bounded]) for i in (0, 1))
        return ((bounded, lo, hi, np.array([math.log(b - a) for a, b in zip(lo, hi)])),
                (positive, np.array([supports[j][0] for j in positive])))

    def from_unconstrained_columns(self, Z):
        """``(X, log|dx/dz|)`` of each coordinate of each row, both (n, k)."""
        Z = self._columns(Z)
        X, log_jacobian = Z.copy(), np.zeros_like(Z)
        (bounded, lo, hi, log_width), (positive, lower) = self._bijections
        X[:, bounded], log_jacobian[:, bounded] = _from_logit(Z[:, bounded], lo, hi, log_width)
        X[:, positive], log_jacobian[:, positive] = _from_log(Z[:, positive], lower)
        return X, log_jacobian

    def logpdf(self, X):
        """Joint log prior density of each row (−inf outside the support)."""
        return self.logpdf_columns(X).sum(axis=1)

    def ppf(self, U):
        """Rows of uniform [0, 1] numbers mapped through each inverse CDF (a
        hierarchical prior's given its row's hyperparameters, which come first)."""
        U = self._columns(U)
        X = np.empty_like(U)
        for j, p in enumerate(self.free.values()):
            X[:, j] = p.ppf_given(U[:, j], self._hyper_values(p, X))
        return X

    def sample(self, rng: np.random.Generator, n: int):
        return self.ppf(rng.random((n, len(self.free))))

    def to_unconstrained(self, X):
        """Rows of values mapped onto ℝ by each coordinate's bijection (:meth:`Prior.to_unconstrained`), all
        columns of one bijection at once."""
        X = self._columns(X)
        Z = X.copy()
        (bounded, lo, hi, _), (positive, lower) = self._bijections
        Z[:, bounded] = _to_logit(X[:, bounded], lo, hi)
        Z[:, positive] = _to_log(X[:, positive], lower)
        return Z

    def from_unconstrained(self, Z):
        """``(X, log|det J|)`` for rows of unconstrained coordinates."""
        X, log_jacobian = self.from_unconstrained_columns(Z)
        return X, log_jacobian.sum(axis=1)

    def as_params(self, X) -> dict[str, np.ndarray]:
        """Rows as a parameter mapping for :mod:`model`, fixed values included."""
        X = self._columns(X)
        params = {name: X[:, j] for j, name in enumerate(self.names)}
        params.update({name: np.full(X.shape[0], value) for name, value in self.fixed.items()})
        return params


def _field(where, table, name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PriorsError(f"{where}, [{table}] {name}: must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise PriorsError(f"{where}, [{table}] {name}: must be finite, got {value!r}")
    return value


def _parse_table(where, name, table):
    known = known_parameters()
    if name not in known:
        hint = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
        advice = f" (did you mean [{hint[0]}]?)" if hint else ""
        raise PriorsError(f"{where}, [{name}]: unknown parameter{advice}; known: {', '.join(known)}")
    if not isinstance(table, dict):
        raise PriorsError(f"{where}, {name}: must be a table [{name}] with dist, its arguments and source")
    dist = table.get("dist")
    if dist is None:
        raise PriorsError(f"{where}, [{name}] dist: missing; one of {', '.join(DIST_ARGS)}")
    if dist not in DIST_ARGS:
        raise PriorsError(f"{where}, [{name}] dist: unknown distribution {dist!r}; one of {', '.join(DIST_ARGS)}")
    source = table.get("source")
    if not isinstance(source, str) or not source.strip():
        raise PriorsError(f"{where}, [{name}] source: missing; every prior must say where its numbers come from")
    per = table.get("per")
    if per is not None and per != "curve":
        raise PriorsError(f"{where}, [{name}] per: must be \"curve\" (one value per curve), got {per!r}")
    if name in ALWAYS_PER_CURVE and per is None:
        raise PriorsError(f"{where}, [{name}] per: {name} has one value per curve; write per = \"curve\"")
    if per == "curve":
        if name not in PER_CURVE:
            raise PriorsError(f"{where}, [{name}] per: one value per curve is supported for {', '.join(PER_CURVE)}")
        if dist not in PER_CURVE[name]:
            why = "is integrated out of the likelihood exactly, which needs" if name in INTEGRATED else "takes"
            raise PriorsError(f"{where}, [{name}] dist: {name} {why} dist = {' or '.join(map(repr, PER_CURVE[name]))}, "
                              f"not {dist!r}")
    expected = DIST_ARGS[dist]
    for key in table:
        if key not in expected and key not in _DESCRIPTIVE and key not in ("dist", "per"):
            raise PriorsError(f"{where}, [{name}] {key}: not an argument of {dist} (expects {', '.join(expected)})")
    args = {}
    for key in expected:
        if key not in table:
            raise PriorsError(f"{where}, [{name}] {key}: missing; {dist} expects {', '.join(expected)}")
        if per == "curve" and name not in INTEGRATED and key in ("mean", "sd") and isinstance(table[key], str):
            if table[key] not in HYPERPARAMETERS:
                raise PriorsError(f"{where}, [{name}] {key}: {table[key]!r} is not a hyperparameter; "
                                  f"one of {', '.join(HYPERPARAMETERS)}")
            args[key] = table[key]  # hierarchical: given by that parameter's own table
            continue
        args[key] = _field(where, name, key, table[key])
    for key in ("sd", "sigma", "scale", "median"):
        if key in args and not isinstance(args[key], str) and args[key] <= 0:
            raise PriorsError(f"{where}, [{name}] {key}: must be positive, got {args[key]:g}")
    if "lower" in args and args["lower"] >= args["upper"]:  # (never hyperparameters)
        raise PriorsError(f"{where}, [{name}] lower: {args['lower']:g} is not below upper {args['upper']:g}")
    lo, hi = known[name]
    if dist == "fixed" and not (lo < args["value"] < hi):
        raise PriorsError(f"{where}, [{name}] value: {args['value']:g} is outside {name}'s physical range ({lo:g}, {hi:g})")
    for key in ("lower", "upper"):
        if key in args and not (lo <= args[key] <= hi):
            raise PriorsError(f"{where}, [{name}] {key}: {args[key]:g} is outside {name}'s physical range ({lo:g}, {hi:g})")
    return dist, args, source.strip(), str(table.get("unit", ""))


def parse_priors(text: str, where: str = "<priors>") -> PriorSet:
    """A :class:`PriorSet` from the text of a priors file (complete: nothing
    is filled in; see :func:`load_priors` for a partial file)."""
    return priors_from_tables(_toml(text, where), where)


def _toml(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PriorsError(f"{where}: not valid TOML ({exc})") from None


def priors_from_tables(data: dict, where: str = "<priors>", origins: dict[str, str] | None = None) -> PriorSet:
    """A :class:`PriorSet` from the tables of a priors file (parsed TOML);
    ``origins`` names the file of each table that did not come from ``where``."""
    if not data:
        raise PriorsError(f"{where}: no parameter tables")
    data = dict(data)
    noise_model = _noise_model(where, data.pop("noise", {"model": "iid"}))
    if not data:
        raise PriorsError(f"{where}: no parameter tables")
    free, fixed, sources, per_curve = {}, {}, {}, {}
    for name, table in data.items():
        dist, args, source, unit = _parse_table(where, name, table)
        sources[name] = source
        if table.get("per") == "curve":
            per_curve[name] = Prior(name, dist, args, source, unit)
        elif dist == "fixed":
            fixed[name] = args["value"]
        else:
            free[name] = Prior(name, dist, args, source, unit)
    for name, prior in per_curve.items():
        for key, hyper in prior.hyper.items():
            if hyper not in free and hyper not in fixed:
                raise PriorsError(f"{where}, [{name}] {key}: names {hyper!r}, which has no table [{hyper}] of its own")
        if prior.hyper:  # fixed hyperparameters are plain numbers
            args = prior.args | {key: fixed[h] for key, h in prior.hyper.items() if h in fixed}
            per_curve[name] = Prior(name, prior.dist, args, prior.source, prior.unit)
    return PriorSet(free, fixed, sources, where, noise_model, per_curve, origins)


def _noise_model(where, table) -> str:
    """The [noise] table: ``model = "iid" | "ou"`` (and an optional source)."""
    if not isinstance(table, dict):
        raise PriorsError(f"{where}, noise: must be a table [noise] with model = one of {', '.join(noise_models.names())}")
    for key in table:
        if key not in ("model", "source", "description"):
            raise PriorsError(f"{where}, [noise] {key}: unknown key; [noise] takes model (and source)")
    model_name = table.get("model", "iid")
    if model_name not in noise_models.names():
        raise PriorsError(f"{where}, [noise] model: unknown noise model {model_name!r}; one of "
                          f"{', '.join(noise_models.names())}")
    return model_name


def load_priors(path=None) -> PriorSet:
    """Load a priors file (docs/guide/priors.md).

    A partial file takes each table it leaves out from the bundled
    ``priors/paper.toml``, and :meth:`PriorSet.origin` says which file each
    came from; a file's own table of a parameter (``[phi]`` per curve, say)
    replaces the default's whole.

    Parameters
    ----------
    path : str or Path, optional
        The TOML file (default: the bundled ``priors/paper.toml``).

    Returns
    -------
    PriorSet
        ``PriorsError`` (a ``ValueError``) naming the file, the table and the
        problem for a bad file.

    Examples
    --------
    >>> priors = su.load_priors()
    >>> priors.noise_model, priors.free["phi"].args["mean"]
    ('iid', 0.635)
    """
    from silo_uq import priors

    default = Path(str(priors.path()))
    path = default if path is None else Path(str(path))
    data = _toml(_read(path), str(path))
    if not data:
        raise PriorsError(f"{path}: no parameter tables")
    defaults = _toml(_read(default), str(default)) if path.resolve() != default.resolve() else {}
    missing = {name: table for name, table in defaults.items() if name not in data and name != "noise"}
    return priors_from_tables(data | missing, str(path), dict.fromkeys(missing, str(default)))


def _read(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise PriorsError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise PriorsError(f"{path}: not UTF-8 text") from None
