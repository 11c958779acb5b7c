"""The sampling loop: emcee's ensemble sampler run in chunks until the chain
has converged (τ, R-hat, ESS; :mod:`uq.sampler.convergence`) or the step
budget is spent, from the maximum a posteriori point and its Laplace
approximation (:mod:`uq.sampler.laplace`) or from prior draws, with the
proposals refitted to the chain at a few early steps, stored in a
resumable HDF5 chain (:mod:`uq.sampler.chainstore`) under a fingerprint of
everything that determines it, the move schedule included."""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import emcee
import numpy as np

from ..curves import curves_digest
from .chainstore import ResumableBackend
from .convergence import burn_and_thin, diagnostics
from .density import Posterior
from .laplace import map_and_laplace
from .mixture import fit_mixture
from .schedule import close_acceptance, count_acceptance, default_moves, describe_moves, record_draw_shape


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
    R-hat − 1 falls as 1/(kept length); a refit still to come restarts the
    kept chain unless the chain expects to converge within as many steps
    as it has run since its last refit."""
    length = step - segment_start
    tau = float(np.max(tau))
    if not np.isfinite(tau):
        return step + 2 * check_every
    burn = min(5 * tau, length / 2)
    kept = max(length - burn, 1.0)
    per_step = ess / kept if np.isfinite(ess) and ess > 0 else walkers / tau
    after_burn = max(min_ess / per_step, kept * (rhat - 1) / (rhat_max - 1) if np.isfinite(rhat) else 0.0)
    expected = segment_start + max(tau_multiple * tau, burn + after_burn, length + check_every)
    for refit in sorted(a for a in adapt_at if a > step):
        if expected <= refit or expected - refit <= refit - segment_start:
            break
        segment_start, expected = refit, refit + max(tau_multiple * tau, 5 * tau + after_burn)
    return int(expected)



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
    seconds: float = 0.0       # the chain's whole sampling time [s], over every run that resumed it



#: The steps at which the proposals are refitted to the chain (see :func:`calibrate`), at doubling steps until
#: the chain expects to converge before it would gain from another: a chain started near the mode of a misfit or
#: ridged posterior is far from it after its first steps, and a proposal fitted there is seldom accepted.  With
#: shared coordinates only the first refit comes at 50 and the second at 200: the independence proposals spread
#: the walkers from their small ball within tens of steps, and a near-Gaussian posterior's chain converges at the
#: second or soon after it, which it then passes without a refit (the bundled data: at step 200-250 over five
#: seeds).  With per-curve coordinates the first refit comes at 100 and the second at 250, since the Laplace
#: approximation can be far off where an optimizer stops at a kink (a slow curve's opening) and a short chain's
#: covariance in tens of dimensions is itself rough; the later ones follow a chain still spreading along a ridge
#: (the bed's resistance against the fills' φ), whose shape at step 250 is narrower than the posterior's.
ADAPT_AT = (50, 200, 400, 800, 1600, 3200)
ADAPT_AT_PER_CURVE = (100, 250, 500, 1000, 2000, 4000, 8000)


def fingerprint(posterior: Posterior, walkers: int, seed: int, start: str) -> dict:
    """What identifies a run, so a stored chain is only resumed by the same
    one: every number and the whole scene of every curve, every prior (free
    and fixed, with all its arguments) and the sampler's settings."""
    tables = json.dumps(posterior.priors.to_tables(), sort_keys=True)
    return {"names": list(posterior.names), "walkers": walkers, "seed": seed, "start": start,
            "data": curves_digest(posterior.likelihood.curves), "priors": hashlib.sha256(tables.encode()).hexdigest(),
            "errors_in_variables": posterior.likelihood.errors_in_variables}


def default_adapt_at(posterior: Posterior) -> tuple:
    """The refit steps of a chain of ``posterior``: :data:`ADAPT_AT_PER_CURVE` with per-curve coordinates, else
    :data:`ADAPT_AT`."""
    return ADAPT_AT_PER_CURVE if posterior.has_curve_coordinates else ADAPT_AT


