"""The log-density the sampler explores: log p(z | data) in the unconstrained
coordinates z of the priors' bijections (log-Jacobian included), every row
of a batch in one vectorized call, split into shared and per-curve terms
for Metropolis-within-Gibbs moves, and the curves shared out between
processes (:meth:`Posterior.parallel`)."""
from __future__ import annotations

from contextlib import ExitStack, contextmanager

import numpy as np
from threadpoolctl import threadpool_limits

from ..executor import ForkedWorker
from ..likelihood import Likelihood, SimulationMemo
from ..priors import PriorSet, split_per_curve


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
        # per curve, the positions of its own coordinates among curve_columns, padded with curve_columns.size
        own = [np.flatnonzero(self.column_curve == i) for i in range(len(ids))]
        self._own_of_curve = np.full((len(ids), max([o.size for o in own] + [0])), self.curve_columns.size)
        for i, o in enumerate(own):
            self._own_of_curve[i, :o.size] = o
        #: Groups of shared coordinates moved together: the physics of each
        #: scene kind, its noise, and the hyperparameters.
        self.shared_blocks = _shared_blocks(self.names, self.shared_columns, likelihood, hyper)
        #: Per block, the curves whose terms it changes (their physics, noise or own priors use it).
        self.block_curves = [self._touched(block) for block in self.shared_blocks]
        #: Per block, whether it holds hyperparameters only that no measured QoI reads: moved alone, it changes
        #: prior terms only.
        self.hyper_only = [all(self.names[j] in hyper and self.names[j] not in likelihood.measured_parameters
                               for j in block) for block in self.shared_blocks]
        #: Per hierarchical prior with a free spread: (the spread's column, the mean's column, the members'
        #: columns), for :class:`~uq.sampler.moves.PopulationScaleMove`.
        self.populations = self._populations()
        #: Per shared parameter that some curve's physics may leave at its prior (its ``PRIOR_DRAWN``): (its
        #: column, the curves it acts on), for :class:`~uq.sampler.moves.PriorDraw`.
        self.prior_drawn = [(j, self._touched([j])) for j in self.shared_columns
                            if any(self.names[j] in getattr(c.scene.physics, "PRIOR_DRAWN", ())
                                   for c in likelihood.curves)]
        # The likelihood of each set of curves evaluated alone (a block's, a worker's share of one), made at
        # its first use; with per-curve coordinates, whose moves go block by block, all share one memo of
        # simulated curves: a move of the noise alone simulates nothing.  Without them every move changes every
        # curve's inputs, and a memo would only cost its bookkeeping.
        self._partial: dict[tuple, Likelihood] = {}
        likelihood.memo = SimulationMemo() if self.has_curve_coordinates else None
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

    @property
    def has_curve_coordinates(self) -> bool:
        """Whether some curve has coordinates of its own (t0, φ): the shape that the sampler's
        Metropolis-within-Gibbs schedule, walkers and refit steps are chosen for."""
        return bool(self.curve_columns.size)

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
        curve there is nothing to split.

        BLAS runs on one thread in this process within the block, one worker
        or several: an evaluation's matrices are a few tens of rows, where a
        second BLAS thread only contends for the cores (the 35-curve
        lab-like set's MAP search: 7.1 s with two threads, 5.0 s with one)."""
        groups = split_curves(self.likelihood.curves, workers)
        with threadpool_limits(limits=1, user_api="blas"):
            if len(groups) <= 1:
                yield self
                return
            with self._forked(groups):
                yield self

    @contextmanager
    def _forked(self, groups):
        """:meth:`terms` split over ``groups``: the first in this process, one forked process for each other."""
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
        the shared coordinates' log prior and log-Jacobian with the measured
        QoIs' log-likelihood (they read shared parameters only), and for each curve
        its log-likelihood plus its own coordinates' terms (a hierarchical
        prior's given the row's hyperparameters); −inf outside the support or
        the model's domain (a row outside it for any curve is −inf for every
        one).  With ``curves`` (one of ``block_curves``), the terms of those
        curves only, the others not evaluated."""
        Z = np.atleast_2d(Z)
        selected = np.arange(len(self.likelihood.curves)) if curves is None else np.asarray(curves, dtype=int)
        if self._split is None or not selected.size:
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
        with np.errstate(invalid="ignore", over="ignore"):  # a proposal far out has density 0, without a warning
            own = self.priors.logpdf_columns(X) + log_jacobian
            shared = own[:, self.shared_columns].sum(axis=1)
            # each curve's own columns (padded with a column of zeros) summed in a fixed order: the same numbers
            # whatever the batch; a density is never infinite, so a term of +inf (or NaN) refuses the row
            padded = np.concatenate([np.nan_to_num(own[:, self.curve_columns], nan=-np.inf, posinf=-np.inf),
                                     np.zeros((Z.shape[0], 1))], axis=1)
            per_curve = padded[:, self._own_of_curve].sum(axis=2)
        return X, np.where(np.isfinite(shared), shared, -np.inf), per_curve

    def _local_terms(self, Z, key=None):
        """:meth:`terms` evaluated in this process, the measured QoIs' log-likelihood in the shared term."""
        X, shared, per_curve = self._prior_terms(Z)
        likelihood = self.likelihood
        if likelihood.measured is not None:
            fine = np.isfinite(shared)
            if fine.any():
                shared[fine] += likelihood.measured_pointwise(self.priors.as_params(X[fine])).sum(axis=1)
            shared = np.where(np.isfinite(shared), shared, -np.inf)
        if key == ():
            return shared, per_curve[:, []]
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
        with np.errstate(over="ignore"):  # terms near −1e308 (a coordinate at its bound, far out) sum to −inf
            out = shared + per_curve.sum(axis=1)
        return np.where(np.isfinite(out), out, -np.inf)


def _shared_blocks(names, shared, likelihood, hyper):
    curves = likelihood.curves
    groups = []
    measured = likelihood.measured.rows if likelihood.measured is not None else ()
    for kind in dict.fromkeys([c.scene.kind for c in curves] + [r.scene.kind for r in measured]):
        physics = {n for s in [c.scene for c in curves] + [r.scene for r in measured] if s.kind == kind
                   for n in s.parameters}
        groups.append([j for j in shared if names[j] in physics])
        groups.append([j for j in shared if names[j] in likelihood.noise_parameters(kind)])
    groups.append([j for j in shared if names[j] in hyper])
    covered = {j for g in groups for j in g}
    groups.append([j for j in shared if j not in covered])
    groups = [g for g in groups if g]
    # a group inside another (water's C_d within the mixture's C_d, K, β) moves with it
    return [np.array(g) for i, g in enumerate(groups)
            if not any(set(g) < set(h) or (set(g) == set(h) and k < i) for k, h in enumerate(groups) if k != i)]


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
