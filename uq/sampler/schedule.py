"""The default move schedule of the sampler: which emcee moves, with which
weights, for the shape of a posterior (:func:`default_moves`), and how a
schedule is described in a chain's fingerprint (:func:`describe_moves`).

Without per-curve coordinates it mixes an independence Metropolis proposal
from a Student-t mixture fitted to the chain (near-Gaussian posteriors mix in
a few steps; its share follows its acceptance, :func:`independence_share`)
with differential evolution (DE and DE-snooker), which keeps the chain honest
where the posterior is not Gaussian and handles the model's linear trade-offs
(C·φ, Kozeny constant vs d²). With per-curve coordinates (t0 and φ of each
curve, tens of them) it is a Metropolis-within-Gibbs sweep
(:class:`~uq.sampler.moves.GibbsSweep`): the shared parameters in blocks (each
kind's physics, its noise, the hyperparameters) from the Gaussian
approximation's conditional, carrying the per-curve ones along their
regression on them, each curve's opening time along the physics of its
discharge (with few curves, each physics block again jointly with its curves'
own coordinates), and every curve's own coordinates at once, each curve
accepted on its own likelihood; and differential evolution of the shared
coordinates dragging the curves' along.
"""
from __future__ import annotations

import emcee
import numpy as np

from silo_uq import model

from .density import Posterior
from .mixture import GaussianMixture
from .moves import (BlockDEMove, Drag, DraggedWalk, GibbsSweep, IndependenceMove, LaplaceDraw, PerCurveMove,
                    PopulationScaleMove, PriorDraw, TimingDrag, timing_weights)


#: The share of the per-curve moves that are a random walk rather than the independence proposal: the walk
#: finds its way where a curve's posterior is far from Gaussian (iid noise, a sharp opening), the independence
#: proposal crosses a near-Gaussian one in a step.
CURVE_WALK_SHARE = 0.5


#: The share of the Gibbs sweeps that also move each population of fills as a whole (its spread with the
#: fills' φ scaled along, its mean with everything along the regression on it; two whole evaluations), by how
#: well the data pin each fill's φ (:func:`population_share`): every sweep where they pin it loosely against
#: the spread (a funnel, whose neck a chain leaves only with these moves), none where they pin it well (then the
#: scale move is seldom accepted, and the hyperparameters' own block moves φ's mean and spread).
POPULATION_SHARE_PINNED = 0.0


#: A fill's φ is loosely pinned where its conditional sd, given everything else, exceeds this share of the spread.
LOOSELY_PINNED = 0.5



def population_share(posterior: Posterior, mean, cov) -> float:
    """The share of sweeps with the population moves under the Gaussian
    approximation N(``mean``, ``cov``) (unconstrained coordinates): 1 if in
    some population the median over its fills of φ's conditional sd given
    everything else exceeds :data:`LOOSELY_PINNED` times the spread, else
    :data:`POPULATION_SHARE_PINNED`."""
    precision = np.linalg.inv(cov)
    X, log_jacobian = posterior.priors.from_unconstrained_columns(mean[None, :])
    for spread, _, members in posterior.populations:
        sd = np.exp(log_jacobian[0, members]) / np.sqrt(np.diag(precision)[members])
        if np.median(sd) > LOOSELY_PINNED * X[0, spread]:
            return 1.0
    return POPULATION_SHARE_PINNED



def _curve_scales(posterior: Posterior, cov, walk: bool):
    """The scale factor of proposals of the curves' coordinates,
    block-diagonal by curve: the Cholesky factor of each curve's conditional
    covariance given everything else (from the precision matrix of the
    Gaussian approximation), times 2.38/√q for a random walk (q the curve's
    coordinates) or 1.2 for an independence proposal; a 0.1 step in each
    without one."""
    columns = posterior.curve_columns
    if cov is None:
        return 0.1 * np.eye(columns.size)
    precision = np.linalg.inv(cov)[np.ix_(columns, columns)]
    scale = np.zeros((columns.size, columns.size))
    for curve in np.unique(posterior.column_curve):
        own = np.flatnonzero(posterior.column_curve == curve)
        factor = 2.38 / np.sqrt(own.size) if walk else 1.2
        scale[np.ix_(own, own)] = factor * np.linalg.cholesky(np.linalg.inv(precision[np.ix_(own, own)]))
    return scale



