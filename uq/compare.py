"""Which variant of the mixture physics the data prefer, and where each one
fails (docs/guide/variants.md).

Two questions with two answers:

* *Which physics predicts the data best*: PSIS-LOO (``arviz.compare``) on
  each variant's pointwise log-likelihood (posterior.nc's group
  ``log_likelihood``), with its Pareto-k diagnostics.  LOO ranks the
  variants; it does not say that the best one is good.
* *Whether a calibrated variant reproduces the surge*: for each curve, the
  model's t_surge and flow ratio against the model-free measurement of
  ``silo-uq surge`` (measured.csv).  The model's ratio is measured the way
  the data's is, as the mean flow rates over :data:`uq.surge.WINDOW` s
  either side of the break (``flow_ratio_window``; the instantaneous Q_l/Q_m
  of the flow_ratio QoI is a spike no digitized curve resolves), and
  adequacy.csv's ``flow_ratio_*`` columns are that windowed ratio.  ``z`` is the difference of the
  medians over the combined spread of both 95% intervals (each read as
  ±1.96 sd), and a curve is a misfit when |z| > :data:`Z_MISFIT` for either
  quantity, or when fewer than :data:`MISFIT_COVERAGE` of its points lie in
  their 95% posterior-predictive band.
"""
from __future__ import annotations

import warnings

import numpy as np

from .curves import scene_columns
from .likelihood import curve_params
from .measured import Z_MISFIT, interval_sd, model_qois
from .surge import WINDOW

#: Below this share of a curve's points inside their 95% posterior-predictive
#: band, the model does not fit the curve (noise alone rarely gets this low
#: with tens of points per curve).
MISFIT_COVERAGE = 0.85
#: adequacy.csv's columns (docs/guide/variants.md).
ADEQUACY_COLUMNS = ["variant", "curve", "kind", "aperture_mm", "grain_um", "inside_95%", "pareto_k_max",
                    "t_surge_measured", "t_surge_predicted", "t_surge_z", "flow_ratio_measured",
                    "flow_ratio_predicted", "flow_ratio_z", "verdict"]
#: Columns adequacy.csv adds after those: the predicted 95% intervals, and the window [s] of the flow ratio
#: (its ``flow_ratio_*`` columns are ``flow_ratio_window``, the mean flows over the windows either side of the break).
INTERVAL_COLUMNS = [f"{name}_predicted_{q}" for name in ("t_surge", "flow_ratio") for q in ("q2.5", "q97.5")] + [
    "flow_ratio_window_s"]
#: compare.csv's columns (ArviZ's compare table, docs/guide/variants.md).
COMPARE_COLUMNS = ["variant", "rank", "elpd_loo", "p_loo", "elpd_diff", "weight", "se", "dse", "warning"]
#: Columns compare.csv adds after those: how elpd_loo was estimated (``uq.crossval``), and the refits behind it.
ESTIMATE_COLUMNS = ["estimate", "refits", "refits_converged"]


def _arviz():
    with warnings.catch_warnings():  # ArviZ 0.2x announces its 1.0 refactor on import
        warnings.simplefilter("ignore", FutureWarning)
        import arviz as az
    return az


def loo_table(posteriors: dict) -> "pd.DataFrame":
    """compare.csv's ArviZ columns: ``arviz.compare`` of {variant:
    InferenceData (pointwise PSIS-LOO) or ELPDData (an estimate of
    :mod:`uq.crossval`)}, with the stacking weights of :func:`stacking_weights`."""
    az = _arviz()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Pareto-k warning is the table's own ``warning`` column
        elpd = {name: value if isinstance(value, az.ELPDData) else az.loo(value, pointwise=True)
                for name, value in posteriors.items()}
        table = az.compare(elpd, ic="loo")
    names = list(elpd)
    weights = stacking_weights(np.column_stack([np.ravel(elpd[name]["loo_i"].values) for name in names]))
    table["weight"] = [weights[names.index(name)] for name in table.index]
    table.insert(0, "variant", table.index)
    return table.reset_index(drop=True)[COMPARE_COLUMNS]


