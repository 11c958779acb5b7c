"""Predictions of the QoIs at scenes nobody measured (docs/guide/predict.md).

Three methods, from a comparison of variants (``silo-uq compare``):

* ``model``: the preferred variant's posterior (LOO's first), with a new
  fill's packing fraction.
* ``stacked``: the variants' posteriors mixed by their LOO stacking weights
  (compare.csv's ``weight``, :func:`uq.compare.stacking_weights`).
* ``discrepancy``: the preferred variant's prediction corrected by a
  discrepancy learned from the measured scenes (Kennedy–O'Hagan at the level
  of the QoIs).  For a QoI q measured on curves i (``silo-uq surge``, with
  its 95% interval: t_surge and both flow ratios) the relative discrepancy

      y_i = c(measured,i) − c(model,i),

  c the median in log q (each interval read as a Gaussian in log q about
  its median, its sd from the interval's width: a measured ratio of two
  slopes is skewed, and the centre of its interval sits far above its
  median and above the truth where the flow after the break is short), is a
  Gaussian process in x = log(D/d): a linear mean μ + λ·(x − x̄) with
  μ ~ N(0, s²) and λ ~ N(0, (r·s)²) integrated out (a discrepancy that
  grows with D/d, as a physics that misses a D/d-dependent effect gives, is
  then carried into an extrapolation, with the slope's uncertainty), a
  squared-exponential kernel σ_f² exp(−(x − x')²/2ℓ²), and a scene-to-scene
  scatter τ (what differs between fills at one D/d), plus each point's own
  variance (the measured and the model's spread, each read off its 95%
  interval).  The hyperparameters (σ_f, ℓ, τ, s) are integrated over their
  posterior on a grid, with weakly informative priors (σ_f ~
  HalfNormal(0.3), τ ~ HalfNormal(0.1), ℓ ~ LogNormal(log(span/2), 0.75),
  the linear mean's scale s ~ HalfNormal(0.5), r = 0.6), so the discrepancy's
  uncertainty grows away from the measured scenes: an extrapolation in D/d
  is wider than an interpolation.  The prediction of q at a new scene is
  q_model · exp(δ), δ drawn from the process given the measurements and a
  hyperparameter draw, for every model draw.  Whether there is a
  discrepancy at all is itself uncertain: against the alternative δ ≡ 0
  (the measurements are the model's within their own uncertainty; prior
  probability ½) the marginal likelihoods decide, and δ is 0 with the
  posterior probability of that alternative, so where the model is right
  its intervals stay as narrow as the data allow.  The mean's scale s is
  itself uncertain, down to nearly 0, so the discrepancy weighed against
  δ ≡ 0 holds small offsets and trends as well as large ones, and how
  large it is comes from the data rather than from a fixed prior width.  The two
  flow ratios take that decision together (:data:`DECIDED_TOGETHER`): "the
  model's flows either side of the break are right" is one hypothesis, and
  the windowed ratio tests it far more precisely than the instantaneous one
  (a ratio of two slopes at the break); their discrepancies, where there
  are any, are learned apart, for the two can differ in size and sign.

Where a QoI has fewer than :data:`MIN_SCENES` measured scenes (or none:
``t_empty``, ``q_initial``) the ``discrepancy`` method gives the model's
prediction and says so.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .measured import interval_sd

#: The methods, in the order the docs give them.
METHODS = ("model", "stacked", "discrepancy")
#: Fewest measured scenes a discrepancy is learned from.
MIN_SCENES = 3
#: Posterior draws that give the model's interval at each measured curve.
LEARN_DRAWS = 1000
#: The grid of each hyperparameter's logarithm: points per axis (four axes).
GRID = 14
#: Matrix entries per block of the grid's evaluation (bounds its memory: 8 bytes each).
GRID_BLOCK = 4_000_000
#: The prior scales: σ_f's and τ's half-normal scales (relative discrepancy), ℓ's log-sd.
SIGMA_SCALE, SCATTER_SCALE, LENGTH_LOG_SD = 0.3, 0.1, 0.75
#: The prior probability that a QoI has no discrepancy: the measured values are the model's within their own
#: uncertainty.  The data decide between the two (Bayes' factor), so where the model is right its intervals stay.
PRIOR_NONE = 0.5
#: The half-normal scale of the linear mean's sd s (the sd of its constant μ: a factor e^±1 at 2 sd where s = 0.5),
#: and the slope's sd in log(D/d) per unit of s (at s = 0.5 a factor e^0.3 per e-fold of D/d at one sd).
MEAN_SCALE, SLOPE_RATIO = 0.5, 0.6


@dataclass(frozen=True)
class Discrepancy:
    """A learned relative discrepancy δ(x) of one QoI, x = log(D/d).

    Attributes
    ----------
    x : ndarray
        log(D/d) of the measured scenes, (m,).
    y : ndarray
        log(measured) − log(model) there, (m,).
    variance : ndarray
        Each point's own variance (measured and model spread), (m,).
    hyper : ndarray
        Draws of (σ_f, ℓ, τ, s) from their posterior, (h, 4): the kernel's scale and length, the scatter and the
        linear mean's sd (all [–] but ℓ, in log(D/d)).
    log_bayes : float
        The log Bayes factor of a discrepancy against none (the measurements are the model's within their
        own uncertainty).
    none : float
        The posterior probability that there is no discrepancy, from the prior :data:`PRIOR_NONE` and
        ``log_bayes`` (:func:`probability_none`; :func:`learn` decides the QoIs of a group of
        :data:`DECIDED_TOGETHER` together).
    """

    x: np.ndarray
    y: np.ndarray
    variance: np.ndarray
    hyper: np.ndarray
    log_bayes: float = np.inf
    none: float = 0.0

    @property
    def center(self) -> float:
        """x̄, the centre of the linear mean: the measured scenes' mean log(D/d)."""
        return float(self.x.mean())

    @property
    def span(self) -> tuple[float, float]:
        """The range of log(D/d) measured: inside it a prediction interpolates."""
        return float(self.x.min()), float(self.x.max())

    def draw(self, x_new: float, n: int, rng) -> np.ndarray:
        """``n`` draws of δ at ``x_new``: 0 with the probability :attr:`none`, else from the process given a
        hyperparameter draw, a new fill's scatter τ included."""
        pick = rng.integers(self.hyper.shape[0], size=n)
        mean, var = self.conditional(x_new, self.hyper[pick])
        delta = mean + np.sqrt(var) * rng.standard_normal(n)
        return np.where(rng.random(n) < self.none, 0.0, delta)

    def conditional(self, x_new: float, hyper):
        """Mean and variance of δ at ``x_new`` (with τ²) given the points, for each row of ``hyper`` (h, 4)."""
        sigma, length, tau, scale = np.asarray(hyper, dtype=float).T
        K = _gram(self.x, self.variance, sigma, length, tau, scale)
        k_new = _covariance(self.x, np.array([x_new]), sigma, length, scale, self.center)[..., 0]
        solved = np.linalg.solve(K, np.stack([np.broadcast_to(self.y, k_new.shape), k_new], axis=-1))
        mean = np.einsum("hm,hm->h", k_new, solved[..., 0])
        shrink = np.einsum("hm,hm->h", k_new, solved[..., 1])
        prior = _covariance(np.array([x_new]), np.array([x_new]), sigma, length, scale, self.center)[:, 0, 0]
        return mean, np.maximum(prior + tau**2 - shrink, 1e-12)


