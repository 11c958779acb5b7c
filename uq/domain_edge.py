"""Whether a posterior lies against the edge of the model's domain.

Each scene bounds some parameters from above (``scene.physics.scene_limits``):
β below the value at which the liquid level meets the grain bed, C_d below
the orifice's limit, k below D/d.  Where the data pull a parameter past the
tightest of these bounds, the posterior piles up against it: the fit there is
the compromise the edge forces rather than the physics' best, and a chain
creeps along the edge instead of mixing.  The pages name such an edge, with
the curve that sets it and why the model stops there.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

#: A posterior lies against an upper limit when at least EDGE_SHARE of its draws lie within EDGE_SD posterior
#: standard deviations below it.  A Gaussian posterior whose tail merely reaches the limit has about 0.1% of its
#: draws there; one cut off at its mode by the limit has about 5%.
EDGE_SD = 0.1
EDGE_SHARE = 0.01
COLUMNS = ("parameter", "curve", "limit", "share", "reason")


def domain_edges(idata, curves) -> pd.DataFrame:
    """The parameters whose posterior lies against the tightest upper limit any of ``curves`` sets.

    Parameters
    ----------
    idata : arviz.InferenceData
        A posterior whose group ``posterior`` holds the parameters in physical units.
    curves : sequence of Curve
        The curves it was calibrated on (each with its scene); a curve whose limit lies below some draw was not
        among them, and is passed over.

    Returns
    -------
    DataFrame
        One row per such parameter: ``parameter``; ``curve``, the curve whose scene sets the limit; ``limit``, the
        largest value that scene allows (in the parameter's unit); ``share``, the fraction of draws within
        :data:`EDGE_SD` posterior sd below it; ``reason``, why the model stops there.  Empty if none.
    """
    rows, limits = [], {}
    for curve in curves:
        for name, (_, upper) in curve.scene.physics.scene_limits(curve.scene).items():
            if name in idata.posterior:
                limits.setdefault(name, []).append((upper, curve))
    for name, bounds in limits.items():
        draws = np.asarray(idata.posterior[name]).ravel()
        inside = [(upper, curve) for upper, curve in bounds if upper >= draws.max()]  # others: curves not fitted
        if not inside:
            continue
        upper, curve = min(inside, key=lambda bound: bound[0])
        sd = draws.std()
        share = float(np.mean(draws > upper - EDGE_SD * sd)) if sd > 0 else 0.0
        if share >= EDGE_SHARE:
            rows.append({"parameter": name, "curve": curve.id, "limit": float(upper), "share": share,
                         "reason": curve.scene.physics.LIMIT_REASONS[name]})
    return pd.DataFrame(rows, columns=list(COLUMNS))


def describe(edges: pd.DataFrame) -> str:
    """``edges`` (:func:`domain_edges`) in one clause, "" if none: e.g. "beta against 6.23, the largest
    mixture-D4.3-d690 allows (a larger beta makes a <= 0: …; 4% of the draws lie within 0.1 sd of it)"."""
    return "; ".join(f"{row.parameter} against {row.limit:.4g}, the largest {row.curve} allows ({row.reason}; "
                     f"{row.share:.0%} of the draws lie within {EDGE_SD:g} sd of it)" for row in edges.itertuples())
