"""Priors files (TOML, SPEC §4) and the distribution objects built from them.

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

import model

#: Observation models of the likelihood (SPEC §8.2): independent Gaussian
#: residuals, or an Ornstein–Uhlenbeck process along each curve.
NOISE_MODELS = ("iid", "ou")


def correlation_name(kind: str) -> str:
    """The OU noise's correlation time [s] of a scene kind (SPEC §8.2)."""
    return f"tcorr_{kind}"


def noise_name(kind: str) -> str:
    """The noise parameter of a scene kind: the standard deviation of its mass
    residuals [g], used where a point carries no mass_sd_g of its own."""
    return f"sigma_{kind}"


def known_parameters() -> dict[str, tuple[float, float]]:
    """Every parameter a priors file may name, with its open physical range:
    the registered physics' parameters (``model.registry``), then the noise."""
    noise = {name(kind): (0.0, math.inf) for name in (noise_name, correlation_name) for kind in model.KINDS}
    return model.registry.parameter_limits() | noise | {"tare": (-math.inf, math.inf)}


#: Parameters with one value per curve (SPEC §8.2, ``per = "curve"``), and the
#: distributions each supports: a Gaussian tare [g] is integrated out of the
#: likelihood exactly (it is linear), so it adds no dimension to the sampler.
PER_CURVE = {"tare": ("normal",)}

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

    @cached_property
    def frozen(self):
        """The scipy.stats distribution."""
        a = self.args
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

    @property
    def support(self) -> tuple[float, float]:
        lo, hi = self.frozen.support()
        return float(lo), float(hi)

    def logpdf(self, x):
        return self.frozen.logpdf(x)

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
            return special.logit((x - lo) / (hi - lo))
        if math.isfinite(lo):
            return np.log(x - lo)
        return x

    def from_unconstrained(self, z):
        """``(x, log|dx/dz|)``: ℝ → support, with the log-Jacobian."""
        lo, hi = self.support
        z = np.asarray(z, dtype=float)
        if math.isfinite(lo) and math.isfinite(hi):
            x = lo + (hi - lo) * special.expit(z)
            return x, math.log(hi - lo) - np.logaddexp(0.0, z) - np.logaddexp(0.0, -z)
        if math.isfinite(lo):
            return lo + np.exp(z), z
        return z, np.zeros_like(z)


def _truncnorm_ppf(q, mean, sd, lower, upper):
    """Inverse CDF of N(mean, sd²) truncated to [lower, upper], through the
    normal quantile on the tail side of the interval (no loss of precision
    when the interval lies far in one tail)."""
    alpha, beta = (lower - mean) / sd, (upper - mean) / sd
    if alpha > 0:  # right tail: work with survival probabilities
        qa, qb = special.ndtr(-alpha), special.ndtr(-beta)
        z = -special.ndtri(qa - q * (qa - qb))
    else:
        pa, pb = special.ndtr(alpha), special.ndtr(beta)
        z = special.ndtri(pa + q * (pb - pa))
    return mean + sd * np.clip(z, alpha, beta)


