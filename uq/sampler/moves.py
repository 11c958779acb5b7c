"""The emcee moves of the calibration (see :mod:`uq.calibration`).

With per-curve parameters (each curve's opening time ``t0[<curve id>]``) the
posterior has tens of dimensions, where an ensemble move alone mixes slowly
(its efficiency falls with the dimension).  The curves are independent given
the shared parameters, so the sampler is a Metropolis-within-Gibbs scheme:

* :class:`IndependenceMove` and :class:`BlockDEMove` move the shared
  parameters (physics and noise), carrying the per-curve ones along their
  regression on them (:class:`Drag`), and each curve's opening time along
  the physics of its discharge (:class:`TimingDrag`);
* :class:`PerCurveMove` moves every curve's own parameters at once, each
  curve accepted or rejected on its own likelihood, so one evaluation of all
  curves updates all of them;
* :class:`PriorDraw` draws a parameter that the data may leave at its prior
  (a variant's ``PRIOR_DRAWN``) afresh from it.

Each move leaves the walker's joint posterior invariant whatever the held
coordinates are, so their mixture does too.
"""
from __future__ import annotations

import emcee
import numpy as np
from emcee.state import State


class Drag:
    """Moves of the shared coordinates that carry each curve's own ones
    along their regression on the shared: o → o + B·Δs, B = Σ_os Σ_ss⁻¹ of
    a Gaussian approximation.  This is sampling in the coordinates
    (s, r = o − B·s), where r is uncorrelated with s (a linear change of
    unit Jacobian, so the Metropolis ratios are unchanged): without it a
    shared move must keep every φ[c] fixed, which the physics ties to C, C_d,
    β, and the chain crawls."""

    def __init__(self, shared, own, cov):
        self.shared, self.own = np.asarray(shared), np.asarray(own)
        cov = np.asarray(cov, dtype=float)
        self.gain = np.linalg.solve(cov[np.ix_(self.shared, self.shared)], cov[np.ix_(self.shared, self.own)]).T

    def restricted(self, block, own=None) -> Drag:
        """The drag of a move of the shared coordinates ``block`` only (the
        own ones move by the block's columns of B), carrying only the own
        coordinates ``own`` (all by default): any gain gives a valid move,
        and the curves left alone need not be evaluated again."""
        drag = object.__new__(Drag)
        keep = np.isin(self.shared, block)
        rows = np.ones(self.own.size, dtype=bool) if own is None else np.isin(self.own, own)
        drag.shared, drag.own, drag.gain = self.shared[keep], self.own[rows], self.gain[np.ix_(rows, keep)]
        return drag

    def location(self, mean, coords):
        """The own coordinates the Gaussian N(mean, ·) expects given the
        shared ones of ``coords``: mean_o + B·(s − mean_s)."""
        return mean[self.own] + (coords[:, self.shared] - mean[self.shared]) @ self.gain.T

    def __call__(self, coords, proposal):
        """``proposal`` (shared coordinates moved) with the own ones dragged."""
        proposal[:, self.own] += (proposal[:, self.shared] - coords[:, self.shared]) @ self.gain.T
        return proposal


