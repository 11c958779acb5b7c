"""The figure of ``silo-uq predict``: the predicted QoIs across D/d with the measured values beside them."""
from __future__ import annotations

import numpy as np

#: The panels: (QoI, its measured counterpart in measured.csv or None, the axis label).
PANELS = (("t_surge", "t_surge [s]"), ("flow_ratio_window", "Q_l / Q_m, mean flows over the windows"),
          ("flow_ratio", "Q_l / Q_m at the surge (instantaneous)"))


def prediction_figure(table, measured, synthetic: bool = False, ax=None):
    """Per mixture QoI, the prediction's median and 95% interval against
    D/d (hollow where it extrapolates beyond the measured D/d) and the
    measured median and 95% interval of each curve where measured.csv has
    them (``measured``), side by side on a log axis (``ax``: three axes).
    The Figure; None without a mixture scene."""
    from .figures import ratio_axis, subplots, suptitle

    rows = table[table.kind == "mixture"]
    if rows.empty:
        return None
    fig, axes, new = subplots(ax, 1, len(PANELS), figsize=(15, 4.4), layout="constrained")
    for ax, (qoi, label) in zip(axes[0], PANELS):
        mine = rows[rows.qoi == qoi]
        x = (mine.aperture_mm * 1e3 / mine.grain_um).to_numpy(dtype=float)
        mid, low, high = (mine[c].to_numpy(dtype=float) for c in ("q50", "q2.5", "q97.5"))
        out = mine.extrapolates.fillna(False).to_numpy(dtype=bool)
        for where, face, words in ((~out, "C0", "predicted (95%)"), (out, "none", "predicted, extrapolating")):
            if where.any():
                ax.errorbar(x[where], mid[where], yerr=[mid[where] - low[where], high[where] - mid[where]],
                            fmt="s", ms=5, mfc=face, color="C0", capsize=2, label=words)
        ticks = list(x)
        m = measured[(measured.qoi == qoi) & (measured.kind == "mixture")].dropna(subset=["q50"])
        if not m.empty:
            mx = (m.aperture_mm * 1e3 / m.grain_um).to_numpy(dtype=float) * 1.03  # beside, not on top
            ax.errorbar(mx, m.q50, yerr=[m.q50 - m["q2.5"], m["q97.5"] - m.q50], fmt="o", ms=4, color="k",
                        capsize=2, label="measured (silo-uq surge, 95%)")
            ticks += list(mx / 1.03)
        ratio_axis(ax, np.array(ticks))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="best", framealpha=0.85)
    method = str(rows.method.iloc[0])
    if new:
        suptitle(fig, f"Predictions by the {method} method" + (" (SYNTHETIC data)" if synthetic else ""))
    return fig
