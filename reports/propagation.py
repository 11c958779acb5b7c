"""Figures of the propagated posterior: QoIs across the grid with intervals,
and credible bands of M(t), Q(t) and Q(h_s) with the data overlaid."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from silo_uq.uq.curves import SETUP, setup_difference

from .sensitivity import QOI_LABELS

BAND_ALPHAS = {0.95: 0.18, 0.9: 0.3, 0.5: 0.5}


def qoi_grid(table, qoi, save):
    """One QoI against grain size, a line per aperture: posterior median and
    95% interval (bars), prior 95% interval (light band)."""
    part = table[(table.qoi == qoi) & (table.kind == "mixture")]
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    for i, ((D, *setup), rows) in enumerate(part.groupby(["aperture_mm", *SETUP], dropna=False)):
        rows = rows.sort_values("grain_um")
        x = rows.grain_um * (1 + 0.03 * (i - 1.5))
        other = setup_difference("mixture", dict(zip(SETUP, setup)))  # "" for the paper's set-up
        ax.fill_between(rows.grain_um, rows["prior_q2.5"], rows["prior_q97.5"], color=f"C{i}", alpha=0.08, lw=0)
        ax.errorbar(x, rows.q50, yerr=[rows.q50 - rows["q2.5"], rows["q97.5"] - rows.q50], fmt="o-", ms=4,
                    capsize=3, color=f"C{i}", label=f"D = {D:g} mm" + (f" ({other})" if other else ""))
    ax.set_xscale("log")
    grains = sorted(part.grain_um.dropna().unique())
    ax.set_xticks(grains, [f"{g:g}" for g in grains])
    ax.minorticks_off()
    ax.set_xlabel("grain diameter d [µm]")
    ax.set_ylabel(QOI_LABELS.get(qoi, qoi) + (" [s]" if qoi.startswith("t_") else ""))
    ax.set_title(f"Posterior {QOI_LABELS.get(qoi, qoi)}: median and 95% interval\n(light bands: prior 95%; "
                 "missing points: outside the model's domain)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, f"qoi_grid_{qoi}.png")


def _bands(ax, x, quantiles, probabilities, color):
    probs = list(probabilities)
    for level in sorted(BAND_ALPHAS, reverse=True):
        lo, hi = probs.index(round((1 - level) / 2, 10)), probs.index(round((1 + level) / 2, 10))
        ax.fill_between(x, quantiles[lo], quantiles[hi], color=color, alpha=BAND_ALPHAS[level], lw=0,
                        label=f"{round(100 * level)}%")
    ax.plot(x, quantiles[probs.index(0.5)], color=color, lw=1, label="median")


def band_plot(kind, what, panels, save):
    """Credible bands of one quantity for every scene of a kind.

    ``what``: "mass" (M(t)), "flow_rate" (Q(t)) or "flow_at_level" (Q(h_s));
    ``panels``: list of (title, bands dict, data (t, m) or None)."""
    cols = 4
    rows = int(np.ceil(len(panels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(12, 2.4 * rows + 0.8), squeeze=False)
    for ax, (title, bands, data) in zip(axes.flat, panels):
        probs = [round(p, 10) for p in bands["probabilities"]]
        x = bands["level"] * 100 if what == "flow_at_level" else bands["t"]
        if what == "mass" and "mass_predictive" in bands:  # a new reading: the model and the gauge noise
            lo, hi = probs.index(0.025), probs.index(0.975)
            ax.fill_between(x, 1e3 * bands["mass_predictive"][lo], 1e3 * bands["mass_predictive"][hi], color="C1",
                            alpha=0.25, lw=0, label="95% predictive")
        _bands(ax, x, 1e3 * bands[what], probs, "C0")
        if what == "mass" and data is not None:
            ax.plot(data[0], 1e3 * data[1], ".", ms=2.5, color="k", label="data")
        if what == "flow_at_level":
            ax.axvspan(0, 5, color="C3", alpha=0.08, lw=0)
            ax.text(0.5, 0.95, "h<5 cm: not\nmeasured", transform=ax.get_xaxis_transform(), fontsize=6, va="top",
                    color="C3")
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=6, ncol=2)
    label = {"mass": ("t [s]", "M [g]"), "flow_rate": ("t [s]", "Q [g/s]"), "flow_at_level": ("h_s [cm]", "Q [g/s]")}
    axes[0, 0].set_ylabel(label[what][1])
    for ax in axes[-1]:
        ax.set_xlabel(label[what][0], fontsize=8)
    name = {"mass": "M(t)", "flow_rate": "Q(t)", "flow_at_level": "Q(h_s)"}[what]
    extra = "; orange: 95% of a new reading, with the gauge noise" if what == "mass" else ""
    fig.suptitle(f"Posterior bands of {name} (50/90/95%){extra}, {kind} scenes")
    fig.subplots_adjust(left=0.06, right=0.99, top=1 - 0.75 / fig.get_figheight(), bottom=0.5 / fig.get_figheight(),
                        hspace=0.55, wspace=0.22)
    return save(fig, f"bands_{what}_{kind}.png")
