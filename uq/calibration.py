"""MCMC calibration with emcee: the joint posterior of the physical and noise
parameters given a set of digitized curves.

The sampler works in the unconstrained coordinates of the priors' bijections
(log-Jacobian included) and evaluates every walker in one vectorized call
(the curves split over processes with ``workers``). With per-curve
parameters (t0 and φ of each curve, tens of coordinates) it is a
Metropolis-within-Gibbs scheme of emcee moves (:mod:`uq.moves`): the shared
parameters in blocks (each kind's physics, its noise, the hyperparameters),
from the Gaussian approximation's conditional and carrying the per-curve
ones along their regression on them, each curve's opening time along the
physics of its discharge (the hyperparameters alone, which changes priors
only), and every curve's own coordinates at once, each curve accepted on its
own likelihood.

From the maximum a posteriori point (L-BFGS-B on the unconstrained
log-posterior, gradients by central differences in one batch; see
:mod:`uq.laplace`) it builds the Laplace approximation (Hessian by central
differences, one batch).  Without per-curve parameters it mixes three
moves: an independence Metropolis proposal from a Student-t around it (50%;
near-Gaussian posteriors mix in a few steps), and differential evolution
(DE 40%, DE-snooker 10%), which keeps the chain honest where the posterior
is not Gaussian and handles the model's linear trade-offs (C·φ, Kozeny
constant vs d²).  Walkers start in a small ball (a tenth of the Laplace
standard deviations) around the MAP, or from prior draws (then DE moves only
until the proposal is first fitted to the chain, see :func:`calibrate`).  It
stops once the chain is longer than ``tau_multiple`` integrated
autocorrelation times and R-hat and ESS reach their targets, or at
``max_steps``; then it drops 5·τ of burn-in and thins by τ/2.
"""
from __future__ import annotations

import hashlib
import json
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import emcee
import numpy as np

from silo_uq import model

from .chainstore import ResumableBackend
from .convergence import burn_and_thin, diagnostics
from .curves import curves_digest
from .executor import ForkedWorker
from .laplace import map_and_laplace
from .likelihood import Likelihood, SimulationMemo
from .moves import (BlockDEMove, Drag, DraggedWalk, GibbsSweep, IndependenceMove, PerCurveMove, PopulationScaleMove,
                    PriorDraw, TimingDrag, timing_weights)
from .priors import PriorSet, split_per_curve