#: How :func:`calibrate` decides at a refit step whether to refit (part of a chain's stamp, so that a chain stored
#: under another rule is not resumed).
REFIT_RULE = "at each refit step, unless the chain expects to converge within its steps since the last refit"


def chain_stamp(posterior: Posterior, walkers: int, seed: int, start: str, moves=None, adapt_at=None) -> dict:
    """What a chain store is stamped with (beyond a study's own identity): :func:`fingerprint`, the move
    schedule (:func:`describe_moves`), the refit steps (default :func:`default_adapt_at`) and
    :data:`REFIT_RULE`."""
    adapt_at = default_adapt_at(posterior) if adapt_at is None else adapt_at
    schedule = describe_moves(moves, per_curve=posterior.has_curve_coordinates)
    return fingerprint(posterior, walkers, seed, start) | {"moves": schedule, "adapt_at": list(adapt_at),
                                                           "refit_rule": REFIT_RULE}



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
    spread = (1.0 if posterior.has_curve_coordinates else 0.01) * cov if cov is not None else 1e-6 * np.eye(k)
    Z = rng.multivariate_normal(z_map, spread, size=walkers)
    bad = ~np.isfinite(posterior(Z))
    Z[bad] = z_map + 1e-6 * rng.standard_normal((bad.sum(), k))
    return Z



def _given_walkers(posterior: Posterior, initial, walkers: int, rng):
    """``walkers`` distinct rows of ``initial`` with a finite log-density, in random order (evaluated a few
    walkers' worth at a time).  A chain's draws repeat a row wherever a walker stayed put; two walkers started
    at one point would make differential evolution's snooker step divide by their zero distance."""
    distinct = np.unique(initial, axis=0)
    rows, good = distinct[rng.permutation(distinct.shape[0])], []
    for at in range(0, rows.shape[0], 2 * walkers):
        batch = rows[at:at + 2 * walkers]
        good.append(batch[np.isfinite(posterior(batch))])
        if sum(g.shape[0] for g in good) >= walkers:
            return np.vstack(good)[:walkers]
    raise ValueError(f"only {sum(g.shape[0] for g in good)} of the {distinct.shape[0]} distinct given draws have a "
                     f"finite posterior; {walkers} walkers need as many")


def calibrate(posterior: Posterior, *, seed: int, walkers: int | None = None, max_steps: int = 20000,
              start: str = "map", check_every: int = 50, tau_multiple: float = 20.0, rhat_max: float = 1.01,
              min_ess: float = 1000.0, adapt_at=None, store=None, identity: dict | None = None, progress=None,
              workers: int = 1, moves=None, initial=None) -> CalibrationResult:
    """Sample the posterior with emcee until converged (see the module docstring).

    Converged means: the chain is longer than ``tau_multiple`` integrated
    autocorrelation times and after burn-in (5τ) and thinning (τ/2) every
    parameter has split R-hat ≤ ``rhat_max`` (ArviZ, over four groups of
    walkers: :func:`~uq.sampler.convergence.walker_groups`) and bulk ESS ≥
    ``min_ess`` (ArviZ, walkers as chains).  τ is not asked to settle: its
    estimate keeps growing slowly with the chain long after R-hat and the
    ESS are met, which R-hat and the ESS, whose estimators see the
    between-walker variance, do not need.

    At the steps in ``adapt_at`` (if not yet converged; by default
    :data:`ADAPT_AT` or, with per-curve coordinates, :data:`ADAPT_AT_PER_CURVE`)
    the Gaussian approximation behind the proposals is refitted to the
    second half of the chain since the last refit (mean and covariance,
    which captures skewed posteriors near a prior bound, and the posterior
    around a kink of a curve's opening, far better than the Laplace
    approximation), and a Gaussian mixture of the shared coordinates
    (:func:`~uq.sampler.mixture.fit_mixture`) becomes the shape of their
    independence proposals, which follows a curved ridge; the chain before
    the last refit is burn-in, so the kept chain has one fixed kernel.  A
    refit after the first is skipped where the last convergence check
    expects the chain to converge within as many steps as it has run since
    its last refit; each refit step decides afresh.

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
    initial : array (n, k), optional
        Unconstrained draws of a posterior close to this one (the full-data
        posterior of a refit without some curves, in this posterior's
        coordinates): instead of ``start``, the walkers start at draws of
        it that have a finite density here, and the first proposals are
        fitted to all of it (then refitted as ``adapt_at`` says: a posterior
        without some curves is wider than the one with them, and a proposal
        of the narrower one is seldom accepted in its tails).
    """
    with posterior.parallel(workers):
        return _calibrate(posterior, seed, walkers, max_steps, start, check_every, tau_multiple, rhat_max,
                          min_ess, adapt_at, store, identity, progress, moves, initial)