#: How much wider than the fitted shape the independence proposals are (each covariance times its square).
PROPOSAL_WIDTH = 1.2


def proposal_shape(extras, posterior: Posterior) -> GaussianMixture:
    """The shape of the independence proposals of the shared coordinates, :data:`PROPOSAL_WIDTH` wider than
    fitted: the Gaussian mixture of the last refit (``extras``' ``mixture_*``), else the Gaussian
    approximation's marginal (Laplace's, or of the draws a chain started from)."""
    if "mixture_weights" in extras:
        fitted = GaussianMixture(extras["mixture_weights"], extras["mixture_means"], extras["mixture_covs"])
    else:
        shared = posterior.shared_columns
        fitted = GaussianMixture.single(extras["laplace_mean"][shared],
                                        np.atleast_2d(extras["laplace_cov"])[np.ix_(shared, shared)])
    return fitted.scaled(PROPOSAL_WIDTH)


#: The most coordinates of the joint proposal of a physics block with the own coordinates (t0, φ) of the curves it
#: moves, from the Gaussian approximation's conditional given everything else.  Where a fill's φ and the bed's
#: resistance pin each other (a mixture's ridge) a move of the physics that carries φ along its linear regression
#: is seldom accepted, and a joint one is; in more dimensions an independence proposal is seldom accepted at all
#: and costs an evaluation of the block's curves each sweep (35 curves: 39% more per step).
JOINT_MAX_COORDINATES = 12


#: Draws behind the opening times' weights (:func:`~uq.sampler.moves.timing_weights`): of the Gaussian
#: approximation before the chain has any, then evenly spaced draws of the chain at each refit (or of the draws a
#: chain started from).
TIMING_DRAWS = 1000


#: A physics coordinate is redrawn on its conditional (:class:`~uq.sampler.moves.LaplaceDraw`) in its block's joint
#: move where the data pin it, given everything else, more than this many times as narrowly (in variance) as its
#: linear regression on the others says: a thin, curved ridge, which a Gaussian fitted to the chain spreads over.
PINNED_RATIO = 10.0

#: The chain's draws at which that ratio is measured (evenly spaced; the median is taken).
PINNED_DRAWS = 16


def _evenly(draws, most: int):
    draws = np.asarray(draws)
    return draws[np.linspace(0, draws.shape[0] - 1, min(most, draws.shape[0])).round().astype(int)]


def _is_noise(posterior: Posterior, block) -> bool:
    noise = {n for kind in model.KINDS for n in posterior.likelihood.noise_parameters(kind)}
    return {posterior.names[j] for j in block} <= noise


def pinned_columns(posterior: Posterior, draws, cov) -> list[int]:
    """Of each physics block, the coordinate with the largest ratio of its local conditional precision
    (−∂²log p/∂z², central differences, median over :data:`PINNED_DRAWS` of ``draws``) to that of its linear
    regression on the others under ``cov`` (1/(Σ⁻¹)_jj), where that ratio exceeds :data:`PINNED_RATIO`."""
    draws = _evenly(draws, PINNED_DRAWS)
    linear_variance = 1.0 / np.diag(np.linalg.inv(cov))
    candidates = [j for block, hyper in zip(posterior.shared_blocks, posterior.hyper_only)
                  if not hyper and not _is_noise(posterior, block) for j in block]
    if not candidates:
        return []
    rows = []
    for j in candidates:
        h = LaplaceDraw.STEP * np.sqrt(linear_variance[j])
        for shift in (-h, 0.0, h):
            moved = draws.copy()
            moved[:, j] += shift
            rows.append(moved)
    f = posterior(np.concatenate(rows)).reshape(len(candidates), 3, -1)
    h = LaplaceDraw.STEP * np.sqrt(linear_variance[candidates])
    with np.errstate(invalid="ignore"):
        curvature = (f[:, 2] - 2 * f[:, 1] + f[:, 0]) / h[:, None] ** 2
    ratio = {j: -np.median(c[np.isfinite(c)]) * linear_variance[j]  # a draw at the domain's edge is left out
             for j, c in zip(candidates, curvature) if np.isfinite(c).any()}
    pinned = []
    for block, hyper in zip(posterior.shared_blocks, posterior.hyper_only):
        mine = [j for j in block if j in ratio]
        if mine and max(ratio[j] for j in mine) > PINNED_RATIO:
            pinned.append(int(max(mine, key=ratio.get)))
    return pinned


