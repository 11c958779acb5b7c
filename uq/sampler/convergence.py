"""Convergence diagnostics of an ensemble's chain: R-hat over groups of
walkers, bulk ESS with the walkers as chains (ArviZ both), and the burn-in
and thinning the calibration and the surge measurement apply."""
from __future__ import annotations

import numpy as np


#: R-hat compares this many groups of walkers (see :func:`walker_groups`).
WALKER_GROUPS = 4


def walker_groups(chains, groups: int = WALKER_GROUPS):
    """(walkers, draws, ...) → (groups, draws·m, ...): the walkers in
    ``groups`` consecutive groups of m = ⌊walkers/groups⌋ (the last
    walkers % groups left out), each group's draws pooled step by step, so
    that a group's first half is its early draws.  R-hat compares these as
    the four chains of Vehtari et al. (2021), whose 1.01 assumes each holds
    ~100 effective draws: computed walker by walker, over tens of walkers
    whose total ESS is in the hundreds, R-hat's own noise (≈ 1 + 1/(2n) for
    n effective draws per half walker) exceeds 1.01 on a chain that mixes
    well, and the rule would ask an ESS of ~50 × the walkers."""
    chains = np.asarray(chains)
    groups = min(groups, chains.shape[0])
    m = chains.shape[0] // groups
    grouped = chains[:groups * m].reshape(groups, m, *chains.shape[1:])
    return np.swapaxes(grouped, 1, 2).reshape(groups, chains.shape[1] * m, *chains.shape[2:])


def diagnostics(Z):
    """(max split R-hat over four groups of walkers, min bulk ESS with
    walkers as chains) over the parameters of a (draws, walkers, k) chain."""
    import arviz as az

    chains = np.moveaxis(Z, 1, 0)  # (walkers, draws, k): walkers as chains, as az.from_emcee does
    grouped = walker_groups(chains)
    rhat = max(float(az.rhat(grouped[:, :, j])) for j in range(Z.shape[2]))
    ess = min(float(az.ess(chains[:, :, j], method="bulk")) for j in range(Z.shape[2]))
    return rhat, ess


def burn_and_thin(tau, steps):
    """(burn-in, thinning) [steps] of a chain of ``steps`` with autocorrelation
    times ``tau``: 5 of the longest τ (at most half the chain), half the
    shortest (at least 1); half the chain and no thinning while τ is unknown."""
    if not np.all(np.isfinite(tau)):
        return steps // 2, 1
    return int(min(np.ceil(5 * np.max(tau)), steps // 2)), max(1, int(0.5 * np.min(tau)))