class Posterior:
    """log p(z | data) in unconstrained coordinates z, vectorized over rows.

    The coordinates are the shared parameters (physics, noise and the
    hyperparameters of per-curve priors) and then each curve's own ones
    (``t0[<curve id>]``, ``phi[<curve id>]``): ``curve_columns`` indexes the
    latter and ``column_curve`` gives the curve of each, ``shared_columns``
    indexes the former.
    """

    def __init__(self, likelihood: Likelihood, priors: PriorSet):
        self.likelihood = likelihood
        ids = [c.id for c in likelihood.curves]
        hyper = [h for p in priors.per_curve.values() for h in p.hyper.values()]
        self.priors = priors.sampled_per_curve(ids).subset(tuple(likelihood.parameters) + tuple(hyper))
        self.names = self.priors.names
        owner = [ids.index(split_per_curve(n)[1]) if split_per_curve(n) else -1 for n in self.names]
        self.curve_columns = np.flatnonzero(np.array(owner) >= 0)
        self.column_curve = np.array(owner, dtype=int)[self.curve_columns]
        self.shared_columns = np.flatnonzero(np.array(owner) < 0)
        #: Groups of shared coordinates moved together: the physics of each
        #: scene kind, its noise, and the hyperparameters.
        self.shared_blocks = _shared_blocks(self.names, self.shared_columns, likelihood, hyper)
        #: Per block, the curves whose terms it changes (their physics, noise or own priors use it).
        self.block_curves = [self._touched(block) for block in self.shared_blocks]
        #: Per block, whether it holds hyperparameters only: moved alone, it changes prior terms only.
        self.hyper_only = [all(self.names[j] in hyper for j in block) for block in self.shared_blocks]
        #: Per hierarchical prior with a free spread: (the spread's column, the mean's column, the members'
        #: columns), for :class:`~uq.moves.PopulationScaleMove`.
        self.populations = self._populations()
        #: Per shared parameter that some curve's physics may leave at its prior (its ``PRIOR_DRAWN``): (its
        #: column, the curves it acts on), for :class:`~uq.moves.PriorDraw`.
        self.prior_drawn = [(j, self._touched([j])) for j in self.shared_columns
                            if any(self.names[j] in getattr(c.scene.physics, "PRIOR_DRAWN", ())
                                   for c in likelihood.curves)]
        # The likelihood of each set of curves evaluated alone (a block's, a worker's share of one), made at
        # its first use; all share one memo of simulated curves: a move of the noise alone simulates nothing.
        self._partial: dict[tuple, Likelihood] = {}
        likelihood.memo = SimulationMemo()
        self._split = None  # (groups of curves, a worker process for each group but the first) in parallel()

    def _touched(self, block):
        names = {self.names[j] for j in block}
        hyper = {name for name, p in self.priors.free.items() if names & set(p.hyper.values())}
        touched = []
        for i, c in enumerate(self.likelihood.curves):
            uses = set(c.scene.parameters) | set(self.likelihood.noise_parameters(c.scene.kind))
            own = {self.names[j] for j in self.curve_columns[self.column_curve == i]}
            if names & uses or own & hyper:
                touched.append(i)
        return np.array(touched, dtype=int)

    def _populations(self):
        groups = {}
        for j in self.curve_columns:
            hyper = self.priors.free[self.names[j]].hyper
            if "sd" in hyper and hyper["sd"] in self.names and hyper.get("mean") in self.names:
                groups.setdefault((hyper["sd"], hyper["mean"]), []).append(j)
        return [(self.names.index(sd), self.names.index(mean), np.array(members))
                for (sd, mean), members in groups.items()]

    def physical(self, Z):
        return self.priors.from_unconstrained(Z)[0]

    @contextmanager
    def parallel(self, workers: int):
        """Within the block, :meth:`terms` splits the curves into ``workers``
        groups of about equal cost (:func:`split_curves`): this process
        evaluates the first, one forked process each of the others, every
        group always in the same process, so that each memo of simulated
        curves keeps its hits.  An evaluation's cost is per curve; each
        process evaluates every row of its curves.  The numbers agree with
        one process's to rounding (~1e-13 in the log-density: a likelihood of
        fewer curves sums its points in other batches), so a Metropolis
        decision could differ with ``workers`` about once in 10¹³.  With one
        curve there is nothing to split."""
        groups = split_curves(self.likelihood.curves, workers)
        if len(groups) <= 1:
            yield self
            return
        _IN_WORKERS[id(self)] = self  # inherited by the processes forked below
        try:
            with ExitStack() as stack:
                workers = [stack.enter_context(ForkedWorker(_terms_in_worker)) for _ in groups[1:]]
                self._split = (groups, workers)
                yield self
        finally:
            self._split = None
            del _IN_WORKERS[id(self)]

    def _key(self, curves):
        """How :meth:`_local_terms` names a set of curves: None for all, in order."""
        curves = np.asarray(curves, dtype=int)
        return None if np.array_equal(curves, np.arange(len(self.likelihood.curves))) else tuple(curves.tolist())

    def terms(self, Z, curves=None):
        """The log-posterior split as (shared (n,), per curve (n, curves)):
        the shared coordinates' log prior and log-Jacobian, and for each curve
        its log-likelihood plus its own coordinates' terms (a hierarchical
        prior's given the row's hyperparameters); −inf outside the support or
        the model's domain (a row outside it for any curve is −inf for every
        one).  With ``curves`` (one of ``block_curves``), the terms of those
        curves only, the others not evaluated."""
        Z = np.atleast_2d(Z)
        selected = np.arange(len(self.likelihood.curves)) if curves is None else np.asarray(curves, dtype=int)
        if self._split is None:
            return self._local_terms(Z, self._key(selected))
        groups, workers = self._split
        shares = [np.isin(selected, group) for group in groups]
        busy = [g for g, share in enumerate(shares) if g and share.any()]
        for g in busy:
            workers[g - 1].send((id(self), Z, self._key(selected[shares[g]])))
        done = {0: self._local_terms(Z, self._key(selected[shares[0]]))} if shares[0].any() else {}
        done |= {g: workers[g - 1].receive() for g in busy}
        per_curve = np.empty((Z.shape[0], selected.size))
        for g, (_, part) in done.items():
            per_curve[:, shares[g]] = part
        shared = next(iter(done.values()))[0]  # every process has the same prior terms
        return shared, np.where(np.all(np.isfinite(per_curve), axis=1, keepdims=True), per_curve, -np.inf)

    def prior_terms(self, Z, curves=None):
        """The priors' part of :meth:`terms` (no likelihood): the shared
        coordinates' log prior and log-Jacobian (n,), and each curve's own
        coordinates' (n, curves), of the curves ``curves`` (all by default)."""
        X, shared, per_curve = self._prior_terms(np.atleast_2d(Z))
        return shared, (per_curve if curves is None else per_curve[:, curves])

    def _prior_terms(self, Z):
        X, log_jacobian = self.priors.from_unconstrained_columns(Z)
        with np.errstate(invalid="ignore"):
            own = self.priors.logpdf_columns(X) + log_jacobian
        shared = own[:, self.shared_columns].sum(axis=1)
        per_curve = np.zeros((len(self.likelihood.curves), Z.shape[0]))
        np.add.at(per_curve, self.column_curve, np.nan_to_num(own[:, self.curve_columns], nan=-np.inf).T)
        # summed in a fixed order: the same numbers whatever the batch
        return X, np.where(np.isfinite(shared), shared, -np.inf), per_curve.T

    def _local_terms(self, Z, key=None):
        X, shared, per_curve = self._prior_terms(Z)
        likelihood = self.likelihood
        if key is not None:
            if key not in self._partial:
                self._partial[key] = Likelihood([likelihood.curves[i] for i in key], likelihood.priors,
                                                errors_in_variables=likelihood.errors_in_variables)
                self._partial[key].memo = likelihood.memo
            per_curve, likelihood = per_curve[:, list(key)], self._partial[key]
        ok = np.isfinite(shared) & np.all(np.isfinite(per_curve), axis=1)
        out = np.full(per_curve.shape, -np.inf)
        if ok.any():
            out[ok] = per_curve[ok] + likelihood.per_curve(self.priors.as_params(X[ok]))
        return shared, np.where(np.isfinite(out), out, -np.inf)

    def __call__(self, Z):
        shared, per_curve = self.terms(Z)
        out = shared + per_curve.sum(axis=1)
        return np.where(np.isfinite(out), out, -np.inf)