def record_draw_shape(extras: dict, posterior: Posterior, draws) -> None:
    """Store in ``extras`` what the schedule takes from ``draws`` (unconstrained rows of the chain, or of the draws
    it starts from): the opening times' weights (among at most :data:`TIMING_DRAWS`, evenly spaced), as an (m, 2)
    array of [column, weight], and with per-curve coordinates (whose schedule has the joint moves) the coordinates
    :func:`pinned_columns` finds under the draws' covariance."""
    weights = timing_weights(posterior, _evenly(draws, TIMING_DRAWS))
    if weights:
        extras["timing_weights"] = np.array(list(weights.items()), dtype=float)
    if posterior.has_curve_coordinates:
        extras["pinned_columns"] = np.array(pinned_columns(posterior, draws, np.cov(np.asarray(draws), rowvar=False)),
                                            dtype=int)


def opening_time_weights(extras, posterior: Posterior) -> dict:
    """The opening times' weights of the schedule: those stored by :func:`record_draw_shape`, else among
    :data:`TIMING_DRAWS` draws of the Gaussian approximation (a fixed seed: the same weights for the same one)."""
    if "timing_weights" in extras:
        return {int(column): float(w) for column, w in extras["timing_weights"]}
    draws = np.random.default_rng(0).multivariate_normal(extras["laplace_mean"], extras["laplace_cov"],
                                                         size=TIMING_DRAWS)
    return timing_weights(posterior, draws)


#: The weights of the default schedule (:func:`default_moves`), by the
#: posterior's shape: shared coordinates only, before and after a Gaussian
#: approximation is known (a share of prior draws where the physics may
#: leave a parameter at its prior), and with per-curve coordinates.
DEFAULT_WEIGHTS = {
    "shared, no approximation": {"de": 0.8, "de_snooker": 0.2},
    # the independence proposal's share runs over this range with its acceptance (:func:`independence_share`);
    # DE and DE-snooker share the rest
    "shared": {"independence": [0.5, 0.9], "de": 0.8, "de_snooker": 0.2, "prior_draw_share": 0.1},
    "per curve, no approximation": {"block_de": 0.5, "per_curve_walk": 0.5},
    "per curve": {"gibbs_sweep": 0.9, "block_de": 0.1},
}



#: The acceptance rates of the independence proposal (since the last refit) over which its share of the steps
#: runs from the lower to the upper end of ``DEFAULT_WEIGHTS["shared"]["independence"]``.  A proposal accepted
#: half the time gives nearly independent draws in two steps, and differential evolution mixes far slower there
#: (the bundled set: 11–12 bulk ESS per kept step at a 0.9 share, 4.5–7 at 0.5); one accepted a fifth of the
#: time or less (a curved ridge, a variant's tail) leaves the exploring to differential evolution.
INDEPENDENCE_ACCEPTANCE = (0.3, 0.5)


def independence_share(acceptance) -> float:
    """The independence proposal's share of the steps without per-curve coordinates, given its acceptance rate
    since the last refit (None or NaN before it is known: the lower end)."""
    low, high = DEFAULT_WEIGHTS["shared"]["independence"]
    if acceptance is None or not np.isfinite(acceptance):
        return float(low)
    return float(np.interp(acceptance, INDEPENDENCE_ACCEPTANCE, (low, high)))


def count_acceptance(extras: dict, moves) -> None:
    """Add the tallies of the :class:`~uq.sampler.moves.IndependenceMove` steps of ``moves`` (an emcee schedule)
    since the last call to ``extras["independence_tally"]`` ([accepted, proposed]), resetting them: the chain
    store keeps them, so a resumed chain refits as an uninterrupted one does.  A schedule without such a step
    (differential evolution alone, the Gibbs sweeps of per-curve coordinates) keeps no tally."""
    independence = [move for move, _ in moves if isinstance(move, IndependenceMove)]
    if not independence:
        return
    total = np.asarray(extras.get("independence_tally", np.zeros(2, dtype=int)), dtype=int)
    for move in independence:
        total = total + move.tally
        move.tally[:] = 0
    extras["independence_tally"] = total


