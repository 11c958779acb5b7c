"""Figures of single discharge curves."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_curve(result, path, title: str | None = None) -> None:
    """M(t) and Q(t) of the first entry of a :class:`model.SimulationResult`,
    with the surge marked, saved as a PNG at ``path``."""
    t = result.t
    order = np.argsort(t)
    fig, (ax_m, ax_q) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 6.0), layout="constrained")
    ax_m.plot(t[order], 1e3 * result.mass[0, order], color="C0")
    ax_q.plot(t[order], 1e3 * result.flow_rate[0, order], color="C1")
    ax_m.set_ylabel("mass in silo M [g]")
    ax_q.set_ylabel("flow rate Q [g/s]")
    ax_q.set_xlabel("time t [s]")
    t_surge = result.t_surge[0]
    if np.isfinite(t_surge):
        for ax in (ax_m, ax_q):
            ax.axvline(t_surge, color="0.4", ls="--", lw=1)
        ax_q.annotate(f"surge, t = {t_surge:.1f} s", (t_surge, ax_q.get_ylim()[1]), xytext=(4, -14),
                      textcoords="offset points", fontsize=9, color="0.3")
    for ax in (ax_m, ax_q):
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    ax_m.set_title(title or result.scene.label())
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)