@dataclass(frozen=True)
class Check:
    """What one convergence check saw (``calibrate``'s ``progress`` gets one
    after each): the step, the largest τ [steps], the largest split R-hat
    and the smallest bulk ESS of the chain kept so far (NaN before there is
    one), and the step at which the chain is expected to converge, from how
    τ and the ESS grow (a refit still to come restarts the kept chain)."""

    step: int
    max_steps: int
    tau: float
    rhat: float
    ess: float
    expected_steps: int
    converged: bool


def _expected_steps(step, segment_start, tau, rhat, ess, walkers, adapt_at, tau_multiple, rhat_max, min_ess,
                    check_every):
    """The step at which the chain should meet the criteria of
    :func:`calibrate`, if τ and the ESS per step stay as they are and
    R-hat − 1 falls as 1/(kept length)."""
    length = step - segment_start
    tau = float(np.max(tau))
    if not np.isfinite(tau):
        return step + 2 * check_every
    burn = min(5 * tau, length / 2)
    kept = max(length - burn, 1.0)
    per_step = ess / kept if np.isfinite(ess) and ess > 0 else walkers / tau
    after_burn = max(min_ess / per_step, kept * (rhat - 1) / (rhat_max - 1) if np.isfinite(rhat) else 0.0)
    later = [a for a in adapt_at if a > step]
    if later:  # the kept chain starts again at the last refit
        return int(max(later) + max(tau_multiple * tau, 5 * tau + after_burn))
    return int(segment_start + max(tau_multiple * tau, burn + after_burn, length + check_every))


@dataclass
class CalibrationResult:
    """Samples kept after burn-in and thinning, in physical units."""

    names: tuple[str, ...]
    samples: np.ndarray        # (draws, walkers, k)
    log_prob: np.ndarray       # (draws, walkers)
    tau: np.ndarray            # (k,) integrated autocorrelation time [steps]
    steps: int
    burn: int
    thin: int
    converged: bool
    acceptance: float
    resumed_from: int = 0
    notes: list[str] = field(default_factory=list)


