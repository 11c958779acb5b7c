"""How well a calibrated variant predicts a curve it has not seen: the
expected log predictive density (elpd) of each curve given the others,
for ``compare`` (docs/guide/variants.md).

Each curve carries its own opening time, tare and packing fraction, which
a few of its points pin.  Pointwise PSIS-LOO asks how well the other points
of the same curve predict one point; the question of a prediction at a new
scene is how well the other curves predict a whole curve.  Two estimates:

* :func:`psis_by_curve`: PSIS-LOO on the log-likelihood summed over each
  curve's points (a measured QoI row is a group of its own).  Free, but
  where a curve's own parameters are pinned by its data the importance
  weights have a heavy tail (Pareto k > 0.7) and the estimate is
  unreliable.
* K-fold by scene (:func:`scene_folds`, :func:`heldout_log_density`,
  :func:`kfold_elpd`): the variant is calibrated again without the curves
  of a fold of scenes, and each held-out curve's density is
  p(y_c | θ) = ∫ p(y_c | θ, λ_c) p(λ_c | θ) dλ_c averaged over the refit's
  draws of the shared parameters θ.  Its own parameters λ_c (opening time,
  packing fraction of its fill) are integrated by importance sampling from
  a Student-t proposal centred on their conditional mean given θ in the
  full-data posterior; the Pareto k of those weights says whether that
  integral can be trusted.  With as many folds as scenes this is exact
  leave-one-scene-out.

Both give ``arviz.ELPDData`` with one entry per curve (and per measured
row, whose PSIS value is kept: it has no own parameters), which
``arviz.compare`` ranks and stacks as it does PSIS-LOO.
"""
from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
from scipy import special

from .compare import _arviz
from .posterior import LOG_LIKELIHOOD

#: Above this Pareto k an importance-sampling estimate is unreliable (Vehtari et al. 2024).
GOOD_K = 0.7
#: Draws of the refit's shared parameters per held-out curve.
HELDOUT_DRAWS = 400
#: Draws of the full-data posterior behind a held-out curve's proposal (and a refit's start).
FULL_DRAWS = 4000
#: Proposals of a held-out curve's own parameters per draw.
PROPOSALS = 16
#: The proposal's scale against the full-data posterior's conditional spread, and its degrees of freedom
#: (heavier tails than the target's, so that the weights are bounded).
PROPOSAL_SCALE = 1.5
PROPOSAL_DF = 4.0
#: The estimate names compare.csv's ``estimate`` column gives.
PSIS_BY_CURVE = "psis-loo by curve"


def kfold_name(folds: int, scenes: int) -> str:
    """compare.csv's ``estimate`` of ``folds`` folds of ``scenes`` scenes."""
    return "leave-one-scene-out" if folds >= scenes else f"{folds}-fold by scene"


def grouped_log_likelihood(idata):
    """The pointwise log-likelihood summed over each curve's points (and each
    measured row alone): an xarray DataArray (chain, draw, curve)."""
    ll = idata.log_likelihood[LOG_LIKELIHOOD]
    ll = ll.drop_vars([c for c in ll.coords if c not in ("chain", "draw", "point")])
    groups = list(dict.fromkeys(ll.coords["point"].values))
    return ll.groupby("point").sum().rename(point="curve").reindex(curve=groups)


def psis_by_curve(idata):
    """PSIS-LOO of whole curves (``arviz.ELPDData``, pointwise: ``loo_i`` and
    ``pareto_k`` per curve and measured row)."""
    az = _arviz()
    grouped = grouped_log_likelihood(idata)
    by_curve = az.InferenceData(posterior=idata.posterior, log_likelihood=grouped.to_dataset(name=LOG_LIKELIHOOD))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Pareto-k warning is the table's own ``warning`` column
        return az.loo(by_curve, pointwise=True)


def scene_folds(curves, folds: int) -> list[np.ndarray]:
    """The curves (indices) held out in each of ``folds`` folds: whole
    scenes, so that repeat curves of a scene are held out together; the
    scenes in order of kind and D/d dealt out in turn, so that each fold
    spans the range of D/d.  At most one fold per scene; at least two scenes."""
    scenes = list(dict.fromkeys(c.scene for c in curves))
    if len(scenes) < 2:
        raise ValueError("cross-validation by scene needs curves of at least two scenes")
    order = sorted(range(len(scenes)), key=lambda s: (scenes[s].kind, scenes[s].aperture / (scenes[s].grain or 1.0)))
    folds = min(folds, len(scenes))
    fold_of_scene = {scenes[s]: rank % folds for rank, s in enumerate(order)}
    fold = np.array([fold_of_scene[c.scene] for c in curves])
    return [np.flatnonzero(fold == f) for f in range(folds)]


def _relevant_shared(posterior, i):
    """The shared columns that curve ``i``'s terms read: its physics, its noise and its own priors' hyperparameters."""
    curve = posterior.likelihood.curves[i]
    names = set(curve.scene.parameters) | set(posterior.likelihood.noise_parameters(curve.scene.kind))
    own = posterior.curve_columns[posterior.column_curve == i]
    names |= {h for j in own for h in posterior.priors.free[posterior.names[j]].hyper.values()}
    return np.array([j for j in posterior.shared_columns if posterior.names[j] in names], dtype=int)


