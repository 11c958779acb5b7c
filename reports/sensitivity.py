"""The sensitivity report: bar charts, D×d heatmaps, time-resolved plots and a
short HTML page that says in words what dominates where."""
from __future__ import annotations

import hashlib

import numpy as np

from silo_uq.uq.curves import SETUP, setup_difference

from .figures import FigureJob, subplots, suptitle
from .page import number

PARAM_COLORS = {"phi": "C0", "Cd": "C1", "C": "C2", "k": "C3", "kozeny": "C4", "beta": "C5"}
PARAM_LABELS = {"phi": "φ", "Cd": "C_d", "C": "C", "k": "k", "kozeny": "K", "beta": "β"}
QOI_LABELS = {"t_surge": "surge time t_surge", "flow_ratio": "flow-rate ratio Q_l/Q_m at the surge",
              "t_empty": "emptying time t_empty", "q_initial": "initial flow rate Q(0)"}


def _grid_layout(fig, rows):
    """Fixed margins for a grid of small panels (constrained layout costs
    seconds per figure at this size)."""
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.5 / height, top=1 - 0.55 / height,
                        wspace=0.12, hspace=0.55 * 2.4 / max(rows * 2.4, 2.4) + 0.25)


def _scene_name(row, setup: bool = True):
    """D and d, and (``setup``) the set-up where it is not the paper's."""
    text = f"D={row.aperture_mm:g} mm"
    if row.grain_um == row.grain_um and row.grain_um is not None:  # not NaN
        text += f", d={row.grain_um:g} µm"
    other = setup_difference(row.kind, row) if setup else ""
    return text + (f" ({other})" if other else "")


def _index(x) -> str:
    """A Sobol index in prose: :func:`number`, or "below 0.001"."""
    return "below 0.001" if x < 0.001 else number(x)


#: The columns that identify a scene in a table: kind, D, d and the whole set-up.
SCENE_KEYS = ("kind", "aperture_mm", "grain_um", *SETUP)


def _groups(df, keys=SCENE_KEYS):
    return df.groupby([k for k in keys if k in df], dropna=False, sort=True)


def bar_chart(by_qoi, qoi, ax=None):
    """One QoI, a row per scene kind: each scene's total indices (coloured
    bars, 95% intervals) and first-order indices (black ticks); ``ax``: one
    axes per kind.  The Figure."""
    kinds = list(dict.fromkeys(by_qoi.kind))
    fig, axes, new = subplots(ax, len(kinds), 1, figsize=(12, 2.9 * len(kinds) + 0.4))
    for ax, kind in zip(axes[:, 0], kinds):
        part = by_qoi[by_qoi.kind == kind]
        scenes = list(_groups(part))
        params = list(dict.fromkeys(part.parameter))
        width = 0.8 / len(params)
        for j, p in enumerate(params):
            rows = [scene[scene.parameter == p] for _, scene in scenes]
            x = np.array([i for i, r in enumerate(rows) if len(r)]) + (j - (len(params) - 1) / 2) * width
            values = [r.iloc[0] for r in rows if len(r)]
            ax.bar(x, [v.ST for v in values], width, yerr=[v.ST_conf for v in values],
                   color=PARAM_COLORS.get(p, "k"), label=f"{PARAM_LABELS.get(p, p)}", capsize=1.5)
            ax.scatter(x, [v.S1 for v in values], marker="_", color="k", s=60, zorder=3,
                       label="first order S1" if j == 0 else None)
        ax.set_xticks(range(len(scenes)), [_scene_name(scene.iloc[0]).replace(", ", "\n") for _, scene in scenes],
                      fontsize=7)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel(f"{kind}: ST")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, ncol=len(params) + 1, loc="upper right")
    axes[0, 0].set_title(f"Sobol indices of the {QOI_LABELS.get(qoi, qoi)} (bars: total ST with 95% "
                         "bootstrap intervals; ticks: first order S1)")
    if new:
        fig.subplots_adjust(left=0.06, right=0.99, bottom=0.6 / fig.get_figheight() + 0.02, top=0.93, hspace=0.45)
    return fig


