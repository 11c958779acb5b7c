"""The posterior on disk: an ArviZ InferenceData (docs/commands.md: posterior,
sample_stats, observed_data, prior; docs/guide/priors.md: log_likelihood; plus
constant_data with each curve's times and the study's description) and its
summary table."""
from __future__ import annotations

import dataclasses
import json
import math
import warnings

import numpy as np

from .executor import SerialExecutor, run_tasks
from .priors import split_per_curve

with warnings.catch_warnings():  # ArviZ 0.2x announces its 1.0 refactor on import
    warnings.simplefilter("ignore", FutureWarning)
    import arviz as az

SUMMARY_COLUMNS = ["parameter", "mean", "sd", "hdi_3%", "hdi_97%", "ess_bulk", "ess_tail", "r_hat"]
#: The one variable of the group log_likelihood: each observation's log-density (dims chain, draw,
#: point; coordinates ``point``, its curve, and ``observable``: mass, flow_rate, level_liquid, level_grains).
LOG_LIKELIHOOD = "obs"


def _point_dim(curve_id):
    return f"point_{curve_id}"


def _pointwise_block(posterior, block):
    like = posterior.likelihood
    out = like.pointwise(posterior.priors.as_params(block), with_tare=like.tare is not None)
    return (out[0].astype(np.float32), *out[1:]) if like.tare is not None else (out.astype(np.float32),)


def pointwise_log_likelihood(posterior, samples, *, executor=None, blocks: int = 8, seed: int = 0, progress=None):
    """Log-density of each data point under each sample (docs/guide/priors.md):
    samples (draws, walkers, k) in physical units → (walkers, draws, points),
    float32 (ample for PSIS-LOO, half the file), evaluated in ``blocks``
    vectorized blocks on ``executor`` (serial by default; ``progress()``
    after each block).  With a tare per
    curve, also one tare [g] per sample and curve (walkers, draws, curves),
    drawn (seeded) from its exact conditional given the sample; else None."""
    draws, walkers, k = samples.shape
    flat = np.moveaxis(samples, 1, 0).reshape(-1, k)
    edges = np.linspace(0, flat.shape[0], blocks + 1).astype(int)
    parts = run_tasks(_pointwise_block, [flat[a:b] for a, b in zip(edges[:-1], edges[1:]) if b > a],
                      executor=executor or SerialExecutor(), shared=posterior, progress=progress)
    n = posterior.likelihood.n_points
    ll = np.concatenate([p[0] for p in parts]) if parts else np.empty((0, n), dtype=np.float32)
    ll = ll.reshape(walkers, draws, n)
    if posterior.likelihood.tare is None:
        return ll, None
    mean, sd = (np.concatenate([p[i] for p in parts]) for i in (1, 2))
    tare = mean + sd * np.random.default_rng(seed).standard_normal(mean.shape)
    return ll, tare.reshape(walkers, draws, -1)


