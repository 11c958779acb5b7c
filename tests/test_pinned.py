"""A coordinate pinned on a thin, curved ridge, redrawn on its conditional
(:class:`~uq.sampler.moves.LaplaceDraw`), and how the schedule finds one."""
import emcee
import numpy as np
from scipy import special

from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.sampler import Posterior
from silo_uq.uq.sampler.laplace import map_and_laplace
from silo_uq.uq.sampler.mixture import GaussianMixture
from silo_uq.uq.sampler.moves import GibbsSweep, IndependenceMove, LaplaceDraw

from test_per_curve import gauge_priors, three_curves

CURVE, WIDTH, SKEW = 2.0, 0.05, 3.0  # the ridge y = CURVE·x², its width [y units], the skewness of y about it


def ridge_log_prob(Z):
    """x ~ N(0, 1); y given x at y − CURVE·x² = WIDTH·u, u skew-normal (SKEW): not Gaussian, so a proposal
    from its Laplace approximation is not the conditional and the Metropolis factor must be right."""
    x, y = Z[:, 0], Z[:, 1]
    u = (y - CURVE * x**2) / WIDTH
    return -0.5 * x**2 - 0.5 * u**2 + special.log_ndtr(SKEW * u)


class RidgeTarget:
    """The ridge as :class:`LaplaceDraw` evaluates a posterior: its terms (the whole log-density shared, no curves)."""

    def terms(self, Z, curves=None):
        return ridge_log_prob(Z), np.zeros((Z.shape[0], 0))


def test_the_laplace_draw_samples_a_thin_curved_ridge_exactly():
    """x by an independence proposal, y redrawn from its conditional's Laplace approximation (from a Gaussian
    fit that spreads y over the whole ridge, 80 times its width): the chain holds the ridge's moments, the
    skew-normal mean and variance of y about the ridge included (the proposal is centred at the mode)."""
    delta = SKEW / np.sqrt(1 + SKEW**2)
    offset_mean, offset_variance = delta * np.sqrt(2 / np.pi), 1 - 2 * delta**2 / np.pi
    mean, cov = np.array([0.0, CURVE]), np.diag([1.0, 2 * CURVE**2])  # a Gaussian fitted to the ridge
    draw = LaplaceDraw(RidgeTarget(), 1, [], mean, cov)
    move = IndependenceMove(GaussianMixture.single([0.0], [[1.0]]), block=[0], columns=[0], laplace=draw)
    rng = np.random.default_rng(0)
    start = np.column_stack([rng.standard_normal(40), np.zeros(40)])
    start[:, 1] = CURVE * start[:, 0] ** 2
    sampler = emcee.EnsembleSampler(40, 2, ridge_log_prob, vectorize=True, moves=[move])
    sampler.random_state = np.random.RandomState(1).get_state()
    sampler.run_mcmc(start, 3000, progress=False)
    x, y = sampler.get_chain(discard=200).reshape(-1, 2).T
    assert sampler.acceptance_fraction.mean() > 0.25
    assert abs(np.mean(x**2) - 1) < 0.05
    assert abs(np.mean(y) - CURVE) < 0.1
    offset = (y - CURVE * x**2) / WIDTH
    assert abs(np.mean(offset) - offset_mean) < 0.03, (np.mean(offset), offset_mean)
    assert abs(np.var(offset) / offset_variance - 1) < 0.05, (np.var(offset), offset_variance)


def test_the_laplace_proposal_depends_on_the_other_coordinates_only():
    """Its location and scale are the same whatever the coordinate's own value (the independence proposal's
    condition), and the Newton step brings the location onto the ridge, and its scale to the ridge's width."""
    draw = LaplaceDraw(RidgeTarget(), 1, [], np.array([0.0, CURVE]), np.diag([1.0, 2 * CURVE**2]))
    x = np.linspace(-2, 2, 9)
    here, there = np.column_stack([x, np.zeros(9)]), np.column_stack([x, 5 + x])
    for a, b in zip(draw.laplace(here), draw.laplace(there)):
        np.testing.assert_array_equal(a, b)
    location, scale = draw.laplace(here)
    start = CURVE  # the regression on x of the Gaussian fit: up to 120 widths off the ridge
    assert np.max(np.abs(start - CURVE * x**2)) > 100 * WIDTH
    assert np.all(np.abs(location - CURVE * x**2) < WIDTH)
    assert np.all(scale < 0.1 * np.sqrt(2) * CURVE)