class TimingDrag:
    """Moves of the physics that carry each curve's opening time along the
    physics of its discharge: when a move changes θ to θ',
    t0 → t0 − w·(f(θ') − f(θ)), f the model's time from the opening to the
    surge (a mixture: the jump of the flow rate) or to the end of the
    discharge (the others), and w the slope of t0 on f among posterior draws
    (:func:`timing_weights`): 1 where the data pin the surge or the end and
    hide the opening (a fine-grain mixture in correlated noise), 0 where
    they pin the opening.  A linear drag cannot follow f where it is
    far from linear in θ (the fine-grain mixtures' t0 against the Kozeny
    constant).

    In physical t0 the shift has unit Jacobian; in the sampler's unconstrained
    coordinates it has the ratio of the prior bijection's derivatives at the
    two points, which :meth:`__call__` returns as the log proposal factor."""

    def __init__(self, posterior, curves, weights=None):
        from ..priors import per_curve_name

        names = list(posterior.names)
        self.priors = posterior.priors
        self.curves, self.columns = [], []
        for i in curves:
            c = posterior.likelihood.curves[i]
            if per_curve_name("t0", c.id) in names:
                self.curves.append(c)
                self.columns.append(names.index(per_curve_name("t0", c.id)))
        self.columns = np.array(self.columns, dtype=int)
        self.weights = np.ones(self.columns.size) if weights is None else np.array([weights[j] for j in self.columns])

    def __bool__(self):
        return bool(self.curves)

    def pinned_times(self, Z):
        """f(θ) [s] of each curve for rows of unconstrained coordinates, (n, curves); NaN outside the domain."""
        from silo_uq import model

        from ..likelihood import own_params

        params = self.priors.as_params(self.priors.from_unconstrained(Z)[0])
        results = model.qoi_many([c.scene for c in self.curves], params,
                                 own=[own_params(c, params) for c in self.curves])
        return np.stack([r[c.scene.physics.PINNED_QOI] for c, r in zip(self.curves, results)], axis=1)

    def __call__(self, coords, proposal):
        """(``proposal`` with the opening times shifted, log proposal factor (n,))."""
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            both = self.pinned_times(np.vstack([proposal, coords]))  # one model call per scene kind
            shift = self.weights * (both[:coords.shape[0]] - both[coords.shape[0]:])
            X, before = self.priors.from_unconstrained_columns(proposal)
            X[:, self.columns] -= np.nan_to_num(shift)  # outside the domain θ' is refused anyway
            moved = self.priors.to_unconstrained(X)
            after = self.priors.from_unconstrained_columns(moved)[1]
        proposal = proposal.copy()
        proposal[:, self.columns] = moved[:, self.columns]
        factor = np.sum(before[:, self.columns] - after[:, self.columns], axis=1)
        # a t0 pushed out of its prior's support is refused (the row stays where it is, and finite)
        out = ~np.all(np.isfinite(proposal[:, self.columns]), axis=1) | ~np.isfinite(factor)
        proposal[out], factor[out] = coords[out], -np.inf
        return proposal, factor


def timing_weights(posterior, Z) -> dict:
    """Per opening-time column, the slope w of t0 on f (see
    :class:`TimingDrag`) among the draws ``Z`` (unconstrained rows):
    −Cov(t0, f)/Var(f), 0 where fewer than 10 draws have both.

    Draws of the chain itself give the slope along the posterior's ridge.
    Draws of a Gaussian approximation leave the ridge, where f spreads far
    more than t0 follows, and give a slope diluted towards 0 (a mixture
    whose data pin the surge: 0.2 from Gaussian draws, 1.0 from the chain's)."""
    timing = TimingDrag(posterior, range(len(posterior.likelihood.curves)))
    if not timing:
        return {}
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        f = timing.pinned_times(Z)
        t0 = posterior.priors.from_unconstrained(Z)[0][:, timing.columns]
    weights = {}
    for k, column in enumerate(timing.columns):
        ok = np.isfinite(f[:, k]) & np.isfinite(t0[:, k])
        spread = np.var(f[ok, k])
        weights[column] = float(-np.cov(t0[ok, k], f[ok, k])[0, 1] / spread) if ok.sum() > 10 and spread > 0 else 0.0
    return weights