def inference_data(result, posterior, study=None, *, prior_draws: int = 2000, attrs=None,
                   executor=None, max_draws: int | None = None, blocks: int = 8, progress=None) -> az.InferenceData:
    """InferenceData of a :class:`~uq.sampler.CalibrationResult`: walkers
    as chains, physical units; observed masses [kg] and times [s] per curve;
    the pointwise log-likelihood (group ``log_likelihood``, variable
    :data:`LOG_LIKELIHOOD`, dims chain, draw, point, one entry per
    observation: ``arviz.loo`` works on it); and the
    :class:`~uq.study.Study` as JSON (attribute ``study``; by default the
    study of the likelihood's curves and priors).  With ``max_draws``, every
    walker's draws are thinned further by the smallest stride that keeps at
    most that many in all (attribute ``thin`` is the whole thinning).
    The log-likelihood is computed in ``blocks`` on ``executor``, with
    ``progress()`` after each (:func:`pointwise_log_likelihood`)."""
    total = result.samples.shape[0] * result.samples.shape[1]
    stride = 1 if max_draws is None else max(1, math.ceil(total / max_draws))
    if stride > 1:
        result = dataclasses.replace(result, samples=result.samples[::stride], log_prob=result.log_prob[::stride],
                                     thin=result.thin * stride)
    curves = posterior.likelihood.curves
    if study is None:
        from .curves import CurveSet
        from .study import Study

        study = Study(CurveSet("<curves in memory>", tuple(curves)), posterior.likelihood.priors, seed=0)
    samples = np.moveaxis(result.samples, 1, 0)  # (walkers, draws, k)
    draws = posterior.priors.sample(np.random.default_rng(study.seed), prior_draws)
    post, dims, coords = _variables(result.names, samples)
    prior = _variables(posterior.names, draws[None])[0]
    observed = {f"{name}_{c.id}": np.where(np.isfinite(getattr(c, name)), getattr(c, name), np.nan)
                if name != "mass" else (c.mass if c.reading is None else c.reading)  # what was read
                for c in curves for name in c.observables}
    constant = {f"time_{c.id}": c.time for c in curves}
    dims |= {f"{name}_{c.id}": [_point_dim(c.id)] for c in curves for name in c.observables}
    dims |= {f"time_{c.id}": [_point_dim(c.id)] for c in curves}
    for c in curves:
        for name, values in (("mass_sd", c.mass_sd), ("time_sd", c.time_sd)):
            if values is not None:
                constant[f"{name}_{c.id}"] = values
                dims[f"{name}_{c.id}"] = [_point_dim(c.id)]
    ll, tare = pointwise_log_likelihood(posterior, result.samples, executor=executor, seed=study.seed, blocks=blocks,
                                        progress=progress)
    log_likelihood = {LOG_LIKELIHOOD: ll}
    dims[LOG_LIKELIHOOD] = ["point"]
    coords["point"] = posterior.likelihood.point_curve
    if tare is not None:  # ArviZ names its summary rows tare[<curve id>] (docs/guide/priors.md)
        post["tare"] = tare
        dims["tare"] = [_curve_dim("tare")]
        coords[_curve_dim("tare")] = [c.id for c in curves]
    meta = {
        "study": study.to_json(),
        "curves": json.dumps([c.id for c in curves]),
        "excluded_curves": json.dumps(posterior.likelihood.excluded),
        "fixed_parameters": json.dumps(posterior.priors.fixed),
        "steps": result.steps, "burn": result.burn, "thin": result.thin,
        "tau": json.dumps(dict(zip(result.names, map(float, result.tau)))),
        "converged": int(result.converged), "acceptance": result.acceptance,
    } | (attrs or {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        idata = az.from_dict(posterior=post, sample_stats={"lp": result.log_prob.T}, prior=prior,
                             observed_data=observed, constant_data=constant, log_likelihood=log_likelihood,
                             coords=coords, dims=dims, attrs=meta)
    idata.log_likelihood.coords["observable"] = ("point", posterior.likelihood.point_observable)
    return idata


def _curve_dim(name):
    """The dimension of a per-curve variable: its curves (all for t0 and
    tare, those with grains for φ), named after it."""
    return f"{name}_curve"


def _variables(names, values):
    """Posterior variables of the columns of ``values`` (chains, draws, k):
    one (chain, draw) variable per shared parameter and one (chain, draw,
    curve) variable per per-curve family, so that ArviZ names its summary
    rows ``t0[<curve id>]`` (docs/guide/priors.md); with their dims and coords."""
    variables, dims, coords, families = {}, {}, {}, {}
    for j, name in enumerate(names):
        split = split_per_curve(name)
        if split is None:
            variables[name] = values[:, :, j]
        else:
            families.setdefault(split[0], []).append((split[1], j))
    for family, members in families.items():
        variables[family] = values[:, :, [j for _, j in members]]
        dims[family] = [_curve_dim(family)]
        coords[_curve_dim(family)] = [curve_id for curve_id, _ in members]
    return variables, dims, coords


def study_of(idata):
    """The :class:`~uq.study.Study` a posterior was computed for, with its
    curves rebuilt from the file's groups."""
    from .study import Study

    def arrays(curve_id):
        const = idata.constant_data
        optional = {name: const[f"{name}_{curve_id}"].values if f"{name}_{curve_id}" in const else None
                    for name in ("mass_sd", "time_sd")}
        return {"time": const[f"time_{curve_id}"].values, "mass": idata.observed_data[f"mass_{curve_id}"].values,
                **optional}

    return Study.from_json(idata.attrs["study"], arrays)


def summary(idata: az.InferenceData):
    """The ArviZ summary with docs/commands.md's columns (94% HDI), R-hat over four
    groups of walkers as the calibration's convergence rule computes it
    (:func:`~uq.sampler.convergence.walker_groups`), then one row per fixed
    parameter: its value as mean and both HDI bounds, sd 0, and no ESS or
    R-hat (nothing was sampled)."""
    import pandas as pd
    import xarray as xr

    from .sampler.convergence import walker_groups

    table = az.summary(idata, kind="all", hdi_prob=0.94, round_to="none")
    posterior = idata.posterior
    grouped = xr.Dataset({name: (var.dims, walker_groups(var.values)) for name, var in posterior.data_vars.items()},
                         coords={dim: posterior.coords[dim] for dim in posterior.dims if dim not in ("chain", "draw")})
    table["r_hat"] = az.summary(grouped, kind="diagnostics", round_to="none")["r_hat"].reindex(table.index)
    table = table.rename_axis("parameter").reset_index()[SUMMARY_COLUMNS]
    fixed = json.loads(idata.attrs.get("fixed_parameters", "{}"))
    rows = [{"parameter": name, "mean": value, "sd": 0.0, "hdi_3%": value, "hdi_97%": value} for name, value in
            fixed.items()]
    return pd.concat([table, pd.DataFrame(rows, columns=SUMMARY_COLUMNS)], ignore_index=True) if rows else table


#: How posterior.nc stores its numbers: deflated after a byte shuffle, which packs the pointwise
#: log-likelihood of a long record a quarter smaller than deflate alone, in well under half the time.
STORAGE = {"zlib": True, "complevel": 4, "shuffle": True}


def save(idata: az.InferenceData, path) -> None:
    """Write ``idata`` to ``path`` (netCDF4/HDF5), every numeric variable
    stored as :data:`STORAGE` says."""
    for group in idata.groups():
        for variable in getattr(idata, group).data_vars.values():
            if variable.dtype.kind in "fiub":
                variable.encoding.update(STORAGE)
    idata.to_netcdf(str(path), compress=False)


def load(path) -> az.InferenceData:
    """An InferenceData written by ``silo-uq calibrate`` (``ValueError`` if
    the file is not one)."""
    try:
        idata = az.from_netcdf(str(path))
    except Exception as exc:  # noqa: BLE001  (netCDF/HDF5 raise many kinds)
        raise ValueError(f"{path}: not a readable posterior file ({type(exc).__name__}: {exc})") from None
    if "posterior" not in idata.groups() or "study" not in idata.attrs:
        raise ValueError(f"{path}: not a silo-uq posterior of this version (no posterior group with its study)")
    return idata


def calibrated_curves(idata, study) -> list:
    """The curves of ``study`` that the calibration of ``idata`` was fitted to
    (those inside the model's domain, attribute ``curves``), in order."""
    kept = json.loads(idata.attrs["curves"])
    by_id = {c.id: c for c in study.curves}
    return [by_id[cid] for cid in kept]
