"""Pushing posterior (or prior) draws through the model: credible bands of
curves and distributions of the quantities of interest."""
from __future__ import annotations

import numpy as np

import model


def thinned_draws(samples, names, fixed, n: int, seed: int) -> dict[str, np.ndarray]:
    """``n`` parameter sets drawn without replacement from posterior samples
    (draws, walkers, k), as a model parameter mapping with fixed values."""
    flat = samples.reshape(-1, samples.shape[-1])
    rng = np.random.default_rng(seed)
    pick = rng.choice(flat.shape[0], size=min(n, flat.shape[0]), replace=False)
    params = {name: flat[pick, j] for j, name in enumerate(names)}
    params.update({name: np.full(pick.size, value) for name, value in fixed.items()})
    return params


def mass_bands(scenes, params, grids, probabilities=(0.025, 0.5, 0.975)):
    """Quantiles over the parameter sets of M(t) on each scene's time grid:
    a list of arrays (len(probabilities), len(grid)) [kg], NaN draws ignored."""
    results = model.simulate_many(scenes, params, grids)
    return [np.nanquantile(r.mass, probabilities, axis=0) for r in results]
