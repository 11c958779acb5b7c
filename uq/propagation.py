"""Pushing posterior (or prior) draws through the model: distributions of the
quantities of interest on every scene, credible bands of M(t), Q(t) and
Q(h_s), posterior-predictive coverage, and the paper's claims as
probabilities."""
from __future__ import annotations

import json

import numpy as np

from silo_uq import model

from .curves import SETUP, scene_columns, setup_columns, to_reading
from . import noise as noise_models
from .likelihood import curve_initial_mass, simulate_curves
from .observables import OTHERS
from .priors import noise_name

BAND_LEVELS = (0.5, 0.9, 0.95)
#: qoi.csv (docs/commands.md), the QoI's unit, then the set-up of each scene (docs/guide/curves.md).
QOI_COLUMNS = ["kind", "aperture_mm", "grain_um", "qoi", "mean", "sd", "q2.5", "q50", "q97.5",
               "prior_q2.5", "prior_q97.5", "unit", *SETUP]
_STAT_COLUMNS = QOI_COLUMNS[4:11]


def thinned_draws(samples, names, fixed, n: int, seed: int) -> dict[str, np.ndarray]:
    """``n`` parameter sets drawn without replacement from samples (..., k),
    as a model parameter mapping with the fixed values added."""
    flat = np.asarray(samples).reshape(-1, np.shape(samples)[-1])
    rng = np.random.default_rng(seed)
    pick = rng.choice(flat.shape[0], size=min(n, flat.shape[0]), replace=False)
    params = {name: flat[pick, j] for j, name in enumerate(names)}
    params.update({name: np.full(pick.size, value) for name, value in fixed.items()})
    return params


def draws_from(idata, group: str, n: int, seed: int) -> dict[str, np.ndarray]:
    """Parameter sets from the ``posterior`` or ``prior`` group of a
    calibration's InferenceData, fixed parameters included."""
    data = getattr(idata, group)
    names = [n for n in data.data_vars if data[n].dims == ("chain", "draw")]
    columns = [data[name].values.reshape(-1) for name in names]
    for name in data.data_vars:  # per-curve parameters: one column t0[<curve id>] per curve
        dims = data[name].dims
        if len(dims) == 3 and dims[:2] == ("chain", "draw"):
            values = data[name].values.reshape(-1, data[name].shape[-1])
            for j, curve_id in enumerate(data[name].coords[dims[2]].values):
                names.append(f"{name}[{curve_id}]")
                columns.append(values[:, j])
    return thinned_draws(np.stack(columns, axis=-1), names, json.loads(idata.attrs["fixed_parameters"]), n, seed)


def with_new_fill(params, priors, seed: int) -> dict[str, np.ndarray]:
    """The draws with the packing fraction of a *new* fill, where φ is one
    per curve (docs/guide/priors.md): φ ~ truncnorm(phi_mu, phi_sd) on the per-curve
    prior's bounds, one per draw (seeded), so that the QoI of a scene
    include the fill-to-fill spread; the draws as they are otherwise."""
    prior = priors.per_curve.get("phi")
    if prior is None or "phi" in params:
        return params
    n = np.size(next(iter(params.values())))
    hyper = {key: np.asarray(params[name]) for key, name in prior.hyper.items()}
    return params | {"phi": prior.ppf_given(np.random.default_rng(seed).random(n), hyper)}


