"""The maximum a posteriori point and the Laplace approximation there, by
central differences in vectorized batches.

The curves are independent given the shared parameters, so the log-posterior
is ``shared(z) + Σ_c T_c(z)`` where curve c's term depends on the shared
coordinates and its own only (:meth:`uq.sampler.Posterior.terms`).  A
step along *all* curves' t0 at once therefore gives every curve's derivative
in t0 from its own term: the gradient costs 2·(shared + families) + 1
evaluations instead of 2·k + 1, and the Hessian (block-arrow: no coupling
between two curves' own coordinates) 4 per pair of directions instead of 4
per pair of coordinates: ~500 evaluations instead of ~13,000 for 35 curves
with t0 and φ each.
"""
from __future__ import annotations

import numpy as np
from scipy import optimize

from ..priors import split_per_curve


def directions(posterior) -> list[np.ndarray]:
    """The coordinates stepped together: each shared one alone, then each
    family of per-curve ones (all t0, all φ), which touch disjoint curves."""
    family = {}
    for column in posterior.curve_columns:
        family.setdefault(split_per_curve(posterior.names[column])[0], []).append(column)
    return [np.array([j]) for j in posterior.shared_columns] + [np.array(c) for c in family.values()]


def _evaluate(posterior, rows):
    """(total (n,), per-curve terms (n, curves)) of rows of coordinates."""
    shared, per_curve = posterior.terms(np.asarray(rows))
    return shared + per_curve.sum(axis=1), per_curve


def _difference(ownership, values, columns_a, columns_b):
    """The entries (a, b) a stencil over directions A and B determines, and
    their stencil sums: from the total where both are shared, else from the
    terms of the curve the per-curve column belongs to (a and b of one curve)."""
    total, per_curve = values
    shared, owner = ownership
    entries = []
    for a in columns_a:
        for b in columns_b:
            if a in shared and b in shared:
                entries.append(((a, b), total))
            elif a in shared or b in shared or owner[a] == owner[b]:
                entries.append(((a, b), per_curve[:, owner[b] if b in owner else owner[a]]))
    return [pair for pair, _ in entries], [values for _, values in entries]


def _ownership(posterior):
    """(the shared columns, per-curve column → its curve), as Python containers."""
    return (set(posterior.shared_columns.tolist()),
            dict(zip(posterior.curve_columns.tolist(), posterior.column_curve.tolist())))


def gradient(posterior, z, step):
    """(log-posterior at z, its gradient) by central differences, steps
    ``step`` (k,), or (−inf, None) where a stencil point is outside."""
    dirs = directions(posterior)
    rows = [z]
    for d in dirs:
        for sign in (1, -1):
            row = z.copy()
            row[d] += sign * step[d]
            rows.append(row)
    total, per_curve = _evaluate(posterior, rows)
    if not np.all(np.isfinite(total)):
        return -np.inf, None
    grad = np.empty(z.size)
    ownership = _ownership(posterior)
    for n, d in enumerate(dirs):
        up, down = 1 + 2 * n, 2 + 2 * n
        for column in d:
            _, sums = _difference(ownership, (total, per_curve), [column], [column])
            grad[column] = (sums[0][up] - sums[0][down]) / (2 * step[column])
    return total[0], grad


#: The objective of :func:`find_map` outside the model's domain, above the start's: a finite value lets
#: L-BFGS-B's line search step back from the domain's edge (an infinite one ends the search at its first trial).
OUTSIDE_PENALTY = 1e10


def find_map(posterior, z0, *, metric=None, step: float = 1e-5, maxiter: int = 1000):
    """Maximum a posteriori point in unconstrained coordinates (L-BFGS-B),
    searched in the coordinates u of z = z0 + metric·u: with the Cholesky
    factor of a covariance as ``metric`` the problem is well-conditioned.

    A posterior that lies against the edge of the model's domain (a
    mixture whose liquid would reach the bed first) is searched up to it: a
    trial outside it counts as :data:`OUTSIDE_PENALTY` worse than the start."""
    steps = np.full(z0.size, step)
    metric = np.eye(z0.size) if metric is None else metric
    start = posterior(z0[None, :])[0]
    outside = (-start + OUTSIDE_PENALTY) if np.isfinite(start) else np.inf

    def objective(u):
        value, grad = gradient(posterior, z0 + metric @ u, steps)
        return (outside, np.zeros(u.size)) if grad is None else (-value, -(metric.T @ grad))

    best = optimize.minimize(objective, np.zeros(z0.size), jac=True, method="L-BFGS-B", options={"maxiter": maxiter})
    return z0 + metric @ best.x