class LaplaceDraw:
    """One shared coordinate drawn afresh from the Laplace approximation of
    its conditional given every other coordinate, as the last part of a
    move of the others: a Student-t (``df``) of scale WIDTH/√(−∂²log p/∂z²)
    around the point that ``iterations`` Newton steps reach from the
    coordinate's linear regression on the others, the derivatives by central
    differences of the terms of ``curves`` (a step of STEP times the
    regression's sd).  Location and scale are functions of the other
    coordinates only, so the draw is an exact independence proposal given
    them, whose log-density ratio :meth:`__call__` returns.

    It is the move of a coordinate the data pin far more narrowly given the
    others than the chain's Gaussian says: a thin, curved ridge.  Two
    mixture curves pin β given C_d, K and the fills' φ about 14 times as
    narrowly (in sd) as β's linear regression on them; a joint move of the
    others that carries β along that regression is accepted 6% of the time,
    one that redraws β on the ridge 31%.  The coordinate is neither proposed
    nor conditioned on by the move it ends: that move's proposal must not
    depend on it."""

    STEP = 0.02
    WIDTH = 1.2

    def __init__(self, posterior, column: int, curves, mean, cov, iterations: int = 1, df: float = 5.0):
        cov = np.asarray(cov, dtype=float)
        self.posterior, self.column, self.curves = posterior, int(column), np.asarray(curves, dtype=int)
        self.others = np.setdiff1d(np.arange(cov.shape[0]), [self.column])
        self.gain = np.linalg.solve(cov[np.ix_(self.others, self.others)], cov[self.others, self.column])
        self.sd = float(np.sqrt(cov[self.column, self.column] - cov[self.column, self.others] @ self.gain))
        self.mean = np.asarray(mean, dtype=float)
        self.iterations, self.df = int(iterations), float(df)

    def laplace(self, Z):
        """Location and scale (n,) of the coordinate's proposal at the rows ``Z`` (its own value unread)."""
        n, c, h = Z.shape[0], self.column, self.STEP * self.sd
        W = Z.copy()
        W[:, c] = self.mean[c] + (Z[:, self.others] - self.mean[self.others]) @ self.gain
        concave, curvature = np.zeros(n, dtype=bool), np.full(n, -1.0)
        for _ in range(self.iterations):
            rows = np.concatenate([W, W, W])
            rows[:n, c] -= h
            rows[2 * n:, c] += h
            shared, own = self.posterior.terms(rows, self.curves)
            f = (shared + own.sum(axis=1)).reshape(3, n)
            with np.errstate(invalid="ignore"):
                slope, curvature = (f[2] - f[0]) / (2 * h), (f[2] - 2 * f[1] + f[0]) / h**2
            # where the log-density is not concave there a step of one sd uphill; where a stencil point is outside
            # the domain (−inf) no step, and the regression's scale
            concave = np.isfinite(slope) & np.isfinite(curvature) & (curvature < 0)
            curvature = np.where(concave, curvature, -1.0)
            step = np.where(concave, -slope / curvature, np.where(np.isfinite(slope), np.sign(slope) * self.sd, 0.0))
            W[:, c] += np.clip(step, -3 * self.sd, 3 * self.sd)
        scale = np.where(concave, 1.0 / np.sqrt(-curvature), self.sd)
        return W[:, c], self.WIDTH * scale

    def _log_density(self, x, location, scale):
        return -0.5 * (self.df + 1) * np.log1p(((x - location) / scale) ** 2 / self.df) - np.log(scale)

    def __call__(self, coords, proposal, random):
        """(``proposal`` with the coordinate drawn, log proposal factor (n,))."""
        n, c = coords.shape[0], self.column
        location, scale = self.laplace(np.vstack([coords, proposal]))  # one evaluation for both ends
        draw = location[n:] + scale[n:] * random.standard_normal(n) * np.sqrt(self.df / random.chisquare(self.df, n))
        factor = (self._log_density(coords[:, c], location[:n], scale[:n])
                  - self._log_density(draw, location[n:], scale[n:]))
        proposal = proposal.copy()
        proposal[:, c] = draw
        return proposal, factor


