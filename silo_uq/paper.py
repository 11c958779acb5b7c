"""The paper's claims, as probabilities under a set of parameter draws.

The paper (docs/index.md) states three findings about its grid of scenes (the
apertures and grains of ``model.scene``, its set-up):

(i) the mixture empties faster than dry grains and slower than water;
(ii) the liquid level drops (1 + 6 d/D) times faster than the grains;
(iii) the flow-rate ratio at the surge grows with D/d and is almost 4 at
D = 6.3 mm, d = 100 µm.

:func:`claims` gives the share of the draws under which the model makes
each true; :func:`claims_table` is claims.csv.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from silo_uq import model
from silo_uq.model.scene import APERTURES, GRAINS

#: The slope the paper reads off its Fig. 5a: the liquid level drops (1 + SLOPE·d/D) times faster than the grains.
SLOPE = 6.0
#: Within this relative difference, claim (ii) holds.
SLOPE_TOLERANCE = 0.05
#: The scene and range of claim (iii-b): the ratio is "almost 4" at D = 6.3 mm, d = 100 µm.
HEADLINE_SCENE = (6.3e-3, 100e-6)
HEADLINE_RANGE = (3.5, 4.5)
#: Claim (iii-a) holds when the Spearman rank correlation of the ratio with D/d exceeds this.
GROWTH_CORRELATION = 0.8


def _scene(kind, D, d, variant):
    variant = variant if model.registry.has(kind, variant) else "paper"
    return model.Scene(kind, D, None if kind == "water" else d, variant=variant)


def claim_parameters(variant: str = "paper") -> tuple[str, ...]:
    """The parameters the claims need: those of all three kinds (of ``variant`` where a kind has it)."""
    return tuple(dict.fromkeys(n for kind in model.KINDS for n in _scene(kind, 4.3e-3, 250e-6, variant).parameters))


def _mean_flow(scene, params):
    """M0 / t_empty [kg/s]: the mean discharge rate of each draw (NaN outside the domain)."""
    return model.initial_mass(scene, params) / model.qoi(scene, params)["t_empty"]


def _increasing(x, y) -> bool:
    from scipy.stats import spearmanr

    ok = np.isfinite(y)
    return bool(ok.sum() > 2 and spearmanr(x[ok], y[ok]).statistic > GROWTH_CORRELATION)


def claims(params, variant: str = "paper") -> list[dict]:
    """The claims, each with the share of the draws ``params`` (name → (n,)
    array; it must hold :func:`claim_parameters`) for which the model makes
    it true over the in-domain scenes of the paper's grid and set-up; claim
    (iii-b) also with the median ratio."""
    n = np.size(next(iter(params.values())))
    order_all = np.ones(n, dtype=bool)
    ratio_ok = np.ones(n, dtype=bool)
    ratios, d_over_D, headline = [], [], None
    for D in APERTURES:
        q_l = _mean_flow(_scene("water", D, None, variant), params)
        for d in GRAINS:
            mix = _scene("mixture", D, d, variant)
            q_m = _mean_flow(mix, params)
            inside = np.isfinite(q_m)
            q_g = _mean_flow(_scene("dry", D, d, variant), params)
            order_all &= ~inside | ((q_g < q_m) & (q_m < q_l))
            b = mix.physics.level_slope(mix, params)
            ratio_ok &= ~inside | (np.abs((1 + b) / (1 + SLOPE * d / D) - 1) <= SLOPE_TOLERANCE)
            ratios.append(model.qoi(mix, params)["flow_ratio"])
            d_over_D.append(D / d)
            if (D, d) == HEADLINE_SCENE:
                headline = ratios[-1]
    ratios, x = np.array(ratios), np.array(d_over_D)  # ratios: (scenes, n)
    grows = np.array([_increasing(x, ratios[:, i]) for i in range(n)])
    low, high = HEADLINE_RANGE
    almost_four = (headline >= low) & (headline <= high)
    return [
        {"claim": "(i) Q_g < Q_m < Q_l: the mixture empties faster than dry grains and slower than water "
                  "(mean rates M0/t_empty), in every in-domain scene", "probability": float(order_all.mean())},
        {"claim": f"(ii) the liquid level drops (1 + {SLOPE:g} d/D) times faster than the grains, within "
                  f"{SLOPE_TOLERANCE:.0%}, in every in-domain scene", "probability": float(ratio_ok.mean())},
        {"claim": f"(iii-a) the flow-rate ratio at the surge grows with D/d (Spearman rank correlation > "
                  f"{GROWTH_CORRELATION:g})", "probability": float(grows.mean())},
        {"claim": f"(iii-b) the flow-rate ratio is almost 4 ({low:g}-{high:g}) at D = {HEADLINE_SCENE[0] * 1e3:g} mm, "
                  f"d = {HEADLINE_SCENE[1] * 1e6:g} µm", "probability": float(almost_four.mean()),
         "median": float(np.nanmedian(headline))},
    ]


def claims_table(posterior, prior, variant: str = "paper") -> pd.DataFrame:
    """claims.csv: each claim's probability under the ``prior`` and the
    ``posterior`` draws and the posterior median of (iii-b); one row saying
    why when the draws lack a kind's parameters."""
    needed = claim_parameters(variant)
    lacking = [n for n in needed if n not in posterior]
    if lacking:
        return pd.DataFrame([{"claim": f"not evaluated: the paper's claims compare dry, water and mixture "
                                       f"scenes, and the posterior has no {', '.join(lacking)}",
                              "prior_probability": None, "posterior_probability": None, "median": None}])
    rows = [{**c, "prior_probability": p["probability"], "posterior_probability": c["probability"]}
            for c, p in zip(claims(posterior, variant), claims(prior, variant))]
    return pd.DataFrame(rows)[["claim", "prior_probability", "posterior_probability", "median"]]