def mixture_posterior():
    curves = three_curves(np.random.default_rng(5))
    return Posterior(Likelihood(curves, gauge_priors()), gauge_priors())


def test_pinned_columns_are_those_a_gaussian_spreads_far_wider_than_the_data_pin():
    """Under the posterior's own Laplace covariance no coordinate is pinned narrower than its regression says;
    with the Kozeny constant's spread ten times as wide it is, and only it."""
    from silo_uq.uq.sampler.schedule import pinned_columns

    post = mixture_posterior()
    z, cov = map_and_laplace(post)
    draws = np.random.default_rng(0).multivariate_normal(z, 0.01 * cov, 16)
    assert pinned_columns(post, draws, cov) == []
    j = post.names.index("kozeny")
    wide = np.ones(z.size)
    wide[j] = 10.0
    assert pinned_columns(post, draws, cov * np.outer(wide, wide)) == [j]


def test_a_sweep_with_a_pinned_coordinate_redraws_it_and_keeps_the_log_probability_exact():
    """With the Kozeny constant pinned, the mixture block's joint move leaves it out of its Gaussian (neither
    proposed nor held) and redraws it on its conditional; each walker's log-probability after a sweep equals the
    posterior's."""
    from emcee.state import State

    from silo_uq.uq.sampler import default_moves, initial_walkers

    post = mixture_posterior()
    z, cov = map_and_laplace(post)
    j = post.names.index("kozeny")
    extras = {"laplace_mean": z, "laplace_cov": cov, "pinned_columns": np.array([j])}
    sweep = next(m for m, _ in default_moves(extras, post) if isinstance(m, GibbsSweep))
    redrawn = [move for move, _, _ in sweep.blocks if getattr(move, "laplace", None) is not None]
    assert len(redrawn) == 1 and redrawn[0].laplace.column == j
    assert j not in redrawn[0].block and j not in redrawn[0].given
    assert {"t0[mixture1]", "phi[mixture1]"} <= {post.names[c] for c in redrawn[0].block}
    rng = np.random.default_rng(2)
    state = State(initial_walkers(post, 12, rng, "map", z, cov))
    state.log_prob = post(state.coords)
    model_stub = type("Model", (), {"random": np.random.RandomState(0)})
    before = state.coords[:, j].copy()
    for _ in range(3):
        state, _ = sweep.propose(model_stub, state)
        np.testing.assert_allclose(state.log_prob, post(state.coords), rtol=1e-12, atol=1e-8)
    assert np.any(state.coords[:, j] != before)


def test_the_laplace_proposal_stays_defined_at_the_edge_of_the_domain():
    """Where a stencil point lies outside the domain (−inf), the proposal takes no Newton step and the
    regression's scale: finite and positive, without a warning (a zero scale would make the move's factor NaN)."""
    import warnings

    class Edged(RidgeTarget):
        def terms(self, Z, curves=None):
            log_prob, own = super().terms(Z)
            return np.where(Z[:, 1] > CURVE + 1e-9, -np.inf, log_prob), own

    draw = LaplaceDraw(Edged(), 1, [], np.array([0.0, CURVE]), np.diag([1.0, 2 * CURVE**2]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        location, scale = draw.laplace(np.array([[0.5, 0.0], [1.0, 0.0]]))
    np.testing.assert_array_equal(location, [CURVE, CURVE])
    np.testing.assert_allclose(scale, LaplaceDraw.WIDTH * np.sqrt(2) * CURVE)