class IndependenceMove(emcee.moves.MHMove):
    """Independence Metropolis on the coordinates ``block`` (all by default):
    proposals from a multivariate Student-t (``df`` degrees of freedom) with
    the location and scale of N(``mean``, ``cov``) conditioned on the
    coordinates ``given`` (held), the others held or moved by ``drag`` (a
    :class:`Drag`) and ``timing`` (a :class:`TimingDrag`), then one
    coordinate outside the block and ``given`` redrawn on its conditional by
    ``laplace`` (a :class:`LaplaceDraw`); independent of the block's current
    value.

    ``mean`` and ``cov`` may also be a :class:`~uq.sampler.mixture.GaussianMixture`
    (pass it as ``mean``, ``cov`` None) of the coordinates ``columns`` (all
    by default; ``block`` and ``given`` among them): the proposal is then
    the mixture's conditional given ``given``, a Student-t per component
    weighted by how well that component explains the held coordinates,
    and the Metropolis factor is the ratio of that mixture's densities.
    """

    def __init__(self, mean, cov=None, df: float = 5.0, block=None, given=(), drag: Drag | None = None,
                 timing: TimingDrag | None = None, columns=None, laplace: LaplaceDraw | None = None):
        from .mixture import GaussianMixture

        mixture = mean if isinstance(mean, GaussianMixture) else GaussianMixture.single(mean, cov)
        self.df = float(df)
        self.timing = timing or None
        self.drag, self.laplace = drag, laplace
        k = mixture.means.shape[1]
        self.columns = np.arange(k) if columns is None else np.asarray(columns, dtype=int)
        local = {int(c): i for i, c in enumerate(self.columns)}
        self.block = self.columns if block is None else np.asarray(block, dtype=int)
        self.given = np.asarray(given, dtype=int)
        b = np.array([local[int(c)] for c in self.block], dtype=int)
        g = np.array([local[int(c)] for c in self.given], dtype=int)
        self.log_weights = np.log(mixture.weights)
        self.means_block, self.means_given, self.gains, self.chols, self.inv_chols = [], [], [], [], []
        self.given_chols, self.log_dets = [], []
        for mu, C in zip(mixture.means, mixture.covs):
            inner, gain = C[np.ix_(b, b)], None
            if g.size:  # the Gaussian conditional: the location shifts by A·(x_given − μ_given)
                cross = C[np.ix_(g, b)]
                gain = np.linalg.solve(C[np.ix_(g, g)], cross).T
                inner = inner - gain @ cross
                self.given_chols.append(np.linalg.cholesky(C[np.ix_(g, g)]))
            chol = np.linalg.cholesky(inner)
            self.means_block.append(mu[b])
            self.means_given.append(mu[g])
            self.gains.append(gain)
            self.chols.append(chol)
            self.inv_chols.append(np.linalg.inv(chol))
            self.log_dets.append(np.log(np.diag(chol)).sum())
        #: [accepted, proposed] of this move's own Metropolis steps (:meth:`propose`; not a sweep's use of it).
        self.tally = np.zeros(2, dtype=int)
        super().__init__(self._propose, ndim=k if columns is None else None)

    def propose(self, model, state):
        """emcee's Metropolis step of every walker, counted in :attr:`tally`."""
        state, accepted = super().propose(model, state)
        self.tally += (int(accepted.sum()), accepted.size)
        return state, accepted

    def _center(self, coords, j):
        center = np.broadcast_to(self.means_block[j], (coords.shape[0], self.block.size))
        if self.gains[j] is not None:
            center = center + (coords[:, self.given] - self.means_given[j]) @ self.gains[j].T
        return center

    def _log_shares(self, coords):
        """(n, m): log of each component's share of the conditional given the held coordinates."""
        m = self.log_weights.size
        if m == 1:
            return np.zeros((coords.shape[0], 1))
        log = np.tile(self.log_weights, (coords.shape[0], 1))
        if self.given.size:
            for j in range(m):
                d = np.linalg.solve(self.given_chols[j], (coords[:, self.given] - self.means_given[j]).T)
                log[:, j] += -0.5 * np.sum(d * d, axis=0) - np.log(np.diag(self.given_chols[j])).sum()
        return log - np.logaddexp.reduce(log, axis=1, keepdims=True)

    def _log_density(self, x, centers, log_shares):
        """log of the proposal's density of the block values ``x`` (n, b), up to a constant, which cancels."""
        per = np.empty(log_shares.shape)
        for j, center in enumerate(centers):
            d = (x - center) @ self.inv_chols[j].T
            per[:, j] = (log_shares[:, j] - self.log_dets[j]
                         - 0.5 * (self.df + self.block.size) * np.log1p(np.sum(d * d, axis=1) / self.df))
        return per[:, 0] if per.shape[1] == 1 else np.logaddexp.reduce(per, axis=1)

    def _propose(self, coords, random):
        n, b = coords.shape[0], self.block.size
        centers = [self._center(coords, j) for j in range(len(self.chols))]
        log_shares = self._log_shares(coords)
        pick = np.zeros(n, dtype=int)
        if len(self.chols) > 1:  # each walker's component, by its share
            pick = (random.rand(n)[:, None] > np.cumsum(np.exp(log_shares), axis=1)[:, :-1]).sum(axis=1)
        chi2 = random.chisquare(self.df, size=n)
        normal = random.standard_normal((n, b))
        draw = np.empty((n, b))
        for j in np.unique(pick):
            rows = pick == j
            draw[rows] = centers[j][rows] + (normal[rows] @ self.chols[j].T) * np.sqrt(self.df / chi2[rows])[:, None]
        proposal = coords.copy()
        proposal[:, self.block] = draw
        if self.drag is not None:
            proposal = self.drag(coords, proposal)
        factor = (self._log_density(coords[:, self.block], centers, log_shares)
                  - self._log_density(draw, centers, log_shares))
        if self.timing is not None:
            proposal, jacobian = self.timing(coords, proposal)
            factor = factor + jacobian
        if self.laplace is not None:
            proposal, ratio = self.laplace(coords, proposal, random)
            factor = factor + ratio
        return proposal, factor


