"""The posterior on disk: an ArviZ InferenceData (SPEC §5: posterior,
sample_stats, observed_data, prior; plus constant_data with each curve's
times) and its summary table."""
from __future__ import annotations

import json
import warnings

import numpy as np

with warnings.catch_warnings():  # ArviZ 0.2x announces its 1.0 refactor on import
    warnings.simplefilter("ignore", FutureWarning)
    import arviz as az

SUMMARY_COLUMNS = ["parameter", "mean", "sd", "hdi_3%", "hdi_97%", "ess_bulk", "ess_tail", "r_hat"]


def _point_dim(curve_id):
    return f"point_{curve_id}"


def inference_data(result, posterior, *, prior_draws: int = 2000, seed: int = 0, attrs=None) -> az.InferenceData:
    """InferenceData of a :class:`~uq.calibration.CalibrationResult`: walkers
    as chains, physical units; observed masses [kg] and times [s] per curve."""
    curves = posterior.likelihood.curves
    samples = np.moveaxis(result.samples, 1, 0)  # (walkers, draws, k)
    post = {name: samples[:, :, j] for j, name in enumerate(result.names)}
    draws = posterior.priors.sample(np.random.default_rng(seed), prior_draws)
    prior = {name: draws[None, :, j] for j, name in enumerate(posterior.names)}
    observed = {f"mass_{c.id}": c.mass for c in curves}
    constant = {f"time_{c.id}": c.time for c in curves}
    dims = {f"mass_{c.id}": [_point_dim(c.id)] for c in curves} | {f"time_{c.id}": [_point_dim(c.id)] for c in curves}
    for c in curves:
        if c.mass_sd is not None:
            constant[f"mass_sd_{c.id}"] = c.mass_sd
            dims[f"mass_sd_{c.id}"] = [_point_dim(c.id)]
    meta = {
        "curves": json.dumps([{"id": c.id, "kind": c.scene.kind, "aperture": c.scene.aperture, "grain": c.scene.grain}
                              for c in curves]),
        "excluded_curves": json.dumps(posterior.likelihood.excluded),
        "fixed_parameters": json.dumps(posterior.priors.fixed),
        "steps": result.steps, "burn": result.burn, "thin": result.thin,
        "tau": json.dumps(dict(zip(result.names, map(float, result.tau)))),
        "converged": int(result.converged), "acceptance": result.acceptance,
    } | (attrs or {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return az.from_dict(posterior=post, sample_stats={"lp": result.log_prob.T}, prior=prior,
                            observed_data=observed, constant_data=constant, dims=dims, attrs=meta)


def summary(idata: az.InferenceData):
    """The ArviZ summary with SPEC §5's columns (94% HDI)."""
    table = az.summary(idata, kind="all", hdi_prob=0.94, round_to="none")
    table = table.rename_axis("parameter").reset_index()
    return table[SUMMARY_COLUMNS]


def load(path) -> az.InferenceData:
    """An InferenceData written by ``silo-uq calibrate`` (``ValueError`` if
    the file is not one)."""
    try:
        idata = az.from_netcdf(str(path))
    except Exception as exc:  # noqa: BLE001  (netCDF/HDF5 raise many kinds)
        raise ValueError(f"{path}: not a readable posterior file ({type(exc).__name__}: {exc})") from None
    if "posterior" not in idata.groups() or "curves" not in idata.attrs:
        raise ValueError(f"{path}: not a silo-uq posterior (no posterior group with curve metadata)")
    return idata
