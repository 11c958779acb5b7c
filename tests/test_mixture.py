"""The Gaussian mixture behind the independence proposals: its fit, and the
exactness of the independence move that draws from it (alone and given held
coordinates)."""
import emcee
import numpy as np
import pytest
from scipy import stats

from silo_uq.uq.sampler.mixture import DEFENSIVE, MAX_DRAWS, GaussianMixture, fit_mixture
from silo_uq.uq.sampler.moves import IndependenceMove

TARGET = GaussianMixture(np.array([0.5, 0.3, 0.2]),
                         np.array([[0.0, 0.0, 0.0, 0.0], [3.0, 1.0, -1.0, 0.5], [-2.0, 2.5, 1.0, -1.0]]),
                         np.array([np.diag([1.0, 0.5, 0.8, 1.2]),
                                   [[0.6, 0.2, 0.0, 0.1], [0.2, 0.4, 0.1, 0.0], [0.0, 0.1, 0.9, 0.2],
                                    [0.1, 0.0, 0.2, 0.7]],
                                   np.diag([0.3, 0.6, 0.4, 0.5])]))


def _draws(mixture, n, rng):
    pick = rng.choice(mixture.components, size=n, p=mixture.weights)
    return np.stack([rng.multivariate_normal(mixture.means[j], mixture.covs[j]) for j in pick])


def test_the_mixture_density_integrates_to_one_and_matches_scipy():
    x = np.random.default_rng(0).standard_normal((50, 4))
    by_scipy = np.log(sum(w * stats.multivariate_normal(m, c).pdf(x)
                          for w, m, c in zip(TARGET.weights, TARGET.means, TARGET.covs)))
    np.testing.assert_allclose(TARGET.logpdf(x), by_scipy, rtol=1e-12)
    one = GaussianMixture(TARGET.weights[:2] / TARGET.weights[:2].sum(), TARGET.means[:2, :1], TARGET.covs[:2, :1, :1])
    grid = np.linspace(-8, 10, 20001)[:, None]
    assert np.trapezoid(np.exp(one.logpdf(grid)), grid[:, 0]) == pytest.approx(1.0, abs=1e-9)


