"""The figure of ``silo-uq compare``: the paper's Fig. 4a with each variant's prediction."""
from __future__ import annotations

import numpy as np


def ratio_figure(adequacy, measured, synthetic: bool = False, ax=None):
    """Left: the measured flow ratio (median, 95%) against D/d and each
    variant's predicted one, both as mean flow rates 5 s either side of the
    break; right: each curve's z for t_surge and the flow ratio, per variant,
    with the band |z| ≤ 3 inside which a curve counts as reproduced
    (``ax``: two axes).  The Figure; None without mixture curves."""
    from silo_uq.uq.compare import Z_MISFIT

    from .figures import ratio_axis, subplots

    mixtures = adequacy[adequacy.kind == "mixture"]
    if mixtures.empty:
        return None
    fig, axes, new = subplots(ax, 1, 2, figsize=(12, 4.6), layout="constrained")
    left, right = axes[0]
    variants = list(dict.fromkeys(mixtures.variant))
    spread = np.exp(0.05 * (np.arange(len(variants) + 1) - len(variants) / 2))  # side by side on a log axis
    ratio = measured[measured.qoi == "flow_ratio_window"].set_index("curve")
    first = mixtures[mixtures.variant == variants[0]]
    x = (first.aperture_mm / (first.grain_um * 1e-3)).to_numpy()
    m = ratio.reindex(first.curve)
    left.errorbar(x * spread[0], m.q50, yerr=[m.q50 - m["q2.5"], m["q97.5"] - m.q50], fmt="o", color="k", ms=4,
                  capsize=2, label="measured (silo-uq surge)")
    for i, variant in enumerate(variants):
        rows = mixtures[mixtures.variant == variant]
        xv = (rows.aperture_mm / (rows.grain_um * 1e-3)).to_numpy() * spread[i + 1]
        med, lo, hi = (rows[f"flow_ratio_{c}"].to_numpy() for c in ("predicted", "predicted_q2.5",
                                                                     "predicted_q97.5"))
        left.errorbar(xv, med, yerr=[med - lo, hi - med], fmt="s", ms=3.5, capsize=2, color=f"C{i}",
                      label=f"{variant} (posterior predictive, 95%)")
        zx = (rows.aperture_mm / (rows.grain_um * 1e-3)).to_numpy() * spread[i + 1]
        right.plot(zx, rows.t_surge_z, "o", color=f"C{i}", ms=4, label=f"{variant}: t_surge")
        right.plot(zx, rows.flow_ratio_z, "s", color=f"C{i}", ms=4, mfc="none", label=f"{variant}: flow ratio")
    top = np.nanmax(np.r_[m["q50"].to_numpy(dtype=float), mixtures.flow_ratio_predicted.to_numpy(dtype=float), 1.0])
    left.set_ylim(0, max(4.5, 1.3 * top))  # a ratio of two uncertain rates can have a long tail
    left.axhline(1, color="0.6", lw=0.8)
    right.axhspan(-Z_MISFIT, Z_MISFIT, color="0.9", zorder=0, label=f"|z| <= {Z_MISFIT:g}: reproduced")
    right.axhline(0, color="0.6", lw=0.8)
    z = np.abs(np.r_[mixtures.t_surge_z.to_numpy(dtype=float), mixtures.flow_ratio_z.to_numpy(dtype=float)])
    if np.isfinite(z).any() and np.nanmax(z) > 30:
        right.set_yscale("symlog", linthresh=Z_MISFIT)
    for ax, label in ((left, "Q_l / Q_m (mean flow 5 s either side of the break)"),
                      (right, "z = (measured - predicted) / combined spread")):
        ratio_axis(ax, x)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    left.set_title("Flow-rate ratio at the surge (the paper's Fig. 4a)", fontsize=10)
    right.set_title("Where each variant misses the measured surge", fontsize=10)
    if synthetic and new:
        fig.suptitle("SYNTHETIC data", fontsize=10, color="#8a1c00")
    return fig
