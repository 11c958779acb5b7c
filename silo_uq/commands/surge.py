"""``silo-uq surge``: the opening, the surge and the flow rates on each side of it, from the data alone (SPEC §8.4)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..common import (UsageError, add_scheduler_argument, figure_saver, opened_executor, positive_int, positive_number,
                      progress_bar, write_csv)
from ..files import Staging


def add(sub):
    """Register the command."""
    p = sub.add_parser("surge", help="model-free t_open, t_surge, q_before, q_after and flow_ratio of each curve",
                       description="Measure from each curve alone, without the paper's equations, when the orifice "
                                   "opened (t_open) and, for mixtures, when the grains ran out (t_surge, from the "
                                   "opening) and the mean flow rates just before and after (q_before, q_after, "
                                   "flow_ratio), with 95%% intervals: OUT/measured.csv and OUT/surge.png.")
    p.add_argument("--data", type=Path, help="tidy CSV of curves (default: the bundled SYNTHETIC dataset)")
    p.add_argument("--priors", type=Path, help="priors file for the observation model: noise model, t0 and "
                                               "tcorr_<kind> priors (default: the bundled priors/paper.toml)")
    p.add_argument("--window", type=positive_number, default=None,
                   help="window [s] of the mean flow rates before and after the surge (default 5)")
    p.add_argument("--seed", type=int, default=2018, help="seed of every random step (default 2018)")
    p.add_argument("--workers", type=positive_int, default=2, help="processes (default 2)")
    add_scheduler_argument(p)
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run_surge)


def _run_surge(args) -> None:
    from silo_uq.uq import surge
    from silo_uq.uq.curves import bundled_data_path, load_curves
    from silo_uq.uq.priors import load_priors

    curves = load_curves(args.data or bundled_data_path())
    priors = load_priors(args.priors)
    try:
        surge.check_priors(priors, {c.scene.kind for c in curves})
    except ValueError as exc:
        raise UsageError(f"{priors.path}: {exc}") from None
    step, close = progress_bar(len(curves), "surge", "curve")
    with opened_executor(args) as executor:
        staging = Staging(args.out, "surge")
        rows, fits = surge.measure_all(curves, priors, args.seed, window=args.window, executor=executor, progress=step)
    close()
    write_csv(staging.path("measured.csv"), rows)
    surge_figure(curves, rows, fits, figure_saver(staging.dir), synthetic=curves.synthetic)
    staging.publish()
    bad = sorted(set(rows.loc[rows.note.fillna("") != "", "curve"]))
    print(f"surge: wrote {args.out / 'measured.csv'} ({len(curves)} curves"
          + (f"; see the note of {', '.join(bad)}" if bad else "") + f") and {args.out / 'surge.png'}")


def surge_figure(curves, rows, fits, save, synthetic=False):
    """Each mixture curve with its fit and the 95% interval of the surge, and
    the measured flow ratio against D/d (the paper's Fig. 4a)."""
    import matplotlib.pyplot as plt

    mixtures = [c for c in curves if c.scene.kind == "mixture"]
    if not mixtures:
        return None
    cols = min(4, len(mixtures))
    panel_rows = int(np.ceil(len(mixtures) / cols)) + 1
    fig = plt.figure(figsize=(3.2 * cols, 2.5 * panel_rows + 0.6))
    grid = fig.add_gridspec(panel_rows, cols)
    value = rows.set_index(["curve", "qoi"])
    for i, c in enumerate(mixtures):
        ax = fig.add_subplot(grid[i // cols, i % cols])
        ax.plot(c.time, 1e3 * c.mass, ".", ms=2.5, color="0.3", label="data")
        if fits.get(c.id) is not None:
            ax.plot(*fits[c.id], color="C0", lw=1, label="fit at the median")
        if (c.id, "t_surge") in value.index:
            t_open = value.loc[(c.id, "t_open"), "q50"]
            lo, hi = value.loc[(c.id, "t_surge"), ["q2.5", "q97.5"]]
            ax.axvspan(t_open + lo, t_open + hi, color="C3", alpha=0.3, lw=0, label="t_surge, 95%")
        ax.set_title(c.id, fontsize=8)
        ax.tick_params(labelsize=7)
        if i == 0:
            ax.legend(fontsize=6)
            ax.set_ylabel("M [g]", fontsize=8)
        if i // cols == panel_rows - 2:
            ax.set_xlabel("data time [s]", fontsize=8)
    ax = fig.add_subplot(grid[-1, :])
    ratios = rows[rows.qoi == "flow_ratio"].dropna(subset=["q50"])
    if len(ratios):
        x = ratios.aperture_mm / (ratios.grain_um * 1e-3)
        ax.errorbar(x, ratios.q50, yerr=[ratios.q50 - ratios["q2.5"], ratios["q97.5"] - ratios.q50], fmt="o",
                    ms=4, capsize=2, label="measured (median, 95%)")
        ax.axhline(1, color="0.6", lw=0.8)
        ax.set_ylim(0, max(4.5, 1.3 * ratios.q50.max()))  # a ratio of two uncertain rates can have a long tail
        ax.set_xscale("log")
        ax.set_xlabel("D/d")
        ax.set_ylabel("Q_l / Q_m (measured)")
        ax.legend(fontsize=7)
    fig.suptitle("Surge measured from the data alone" + (" (SYNTHETIC data)" if synthetic else ""), fontsize=10)
    fig.tight_layout()
    return save(fig, "surge.png")