def test_the_fit_finds_the_components_of_a_mixture_and_one_for_a_gaussian():
    """Draws of a 3-component mixture, as 40 walkers of 100 steps: the
    held-out choice gives 3 or more components (not 1 or 2), the fitted
    components (the defensive one set aside) match the target's density to
    within sampling error, and the defensive one is the draws' own Gaussian
    with weight DEFENSIVE; draws of one Gaussian give one component."""
    rng = np.random.default_rng(1)
    chain = _draws(TARGET, 4000, rng).reshape(100, 40, 4)
    fitted = fit_mixture(chain, seed=0)
    assert fitted.components >= 4  # 3 or more, and the defensive one
    flat = chain[::-(-chain[..., 0].size // MAX_DRAWS)].reshape(-1, 4)  # the draws fitted: thinned to MAX_DRAWS
    assert fitted.weights[-1] == pytest.approx(DEFENSIVE)
    assert fitted.means[-1] == pytest.approx(flat.mean(axis=0), rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(fitted.covs[-1], np.cov(flat, rowvar=False), rtol=1e-4, atol=1e-8)
    em = GaussianMixture(fitted.weights[:-1] / (1 - DEFENSIVE), fitted.means[:-1], fitted.covs[:-1])
    test = _draws(TARGET, 4000, rng)
    assert np.mean(em.logpdf(test) - TARGET.logpdf(test)) == pytest.approx(0.0, abs=0.03)
    gaussian = rng.multivariate_normal(np.zeros(4), TARGET.covs[1], size=(100, 40))
    assert fit_mixture(gaussian, seed=0).components == 1
    assert fit_mixture(chain, seed=0).means == pytest.approx(fitted.means)  # the same chain, the same fit


def _run(move, log_prob, start, steps, seed=3):
    sampler = emcee.EnsembleSampler(start.shape[0], start.shape[1], log_prob, vectorize=True, moves=[move])
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(start, steps, progress=False)
    return sampler


@pytest.mark.parametrize("block, given", [(None, ()), ([0, 1], [2, 3]), ([3], [0, 1, 2])])
def test_a_proposal_equal_to_the_target_is_always_accepted(block, given):
    """With Gaussian tails (df → ∞) and no widening, the mixture's
    conditional given the held coordinates is the target's own: the
    Metropolis factor cancels the target ratio exactly and every proposal
    is accepted; a proposal 1.5 times wider is not."""
    rng = np.random.default_rng(2)
    start = _draws(TARGET, 30, rng)
    exact = _run(IndependenceMove(TARGET, df=1e9, block=block, given=given), TARGET.logpdf, start, 60)
    assert exact.acceptance_fraction.mean() > 0.999
    wider = _run(IndependenceMove(TARGET.scaled(1.5), df=1e9, block=block, given=given), TARGET.logpdf, start, 60)
    assert wider.acceptance_fraction.mean() < 0.9


def test_an_imperfect_mixture_proposal_samples_the_target():
    """A two-component fit widened by 1.2 (Student-t, 5 dof) on a
    three-component target, given held coordinates moved by a random walk:
    the chain's means and variances agree with the target's (exact, from
    its parameters)."""
    rng = np.random.default_rng(4)
    rough = fit_mixture(_draws(TARGET, 2000, rng).reshape(50, 40, 4), seed=0, max_components=2).scaled(1.2)
    block_move = IndependenceMove(rough, df=5.0, block=[0, 1], given=[2, 3])
    rest_move = IndependenceMove(rough, df=5.0, block=[2, 3], given=[0, 1])
    sampler = emcee.EnsembleSampler(40, 4, TARGET.logpdf, vectorize=True,
                                    moves=[(block_move, 0.4), (rest_move, 0.4), (emcee.moves.DEMove(), 0.2)])
    sampler.random_state = np.random.RandomState(5).get_state()
    sampler.run_mcmc(_draws(TARGET, 40, rng), 3000, progress=False)
    x = sampler.get_chain(discard=300).reshape(-1, 4)
    mean = TARGET.weights @ TARGET.means
    second = sum(w * (c + np.outer(m, m)) for w, m, c in zip(TARGET.weights, TARGET.means, TARGET.covs))
    variance = np.diag(second) - mean**2
    tau = np.max(emcee.autocorr.integrated_time(sampler.get_chain(discard=300), tol=0))
    se = np.sqrt(variance * tau / x.shape[0])
    assert np.all(np.abs(x.mean(axis=0) - mean) < 5 * se)
    assert x.var(axis=0) == pytest.approx(variance, rel=0.1)


def test_the_independence_share_follows_the_proposals_acceptance():
    """The move counts its own accepted steps (the sampler's acceptance fraction, step for step); the count
    since the last refit sets the independence proposal's share of the next schedule, between the ends of
    DEFAULT_WEIGHTS' range, with differential evolution in the rest."""
    from silo_uq.uq.sampler.schedule import (DEFAULT_WEIGHTS, INDEPENDENCE_ACCEPTANCE, close_acceptance,
                                             count_acceptance, independence_share)

    rng = np.random.default_rng(6)
    move = IndependenceMove(TARGET.scaled(1.5), df=1e9)
    sampler = _run(move, TARGET.logpdf, _draws(TARGET, 30, rng), 40)
    extras = {}
    count_acceptance(extras, [(move, 1.0)])
    assert extras["independence_tally"].tolist() == [round(sampler.acceptance_fraction.sum() * 40), 30 * 40]
    assert move.tally.tolist() == [0, 0]  # counted once
    close_acceptance(extras)
    assert extras["independence_acceptance"] == pytest.approx(sampler.acceptance_fraction.mean())
    assert "independence_tally" not in extras
    untallied = {}  # a schedule without the move (differential evolution alone) keeps no count, and no rate
    count_acceptance(untallied, [(emcee.moves.DEMove(), 1.0)])
    close_acceptance(untallied)
    assert untallied == {}
    low, high = DEFAULT_WEIGHTS["shared"]["independence"]
    assert independence_share(None) == independence_share(np.nan) == independence_share(0.1) == low
    assert independence_share(0.9) == high
    assert low < independence_share(np.mean(INDEPENDENCE_ACCEPTANCE)) < high