class PopulationScaleMove(emcee.moves.MHMove):
    """A random walk of a hierarchical prior's spread that carries its
    members along: s → s·e^ε and every member x → μ + e^ε·(x − μ), μ the
    population mean (held).  With few curves each fill's φ is pinned only
    loosely, and the joint density grows like s^(−n) as s → 0 with every φ
    on μ: a funnel whose neck holds a chain whose moves change s or the φ's
    one at a time.
    Along this move the deviations keep their standardized values, the
    s^(−n) is cancelled by the map's Jacobian, and the neck is left in a step.

    ε ~ N(0, w²), w log-uniform in ``widths`` for each proposal (the choice is
    independent of the state, so each kernel is exact and so is their
    mixture): wide steps cross the neck, narrow ones move an informed spread.
    In the sampler's unconstrained coordinates the move's log proposal
    factor is (n + 1)·ε plus the bijections' log-derivative ratios of the
    moved coordinates.  With ``drag`` (a :class:`Drag` of other coordinates
    on the members) the physics the data tie to the members follows them
    (k with the ratios of the dry fills' φ): a shift that depends on the
    members only, so the factor is unchanged."""

    def __init__(self, priors, spread: int, mean: int, members, widths=(0.05, 2.0), drag: Drag | None = None):
        self.priors, self.spread, self.mean, self.drag = priors, int(spread), int(mean), drag
        self.members = np.asarray(members, dtype=int)
        self.moved = np.concatenate([[self.spread], self.members])
        self.widths = np.log(widths)
        super().__init__(self._propose)

    def _propose(self, coords, random):
        n = coords.shape[0]
        X, before = self.priors.from_unconstrained_columns(coords)
        eps = np.exp(random.uniform(*self.widths, size=n)) * random.standard_normal(n)
        ratio = np.exp(eps)
        mu = X[:, [self.mean]]
        X[:, self.spread] *= ratio
        X[:, self.members] = mu + ratio[:, None] * (X[:, self.members] - mu)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            moved = self.priors.to_unconstrained(X)
            after = self.priors.from_unconstrained_columns(moved)[1]
            factor = self.moved.size * eps + np.sum(before[:, self.moved] - after[:, self.moved], axis=1)
        proposal = coords.copy()
        proposal[:, self.moved] = moved[:, self.moved]
        # a member pushed out of its prior's support is refused (the row stays where it is, and finite)
        out = ~np.all(np.isfinite(proposal[:, self.moved]), axis=1) | ~np.isfinite(factor)
        proposal[out], factor[out] = coords[out], -np.inf
        return proposal if self.drag is None else self.drag(coords, proposal), factor