def _shared_blocks(names, shared, likelihood, hyper):
    curves = likelihood.curves
    groups = []
    for kind in dict.fromkeys(c.scene.kind for c in curves):
        physics = {n for c in curves if c.scene.kind == kind for n in c.scene.parameters}
        groups.append([j for j in shared if names[j] in physics])
        groups.append([j for j in shared if names[j] in likelihood.noise_parameters(kind)])
    groups.append([j for j in shared if names[j] in hyper])
    covered = {j for g in groups for j in g}
    groups.append([j for j in shared if j not in covered])
    groups = [g for g in groups if g]
    # a group inside another (water's C_d within the mixture's C_d, K, β) moves with it
    return [np.array(g) for i, g in enumerate(groups)
            if not any(set(g) < set(h) or (set(g) == set(h) and k < i) for k, h in enumerate(groups) if k != i)]


#: The share of the per-curve moves that are a random walk rather than the independence proposal: the walk
#: finds its way where a curve's posterior is far from Gaussian (iid noise, a sharp opening), the independence
#: proposal crosses a near-Gaussian one in a step (benchmarks/lablike_sampler.py).
CURVE_WALK_SHARE = 0.5

#: The steps at which the proposals are refitted to the chain (see :func:`calibrate`): once, early, with the
#: few shared coordinates only; with per-curve ones twice, since the Laplace approximation can be far off where
#: an optimizer stops at a kink (a slow curve's opening), and a short chain's covariance in tens of dimensions is
#: itself rough: the second refit starts from a chain that already mixes.  On lab-like seed 2 one refit at 100
#: left τ at 40 steps after 1,400; on the bundled set a second at 250 rather than 400 stops the chain at 500
#: steps instead of 800 (benchmarks/lablike_coverage.py, benchmarks/lablike_sampler.py).
ADAPT_AT = (100,)
ADAPT_AT_PER_CURVE = (100, 250)

#: The share of the Gibbs sweeps that also move each population of fills as a whole (its spread with the
#: fills' φ scaled along, its mean with everything along the regression on it; two whole evaluations), by how
#: well the data pin each fill's φ (:func:`population_share`): every sweep where they pin it loosely against
#: the spread (a funnel: benchmarks/sbc.py --model full, whose chains sat in its neck with these moves in a
#: quarter of the sweeps), none where they pin it well: on the lab-like set, in one sweep of ten, the scale
#: move accepted 0.7% and cost 7% of the time, and the hyperparameters' own block moves φ's mean and spread
#: (70% accepted; benchmarks/lablike_sampler.py).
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


#: A curve's own overhead in an evaluation, in dry data points (~0.6 ms per curve and call); a point's cost is its
#: physics' ``POINT_COST``.
CURVE_COST = 80.0


def split_curves(curves, parts: int) -> list[np.ndarray]:
    """The indices of ``curves`` in up to ``parts`` non-empty groups of
    about equal cost, each scene kind spread evenly over them (a Gibbs block
    moves one kind's physics: its curves too are shared out): the longest
    curves first, each to the group with the least of that kind so far
    (then the least in all)."""
    cost = [CURVE_COST + c.scene.physics.POINT_COST * len(c) for c in curves]
    parts = max(1, min(parts, len(curves)))
    groups, kind_load, load = [[] for _ in range(parts)], {}, np.zeros(parts)
    for i in sorted(range(len(curves)), key=lambda i: -cost[i]):
        mine = kind_load.setdefault(curves[i].scene.kind, np.zeros(parts))
        g = min(range(parts), key=lambda g: (mine[g], load[g]))
        groups[g].append(i)
        mine[g] += cost[i]
        load[g] += cost[i]
    return [np.array(sorted(g), dtype=int) for g in groups if g]


_IN_WORKERS: dict = {}  # posteriors being evaluated in forked processes (Posterior.parallel)


def _terms_in_worker(task):
    key, rows, curves = task
    return _IN_WORKERS[key]._local_terms(rows, curves)


def fingerprint(posterior: Posterior, walkers: int, seed: int, start: str) -> dict:
    """What identifies a run, so a stored chain is only resumed by the same
    one: every number and the whole scene of every curve, every prior (free
    and fixed, with all its arguments) and the sampler's settings."""
    tables = json.dumps(posterior.priors.to_tables(), sort_keys=True)
    return {"names": list(posterior.names), "walkers": walkers, "seed": seed, "start": start,
            "data": curves_digest(posterior.likelihood.curves), "priors": hashlib.sha256(tables.encode()).hexdigest(),
            "errors_in_variables": posterior.likelihood.errors_in_variables}