def heatmap(part, kind, qoi, setup, ax=None):
    """One kind, QoI and set-up (in words; "" for the paper's) over the D×d
    grid: each parameter's ST (``ax``: one axes per parameter).  The Figure."""
    params = list(dict.fromkeys(part.parameter))
    apertures = sorted(part.aperture_mm.unique())
    grains = sorted(part.grain_um.unique())
    fig, axes, new = subplots(ax, 1, len(params), figsize=(3.2 * len(params) + 0.8, 3.3), layout="constrained")
    for ax, p in zip(axes[0], params):
        grid = np.full((len(apertures), len(grains)), np.nan)
        for row in part[part.parameter == p].itertuples():
            grid[apertures.index(row.aperture_mm), grains.index(row.grain_um)] = row.ST
        image = ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", origin="lower", aspect="auto")
        for i in range(len(apertures)):
            for j in range(len(grains)):
                text = "out of\ndomain" if np.isnan(grid[i, j]) else f"{grid[i, j]:.2f}"
                ax.text(j, i, text, ha="center", va="center", fontsize=7,
                        color="0.35" if np.isnan(grid[i, j]) else "w" if grid[i, j] < 0.6 else "k")
        ax.set_xticks(range(len(grains)), [f"{g:g}" for g in grains])
        ax.set_yticks(range(len(apertures)), [f"{a:g}" for a in apertures])
        ax.set_xlabel("grain d [µm]")
        ax.set_title(f"ST of {PARAM_LABELS.get(p, p)}")
    axes[0, 0].set_ylabel("aperture D [mm]")
    fig.colorbar(image, ax=axes[0, -1], shrink=0.8, label="total index ST")
    if new:
        suptitle(fig, f"{QOI_LABELS.get(qoi, qoi)} ({kind}{'; ' + setup if setup else ''}): which parameter "
                      "matters where")
    return fig


def time_plot(part, kind, ax=None):
    """One kind: ST of M(t) (solid) and Q(t) (dashed) against time per scene
    (``ax``: (⌈scenes/c⌉, c) axes, c = min(4, scenes)).  The Figure."""
    scenes = list(_groups(part))
    cols = min(4, len(scenes))
    rows = int(np.ceil(len(scenes) / cols))
    fig, axes, new = subplots(ax, rows, cols, figsize=(max(3.0 * cols, 6.0), 2.3 * rows + 0.8), sharey=True)
    if new:
        _grid_layout(fig, rows)
    for ax, (_, scene) in zip(axes.flat, scenes):
        for p, by_p in scene.groupby("parameter", sort=False):
            for output, ls in (("mass", "-"), ("flow_rate", "--")):
                line = by_p[by_p.output == output]
                ax.plot(line.t_s, line.ST, ls=ls, color=PARAM_COLORS.get(p, "k"),
                        label=f"{PARAM_LABELS.get(p, p)}" if output == "mass" else None)
        ax.set_title(_scene_name(scene.iloc[0]), fontsize=9)
        ax.set_ylim(-0.02, 1.05)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(scenes):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]")
    axes[0, 0].set_ylabel("total index ST")
    axes[0, 0].legend(fontsize=7, ncol=2)
    if new:
        suptitle(fig, f"Which parameter matters when: ST of M(t) (solid) and Q(t) (dashed), {kind} scenes")
    return fig