class DraggedWalk(emcee.moves.MHMove):
    """A Gaussian random walk of the coordinates ``block`` with covariance
    (2.38²/len(block))·Σ_bb, every other coordinate carried along its
    regression on them (a :class:`Drag` of N(·, ``cov``)): a walk along the
    Gaussian approximation's own direction of the block, of unit Jacobian
    and symmetric.  It moves a population's mean with its members and the
    physics that the data tie to them (C·φ of a dry curve, its initial mass
    φ + tare), which no move of the mean alone or of the physics alone can
    where the fills' spread is small."""

    def __init__(self, block, cov):
        cov = np.asarray(cov, dtype=float)
        self.block = np.asarray(block, dtype=int)
        others = np.setdiff1d(np.arange(cov.shape[0]), self.block)
        self.drag = Drag(self.block, others, cov)
        self.chol = 2.38 / np.sqrt(self.block.size) * np.linalg.cholesky(cov[np.ix_(self.block, self.block)])
        super().__init__(self._propose)

    def _propose(self, coords, random):
        proposal = coords.copy()
        proposal[:, self.block] += random.standard_normal((coords.shape[0], self.block.size)) @ self.chol.T
        return self.drag(coords, proposal), np.zeros(coords.shape[0])


class PriorDraw(emcee.moves.MHMove):
    """Independence Metropolis of the coordinates ``columns`` from their own
    priors (``priors``, a :class:`~uq.priors.PriorSet` without hyperparameters
    for them), the others held: the proposal density is the prior's part of
    the target, so a walker moves with the likelihood ratio alone.  It is
    the move of a parameter that the data can leave at its prior: with a
    variant's effect absent (the jet's excess viscosity A → 0) its other
    parameter (the jet's n_c) no longer acts, and a walk along its prior's
    whole width is slow where one draw crosses it."""

    def __init__(self, priors, columns):
        self.columns = np.asarray(columns, dtype=int)
        self.laws = [list(priors.free.values())[j] for j in self.columns]
        if any(law.hyper for law in self.laws):
            raise ValueError("PriorDraw needs priors without hyperparameters")
        super().__init__(self._propose)

    def _log_density(self, Z):
        """The prior's log-density of the moved coordinates, unconstrained (with the Jacobian)."""
        total = np.zeros(Z.shape[0])
        for law, j in zip(self.laws, self.columns):
            x, log_jacobian = law.from_unconstrained(Z[:, j])
            total += law.logpdf(x) + log_jacobian
        return total

    def _propose(self, coords, random):
        proposal = coords.copy()
        for law, j in zip(self.laws, self.columns):
            proposal[:, j] = law.to_unconstrained(law.ppf(random.uniform(size=coords.shape[0])))
        return proposal, self._log_density(coords) - self._log_density(proposal)