def fill_table(curves, params):
    """Per calibrated curve with its own packing fraction: the 95% interval
    of each QoI of its scene for its own fill (φ = phi[<curve id>]) and for a
    new fill (``params["phi"]``, see :func:`with_new_fill`), and how many
    times wider the latter is."""
    import pandas as pd

    rows = []
    for c in curves:
        own = params.get(f"phi[{c.id}]")
        if own is None:
            continue
        for fill, phi in (("own", own), ("new", params["phi"])):
            values = model.qoi(c.scene, params | {"phi": phi})
            for name in model.QOI_NAMES:
                x = values[name][np.isfinite(values[name])]
                if model.qoi_parameters(c.scene, name) and x.size:
                    lo, mid, hi = np.quantile(x, [0.025, 0.5, 0.975])
                    rows.append({"curve": c.id, **scene_columns(c.scene), "qoi": name, "fill": fill,
                                 "q2.5": lo, "q50": mid, "q97.5": hi})
    table = pd.DataFrame(rows, columns=["curve", "kind", "aperture_mm", "grain_um", "qoi", "fill", "q2.5", "q50",
                                        "q97.5"])
    if table.empty:
        return table.assign(widening=[])
    width = (table["q97.5"] - table["q2.5"]).to_numpy()
    own = table.fill == "own"
    ratio = width[~own.to_numpy()] / width[own.to_numpy()]
    wide = table[own].drop(columns="fill").rename(columns={k: f"own_{k}" for k in ("q2.5", "q50", "q97.5")})
    new = table[~own]
    for k in ("q2.5", "q50", "q97.5"):
        wide[f"new_{k}"] = new[k].to_numpy()
    return wide.assign(widening=ratio).reset_index(drop=True)


def mass_bands(curves, params, grids, probabilities=(0.025, 0.5, 0.975)):
    """Quantiles over the parameter sets of what each curve's gauge reads
    on a grid of its data times: M(t − t0) plus the tare, each curve's own
    where the draws hold them (``t0[<id>]``, ``phi[<id>]``, ``tare[<id>]``),
    a list of arrays (len(probabilities), len(grid)) [kg], NaN draws ignored."""
    results = simulate_curves(curves, params, grids)
    return [np.nanquantile(r.mass + 1e-3 * np.reshape(params.get(f"tare[{c.id}]", 0.0), (-1, 1)), probabilities,
                           axis=0) for c, r in zip(curves, results)]


def band_probabilities(levels=BAND_LEVELS):
    """Quantile probabilities of the central bands, lowest first, median in the middle."""
    tails = sorted({(1 - level) / 2 for level in levels})
    return tuple(tails) + (0.5,) + tuple(1 - t for t in reversed(tails))


def qoi_table(scenes, posterior_params, prior_params):
    """Rows of qoi.csv (docs/commands.md): the QoI's unit, posterior mean, sd,
    2.5/50/97.5% and prior 2.5/97.5% of every QoI a scene defines, over the
    draws inside the domain."""
    import pandas as pd

    rows = []
    for scene in scenes:
        post = model.qoi(scene, posterior_params)
        prior = model.qoi(scene, prior_params)
        for name in model.QOI_NAMES:
            if not model.qoi_parameters(scene, name):
                continue
            x, y = post[name][np.isfinite(post[name])], prior[name][np.isfinite(prior[name])]
            stats = dict.fromkeys(_STAT_COLUMNS, np.nan)
            if x.size:
                stats.update({"mean": x.mean(), "sd": x.std(ddof=1) if x.size > 1 else 0.0,
                              "q2.5": np.quantile(x, 0.025), "q50": np.quantile(x, 0.5),
                              "q97.5": np.quantile(x, 0.975)})
            if y.size:
                stats.update({"prior_q2.5": np.quantile(y, 0.025), "prior_q97.5": np.quantile(y, 0.975)})
            rows.append({**scene_columns(scene), "qoi": name, **stats, "unit": model.QOI_UNITS[name],
                         **setup_columns(scene)})
    return pd.DataFrame(rows, columns=QOI_COLUMNS)


def curve_bands(scene, params, n_times: int = 150, n_levels: int = 80, seed: int = 0, observation=noise_models.IID):
    """Quantiles (see :func:`band_probabilities`) of M(t) and Q(t) on a time
    grid up to the 97.5% emptying time, of a new reading of M(t) (the model
    plus the noise model ``observation``'s marginal of the draw's σ of the
    kind, where the draws hold one: ``mass_predictive``), and
    of Q(h_s) for mixtures on a grain-level grid from 0 (the region h_s < 5
    cm the paper could not measure included) to h_s0.  None when every draw
    is outside the domain."""
    probs = band_probabilities()
    t_empty = model.qoi(scene, params)["t_empty"]
    if not np.isfinite(t_empty).any():
        return None
    t = np.linspace(0.0, 1.02 * np.nanquantile(t_empty, 0.975), n_times)
    res = model.simulate(scene, params, t)
    out = {"probabilities": probs, "t": t, "mass": np.nanquantile(res.mass, probs, axis=0),
           "flow_rate": np.nanquantile(res.flow_rate, probs, axis=0)}
    noise = params.get(noise_name(scene.kind))
    if noise is not None:  # what a new reading would show: the model plus the gauge noise of each draw
        rng = np.random.default_rng(seed)
        reading = res.mass + observation.draws(rng, res.mass.shape) * (np.asarray(noise)[:, None] * 1e-3)
        out["mass_predictive"] = np.nanquantile(reading, probs, axis=0)
    if scene.kind == "mixture":
        levels = np.linspace(0.0, scene.fill_grains, n_levels)
        out["level"] = levels
        out["flow_at_level"] = np.nanquantile(model.flow_at_level(scene, params, levels), probs, axis=0)
    return out