def figure_jobs(indices, timed=None) -> list[FigureJob]:
    """Every figure of the report (:class:`~reports.figures.FigureJob`); the
    slowest come first, so that a pool of workers finishes them together.
    The heatmap of the mixture's surge time is a headline of a study."""
    jobs = []
    if timed is not None:
        jobs += [FigureJob(f"Time-resolved indices of M(t) and Q(t), {k} scenes", f"sobol_time_{k}.png", time_plot,
                           (part, k)) for k, part in timed.groupby("kind", sort=False)]
    jobs += [FigureJob(f"Indices of the {QOI_LABELS.get(q, q)}", f"sobol_bars_{q}.png", bar_chart, (part, q))
             for q, part in indices.groupby("qoi", sort=False)]
    setups = [c for c in SETUP if c in indices]
    for (k, q, *setup), part in indices.groupby(["kind", "qoi", *setups], sort=False, dropna=False):
        if not part.grain_um.isna().all():
            other = setup_difference(k, dict(zip(setups, setup)))
            where = f"{k}" + (f"; {other}" if other else "")
            tag = f"_{hashlib.sha1(other.encode()).hexdigest()[:8]}" if other else ""
            jobs.append(FigureJob(f"Total index over the D x d grid: {QOI_LABELS.get(q, q)} ({where})",
                                  f"sobol_heatmap_{k}_{q}{tag}.png", heatmap, (part, k, q, other),
                                  headline=k == "mixture"))
    return jobs


def _scene_list(rows, setup: bool = True):
    return "; ".join(_scene_name(r, setup) for r in rows.itertuples())


def _range(values) -> str:
    low, high = _index(values.min()), _index(values.max())
    return low if low == high else f"{low} to {high}"


def summary_sentences(indices, runs):
    """What dominates each QoI, and where in the grid that changes, in words."""
    sentences = []
    for (kind, qoi), part in indices.groupby(["kind", "qoi"], sort=False):
        top = part.loc[part.groupby([k for k in SCENE_KEYS[1:] if k in part], dropna=False).ST.idxmax()]
        counts = top.parameter.value_counts()
        leader = counts.index[0]
        lead_rows = top[top.parameter == leader]
        setups = {setup_difference(kind, row) for row in top.itertuples()}
        common = setups.pop() if len(setups) == 1 else None  # one set-up for every scene: said once
        where = f"; set-up: {common}" if common else ""
        text = (f"{QOI_LABELS.get(qoi, qoi)} ({kind}{where}): {PARAM_LABELS.get(leader, leader)} dominates in "
                f"{len(lead_rows)} of {len(top)} scenes (ST {_range(lead_rows.ST)})")
        others = top[top.parameter != leader]
        if len(others):
            text += "; elsewhere " + "; ".join(f"{PARAM_LABELS.get(p, p)} leads at {_scene_list(rows, common is None)}"
                                               for p, rows in others.groupby("parameter"))
        also = []
        for p, rows in part[part.parameter != leader].groupby("parameter", sort=False):
            if rows.ST.max() >= 0.1:
                lo, hi = rows.loc[rows.ST.idxmin()], rows.loc[rows.ST.idxmax()]
                also.append((hi.ST, f"{PARAM_LABELS.get(p, p)} (ST from {_index(lo.ST)} at "
                                    f"{_scene_name(lo, common is None)} to {_index(hi.ST)} at "
                                    f"{_scene_name(hi, common is None)})"))
        if also:
            text += ". Also important: " + ", ".join(t for _, t in sorted(also, reverse=True))
        interactions = part[(part.ST - part.S1) > 0.05]
        if len(interactions):
            text += (". Interactions (ST - S1 > 0.05) for "
                     + ", ".join(sorted({PARAM_LABELS.get(p, p) for p in interactions.parameter})))
        negligible = part.groupby("parameter").ST.max()
        negligible = [PARAM_LABELS.get(p, p) for p, v in negligible.items() if v < 0.01]
        if negligible:
            text += f". Negligible everywhere (ST < 0.01): {', '.join(negligible)}"
        sentences.append(text + ".")
    for row in runs[(runs.note != "") & ~runs.converged].itertuples():
        sentences.append(f"{row.kind} {_scene_name(row)}, {row.qoi}: {row.note}.")
    return sentences
