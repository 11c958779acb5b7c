"""Figures of single discharge curves (the frames of :func:`silo_uq.api.simulate`)."""
from __future__ import annotations

import numpy as np

_LABELS = {"mass_g": "mass in silo M [g]", "flow_rate_g_s": "flow rate Q [g/s]",
           "level_grains_cm": "grain level h_s [cm]", "level_liquid_cm": "liquid level h_l [cm]"}


def draw_curve(ax, frame, column: str = "mass_g"):
    """``column`` of a simulated curve against t on ``ax``, the surge (the
    frame's ``t_surge_s`` attribute) marked; the axes."""
    if column not in _LABELS:
        raise KeyError(f"no column {column!r} to plot; one of {', '.join(_LABELS)}")
    order = np.argsort(frame["time_s"].to_numpy())
    ax.plot(frame["time_s"].to_numpy()[order], frame[column].to_numpy()[order], color="C0" if column == "mass_g" else "C1")
    ax.set_ylabel(_LABELS[column])
    ax.set_xlabel("time t [s]")
    t_surge = frame.attrs.get("t_surge_s", np.nan)
    if np.isfinite(t_surge):
        ax.axvline(t_surge, color="0.4", ls="--", lw=1)
        ax.annotate(f"surge, t = {t_surge:.1f} s", (t_surge, 1), xycoords=("data", "axes fraction"), xytext=(4, -14),
                    textcoords="offset points", fontsize=9, color="0.3")
    ax.grid(alpha=0.3)
    ax.set_ylim(bottom=0)
    return ax


def curve_figure(frame, title: str):
    """M(t) above Q(t) of a simulated curve: the Figure (``silo-uq simulate --plot``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    ax_m, ax_q = fig.subplots(2, 1, sharex=True)
    draw_curve(ax_m, frame, "mass_g").set_xlabel("")
    draw_curve(ax_q, frame, "flow_rate_g_s")
    ax_m.set_title(title)
    return fig