def stacking_weights(pointwise) -> np.ndarray:
    """The stacking weights of K predictive distributions (Yao et al. 2018,
    eq. 4): the w on the simplex that maximize Σ_i log Σ_k w_k exp(elpd_ik).

    Parameters
    ----------
    pointwise : array (n, K)
        Each entry's held-out log predictive density [nats] under each
        variant (a whole curve's, in the thousands where its readings are
        precise).

    Returns
    -------
    array (K,)
        Non-negative, summing to 1.  Each row is shifted by its largest
        entry before the exponential, which changes the objective by a
        constant only: ``arviz.compare(method="stacking")`` exponentiates
        the elpd as it is, so a whole curve's overflows and its weights stay
        at their start, 1/K each.
    """
    from scipy import optimize

    elpd = np.asarray(pointwise, dtype=float)
    k = elpd.shape[1]
    elpd = elpd[np.isfinite(elpd.max(axis=1))]  # an entry no variant can hold weighs no mixture above another
    if k == 1 or not elpd.size:
        return np.full(k, 1.0 / k)
    scaled = np.exp(elpd - elpd.max(axis=1, keepdims=True))  # each row's best variant at 1

    def objective(w):
        mixed = scaled @ w
        return -np.sum(np.log(mixed)), -np.sum(scaled / mixed[:, None], axis=0)

    result = optimize.minimize(objective, np.full(k, 1.0 / k), jac=True, method="SLSQP",
                               bounds=optimize.Bounds(np.zeros(k), np.ones(k)),
                               constraints=optimize.LinearConstraint(np.ones(k), 1.0, 1.0))
    w = np.clip(result.x, 0.0, None)
    return w / w.sum()


def pareto_k_by_curve(idata) -> dict[str, float]:
    """curve id → the largest Pareto k of its points' PSIS-LOO weights
    (above 0.7 the LOO estimate of those points is unreliable)."""
    az = _arviz()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        k = az.loo(idata, pointwise=True).pareto_k
    return k.groupby("point").max().to_series().to_dict()


def adequacy(variant, curves, measured, params, coverage, pareto_k, window: float = WINDOW) -> "pd.DataFrame":
    """adequacy.csv rows of one variant: each curve's measured against
    predicted t_surge and flow ratio (medians), their z and the verdict,
    then the predicted 95% intervals.

    ``measured``: measured.csv; ``params``: posterior draws with each
    curve's own parameters (``uq.propagation.draws_from``); ``coverage``:
    ``uq.propagation.predictive_coverage`` of the same draws;
    ``pareto_k``: :func:`pareto_k_by_curve`."""
    import pandas as pd

    value = measured.set_index(["curve", "qoi"])
    inside = coverage.groupby("curve")["inside_95%"].min()  # a curve fits when each of its observables does
    rows = []
    for c in curves:
        row = {"variant": variant, "curve": c.id, **scene_columns(c.scene), "inside_95%": inside.get(c.id, np.nan),
               "pareto_k_max": pareto_k.get(c.id, np.nan)}
        misfit = not row["inside_95%"] >= MISFIT_COVERAGE
        if c.scene.kind == "mixture":
            predicted = model_qois(c.scene, curve_params(c, params), ("t_surge", "flow_ratio_window"), window)
            for name, measured_name in (("t_surge", "t_surge"), ("flow_ratio", "flow_ratio_window")):
                draws = predicted[measured_name][np.isfinite(predicted[measured_name])]
                p_lo, p50, p_hi = np.quantile(draws, [0.025, 0.5, 0.975]) if draws.size else (np.nan,) * 3
                z = m50 = np.nan
                if (c.id, measured_name) in value.index:
                    lo, m50, hi = value.loc[(c.id, measured_name), ["q2.5", "q50", "q97.5"]]
                    z = (m50 - p50) / np.hypot(interval_sd(lo, hi), interval_sd(p_lo, p_hi))
                    misfit |= bool(abs(z) > Z_MISFIT)
                misfit |= not draws.size  # no posterior draw inside the model's domain for this scene
                row |= {f"{name}_measured": m50, f"{name}_predicted": p50, f"{name}_z": z,
                        f"{name}_predicted_q2.5": p_lo, f"{name}_predicted_q97.5": p_hi, "flow_ratio_window_s": window}
        rows.append(row | {"verdict": "misfit" if misfit else "ok"})
    return pd.DataFrame(rows).reindex(columns=ADEQUACY_COLUMNS + INTERVAL_COLUMNS)


def preferred(table) -> str:
    """The variant LOO ranks first (compare.csv)."""
    return str(table.loc[table["rank"].idxmin(), "variant"])
