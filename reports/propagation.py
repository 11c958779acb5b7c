"""Figures of the propagated posterior: QoIs across the grid with intervals,
and credible bands of M(t), Q(t) and Q(h_s) with the data overlaid."""
from __future__ import annotations

import numpy as np

from silo_uq.uq.curves import SETUP, setup_difference

from .figures import subplots, suptitle
from .sensitivity import QOI_LABELS

BAND_ALPHAS = {0.95: 0.18, 0.9: 0.3, 0.5: 0.5}


def qoi_grid(table, qoi, ax=None):
    """One QoI of the mixture scenes against grain size, a line per
    aperture: posterior median and 95% interval (bars), prior 95% interval
    (light band).  The Figure; None if no mixture scene has the QoI."""
    part = table[(table.qoi == qoi) & (table.kind == "mixture")]
    if part.empty:
        return None
    fig, axes, new = subplots(ax, 1, 1, figsize=(7.5, 4.6))
    ax = axes[0, 0]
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
    if new:
        fig.tight_layout()
    return fig


def _bands(ax, x, quantiles, probabilities, color):
    probs = list(probabilities)
    for level in sorted(BAND_ALPHAS, reverse=True):
        lo, hi = probs.index(round((1 - level) / 2, 10)), probs.index(round((1 + level) / 2, 10))
        ax.fill_between(x, quantiles[lo], quantiles[hi], color=color, alpha=BAND_ALPHAS[level], lw=0,
                        label=f"{round(100 * level)}%")
    ax.plot(x, quantiles[probs.index(0.5)], color=color, lw=1, label="median")


def _deviation_panel(ax, x, bands, probs, data):
    """The M(t) bands as their difference from the posterior median [g],
    the 95% band of a new reading (model and gauge noise) and the data."""
    median = bands["mass"][probs.index(0.5)]
    if "mass_predictive" in bands:
        lo, hi = probs.index(0.025), probs.index(0.975)
        ax.fill_between(x, 1e3 * (bands["mass_predictive"][lo] - median), 1e3 * (bands["mass_predictive"][hi] - median),
                        color="C1", alpha=0.25, lw=0, label="95% new reading")
    _bands(ax, x, 1e3 * (bands["mass"] - median), probs, "C0")
    if data is not None:
        ax.plot(data[0], 1e3 * (data[1] - np.interp(data[0], x, median)), ".", ms=2.5, color="k", label="data")
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def band_plot(kind, what, panels, ax=None):
    """Credible bands of one quantity for every scene of a kind.

    ``what``: "mass" (M(t)), "flow_rate" (Q(t)) or "flow_at_level" (Q(h_s));
    ``panels``: list of (title, bands dict, data (t, m) or None).  A band of
    a few grams is invisible on a 1 kg curve, so each M(t) panel has a
    second one below it: the bands, the 95% band of a new reading and the
    data as their difference from the posterior median [g].  ``ax``: (R, c)
    axes, c = min(4, panels), R = ⌈panels/c⌉ (twice that for M(t)).  The Figure; None without
    panels."""
    if not panels:
        return None
    cols = min(4, len(panels))
    rows = int(np.ceil(len(panels) / cols))
    deviations = what == "mass"
    height = (3.4 if deviations else 2.4) * rows + 0.8
    fig, axes, new = subplots(ax, rows * (2 if deviations else 1), cols, figsize=(max(3.0 * cols, 6.0) + 0.6, height),
                              gridspec_kw={"height_ratios": [1.6, 1.0] * rows} if deviations else None)
    label = {"mass": ("t [s]", "M [g]"), "flow_rate": ("t [s]", "Q [g/s]"), "flow_at_level": ("h_s [cm]", "Q [g/s]")}
    for i, (title, bands, data) in enumerate(panels):
        row, col = divmod(i, cols)
        ax = axes[2 * row if deviations else row, col]
        probs = [round(p, 10) for p in bands["probabilities"]]
        x = bands["level"] * 100 if what == "flow_at_level" else bands["t"]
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
        if col == 0:
            ax.set_ylabel(label[what][1], fontsize=8)
        if i == 0:
            ax.legend(fontsize=6, ncol=2)
        if deviations:
            ax.tick_params(labelbottom=False)
            top, ax = ax, axes[2 * row + 1, col]
            ax.sharex(top)
            _deviation_panel(ax, x, bands, probs, data)
            if col == 0:
                ax.set_ylabel("M − median [g]", fontsize=8)
            if i == 0:
                ax.legend(fontsize=6, ncol=2, loc="lower left")
        if row == rows - 1 or i + cols >= len(panels):
            ax.set_xlabel(label[what][0], fontsize=8)
    name = {"mass": "M(t)", "flow_rate": "Q(t)", "flow_at_level": "Q(h_s)"}[what]
    extra = ("\nbelow each: the bands and the data minus the posterior median [g]; orange: 95% of a new reading "
             "(model and gauge noise)" if deviations else "")
    for row in range(rows):  # the panels of the last row that no scene fills
        for col in range(cols):
            if row * cols + col >= len(panels):
                for r in ((2 * row, 2 * row + 1) if deviations else (row,)):
                    axes[r, col].set_visible(False)
    if new:
        suptitle(fig, f"Posterior bands of {name} (50/90/95%), {kind} scenes{extra}", fontsize=11)
        fig.subplots_adjust(left=0.06, right=0.99, top=1 - (1.0 if deviations else 0.75) / height,
                            bottom=0.5 / height, hspace=0.35 if deviations else 0.55, wspace=0.25)
    return fig