def _covariance(a, b, sigma, length, scale, center):
    """The discrepancy's covariance between points ``a`` (m,) and ``b`` (m',) for a batch of hyperparameters,
    (h, m, m'): σ_f² exp(−Δx²/2ℓ²) + s² (1 + r² (a − x̄)(b − x̄))."""
    distance = (a[:, None] - b[None, :])[None]
    linear = 1 + SLOPE_RATIO**2 * ((a[:, None] - center) * (b[None, :] - center))[None]
    return (sigma[:, None, None] ** 2 * np.exp(-0.5 * (distance / length[:, None, None]) ** 2)
            + scale[:, None, None] ** 2 * linear)


def _gram(x, variance, sigma, length, tau, scale):
    """The points' covariance (h, m, m): the process's, plus each point's own variance and the scatter τ²."""
    return _covariance(x, x, sigma, length, scale, x.mean()) + np.eye(x.size)[None] * (
        variance[None, :] + tau[:, None] ** 2)[:, None, :]


def _log_prior(log_sigma, log_length, log_tau, log_scale, length_median):
    """log p of the hyperparameters in their logarithms (the Jacobian of the log included)."""
    sigma, tau, scale = np.exp(log_sigma), np.exp(log_tau), np.exp(log_scale)
    return (log_sigma - 0.5 * (sigma / SIGMA_SCALE) ** 2 + log_tau - 0.5 * (tau / SCATTER_SCALE) ** 2
            + log_scale - 0.5 * (scale / MEAN_SCALE) ** 2
            - 0.5 * ((log_length - np.log(length_median)) / LENGTH_LOG_SD) ** 2)