def close_acceptance(extras: dict) -> None:
    """At a refit: the independence proposal's acceptance rate since the last one (NaN if it made no step) as
    ``extras["independence_acceptance"]``, and a new tally; nothing where no tally was kept."""
    if "independence_tally" not in extras:
        return
    accepted, proposed = extras.pop("independence_tally")
    extras["independence_acceptance"] = np.float64(accepted / proposed if proposed else np.nan)


def _joint_move(posterior: Posterior, joint, curves, mean, cov, pinned) -> IndependenceMove:
    """The joint move of a physics block with its curves' own coordinates ``joint``, from the Gaussian
    approximation's conditional given everything else; a coordinate of it in ``pinned`` is left out of that
    Gaussian and redrawn on its conditional (:class:`~uq.sampler.moves.LaplaceDraw`) instead."""
    given = np.setdiff1d(np.arange(mean.size), joint)
    if not len(pinned):
        return IndependenceMove(GaussianMixture.single(mean, cov).scaled(PROPOSAL_WIDTH), block=joint, given=given)
    column = int(pinned[0])
    keep = np.setdiff1d(np.arange(mean.size), [column])
    shape = GaussianMixture.single(mean[keep], cov[np.ix_(keep, keep)]).scaled(PROPOSAL_WIDTH)
    return IndependenceMove(shape, block=np.setdiff1d(joint, [column]), given=given, columns=keep,
                            laplace=LaplaceDraw(posterior, column, curves, mean, cov))