def _calibrate(posterior, seed, walkers, max_steps, start, check_every, tau_multiple, rhat_max, min_ess,
               adapt_at, store, identity, progress, moves, initial):
    began = time.perf_counter()
    k = len(posterior.names)
    # Gibbs moves need no large ensemble: R-hat wants long chains more than many
    walkers = walkers or (max(24, 2 * posterior.shared_columns.size) if posterior.has_curve_coordinates
                          else max(32, 4 * posterior.shared_columns.size))
    if start not in ("map", "prior"):
        raise ValueError(f"start must be 'map' or 'prior', got {start!r}")
    if initial is not None:
        start = "given"
    adapt_at = default_adapt_at(posterior) if adapt_at is None else adapt_at
    stamp = chain_stamp(posterior, walkers, seed, start, moves, adapt_at) | (identity or {})
    rng = np.random.default_rng(seed)
    if store is not None and Path(store).is_file():
        backend = ResumableBackend.load(store, stamp)
        state, resumed = None, backend.iteration  # continue from the stored last sample and random state
    else:
        backend, resumed = ResumableBackend(), 0
        backend.extras = {}
        z_map = cov = None
        if initial is not None:
            state = _given_walkers(posterior, np.atleast_2d(initial), walkers, rng)
            backend.extras = {"laplace_mean": initial.mean(axis=0), "laplace_cov": np.atleast_2d(np.cov(initial, rowvar=False))}
            record_draw_shape(backend.extras, posterior, initial)
        elif start == "map":
            z_map, cov = map_and_laplace(posterior)
            if cov is not None:
                backend.extras = {"laplace_mean": z_map, "laplace_cov": cov}
        if initial is None:
            state = initial_walkers(posterior, walkers, rng, start, z_map, cov)
    earlier = float(backend.extras.get("seconds", 0.0))  # the runs this one resumes

    def seconds():
        return earlier + time.perf_counter() - began

    schedule = []

    def make_sampler():
        schedule[:] = default_moves(backend.extras, posterior) if moves is None else list(moves)
        return emcee.EnsembleSampler(walkers, k, posterior, vectorize=True, moves=schedule, backend=backend)

    sampler = make_sampler()
    if resumed == 0:
        sampler.random_state = np.random.RandomState(seed).get_state()

    def start_of_segment():  # the chain kept for analysis begins at the last adaptation
        return int(backend.extras.get("adapted_at", 0))

    def check():
        """The convergence check of the chain so far: (τ, converged, what failed)."""
        with np.errstate(invalid="ignore"):  # a coordinate no walker has moved yet: τ is NaN, and shown as such
            tau = emcee.autocorr.integrated_time(sampler.get_chain()[start_of_segment():], tol=0)
        length = sampler.iteration - start_of_segment()
        burn, thin = burn_and_thin(tau, length)
        rhat, ess = diagnostics(sampler.get_chain(discard=start_of_segment() + burn, thin=thin))
        failed = ([] if np.all(np.isfinite(tau)) and np.all(tau_multiple * tau < length) else
                  [f"{tau_multiple:g} tau = {tau_multiple * np.max(tau):.0f} steps is longer than the chain's "
                   f"{length} since its last refit"])
        failed += [] if rhat <= rhat_max else [f"R-hat {rhat:.3f} is above {rhat_max:g}"]
        failed += [] if ess >= min_ess else [f"the smallest bulk ESS {ess:.0f} is below {min_ess:g} (--min-ess)"]
        converged = not failed
        outlook["steps"] = _expected_steps(sampler.iteration, start_of_segment(), tau, rhat, ess, walkers, (),
                                           tau_multiple, rhat_max, min_ess, check_every)
        if progress:
            expected = sampler.iteration if converged else min(max_steps, _expected_steps(
                sampler.iteration, start_of_segment(), tau, rhat, ess, walkers, adapt_at, tau_multiple, rhat_max,
                min_ess, check_every))
            progress(Check(sampler.iteration, max_steps, float(np.max(tau)), rhat, ess, expected, converged))
        return tau, converged, failed

    outlook = {"steps": np.inf}  # where the last check expected the chain to converge without another refit

    # Decisions are taken at multiples of check_every only, from the chain so far,
    # so that a resumed run stops exactly where an uninterrupted one does.
    tau, converged, failed = np.full(k, np.inf), False, ["the chain is shorter than one check"]
    if sampler.iteration - start_of_segment() >= check_every:
        tau, converged, failed = check()
    while not converged and sampler.iteration < max_steps:
        chunk = min(check_every - sampler.iteration % check_every, max_steps - sampler.iteration)
        state = sampler.run_mcmc(state, chunk, progress=False,  # fewer walkers than coordinates is
                                 skip_initial_state_check=posterior.has_curve_coordinates)  # fine in blocks
        count_acceptance(backend.extras, schedule)
        if sampler.iteration in adapt_at and start_of_segment() < sampler.iteration:
            # Refit the proposals to the second half of the chain since the last refit; everything before
            # this point is burn-in.  Where the chain expects to converge within as many steps as it has run
            # since its last refit (a refit would restart it), it goes on as it is; the next refit step decides
            # afresh, so a chain that drifts after it seemed near is refitted again.
            recent = sampler.get_chain()[(start_of_segment() + sampler.iteration) // 2:]
            near = outlook["steps"] - sampler.iteration <= sampler.iteration - start_of_segment()
            if not ("mixture_weights" in backend.extras and near):
                mixture = fit_mixture(recent[:, :, posterior.shared_columns], seed=seed)
                flat = recent.reshape(-1, k)
                backend.extras.update(laplace_mean=flat.mean(axis=0),
                                      laplace_cov=np.atleast_2d(np.cov(flat, rowvar=False)),  # (k, k), k = 1 too
                                      mixture_weights=mixture.weights, mixture_means=mixture.means,
                                      mixture_covs=mixture.covs, adapted_at=sampler.iteration)
                record_draw_shape(backend.extras, posterior, flat)
                close_acceptance(backend.extras)
                state, sampler = None, make_sampler()
        if store is not None:
            backend.extras["seconds"] = np.float64(seconds())
            sampler.backend.save(store, stamp)
        if sampler.iteration - start_of_segment() < check_every:
            if progress:
                progress(Check(sampler.iteration, max_steps, np.nan, np.nan, np.nan, min(max_steps, _expected_steps(
                    sampler.iteration, start_of_segment(), np.inf, np.nan, np.nan, walkers, adapt_at, tau_multiple,
                    rhat_max, min_ess, check_every)), False))
            continue
        tau, converged, failed = check()
    start = start_of_segment()
    if sampler.iteration == start:  # the budget ended on a refit: keep the whole chain rather than none
        start = 0
        with np.errstate(invalid="ignore"):
            tau = emcee.autocorr.integrated_time(sampler.get_chain(), tol=0)
    burn, thin = burn_and_thin(tau, sampler.iteration - start)
    burn += start
    Z = sampler.get_chain(discard=burn, thin=thin)
    X = posterior.physical(Z.reshape(-1, k)).reshape(Z.shape)
    notes = [] if converged else [f"not converged within {max_steps} steps: " + "; ".join(failed)]
    return CalibrationResult(names=posterior.names, samples=X, log_prob=sampler.get_log_prob(discard=burn, thin=thin),
                             tau=tau, steps=sampler.iteration, burn=burn, thin=thin, converged=converged,
                             acceptance=float(np.mean(sampler.acceptance_fraction)), resumed_from=resumed,
                             notes=notes, seconds=seconds())
