"""A Gaussian mixture fitted to a chain, the shape behind the independence
proposals (:class:`~uq.sampler.moves.IndependenceMove`) once the chain has
run a while.

One Gaussian cannot follow the curved ridge of the bed's resistance
(K·φ²/(1 − φ)³ is what the data pin, and the bijections bend it) or the
long tail of a parameter piled against a prior bound, and an independence
proposal from it is accepted a quarter of the time or less.  A mixture of
a few Gaussians follows both.  The number of components is chosen by how
well a mixture fitted to half the walkers predicts the other half (the
walkers are independent chains, so this is a held-out likelihood), then
the mixture is fitted to all of them by EM.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import logsumexp

#: Most components tried.
MAX_COMPONENTS = 6
#: Fewest draws per component and coordinate: fewer components are tried where the chain is short.
DRAWS_PER_PARAMETER = 2
#: EM stops when the mean log-likelihood gains less than this, or after EM_STEPS steps.
EM_TOLERANCE, EM_STEPS = 1e-4, 100
#: Most draws a mixture is fitted to: a longer chain is thinned evenly in steps (its neighbours are alike).
MAX_DRAWS = 2000
#: The weight of the draws' own Gaussian (their mean and covariance) in a mixture of several components: a
#: defensive component, so that no region the chain reaches is proposed much less often than one Gaussian
#: proposes it (an independence proposal whose tails are too thin there leaves walkers stuck for hundreds of
#: steps).
DEFENSIVE = 0.25
#: Added to each component's covariance, in units of the draws' own covariance (keeps a component proper).
RIDGE = 1e-6


@dataclass(frozen=True)
class GaussianMixture:
    """Σ_j w_j N(μ_j, Σ_j) in the sampler's unconstrained coordinates.

    Attributes
    ----------
    weights : ndarray
        (m,), summing to one.
    means : ndarray
        (m, k).
    covs : ndarray
        (m, k, k).
    """

    weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray

    @classmethod
    def single(cls, mean, cov) -> GaussianMixture:
        """The one-component mixture N(``mean``, ``cov``)."""
        mean = np.asarray(mean, dtype=float)
        return cls(np.ones(1), mean[None, :], np.atleast_2d(np.asarray(cov, dtype=float))[None])

    @property
    def components(self) -> int:
        return self.weights.size

    def scaled(self, factor: float) -> GaussianMixture:
        """The mixture with every covariance times ``factor``² (a proposal a little wider than the fit)."""
        return GaussianMixture(self.weights, self.means, factor**2 * self.covs)

    def logpdf(self, x) -> np.ndarray:
        """log density at the rows of ``x`` (n, k)."""
        return logsumexp(_component_logpdf(np.atleast_2d(x), self.means, self.covs) + np.log(self.weights), axis=1)


def _component_logpdf(x, means, covs):
    """(n, m): log N(x_i; μ_j, Σ_j)."""
    out = np.empty((x.shape[0], means.shape[0]))
    for j, (mean, cov) in enumerate(zip(means, covs)):
        chol = np.linalg.cholesky(cov)
        d = np.linalg.solve(chol, (x - mean).T)
        out[:, j] = -0.5 * np.sum(d * d, axis=0) - np.log(np.diag(chol)).sum() - 0.5 * mean.size * np.log(2 * np.pi)
    return out


def _em(x, components: int, rng) -> GaussianMixture:
    """EM from k-means++ seeds: the mixture of ``x`` (whitened draws)."""
    n, k = x.shape
    seeds = [x[rng.integers(n)]]
    for _ in range(1, components):
        distance = np.min([np.sum((x - s) ** 2, axis=1) for s in seeds], axis=0)
        seeds.append(x[rng.choice(n, p=distance / distance.sum())])
    means = np.array(seeds)
    covs = np.repeat(np.eye(k)[None], components, axis=0)
    weights = np.full(components, 1.0 / components)
    previous = -np.inf
    for _ in range(EM_STEPS):
        joint = _component_logpdf(x, means, covs) + np.log(weights)
        total = logsumexp(joint, axis=1)
        mean_loglik = float(total.mean())
        if mean_loglik - previous < EM_TOLERANCE:
            break
        previous = mean_loglik
        share = np.exp(joint - total[:, None])
        counts = share.sum(axis=0) + 1e-300
        weights = counts / n
        means = share.T @ x / counts[:, None]
        for j in range(components):
            d = x - means[j]
            covs[j] = (share[:, j, None] * d).T @ d / counts[j] + RIDGE * np.eye(k)
    return GaussianMixture(weights, means, covs)


def fit_mixture(chain, seed: int = 0, max_components: int = MAX_COMPONENTS) -> GaussianMixture:
    """The Gaussian mixture of the draws ``chain`` (steps, walkers, k).

    Parameters
    ----------
    chain : array
        Draws of the unconstrained coordinates, (steps, walkers, k), at least two walkers.
    seed : int
        Seeds EM's starting points (the same chain gives the same mixture).
    max_components : int
        Most components tried.

    Returns
    -------
    GaussianMixture
        Of the number of components beyond which one more, fitted to every
        other walker, predicts the remaining ones worse (both halves each
        way); fitted to at most :data:`MAX_DRAWS` draws, the chain thinned
        evenly; with more than one, the draws' own Gaussian joins them with
        the weight :data:`DEFENSIVE`.
    """
    chain = np.asarray(chain, dtype=float)
    chain = chain[::max(1, -(-chain.shape[0] * chain.shape[1] // MAX_DRAWS))]
    steps, walkers, k = chain.shape
    flat = chain.reshape(-1, k)
    center = flat.mean(axis=0)
    cov = np.atleast_2d(np.cov(flat, rowvar=False))
    chol = np.linalg.cholesky(cov + RIDGE * np.diag(np.diag(cov)))
    white = np.linalg.solve(chol, (chain - center).reshape(-1, k).T).T.reshape(steps, walkers, k)
    halves = [white[:, 0::2].reshape(-1, k), white[:, 1::2].reshape(-1, k)]
    most = max(1, min(max_components, min(h.shape[0] for h in halves) // (DRAWS_PER_PARAMETER * (k + 1) * (k + 2) // 2)))
    rng = np.random.default_rng(seed)
    scores = []
    for m in range(1, most + 1):  # until a component more predicts the held-out walkers worse
        score = 0.0
        for fit, held in (halves, halves[::-1]):
            mixture = _em(fit, m, rng)
            score += float(mixture.logpdf(held).sum())
        if scores and score <= scores[-1]:
            break
        scores.append(score)
    best = _em(white.reshape(-1, k), len(scores), rng)
    if best.components > 1:  # with the draws' own Gaussian (whitened: N(0, I)) as a defensive component
        best = GaussianMixture(np.append((1 - DEFENSIVE) * best.weights, DEFENSIVE),
                               np.vstack([best.means, np.zeros(k)]), np.concatenate([best.covs, np.eye(k)[None]]))
    # back to the sampler's coordinates: x = center + L·w
    return GaussianMixture(best.weights, center + best.means @ chol.T, chol @ best.covs @ chol.T)