def _student_t(rng, loc, cov, df, size):
    """Draws (size, n, d) of a multivariate t about each row of ``loc`` (n, d), and their log-density."""
    d = loc.shape[1]
    chol = np.linalg.cholesky(cov)
    normal = rng.standard_normal((size, loc.shape[0], d))
    scale = np.sqrt(df / rng.chisquare(df, (size, loc.shape[0], 1)))
    x = loc + scale * normal @ chol.T
    white = np.linalg.solve(chol, (x - loc).reshape(-1, d).T).T.reshape(x.shape)
    m = np.sum(white ** 2, axis=-1)
    log_density = (special.gammaln((df + d) / 2) - special.gammaln(df / 2) - 0.5 * d * np.log(df * np.pi)
                   - np.sum(np.log(np.diag(chol))) - 0.5 * (df + d) * np.log1p(m / df))
    return x, log_density


class FullPosterior(NamedTuple):
    """What every held-out curve's proposal reads of the full-data posterior (:func:`full_posterior`)."""

    median: np.ndarray  # (k,) physical: the other curves' own coordinates, which a curve's terms do not read
    mean: np.ndarray    # (k,) unconstrained
    cov: np.ndarray     # (k, k) unconstrained


def full_posterior(posterior, draws) -> FullPosterior:
    """The median, and the unconstrained mean and covariance, of draws of the full-data ``posterior``
    (parameter → array; physical units), once for all its held-out curves."""
    X = np.column_stack([np.asarray(draws[n], dtype=float) for n in posterior.names])
    Z = posterior.priors.to_unconstrained(X)
    k = len(posterior.names)
    return FullPosterior(np.median(X, axis=0), Z.mean(axis=0), np.cov(Z, rowvar=False).reshape(k, k))


def heldout_log_density(posterior, full: FullPosterior, train_draws, i: int, seed: int) -> tuple[float, float]:
    """log p(y_i | training data) of curve ``i`` of the full-data
    ``posterior`` (:class:`~uq.sampler.Posterior`), and the Pareto k of its
    importance weights.

    Parameters
    ----------
    posterior : Posterior
        The log-density of every curve (the held-out one among them).
    full : FullPosterior
        :func:`full_posterior` of its draws: the proposal of the curve's own
        parameters is their conditional given the shared ones there.
    train_draws : dict
        Draws of the posterior without the curve (physical units).  A shared
        parameter they lack (no training curve reads it) is drawn from its prior.
    i : int
        The curve's index in ``posterior.likelihood.curves``.
    seed : int
        Of the prior draws and the proposals.
    """
    az = _arviz()
    rng = np.random.default_rng(seed)
    names = posterior.names
    n = np.size(next(iter(train_draws.values())))
    base = np.tile(full.median, (n, 1))
    for j in posterior.shared_columns:
        base[:, j] = train_draws[names[j]] if names[j] in train_draws else posterior.priors.free[names[j]].sample(rng, n)
    Z = posterior.priors.to_unconstrained(base)
    own = posterior.curve_columns[posterior.column_curve == i]
    if not own.size:
        _, per = posterior.terms(Z, curves=[i])
        log_weights = per[:, 0]
    else:
        shared = _relevant_shared(posterior, i)
        mean, cov = full.mean, full.cov
        S = np.ix_(shared, shared)
        gain = np.linalg.lstsq(cov[S], cov[np.ix_(shared, own)], rcond=None)[0].T if shared.size else np.zeros((own.size, 0))
        conditional = cov[np.ix_(own, own)] - gain @ cov[np.ix_(shared, own)] if shared.size else cov[np.ix_(own, own)]
        conditional = 0.5 * (conditional + conditional.T) + 1e-12 * np.eye(own.size)
        loc = mean[own] + (Z[:, shared] - mean[shared]) @ gain.T
        lam, log_q = _student_t(rng, loc, PROPOSAL_SCALE ** 2 * conditional, PROPOSAL_DF, PROPOSALS)
        rows = np.repeat(Z[None], PROPOSALS, axis=0)
        rows[..., own] = lam
        _, per = posterior.terms(rows.reshape(-1, len(names)), curves=[i])
        log_weights = per[:, 0] - log_q.reshape(-1)
    finite = np.isfinite(log_weights)
    if not finite.any():
        return -np.inf, np.inf
    elpd = float(special.logsumexp(log_weights[finite]) - np.log(log_weights.size))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, k = az.psislw(log_weights[finite] - log_weights[finite].max(), reff=1.0)
    return elpd, float(k)


def kfold_elpd(psis, heldout: dict, *, draws: int, unreliable: bool):
    """``arviz.ELPDData`` of a K-fold estimate, in :func:`psis_by_curve`'s
    form so that ``arviz.compare`` ranks and stacks it.

    Parameters
    ----------
    psis : ELPDData
        :func:`psis_by_curve` of the full-data posterior: a measured row keeps its value and k, and its
        ``p_loo + elpd_loo`` is the full posterior's log predictive density, of which ``p_loo`` is the excess.
    heldout : dict
        curve id → (its held-out elpd, the Pareto k of its importance weights).
    draws : int
        Draws behind each held-out density.
    unreliable : bool
        Whether some fold's chain did not converge (the estimate then warns).
    """
    az = _arviz()
    loo_i, k = psis["loo_i"].copy(), psis["pareto_k"].copy()
    for curve, (value, shape) in heldout.items():
        loo_i.loc[{"curve": curve}], k.loc[{"curve": curve}] = value, shape
    values = loo_i.values
    elpd = float(values.sum())
    lppd = float(psis["p_loo"] + psis["elpd_loo"])
    warn = bool(unreliable or np.any(k.values > GOOD_K) or not np.isfinite(elpd))
    return az.ELPDData(
        data=[elpd, float(np.sqrt(values.size * np.var(values))), lppd - elpd, draws, values.size, warn,
              loo_i, k, "log", GOOD_K],
        index=["elpd_loo", "se", "p_loo", "n_samples", "n_data_points", "warning", "loo_i", "pareto_k", "scale",
               "good_k"])
