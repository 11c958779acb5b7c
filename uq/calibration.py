"""MCMC calibration with emcee: the joint posterior of the physical and noise
parameters given a set of digitized curves.

The sampler works in the unconstrained coordinates of the priors' bijections
(log-Jacobian included) and evaluates every walker in one vectorized call.
From the maximum a posteriori point (L-BFGS-B on the unconstrained
log-posterior, gradients by central differences in one batch) it builds the
Laplace approximation (Hessian by central differences, one batch) and mixes
three moves: an independence Metropolis proposal from a Student-t around it
(50%; near-Gaussian posteriors mix in a few steps), and differential evolution
(DE 40%, DE-snooker 10%), which keeps the chain honest where the posterior
is not Gaussian and handles the model's linear trade-offs (C·φ, Kozeny
constant vs d²).  Walkers start in a small ball (a tenth of the Laplace
standard deviations) around the MAP, or from prior draws (then DE moves only
until the proposal is first fitted to the chain, see :func:`calibrate`).  It
stops once the chain is longer than ``tau_multiple`` integrated
autocorrelation times, the estimate has settled and R-hat and ESS reach their
targets, or at ``max_steps``; then it drops 5·τ of burn-in and thins by τ/2.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import emcee
import numpy as np
from scipy import optimize

from .chainstore import ResumableBackend
from .curves import curves_digest
from .likelihood import Likelihood
from .priors import PriorSet


class Posterior:
    """log p(z | data) in unconstrained coordinates z, vectorized over rows."""

    def __init__(self, likelihood: Likelihood, priors: PriorSet):
        self.likelihood = likelihood
        self.priors = priors.subset(likelihood.parameters)
        self.names = self.priors.names

    def physical(self, Z):
        return self.priors.from_unconstrained(Z)[0]

    def __call__(self, Z):
        Z = np.atleast_2d(Z)
        X, log_jac = self.priors.from_unconstrained(Z)
        lp = self.priors.logpdf(X) + log_jac
        ok = np.isfinite(lp)
        out = np.full(Z.shape[0], -np.inf)
        if ok.any():
            out[ok] = lp[ok] + self.likelihood(self.priors.as_params(X[ok]))
        return np.where(np.isfinite(out), out, -np.inf)


def find_map(posterior: Posterior, z0, step: float = 1e-5):
    """Maximum a posteriori point in unconstrained coordinates and the inverse
    Hessian estimate of L-BFGS-B there."""
    k = z0.size
    offsets = np.vstack([np.zeros(k), step * np.eye(k), -step * np.eye(k)])

    def objective(z):
        values = posterior(z + offsets)
        if not np.all(np.isfinite(values)):
            return np.inf, np.zeros(k)
        grad = (values[1:k + 1] - values[k + 1:]) / (2 * step)
        return -values[0], -grad

    best = optimize.minimize(objective, z0, jac=True, method="L-BFGS-B", options={"maxiter": 500})
    return best.x, np.asarray(best.hess_inv.todense())


def laplace_covariance(posterior: Posterior, z, scale):
    """Inverse of the negative Hessian of the log-posterior at ``z``, by
    central differences with steps ``scale`` (one vectorized batch)."""
    k = z.size
    h = np.asarray(scale, dtype=float) * np.ones(k)
    E = np.eye(k) * h
    rows = [z]
    pairs = [(i, j) for i in range(k) for j in range(i, k)]
    for i, j in pairs:
        rows += [z + E[i] + E[j], z + E[i] - E[j], z - E[i] + E[j], z - E[i] - E[j]]
    f = posterior(np.array(rows))
    if not np.all(np.isfinite(f)):
        return None
    H = np.empty((k, k))
    for n, (i, j) in enumerate(pairs):
        pp, pm, mp, mm = f[1 + 4 * n: 5 + 4 * n]
        H[i, j] = H[j, i] = (pp - pm - mp + mm) / (4 * h[i] * h[j])
    values, vectors = np.linalg.eigh(-H)
    if not np.all(values > 0):
        return None
    return (vectors / values) @ vectors.T


class IndependenceMove(emcee.moves.MHMove):
    """Independence Metropolis: proposals from a multivariate Student-t
    (``df`` degrees of freedom) around ``mean`` with scale matrix ``cov``,
    independent of the current position."""

    def __init__(self, mean, cov, df: float = 5.0):
        self.mean, self.df = np.asarray(mean, dtype=float), float(df)
        self.chol = np.linalg.cholesky(cov)
        self.inv_chol = np.linalg.inv(self.chol)
        super().__init__(self._propose, ndim=self.mean.size)

    def _log_density(self, x):  # up to a constant, which cancels
        d = (x - self.mean) @ self.inv_chol.T
        return -0.5 * (self.df + self.mean.size) * np.log1p(np.sum(d * d, axis=1) / self.df)

    def _propose(self, coords, random):
        n, k = coords.shape
        chi2 = random.chisquare(self.df, size=n)
        proposal = self.mean + (random.standard_normal((n, k)) @ self.chol.T) * np.sqrt(self.df / chi2)[:, None]
        return proposal, self._log_density(coords) - self._log_density(proposal)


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


def fingerprint(posterior: Posterior, walkers: int, seed: int, start: str) -> dict:
    """What identifies a run, so a stored chain is only resumed by the same
    one: every number and the whole scene of every curve, every prior (free
    and fixed, with all its arguments) and the sampler's settings."""
    tables = json.dumps(posterior.priors.to_tables(), sort_keys=True)
    return {"names": list(posterior.names), "walkers": walkers, "seed": seed, "start": start,
            "data": curves_digest(posterior.likelihood.curves), "priors": hashlib.sha256(tables.encode()).hexdigest(),
            "errors_in_variables": posterior.likelihood.errors_in_variables}


