"""MCMC calibration with emcee: the joint posterior of the physical and noise
parameters given a set of digitized curves.

The sampler works in the unconstrained coordinates of the priors' bijections
(log-Jacobian included), evaluates every walker in one vectorized call, and
mixes differential-evolution moves (DE 80%, DE-snooker 20%), which handle
the strong linear trade-offs of this model (C·φ, Kozeny constant vs d²) well.
It starts from the maximum a posteriori point (L-BFGS-B on the unconstrained
log-posterior, gradients by central differences in one batch) plus a ball of
a tenth of the Laplace covariance, or from prior draws.  It stops once the
chain is longer than ``tau_multiple`` integrated autocorrelation times and
the estimate has changed by less than ``tau_rtol`` since the last check, or
at ``max_steps``; then it drops 2·τ of burn-in and thins by τ/2.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import emcee
import numpy as np
from scipy import optimize

from .chainstore import ResumableBackend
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
    """What identifies a run, so a stored chain is only resumed by the same one."""
    data = hashlib.sha256()
    for c in posterior.likelihood.curves:
        data.update(c.id.encode())
        data.update(np.ascontiguousarray(c.time).tobytes())
        data.update(np.ascontiguousarray(c.mass).tobytes())
    priors = {n: [p.dist, sorted(p.args.items())] for n, p in posterior.priors.free.items()}
    return {"names": list(posterior.names), "walkers": walkers, "seed": seed, "start": start,
            "data": data.hexdigest(), "priors": repr(priors), "fixed": repr(sorted(posterior.priors.fixed.items())),
            "errors_in_variables": posterior.likelihood.errors_in_variables}


def initial_walkers(posterior: Posterior, walkers: int, rng, start: str):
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
    medians = posterior.priors.ppf(np.full((1, k), 0.5))
    z_map, cov = find_map(posterior, posterior.priors.to_unconstrained(medians)[0])
    cov = 0.5 * (cov + cov.T)
    if not np.all(np.linalg.eigvalsh(cov) > 0):
        cov = np.eye(k) * 1e-4
    Z = rng.multivariate_normal(z_map, 0.01 * cov, size=walkers)
    bad = ~np.isfinite(posterior(Z))
    Z[bad] = z_map + 1e-6 * rng.standard_normal((bad.sum(), k))
    return Z


def calibrate(posterior: Posterior, *, seed: int, walkers: int | None = None, max_steps: int = 20000,
              start: str = "map", check_every: int = 100, tau_multiple: float = 50.0, tau_rtol: float = 0.01,
              store=None, progress=None) -> CalibrationResult:
    """Sample the posterior with emcee until converged (see the module docstring).

    Parameters
    ----------
    store : path, optional
        HDF5 chain store: saved every ``check_every`` steps; an existing store
        of the same run is resumed, one of another run refused.
    progress : callable, optional
        ``progress(steps_done, max_steps, tau_max)`` after each check.
    """
    k = len(posterior.names)
    walkers = walkers or max(32, 4 * k)
    if start not in ("map", "prior"):
        raise ValueError(f"start must be 'map' or 'prior', got {start!r}")
    stamp = fingerprint(posterior, walkers, seed, start)
    resumed = 0
    backend = None
    if store is not None and _exists(store):
        backend = ResumableBackend.load(store, stamp)
        resumed = backend.iteration
    moves = [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    sampler = emcee.EnsembleSampler(walkers, k, posterior, vectorize=True, moves=moves,
                                    backend=backend or ResumableBackend())
    rng = np.random.default_rng(seed)
    if backend is None:
        sampler.random_state = np.random.RandomState(seed).get_state()
        state = initial_walkers(posterior, walkers, rng, start)
    else:
        state = None  # continue from the stored last sample and random state
    tau, previous, converged = np.full(k, np.inf), None, False
    while sampler.iteration < max_steps:
        chunk = min(check_every - sampler.iteration % check_every, max_steps - sampler.iteration)
        state = sampler.run_mcmc(state, chunk, progress=False)
        if store is not None:
            sampler.backend.save(store, stamp)
        tau = sampler.get_autocorr_time(tol=0)
        settled = previous is not None and np.all(np.abs(previous - tau) <= tau_rtol * tau)
        converged = bool(np.all(np.isfinite(tau)) and np.all(tau_multiple * tau < sampler.iteration) and settled)
        previous = tau
        if progress:
            progress(sampler.iteration, max_steps, float(np.max(tau)))
        if converged:
            break
    burn = int(min(2 * np.ceil(np.max(tau)), sampler.iteration // 2)) if np.all(np.isfinite(tau)) \
        else sampler.iteration // 2
    thin = max(1, int(0.5 * np.min(tau))) if np.all(np.isfinite(tau)) else 1
    Z = sampler.get_chain(discard=burn, thin=thin)
    X = posterior.physical(Z.reshape(-1, k)).reshape(Z.shape)
    notes = [] if converged else [f"not converged within {max_steps} steps (chain {sampler.iteration} steps, "
                                  f"{tau_multiple:g} tau = {tau_multiple * np.max(tau):.0f})"]
    return CalibrationResult(names=posterior.names, samples=X, log_prob=sampler.get_log_prob(discard=burn, thin=thin),
                             tau=tau, steps=sampler.iteration, burn=burn, thin=thin, converged=converged,
                             acceptance=float(np.mean(sampler.acceptance_fraction)), resumed_from=resumed,
                             notes=notes)


def _exists(path) -> bool:
    from pathlib import Path

    return Path(path).is_file()