class BlockDEMove(emcee.moves.DEMove):
    """Differential evolution on the coordinates ``block`` only, with the
    stretch factor 2.38/√(2·len(block)) of its dimension; the others held or
    moved by ``drag`` and ``timing``."""

    def __init__(self, block, drag: Drag | None = None, timing: TimingDrag | None = None, **kwargs):
        self.block, self.drag, self.timing = np.asarray(block), drag, timing or None
        super().__init__(gamma0=2.38 / np.sqrt(2 * self.block.size), live_dangerously=True, **kwargs)

    def get_proposal(self, s, c, random):
        q, factors = super().get_proposal(s, c, random)
        held = np.setdiff1d(np.arange(s.shape[1]), self.block)
        q[:, held] = s[:, held]
        if self.drag is not None:
            q = self.drag(s, q)
        if self.timing is not None:
            q, jacobian = self.timing(s, q)
            factors = factors + jacobian
        return q, factors


class PerCurveMove(emcee.moves.Move):
    """Metropolis on every curve's own coordinates at once.

    ``columns`` are the coordinates that belong to a curve, ``curve`` the
    index of the curve of each; ``posterior.terms(Z)`` gives the shared
    log-density and one term per curve (its likelihood, its own coordinates'
    priors).  Each of ``sweeps`` sweeps costs one vectorized evaluation (plus
    one for the start) and accepts each curve's proposal on its own term
    alone, which is exact: the held coordinates fix the others.

    The proposal is a Gaussian random walk with factor ``step`` (square,
    block-diagonal by curve), or, with ``center`` (a function of the
    coordinates giving each curve's location given the shared ones), an
    independence Student-t (``df``) around it with scale factor ``step``;
    with ``center`` and ``walk`` (a random walk's factor), each curve takes
    the random walk with probability ``walk_share`` and the independence
    proposal otherwise (a mixture of two exact kernels, chosen at random
    whatever the state: one evaluation for both).
    """

    def __init__(self, posterior, columns, curve, step, sweeps: int = 1, center=None, df: float = 5.0,
                 walk=None, walk_share: float = 0.5):
        self.posterior = posterior
        self.columns = np.asarray(columns)
        self.curve = np.asarray(curve)
        self.step = np.asarray(step, dtype=float)
        self.sweeps = int(sweeps)
        self.center, self.df = center, float(df)
        self.walk = None if walk is None else np.asarray(walk, dtype=float)
        self.walk_share = float(walk_share) if walk is not None else 0.0
        self.curves = len(posterior.likelihood.curves)
        if center is not None:
            self.inv_step = np.linalg.inv(self.step)

    def _log_density(self, x, center):
        """Per curve, the log of the independence proposal's density (up to a constant)."""
        d = (x - center) @ self.inv_step.T
        per_curve = np.zeros((self.curves, x.shape[0]))
        np.add.at(per_curve, self.curve, (d * d).T)
        q = np.bincount(self.curve, minlength=self.curves)
        return -0.5 * (self.df + q) * np.log1p(per_curve.T / self.df)

    def propose(self, model, state):
        Z = state.coords.copy()
        shared, current = self.posterior.terms(Z)
        Z, current, moved = self.sweep(Z, current, model.random)
        return State(Z, log_prob=shared + current.sum(axis=1), blobs=state.blobs, random_state=state.random_state), moved

    def sweep(self, Z, current, random):
        """``sweeps`` sweeps from coordinates Z with per-curve terms
        ``current``: the new (Z, current) and which walkers moved."""
        walkers = Z.shape[0]
        moved = np.zeros(walkers, dtype=bool)
        for _ in range(self.sweeps):
            trial = Z.copy()
            noise = random.standard_normal((walkers, self.columns.size)) @ self.step.T
            log_ratio = 0.0
            if self.center is None:
                trial[:, self.columns] += noise
            else:  # Student-t: one chi-square per curve
                center = self.center(Z)
                chi2 = random.chisquare(self.df, size=(walkers, self.curves))
                trial[:, self.columns] = center + noise * np.sqrt(self.df / chi2)[:, self.curve]
                log_ratio = self._log_density(Z[:, self.columns], center) - self._log_density(trial[:, self.columns],
                                                                                              center)
                if self.walk is not None:  # these curves take the random walk instead (symmetric: no ratio)
                    walking = random.rand(walkers, self.curves) < self.walk_share
                    step = random.standard_normal((walkers, self.columns.size)) @ self.walk.T
                    trial[:, self.columns] = np.where(walking[:, self.curve], Z[:, self.columns] + step,
                                                      trial[:, self.columns])
                    log_ratio = np.where(walking, 0.0, log_ratio)
            _, proposed = self.posterior.terms(trial)
            accept = np.log(random.rand(*current.shape)) < proposed - current + log_ratio
            Z[:, self.columns] = np.where(accept[:, self.curve], trial[:, self.columns], Z[:, self.columns])
            current = np.where(accept, proposed, current)
            moved |= accept.any(axis=1)
        return Z, current, moved