def predictive_coverage(curves, params, noise=None, seed: int = 0, levels=BAND_LEVELS, observation=noise_models.IID):
    """Share of each curve's observations inside their central posterior-predictive
    bands, one row per curve and observable (model plus the noise model
    ``observation``'s marginal of the draw's σ, or of the point's mass_sd,
    for the masses; an independent Gaussian of the draw's σ of the
    observable, or of the row's own sd, for flow rates and levels).

    ``noise``: name → (n,) noise draws [g] per kind (``sigma_<kind>``;
    default: those of ``params``);
    ``params`` may hold each curve's tare draws [g] (``tare[<curve id>]``),
    added to its model curve, its opening time and its packing fraction
    (``t0[<curve id>]``, ``phi[<curve id>]``, see :func:`~uq.likelihood.simulate_curves`).  The marginal of each point is the same under
    iid and OU noise, so the bands are.  A curve read as M/M0 or as
    discharged mass is checked in what was read, through each draw's M0."""
    import pandas as pd

    noise = params if noise is None else noise
    rng = np.random.default_rng(seed)
    results = simulate_curves(curves, params)
    rows = []
    for c, r in zip(curves, results):
        keep = r.valid
        for name in c.observables:
            index, data, own_sd = c.observed(name)
            if name == "mass":
                if c.mass_sd is not None:
                    sd = np.broadcast_to(c.mass_sd, r.mass.shape)
                else:
                    sd = np.broadcast_to(noise[noise_name(c.scene.kind)][:, None] * 1e-3, r.mass.shape)
                tare = np.asarray(params.get(f"tare[{c.id}]", 0.0)) * 1e-3
                offset = np.reshape(tare, (-1, 1)) + observation.draws(rng, r.mass.shape) * sd  # on the reading, kg
                full = curve_initial_mass(c, params)[:, None]
                if c.measured == "mass_frac":  # the reading is (M + offset)/M0
                    predictive = (r.mass + offset) / full
                else:
                    predictive = to_reading(c.measured, r.mass, full) + offset
            else:  # an independent Gaussian reading of the model's flow rate or level
                o = OTHERS[name]
                sd = o.noise_sd(c.scene.kind, noise, own_sd)
                predicted = getattr(r, name)[:, index]
                predictive = predicted + rng.standard_normal(predicted.shape) * sd
            row = {**scene_columns(c.scene), "curve": c.id, "observable": name, "points": int(np.size(data))}
            for level in levels:
                lo, hi = np.quantile(predictive[keep], [(1 - level) / 2, (1 + level) / 2], axis=0)
                row[f"inside_{round(100 * level)}%"] = float(np.mean((data >= lo) & (data <= hi)))
            rows.append(row | setup_columns(c.scene))
    return pd.DataFrame(rows)


def model_frame(curve, draws):
    """A curve's points in the model's frame, to show against the bands of
    its scene: time since the opening [s] and mass without the tare [kg],
    at the posterior medians of its own t0 and tare where it has them."""
    from .likelihood import mass_as_read

    t0 = np.median(draws.get(f"t0[{curve.id}]", 0.0))
    tare = 1e-3 * np.median(draws.get(f"tare[{curve.id}]", 0.0))
    if curve.measured == "discharged_g":  # a tare on the discharged reading lowers the mass it means
        tare = -tare
    return curve.time - t0, mass_as_read(curve, draws) - tare