class PriorSet:
    """The priors of one file: ``free`` (ordered, name → :class:`Prior`) and
    ``fixed`` (name → value).  Vectors are arrays (n, len(names)) in the order
    of ``names``."""

    def __init__(self, free: dict[str, Prior], fixed: dict[str, float], sources: dict[str, str], path: str = "",
                 noise_model: str = "iid", per_curve: dict[str, Prior] | None = None):
        self.free = dict(free)
        #: Priors of the parameters with one value per curve (``PER_CURVE``), integrated out.
        self.per_curve = dict(per_curve or {})
        self.fixed = dict(fixed)
        self.sources = dict(sources)
        self.path = path
        #: The observation model of the likelihood (the file's [noise] table; SPEC §8.2).
        self.noise_model = noise_model

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.free)

    def __contains__(self, name):
        return name in self.free or name in self.fixed or name in self.per_curve

    def subset(self, names) -> PriorSet:
        """The same priors restricted to ``names`` (free or fixed)."""
        names = set(names)
        return PriorSet({k: v for k, v in self.free.items() if k in names},
                        {k: v for k, v in self.fixed.items() if k in names},
                        {k: v for k, v in self.sources.items() if k in names}, self.path, self.noise_model,
                        self.per_curve)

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

    def logpdf(self, X):
        """Joint log prior density of each row (−inf outside the support)."""
        X = self._columns(X)
        return sum(p.logpdf(X[:, j]) for j, p in enumerate(self.free.values()))

    def ppf(self, U):
        """Rows of uniform [0, 1] numbers mapped through each inverse CDF."""
        U = self._columns(U)
        return np.column_stack([p.ppf(U[:, j]) for j, p in enumerate(self.free.values())])

    def sample(self, rng: np.random.Generator, n: int):
        return np.column_stack([p.sample(rng, n) for p in self.free.values()])

    def to_unconstrained(self, X):
        X = self._columns(X)
        return np.column_stack([p.to_unconstrained(X[:, j]) for j, p in enumerate(self.free.values())])

    def from_unconstrained(self, Z):
        """``(X, log|det J|)`` for rows of unconstrained coordinates."""
        Z = self._columns(Z)
        pairs = [p.from_unconstrained(Z[:, j]) for j, p in enumerate(self.free.values())]
        return np.column_stack([x for x, _ in pairs]), sum(j for _, j in pairs)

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
    if name in PER_CURVE:
        if per != "curve":
            raise PriorsError(f"{where}, [{name}] per: {name} has one value per curve; write per = \"curve\"")
        if dist not in PER_CURVE[name]:
            raise PriorsError(f"{where}, [{name}] dist: {name} is integrated out of the likelihood exactly, which "
                              f"needs dist = {' or '.join(map(repr, PER_CURVE[name]))}, not {dist!r}")
    elif per is not None:
        raise PriorsError(f"{where}, [{name}] per: one value per curve is supported for "
                          f"{', '.join(PER_CURVE)} (t0 and phi per curve are not yet)")
    expected = DIST_ARGS[dist]
    for key in table:
        if key not in expected and key not in _DESCRIPTIVE and key not in ("dist", "per"):
            raise PriorsError(f"{where}, [{name}] {key}: not an argument of {dist} (expects {', '.join(expected)})")
    args = {}
    for key in expected:
        if key not in table:
            raise PriorsError(f"{where}, [{name}] {key}: missing; {dist} expects {', '.join(expected)}")
        args[key] = _field(where, name, key, table[key])
    for key in ("sd", "sigma", "scale", "median"):
        if key in args and args[key] <= 0:
            raise PriorsError(f"{where}, [{name}] {key}: must be positive, got {args[key]:g}")
    if "lower" in args and args["lower"] >= args["upper"]:
        raise PriorsError(f"{where}, [{name}] lower: {args['lower']:g} is not below upper {args['upper']:g}")
    lo, hi = known[name]
    if dist == "fixed" and not (lo < args["value"] < hi):
        raise PriorsError(f"{where}, [{name}] value: {args['value']:g} is outside {name}'s physical range ({lo:g}, {hi:g})")
    for key in ("lower", "upper"):
        if key in args and not (lo <= args[key] <= hi):
            raise PriorsError(f"{where}, [{name}] {key}: {args[key]:g} is outside {name}'s physical range ({lo:g}, {hi:g})")
    return dist, args, source.strip(), str(table.get("unit", ""))


def parse_priors(text: str, where: str = "<priors>") -> PriorSet:
    """A :class:`PriorSet` from the text of a priors file."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PriorsError(f"{where}: not valid TOML ({exc})") from None
    return priors_from_tables(data, where)


def priors_from_tables(data: dict, where: str = "<priors>") -> PriorSet:
    """A :class:`PriorSet` from the tables of a priors file (parsed TOML)."""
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
        if name in PER_CURVE:
            per_curve[name] = Prior(name, dist, args, source, unit)
        elif dist == "fixed":
            fixed[name] = args["value"]
        else:
            free[name] = Prior(name, dist, args, source, unit)
    return PriorSet(free, fixed, sources, where, noise_model, per_curve)


def _noise_model(where, table) -> str:
    """The [noise] table: ``model = "iid" | "ou"`` (and an optional source)."""
    if not isinstance(table, dict):
        raise PriorsError(f"{where}, noise: must be a table [noise] with model = one of {', '.join(NOISE_MODELS)}")
    for key in table:
        if key not in ("model", "source", "description"):
            raise PriorsError(f"{where}, [noise] {key}: unknown key; [noise] takes model (and source)")
    model_name = table.get("model", "iid")
    if model_name not in NOISE_MODELS:
        raise PriorsError(f"{where}, [noise] model: unknown noise model {model_name!r}; one of {', '.join(NOISE_MODELS)}")
    return model_name


def load_priors(path=None) -> PriorSet:
    """Load a priors file; the bundled ``priors/paper.toml`` by default."""
    if path is None:
        import priors

        path = priors.path()
    path = Path(str(path))
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise PriorsError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise PriorsError(f"{path}: not UTF-8 text") from None
    return parse_priors(text, str(path))