def initial_walkers(posterior: Posterior, walkers: int, rng, start: str, z_map=None, cov=None):
    k = len(posterior.names)
    if start == "prior":
        Z, found = np.empty((0, k)), 0
        for _ in range(100):
            draws = posterior.priors.to_unconstrained(posterior.priors.sample(rng, 4 * walkers))
            good = draws[np.isfinite(posterior(draws))]
            Z = np.vstack([Z, good])
            found = Z.shape[0]
            if found >= walkers:
                return Z[:walkers]
        raise ValueError(f"only {found} of {walkers} prior draws have a finite posterior")
    # A small ball for the ensemble moves to spread from; the whole Laplace
    # approximation for the Gibbs moves of per-curve posteriors, which need no spread.
    spread = (1.0 if posterior.curve_columns.size else 0.01) * cov if cov is not None else 1e-6 * np.eye(k)
    Z = rng.multivariate_normal(z_map, spread, size=walkers)
    bad = ~np.isfinite(posterior(Z))
    Z[bad] = z_map + 1e-6 * rng.standard_normal((bad.sum(), k))
    return Z


def calibrate(posterior: Posterior, *, seed: int, walkers: int | None = None, max_steps: int = 20000,
              start: str = "map", check_every: int = 50, tau_multiple: float = 20.0, rhat_max: float = 1.01,
              min_ess: float = 1000.0, adapt_at=None, store=None, identity: dict | None = None, progress=None,
              workers: int = 1, moves=None) -> CalibrationResult:
    """Sample the posterior with emcee until converged (see the module docstring).

    Converged means: the chain is longer than ``tau_multiple`` integrated
    autocorrelation times and after burn-in (5τ) and thinning (τ/2) every
    parameter has split R-hat ≤ ``rhat_max`` (ArviZ, over four groups of
    walkers: :func:`~uq.convergence.walker_groups`) and bulk ESS ≥
    ``min_ess`` (ArviZ, walkers as chains).  τ is not asked to settle: its
    estimate grows slowly with the chain long after R-hat and the ESS are
    met (lab-like seed 1: 6.9 steps at 350, 10.5 at 900, none of 79 within
    5% of the last check's for 800 steps), which R-hat and the ESS, whose
    estimators see the between-walker variance, do not need.

    At the steps in ``adapt_at`` (if not yet converged; by default
    :data:`ADAPT_AT` or, with per-curve coordinates, :data:`ADAPT_AT_PER_CURVE`)
    the Gaussian approximation behind the proposals is refitted to the
    second half of the chain since the last refit (mean and covariance,
    which captures skewed posteriors near a prior bound, and the posterior
    around a kink of a curve's opening, far better than the Laplace
    approximation); the chain before the last refit is burn-in, so the kept
    chain has one fixed kernel.

    Parameters
    ----------
    store : path, optional
        HDF5 chain store: saved every ``check_every`` steps; an existing store
        of the same run is resumed (no new MAP search), one of another run
        refused.
    identity : dict, optional
        More of what identifies the run (e.g. ``Study.fingerprint()``),
        added to :func:`fingerprint`.
    progress : callable, optional
        ``progress(check)`` after each convergence check, with a :class:`Check`.
    workers : int
        Processes that share out the curves, each evaluating its own for every walker (:meth:`Posterior.parallel`).
    moves : list of (emcee.moves.Move, float), optional
        The move schedule, as emcee's ``moves=`` (weights need not sum to
        one); default: :func:`default_moves`, rebuilt at each refit.  The
        schedule's description (:func:`describe_moves`) is part of the
        chain's fingerprint, so a stored chain is never resumed under
        another kernel.
    """
    with posterior.parallel(workers):
        return _calibrate(posterior, seed, walkers, max_steps, start, check_every, tau_multiple, rhat_max,
                          min_ess, adapt_at, store, identity, progress, moves)


def describe_moves(moves=None) -> list:
    """What identifies a move schedule: [qualified class name, weight] of
    each move of ``moves``, or for the default schedule its function and
    weights (:data:`DEFAULT_WEIGHTS`)."""
    if moves is None:
        return [f"{default_moves.__module__}.{default_moves.__qualname__}", DEFAULT_WEIGHTS]
    return [[f"{type(move).__module__}.{type(move).__qualname__}", float(weight)] for move, weight in moves]