class GibbsSweep(emcee.moves.Move):
    """One Metropolis-within-Gibbs sweep per step: each block of shared
    coordinates in turn (an :class:`IndependenceMove` whose drag carries
    only the curves the block touches), accepted per walker on the terms of
    those curves alone (``posterior.terms(Z, curves)``; the others are
    unchanged, so they are not evaluated again), then each
    :class:`PerCurveMove` sweep.  ``blocks``: [(move, curve indices,
    prior_only)]; a ``prior_only`` move changes the priors' terms only (the
    hyperparameters of the curves' priors, no drag), which
    ``posterior.prior_terms`` gives without the likelihood.  The blocks
    ``occasional`` (same form) join a sweep with probability
    ``occasional_share`` (drawn whatever the state, so the sweep stays
    exact): moves that cost a whole evaluation and are needed only where
    the posterior has their shape (:class:`PopulationScaleMove`)."""

    def __init__(self, posterior, blocks, curve_moves, occasional=(), occasional_share: float = 0.0):
        self.posterior, self.blocks, self.curve_moves = posterior, blocks, curve_moves
        self.occasional, self.occasional_share = list(occasional), float(occasional_share)
        self._last = None  # (coordinates, shared, per-curve terms) where the last sweep ended

    def propose(self, model, state):
        Z = state.coords.copy()
        walkers = Z.shape[0]
        if self._last is not None and np.array_equal(self._last[0], Z):  # no other move since: reuse its terms
            shared, per_curve = self._last[1].copy(), self._last[2].copy()
        else:
            shared, per_curve = self.posterior.terms(Z)
        moved = np.zeros(walkers, dtype=bool)
        blocks = self.blocks
        if self.occasional and model.random.rand() < self.occasional_share:
            blocks = blocks + self.occasional
        for move, curves, prior_only in blocks:
            trial, factor = move.get_proposal(Z, model.random)
            # a trial far out has terms near −1e308 or −inf, whose sums overflow (∞ − ∞ is NaN): it is refused
            with np.errstate(over="ignore", invalid="ignore"):
                if prior_only:  # the likelihood is unchanged: only the prior terms move
                    shared_trial, own_trial = self.posterior.prior_terms(trial, curves)
                    shared_now, own_now = self.posterior.prior_terms(Z, curves)
                    shared_trial = shared + (shared_trial - shared_now)  # the measured QoIs' share stays
                    touched = per_curve[:, curves] + own_trial - own_now
                else:
                    shared_trial, touched = self.posterior.terms(trial, curves)
                change = shared_trial - shared + touched.sum(axis=1) - per_curve[:, curves].sum(axis=1)
            accept = np.log(model.random.rand(walkers)) < np.where(np.isnan(change), -np.inf, change) + factor
            Z[accept], shared[accept] = trial[accept], shared_trial[accept]
            per_curve[np.ix_(accept, curves)] = touched[accept]
            moved |= accept
        for move in self.curve_moves:
            Z, per_curve, curve_moved = move.sweep(Z, per_curve, model.random)
            moved |= curve_moved
        self._last = (Z.copy(), shared.copy(), per_curve.copy())
        return State(Z, log_prob=shared + per_curve.sum(axis=1), blobs=state.blobs,
                     random_state=state.random_state), moved