def laplace_covariance(posterior, z, scale, *, repair: bool = False):
    """Inverse of the negative Hessian of the log-posterior at ``z``, by
    central differences with steps ``scale`` (one vectorized batch); None
    where a stencil point is outside, or where it is not positive definite
    (with ``repair``: then the magnitudes of its curvatures, see
    :func:`positive_inverse`)."""
    k = z.size
    h = np.asarray(scale, dtype=float) * np.ones(k)
    dirs = directions(posterior)
    pairs = [(i, j) for i in range(len(dirs)) for j in range(i, len(dirs))]
    rows = []
    for i, j in pairs:
        for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            row = z.copy()
            row[dirs[i]] += si * h[dirs[i]]
            row[dirs[j]] += sj * h[dirs[j]]
            rows.append(row)
    total, per_curve = _evaluate(posterior, rows)
    if not np.all(np.isfinite(total)):
        return None
    H = np.zeros((k, k))
    ownership = _ownership(posterior)
    for n, (i, j) in enumerate(pairs):
        stencil = slice(4 * n, 4 * n + 4)
        entries, sums = _difference(ownership, (total[stencil], per_curve[stencil]), dirs[i], dirs[j])
        for (a, b), f in zip(entries, sums):
            H[a, b] = H[b, a] = (f[0] - f[1] - f[2] + f[3]) / (4 * h[a] * h[b])
    return positive_inverse(-H, repair=repair)


def positive_inverse(A, *, repair: bool = False):
    """A⁻¹ of a symmetric positive definite A; None if A is not, or with
    ``repair`` the inverse with each eigenvalue λ replaced by |λ| (and
    zeros by the smallest nonzero magnitude).  An optimizer can stop at a
    kink of the log-posterior (a curve's opening time, where the model's
    slope jumps), where the Hessian points the wrong way along the kink; as
    a proposal's scale its magnitude is what matters, and the chain corrects
    the rest."""
    values, vectors = np.linalg.eigh(A)
    if not np.all(values > 0):
        if not repair:
            return None
        magnitude = np.abs(values)
        values = np.where(magnitude > 0, magnitude, magnitude[magnitude > 0].min())
    return (vectors / values) @ vectors.T


#: Iterations of the rough search of :func:`map_and_laplace`, with per-curve coordinates and without: past them
#: the whitened search is the faster way.  With per-curve coordinates forty reach the same maximum as a hundred;
#: with shared ones twenty do (the bundled data: the same maximum to 1e-10), and fewer do not everywhere (ten leave
#: the viscous jet's 35 lab-like curves at a log-density 437 below the mode, where the whitened search stops).
ROUGH_ITERATIONS = {"per curve": 40, "shared": 20}


def map_and_laplace(posterior, *, rough_iterations: int | None = None):
    """(MAP in unconstrained coordinates, Laplace covariance or None), from
    the prior medians: a rough search (``rough_iterations``, default
    :data:`ROUGH_ITERATIONS`), then a search whitened by the Laplace
    covariance there (where a stencil point is not outside), which the
    per-curve coordinates' disparate scales make hundreds of iterations
    shorter (also where the rough point sits at a kink: the repaired
    curvatures still give the scales)."""
    if rough_iterations is None:
        rough_iterations = ROUGH_ITERATIONS["per curve" if posterior.has_curve_coordinates else "shared"]
    k = len(posterior.names)
    medians = posterior.priors.ppf(np.full((1, k), 0.5))
    z_map = find_map(posterior, posterior.priors.to_unconstrained(medians)[0], maxiter=rough_iterations)
    cov = laplace_covariance(posterior, z_map, 1e-4, repair=True)
    z_map = find_map(posterior, z_map, metric=None if cov is None else np.linalg.cholesky(cov))
    cov = laplace_covariance(posterior, z_map, 1e-4, repair=True)
    if cov is not None:  # refine the steps to a fifth of the standard deviations
        refined = laplace_covariance(posterior, z_map, 0.2 * np.sqrt(np.diag(cov)), repair=True)
        cov = cov if refined is None else refined
    return z_map, cov