def _calibrate(posterior, seed, walkers, max_steps, start, check_every, tau_multiple, rhat_max, min_ess,
               adapt_at, store, identity, progress, moves):
    k = len(posterior.names)
    # Gibbs moves need no large ensemble: R-hat wants long chains more than many
    walkers = walkers or (max(24, 2 * posterior.shared_columns.size) if posterior.curve_columns.size
                          else max(32, 4 * posterior.shared_columns.size))
    if start not in ("map", "prior"):
        raise ValueError(f"start must be 'map' or 'prior', got {start!r}")
    stamp = fingerprint(posterior, walkers, seed, start) | {"moves": describe_moves(moves)} | (identity or {})
    rng = np.random.default_rng(seed)
    if store is not None and Path(store).is_file():
        backend = ResumableBackend.load(store, stamp)
        state, resumed = None, backend.iteration  # continue from the stored last sample and random state
    else:
        backend, resumed = ResumableBackend(), 0
        backend.extras = {}
        z_map = cov = None
        if start == "map":
            z_map, cov = map_and_laplace(posterior)
            if cov is not None:
                backend.extras = {"laplace_mean": z_map, "laplace_cov": cov}
        state = initial_walkers(posterior, walkers, rng, start, z_map, cov)
    def make_sampler():
        schedule = default_moves(backend.extras, posterior) if moves is None else list(moves)
        return emcee.EnsembleSampler(walkers, k, posterior, vectorize=True, moves=schedule, backend=backend)

    if adapt_at is None:
        adapt_at = ADAPT_AT_PER_CURVE if posterior.curve_columns.size else ADAPT_AT
    sampler = make_sampler()
    if resumed == 0:
        sampler.random_state = np.random.RandomState(seed).get_state()

    def start_of_segment():  # the chain kept for analysis begins at the last adaptation
        return int(backend.extras.get("adapted_at", 0))

    def check():
        """The convergence check of the chain so far: (τ, converged)."""
        with np.errstate(invalid="ignore"):  # a coordinate no walker has moved yet: τ is NaN, and shown as such
            tau = emcee.autocorr.integrated_time(sampler.get_chain()[start_of_segment():], tol=0)
        length = sampler.iteration - start_of_segment()
        burn, thin = burn_and_thin(tau, length)
        rhat, ess = diagnostics(sampler.get_chain(discard=start_of_segment() + burn, thin=thin))
        converged = bool(np.all(np.isfinite(tau)) and np.all(tau_multiple * tau < length)
                         and rhat <= rhat_max and ess >= min_ess)
        if progress:
            expected = sampler.iteration if converged else min(max_steps, _expected_steps(
                sampler.iteration, start_of_segment(), tau, rhat, ess, walkers, adapt_at, tau_multiple, rhat_max,
                min_ess, check_every))
            progress(Check(sampler.iteration, max_steps, float(np.max(tau)), rhat, ess, expected, converged))
        return tau, converged

    # Decisions are taken at multiples of check_every only, from the chain so far,
    # so that a resumed run stops exactly where an uninterrupted one does.
    tau, converged = np.full(k, np.inf), False
    if sampler.iteration - start_of_segment() >= check_every:
        tau, converged = check()
    while not converged and sampler.iteration < max_steps:
        chunk = min(check_every - sampler.iteration % check_every, max_steps - sampler.iteration)
        state = sampler.run_mcmc(state, chunk, progress=False,  # fewer walkers than coordinates is
                                 skip_initial_state_check=posterior.curve_columns.size > 0)  # fine in blocks
        if sampler.iteration in adapt_at and start_of_segment() < sampler.iteration:
            # Refit the Gaussian approximation to the second half of the chain since the last refit;
            # everything before this point is burn-in.
            recent = sampler.get_chain()[(start_of_segment() + sampler.iteration) // 2:].reshape(-1, k)
            backend.extras.update(laplace_mean=recent.mean(axis=0), laplace_cov=np.cov(recent.T),
                                  adapted_at=sampler.iteration)
            state, sampler = None, make_sampler()
        if store is not None:
            sampler.backend.save(store, stamp)
        if sampler.iteration - start_of_segment() < check_every:
            if progress:
                progress(Check(sampler.iteration, max_steps, np.nan, np.nan, np.nan, min(max_steps, _expected_steps(
                    sampler.iteration, start_of_segment(), np.inf, np.nan, np.nan, walkers, adapt_at, tau_multiple,
                    rhat_max, min_ess, check_every)), False))
            continue
        tau, converged = check()
    burn, thin = burn_and_thin(tau, sampler.iteration - start_of_segment())
    burn += start_of_segment()
    Z = sampler.get_chain(discard=burn, thin=thin)
    X = posterior.physical(Z.reshape(-1, k)).reshape(Z.shape)
    notes = [] if converged else [f"not converged within {max_steps} steps (chain {sampler.iteration} steps, "
                                  f"{tau_multiple:g} tau = {tau_multiple * np.max(tau):.0f})"]
    return CalibrationResult(names=posterior.names, samples=X, log_prob=sampler.get_log_prob(discard=burn, thin=thin),
                             tau=tau, steps=sampler.iteration, burn=burn, thin=thin, converged=converged,
                             acceptance=float(np.mean(sampler.acceptance_fraction)), resumed_from=resumed,
                             notes=notes)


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


#: The weights of the default schedule (:func:`default_moves`), by the
#: posterior's shape: shared coordinates only, before and after a Gaussian
#: approximation is known (a share of prior draws where the physics may
#: leave a parameter at its prior), and with per-curve coordinates.
DEFAULT_WEIGHTS = {
    "shared, no approximation": {"de": 0.8, "de_snooker": 0.2},
    "shared": {"independence": 0.5, "de": 0.4, "de_snooker": 0.1, "prior_draw_share": 0.1},
    "per curve, no approximation": {"block_de": 0.5, "per_curve_walk": 0.5},
    "per curve": {"gibbs_sweep": 0.9, "block_de": 0.1},
}


def default_moves(extras, posterior: Posterior) -> list:
    """The move mixture: independence proposals (when a proposal is known)
    and differential evolution; with per-curve coordinates, a
    :class:`~uq.moves.GibbsSweep` (every block of shared coordinates, then
    every curve's own, by independence proposals; 90% of the steps) and
    differential evolution of the shared coordinates dragging the curves'
    along (10%); without a Gaussian approximation, that and a random walk of
    every curve's own.  benchmarks/lablike_sampler.py measured the options (a
    random-walk sweep of the curves' coordinates after the independence one
    cost more time than it saved steps)."""
    if posterior.curve_columns.size == 0:
        if "laplace_cov" not in extras:
            w = DEFAULT_WEIGHTS["shared, no approximation"]
            return [(emcee.moves.DEMove(), w["de"]), (emcee.moves.DESnookerMove(), w["de_snooker"])]
        w = DEFAULT_WEIGHTS["shared"]
        independence = IndependenceMove(extras["laplace_mean"], 1.2**2 * extras["laplace_cov"])
        moves = [(independence, w["independence"]), (emcee.moves.DEMove(), w["de"]),
                 (emcee.moves.DESnookerMove(), w["de_snooker"])]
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
    mean, scaled = extras["laplace_mean"], 1.2**2 * cov

    independent = PerCurveMove(posterior, own, posterior.column_curve, _curve_scales(posterior, cov, walk=False),
                               center=lambda Z: drag.location(mean, Z),
                               walk=_curve_scales(posterior, cov, walk=True), walk_share=CURVE_WALK_SHARE)
    weights = timing_weights(posterior, mean, cov)
    blocks = []
    for block, curves, hyper in zip(posterior.shared_blocks, posterior.block_curves, posterior.hyper_only):
        # The hyperparameters move alone: φ of each fill is pinned by its curve's initial mass, so their
        # regression on the hyperparameters gains little and a move then costs no simulation.
        if hyper:
            blocks.append((IndependenceMove(mean, scaled, block=block, given=np.setdiff1d(shared, block)), curves,
                           hyper))
            continue
        # The opening times of the curves whose physics the block moves follow the physics (TimingDrag); the
        # other per-curve coordinates follow their linear regression.  A block of noise parameters moves
        # alone: the curves' own coordinates hardly depend on it, and then the move simulates nothing (the
        # likelihood's SimulationMemo holds the current state's curves).
        names = {posterior.names[j] for j in block}
        timing = TimingDrag(posterior, [i for i in curves
                                        if names & set(posterior.likelihood.curves[i].scene.parameters)], weights)
        noise = names <= {n for kind in model.KINDS for n in posterior.likelihood.noise_parameters(kind)}
        carried = [] if noise else np.setdiff1d(own[np.isin(posterior.column_curve, curves)], timing.columns)
        blocks.append((IndependenceMove(mean, scaled, block=block, given=np.setdiff1d(shared, block),
                                        drag=drag.restricted(block, carried), timing=timing), curves, hyper))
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