def _map_and_laplace(posterior: Posterior):
    """(MAP in unconstrained coordinates, Laplace covariance or None)."""
    k = len(posterior.names)
    medians = posterior.priors.ppf(np.full((1, k), 0.5))
    z_map, hess_inv = find_map(posterior, posterior.priors.to_unconstrained(medians)[0])
    cov = laplace_covariance(posterior, z_map, 1e-4)
    if cov is not None:  # refine the steps to a fifth of the standard deviations
        refined = laplace_covariance(posterior, z_map, 0.2 * np.sqrt(np.diag(cov)))
        cov = cov if refined is None else refined
    return z_map, cov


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
    spread = 0.01 * cov if cov is not None else 1e-6 * np.eye(k)
    Z = rng.multivariate_normal(z_map, spread, size=walkers)
    bad = ~np.isfinite(posterior(Z))
    Z[bad] = z_map + 1e-6 * rng.standard_normal((bad.sum(), k))
    return Z


def _burn_and_thin(tau, steps):
    if not np.all(np.isfinite(tau)):
        return steps // 2, 1
    return int(min(np.ceil(5 * np.max(tau)), steps // 2)), max(1, int(0.5 * np.min(tau)))


def _diagnostics(Z):
    """(max split R-hat, min bulk ESS) over parameters of a (draws, walkers, k) chain."""
    import arviz as az

    chains = np.moveaxis(Z, 1, 0)  # (walkers, draws, k): walkers as chains, as az.from_emcee does
    rhat = max(float(az.rhat(chains[:, :, j])) for j in range(Z.shape[2]))
    ess = min(float(az.ess(chains[:, :, j], method="bulk")) for j in range(Z.shape[2]))
    return rhat, ess


def calibrate(posterior: Posterior, *, seed: int, walkers: int | None = None, max_steps: int = 20000,
              start: str = "map", check_every: int = 50, tau_multiple: float = 50.0, tau_rtol: float = 0.05,
              rhat_max: float = 1.01, min_ess: float = 1000.0, adapt_at=(100,), store=None,
              identity: dict | None = None, progress=None) -> CalibrationResult:
    """Sample the posterior with emcee until converged (see the module docstring).

    Converged means: the chain is longer than ``tau_multiple`` integrated
    autocorrelation times, τ moved by less than ``tau_rtol`` since the last
    check, and after burn-in (5τ) and thinning (τ/2) every parameter has split
    R-hat ≤ ``rhat_max`` and bulk ESS ≥ ``min_ess`` (ArviZ, walkers as chains).

    At the steps in ``adapt_at`` (if not yet converged) the independence
    proposal is refitted to the second half of the chain so far (mean and
    covariance, which captures skewed posteriors near a prior bound far better
    than the Laplace approximation); the chain before the last refit is
    burn-in, so the kept chain has one fixed kernel.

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
        ``progress(steps_done, max_steps, tau_max)`` after each check.
    """
    k = len(posterior.names)
    walkers = walkers or max(32, 4 * k)
    if start not in ("map", "prior"):
        raise ValueError(f"start must be 'map' or 'prior', got {start!r}")
    stamp = fingerprint(posterior, walkers, seed, start) | (identity or {})
    rng = np.random.default_rng(seed)
    if store is not None and Path(store).is_file():
        backend = ResumableBackend.load(store, stamp)
        state, resumed = None, backend.iteration  # continue from the stored last sample and random state
    else:
        backend, resumed = ResumableBackend(), 0
        backend.extras = {}
        z_map = cov = None
        if start == "map":
            z_map, cov = _map_and_laplace(posterior)
            if cov is not None:
                backend.extras = {"laplace_mean": z_map, "laplace_cov": cov}
        state = initial_walkers(posterior, walkers, rng, start, z_map, cov)
    def make_sampler():
        return emcee.EnsembleSampler(walkers, k, posterior, vectorize=True, moves=_moves(backend.extras),
                                     backend=backend)

    sampler = make_sampler()
    if resumed == 0:
        sampler.random_state = np.random.RandomState(seed).get_state()

    def start_of_segment():  # the chain kept for analysis begins at the last adaptation
        return int(backend.extras.get("adapted_at", 0))

    def autocorr(steps):
        return emcee.autocorr.integrated_time(sampler.get_chain()[start_of_segment():steps], tol=0)

    def is_converged(tau, previous):
        length = sampler.iteration - start_of_segment()
        settled = previous is not None and np.all(np.abs(previous - tau) <= tau_rtol * tau)
        if not (np.all(np.isfinite(tau)) and np.all(tau_multiple * tau < length) and settled):
            return False
        burn, thin = _burn_and_thin(tau, length)
        rhat, ess = _diagnostics(sampler.get_chain(discard=start_of_segment() + burn, thin=thin))
        return rhat <= rhat_max and ess >= min_ess

    # Decisions are taken at multiples of check_every only, from the chain so far,
    # so that a resumed run stops exactly where an uninterrupted one does.
    tau, previous, converged = np.full(k, np.inf), None, False
    if sampler.iteration - start_of_segment() >= check_every:
        if sampler.iteration - start_of_segment() >= 2 * check_every:
            previous = autocorr(sampler.iteration - check_every)
        tau = autocorr(sampler.iteration)
        converged = is_converged(tau, previous)
        previous = tau
    while not converged and sampler.iteration < max_steps:
        chunk = min(check_every - sampler.iteration % check_every, max_steps - sampler.iteration)
        state = sampler.run_mcmc(state, chunk, progress=False)
        if sampler.iteration in adapt_at and start_of_segment() < sampler.iteration:
            # Refit the independence proposal to the second half of the chain so far;
            # everything before this point is burn-in.
            recent = sampler.get_chain()[sampler.iteration // 2:].reshape(-1, k)
            backend.extras.update(laplace_mean=recent.mean(axis=0), laplace_cov=np.cov(recent.T),
                                  adapted_at=sampler.iteration)
            state, sampler = None, make_sampler()
        if store is not None:
            sampler.backend.save(store, stamp)
        if sampler.iteration - start_of_segment() < check_every:
            previous = None
            continue
        tau = autocorr(sampler.iteration)
        converged = is_converged(tau, previous)
        previous = tau
        if progress:
            progress(sampler.iteration, max_steps, float(np.max(tau)))
    burn, thin = _burn_and_thin(tau, sampler.iteration - start_of_segment())
    burn += start_of_segment()
    Z = sampler.get_chain(discard=burn, thin=thin)
    X = posterior.physical(Z.reshape(-1, k)).reshape(Z.shape)
    notes = [] if converged else [f"not converged within {max_steps} steps (chain {sampler.iteration} steps, "
                                  f"{tau_multiple:g} tau = {tau_multiple * np.max(tau):.0f})"]
    return CalibrationResult(names=posterior.names, samples=X, log_prob=sampler.get_log_prob(discard=burn, thin=thin),
                             tau=tau, steps=sampler.iteration, burn=burn, thin=thin, converged=converged,
                             acceptance=float(np.mean(sampler.acceptance_fraction)), resumed_from=resumed,
                             notes=notes)


def _moves(extras):
    """The move mixture: independence proposals (when a proposal is known) and
    differential evolution."""
    if "laplace_cov" not in extras:
        return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    independence = IndependenceMove(extras["laplace_mean"], 1.2**2 * extras["laplace_cov"])
    return [(independence, 0.5), (emcee.moves.DEMove(), 0.4), (emcee.moves.DESnookerMove(), 0.1)]