def fit_discrepancy(x, y, variance, seed: int = 0, draws: int = 4000, grid: int = GRID) -> Discrepancy:
    """The discrepancy of one QoI from its measured scenes (see the module docstring).

    Parameters
    ----------
    x : array
        log(D/d) of each measured scene [–], (m,), m ≥ :data:`MIN_SCENES`.
    y : array
        log(measured) − log(model) there [–], (m,).
    variance : array
        Each point's own variance [–], (m,).
    seed : int
        Seeds the hyperparameter draws.
    draws : int
        Hyperparameter draws kept.
    grid : int
        Grid points per hyperparameter (the posterior is evaluated on grid⁴ points).

    Returns
    -------
    Discrepancy
    """
    x, y, variance = (np.asarray(a, dtype=float) for a in (x, y, variance))
    if x.size < MIN_SCENES:
        raise ValueError(f"a discrepancy needs at least {MIN_SCENES} measured scenes, got {x.size}")
    length_median = max((x.max() - x.min()) / 2, 0.1)
    axes = (np.linspace(np.log(0.005), np.log(1.5), grid),
            np.linspace(np.log(length_median) - 3 * LENGTH_LOG_SD, np.log(length_median) + 3 * LENGTH_LOG_SD, grid),
            np.linspace(np.log(0.002), np.log(0.5), grid),
            np.linspace(np.log(0.002), np.log(2.0), grid))
    log_sigma, log_length, log_tau, log_scale = (a.ravel() for a in np.meshgrid(*axes, indexing="ij"))
    log_marginal = np.concatenate([_log_marginal(x, y, variance, *(np.exp(a[block]) for a in (
        log_sigma, log_length, log_tau, log_scale))) for block in np.array_split(
        np.arange(log_sigma.size), max(1, log_sigma.size * x.size**2 // GRID_BLOCK))])
    log_prior = _log_prior(log_sigma, log_length, log_tau, log_scale, length_median)
    log_prior -= np.logaddexp.reduce(log_prior)  # the prior on the grid, normalized
    log_post = log_marginal + log_prior
    null = -0.5 * np.sum(y**2 / variance + np.log(2 * np.pi * variance))
    log_bayes = float(np.logaddexp.reduce(log_post) - null)
    weight = np.exp(log_post - log_post.max())
    rng = np.random.default_rng(seed)
    pick = rng.choice(weight.size, size=draws, p=weight / weight.sum())
    step = np.array([a[1] - a[0] for a in axes])
    logs = np.column_stack([log_sigma[pick], log_length[pick], log_tau[pick], log_scale[pick]])
    logs = logs + (rng.random(logs.shape) - 0.5) * step  # spread over each grid cell
    return Discrepancy(x, y, variance, np.exp(logs), log_bayes, probability_none(log_bayes))


def _log_marginal(x, y, variance, sigma, length, tau, scale):
    """log N(y; 0, K) of the points under each set of hyperparameters (arrays of one length h), (h,)."""
    K = _gram(x, variance, sigma, length, tau, scale)
    _, log_det = np.linalg.slogdet(K)
    quadratic = np.einsum("m,hm->h", y, np.linalg.solve(K, np.broadcast_to(y, (K.shape[0], y.size))[..., None])[..., 0])
    return -0.5 * (quadratic + log_det + x.size * np.log(2 * np.pi))


def probability_none(log_bayes: float) -> float:
    """The posterior probability of no discrepancy given the log Bayes factor of one against it [–]."""
    log_odds = log_bayes + np.log((1 - PRIOR_NONE) / PRIOR_NONE)
    return float(np.exp(-np.logaddexp(0.0, log_odds)))


def log_gaussian(low, median, high):
    """(mean, sd) [–] of the Gaussian in the logarithm of a positive quantity with this median and 95% interval
    [low, high]: centred at the median, its sd from the interval's width (the centre of the interval where the
    median is missing or outside it)."""
    centre = np.log(median) if np.isfinite(median) and low <= median <= high else 0.5 * (np.log(low) + np.log(high))
    return float(centre), interval_sd(np.log(low), np.log(high))


def stacked_counts(weights, n: int) -> np.ndarray:
    """How many of ``n`` draws each variant gives to a mixture with ``weights`` (largest remainders)."""
    weights = np.clip(np.asarray(weights, dtype=float), 0, None)
    share = weights / weights.sum() * n
    counts = np.floor(share).astype(int)
    counts[np.argsort(counts - share)[: n - counts.sum()]] += 1
    return counts


#: The QoIs predicted (their units are :data:`uq.measured.UNITS`'); dry and water scenes have the last two only.
QOIS = ("t_surge", "flow_ratio", "flow_ratio_window", "t_empty", "q_initial")
#: The measured QoIs a discrepancy is learned for (those ``silo-uq surge`` measures on a mixture curve).
LEARNED = ("t_surge", "flow_ratio_window", "flow_ratio")
#: The QoIs whose "no discrepancy" alternative is decided together (their Bayes factors multiply).
DECIDED_TOGETHER = ("flow_ratio_window", "flow_ratio")
#: prediction.csv's columns after the scene's: the fixed ones, then what the rows also say (``p_no_discrepancy``: the
#: posterior probability that a learned QoI has no discrepancy, :attr:`Discrepancy.none`).
COLUMNS = ["qoi", "method", "mean", "sd", "q2.5", "q50", "q97.5", "unit", "window_s", "source", "extrapolates",
           "p_no_discrepancy", "note"]


def scene_qois(scene, params, window: float) -> dict[str, np.ndarray]:
    """The QoIs :data:`QOIS` a scene defines, for a batch of parameter sets, in prediction.csv's units
    (NaN outside the domain)."""
    from .measured import UNITS, model_qois

    names = QOIS if scene.kind == "mixture" else QOIS[3:]
    values = model_qois(scene, params, names, window)
    return {name: values[name] / UNITS[name][1] for name in names}


def learn(curves, measured, params, variant: str, window: float, seed: int = 0) -> dict[str, Discrepancy]:
    """The discrepancy of each QoI of :data:`LEARNED` (qoi → :class:`Discrepancy`) between the measured values of
    the mixture ``curves`` (``measured``: measured.csv, its converged rows) and the model's posterior there
    (``params``: draws with each curve's own parameters, the variant ``variant``); a QoI with fewer than
    :data:`MIN_SCENES` usable curves has none; a curve whose measured interval reaches 0 or below is not usable.
    The QoIs of :data:`DECIDED_TOGETHER` learned here share one probability of no discrepancy."""
    from .likelihood import curve_params
    from .measured import model_qois

    mixtures = [c for c in curves if c.scene.kind == "mixture"]
    predicted = [model_qois(c.scene.with_variant(variant), curve_params(c, params), LEARNED, window)
                 for c in mixtures]
    found = {}
    for j, qoi in enumerate(LEARNED):
        rows = measured[(measured.qoi == qoi) & measured["q2.5"].notna()]
        if "converged" in rows:
            rows = rows[rows.converged.astype(str).str.lower().isin(["true", "1"])]
        rows = rows.set_index("curve")
        x, y, variance = [], [], []
        for c, values in zip(mixtures, predicted):
            draws = values[qoi][np.isfinite(values[qoi])]
            if c.id not in rows.index or draws.size < 10:
                continue
            low, high = rows.loc[c.id, ["q2.5", "q97.5"]].to_numpy(dtype=float)
            median = float(rows.loc[c.id, "q50"]) if "q50" in rows else np.nan
            p_low, p_median, p_high = np.quantile(draws, [0.025, 0.5, 0.975])
            if min(low, p_low) <= 0:
                continue
            x.append(np.log(c.scene.aperture / c.scene.grain))
            (centre, sd), (p_centre, p_sd) = log_gaussian(low, median, high), log_gaussian(p_low, p_median, p_high)
            y.append(centre - p_centre)
            variance.append(sd**2 + p_sd**2)
        if len(x) >= MIN_SCENES:
            found[qoi] = fit_discrepancy(x, y, variance, seed=seed + j)
    together = [qoi for qoi in DECIDED_TOGETHER if qoi in found]
    none = probability_none(sum(found[qoi].log_bayes for qoi in together))
    return {qoi: replace(d, none=none) if qoi in together else d for qoi, d in found.items()}


def summary(values) -> dict:
    """mean, sd, q2.5, q50, q97.5 of the finite ``values`` (NaN where none is)."""
    x = values[np.isfinite(values)]
    if not x.size:
        return dict.fromkeys(("mean", "sd", "q2.5", "q50", "q97.5"), np.nan)
    low, mid, high = np.quantile(x, [0.025, 0.5, 0.975])
    return {"mean": float(x.mean()), "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0, "q2.5": low, "q50": mid,
            "q97.5": high}