def default_moves(extras, posterior: Posterior) -> list:
    """The move mixture: independence proposals (when a proposal is known)
    and differential evolution; with per-curve coordinates, a
    :class:`~uq.sampler.moves.GibbsSweep` (every block of shared coordinates, then
    every curve's own, by independence proposals; 90% of the steps) and
    differential evolution of the shared coordinates dragging the curves'
    along (10%); without a Gaussian approximation, that and a random walk of
    every curve's own (:data:`DEFAULT_WEIGHTS`).  ``benchmarks/lablike_sampler.py``
    measures the schedule against emcee's stretch move."""
    if not posterior.has_curve_coordinates:
        if "laplace_cov" not in extras:
            w = DEFAULT_WEIGHTS["shared, no approximation"]
            return [(emcee.moves.DEMove(), w["de"]), (emcee.moves.DESnookerMove(), w["de_snooker"])]
        w = DEFAULT_WEIGHTS["shared"]
        independence = IndependenceMove(proposal_shape(extras, posterior))
        share = independence_share(extras.get("independence_acceptance"))
        moves = [(independence, share), (emcee.moves.DEMove(), (1 - share) * w["de"]),
                 (emcee.moves.DESnookerMove(), (1 - share) * w["de_snooker"])]
        if posterior.prior_drawn:
            drawn = PriorDraw(posterior.priors, [j for j, _ in posterior.prior_drawn])
            share = w["prior_draw_share"]
            moves = [(move, (1 - share) * weight) for move, weight in moves] + [(drawn, share)]
        return moves
    shared, own, cov = posterior.shared_columns, posterior.curve_columns, extras.get("laplace_cov")
    if cov is None:
        walk = PerCurveMove(posterior, own, posterior.column_curve, _curve_scales(posterior, cov, walk=True))
        w = DEFAULT_WEIGHTS["per curve, no approximation"]
        return [(BlockDEMove(shared), w["block_de"]), (walk, w["per_curve_walk"])]
    drag = Drag(shared, own, cov)
    mean = extras["laplace_mean"]
    shape = proposal_shape(extras, posterior)

    independent = PerCurveMove(posterior, own, posterior.column_curve, _curve_scales(posterior, cov, walk=False),
                               center=lambda Z: drag.location(mean, Z),
                               walk=_curve_scales(posterior, cov, walk=True), walk_share=CURVE_WALK_SHARE)
    weights = opening_time_weights(extras, posterior)
    pinned = extras.get("pinned_columns", np.zeros(0, dtype=int))
    blocks = []
    for block, curves, hyper in zip(posterior.shared_blocks, posterior.block_curves, posterior.hyper_only):
        # The hyperparameters move alone: φ of each fill is pinned by its curve's initial mass, so their
        # regression on the hyperparameters gains little and a move then costs no simulation.
        if hyper:
            blocks.append((IndependenceMove(shape, block=block, given=np.setdiff1d(shared, block), columns=shared),
                           curves, hyper))
            continue
        # The opening times of the curves whose physics the block moves follow the physics (TimingDrag); the
        # other per-curve coordinates follow their linear regression.  A block of noise parameters moves
        # alone: the curves' own coordinates hardly depend on it, and then the move simulates nothing (the
        # likelihood's SimulationMemo holds the current state's curves).
        names = {posterior.names[j] for j in block}
        timing = TimingDrag(posterior, [i for i in curves
                                        if names & set(posterior.likelihood.curves[i].scene.parameters)], weights)
        noise = _is_noise(posterior, block)
        theirs = own[np.isin(posterior.column_curve, curves)]  # the own coordinates of the block's curves
        carried = [] if noise else np.setdiff1d(theirs, timing.columns)
        blocks.append((IndependenceMove(shape, block=block, given=np.setdiff1d(shared, block), columns=shared,
                                        drag=drag.restricted(block, carried), timing=timing), curves, hyper))
        joint = np.concatenate([block, theirs])
        if not noise and joint.size <= JOINT_MAX_COORDINATES:
            blocks.append((_joint_move(posterior, joint, curves, mean, cov, np.intersect1d(block, pinned)),
                           curves, hyper))
    # A parameter the data may leave at its prior is drawn from it as well (its own block of the sweep).
    blocks += [(PriorDraw(posterior.priors, [j]), curves, False) for j, curves in posterior.prior_drawn]
    # Each population's spread with its members scaled along (the funnel of few fills, see the move), and its
    # mean with everything else along the regression on it.
    population = []
    every_curve = np.arange(len(posterior.likelihood.curves))
    for spread, mean_column, members in posterior.populations:
        physics = np.setdiff1d(shared, [spread, mean_column])
        scale = PopulationScaleMove(posterior.priors, spread, mean_column, members, drag=Drag(members, physics, cov))
        population += [(scale, every_curve, False), (DraggedWalk([mean_column], cov), every_curve, False)]
    timing = TimingDrag(posterior, range(len(posterior.likelihood.curves)), weights)
    de = BlockDEMove(shared, drag.restricted(shared, np.setdiff1d(own, timing.columns)), timing=timing)
    sweep = GibbsSweep(posterior, blocks, [independent], population, population_share(posterior, mean, cov))
    w = DEFAULT_WEIGHTS["per curve"]
    return [(sweep, w["gibbs_sweep"]), (de, w["block_de"])]



def describe_moves(moves=None, per_curve: bool = False) -> list:
    """What identifies a move schedule: [qualified class name, weight] of
    each move of ``moves``, or for the default schedule its function and
    weights (:data:`DEFAULT_WEIGHTS`) and the shape of its proposals (:func:`proposal_shape`), those of the
    posteriors with per-curve coordinates if ``per_curve``, else of those without."""
    if moves is None:
        weights = {key: w for key, w in DEFAULT_WEIGHTS.items() if key.startswith("per curve") == per_curve}
        shape = {"proposal_shape": "gaussian mixture", "proposal_width": PROPOSAL_WIDTH}
        if per_curve:
            shape |= {"opening_time_weights": "chain draws", "joint_max_coordinates": JOINT_MAX_COORDINATES,
                      "pinned_ratio": PINNED_RATIO}
        else:
            shape |= {"independence_acceptance": list(INDEPENDENCE_ACCEPTANCE)}
        return [f"{default_moves.__module__}.{default_moves.__qualname__}", weights, shape]
    return [[f"{type(move).__module__}.{type(move).__qualname__}", float(weight)] for move, weight in moves]
