"""Figures as files: what to draw (:class:`FigureJob`), drawn in parallel
into a folder (:func:`draw_figures`), and the axes a plot function draws on.

Every plot function of ``reports`` takes ``ax=None`` (an Axes, or an array
of Axes of the shape it documents; by default a new figure of its own) and
returns the Figure, or None when there is nothing to draw.  Which file a
figure goes to, and whether a study's index shows it, is the job's business,
not the plot's.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from silo_uq.files import atomic_path

#: Resolution of every figure file [dots per inch].
DPI = 110


@dataclass(frozen=True)
class FigureJob:
    """One figure to draw: ``draw(*args)`` returns it (or None), saved as
    ``file`` (PNG) with ``caption`` on the page; ``headline`` figures are
    also shown on a study's index.html."""

    caption: str
    file: str
    draw: Callable
    args: tuple
    headline: bool = False


@dataclass(frozen=True)
class Drawn:
    """A figure written to a folder: its caption, its file name, and whether it is a headline."""

    caption: str
    file: str
    headline: bool = False


def subplots(ax, rows: int, cols: int, **figure):
    """(Figure, axes as a (rows, cols) array): the Axes given (one, or an
    array of rows·cols), else a new figure with ``plt.subplots(rows, cols,
    **figure)``; a third value says whether the figure is new (its layout is
    then the plot's to set)."""
    if ax is None:
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(rows, cols, squeeze=False, **figure)
        return fig, axes, True
    axes = np.asarray(ax, dtype=object).reshape(-1)
    if axes.size != rows * cols:
        raise ValueError(f"this plot draws on {rows} x {cols} axes; ax has {axes.size}")
    return axes[0].figure, axes.reshape(rows, cols), False


def suptitle(fig, text: str, **kwargs):
    """``fig.suptitle(text)`` wrapped onto as many lines as the figure's
    width needs, so a long title (a set-up, a QoI's name) is never clipped
    at the figure's edges."""
    import textwrap

    size = kwargs.get("fontsize", 12)
    per_line = max(20, int(fig.get_figwidth() * 72 / (0.6 * size)))  # a sans-serif character is ~0.6 em wide
    return fig.suptitle("\n".join(textwrap.fill(line, per_line) for line in text.split("\n")), **kwargs)


def ratio_axis(ax, values) -> None:
    """A log axis of D/d whose ticks are the data's own ratios (at most 8, to two digits), written plainly."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    ax.set_xscale("log")
    ratios = np.unique(np.round(np.asarray(values, dtype=float)[np.isfinite(values)], 0))
    if ratios.size > 8:
        ratios = ratios[np.linspace(0, ratios.size - 1, 8).round().astype(int)]
    ax.xaxis.set_major_locator(FixedLocator(ratios))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:.0f}"))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xlabel("D/d")


def _draw_one(job_and_folder):
    import matplotlib.pyplot as plt

    job, folder = job_and_folder
    fig = job.draw(*job.args)
    if fig is None:
        return None
    with atomic_path(Path(folder) / job.file) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    plt.close(fig)
    return Drawn(job.caption, job.file, job.headline)


def draw_figures(jobs, folder, workers: int = 1, executor=None, progress=None) -> list[Drawn]:
    """Draw ``jobs`` into ``folder`` on ``executor`` (or ``workers``
    processes), calling ``progress()`` after each; the figures drawn, in
    job order (a job with nothing to draw is left out)."""
    from silo_uq.uq.executor import run_tasks

    Path(folder).mkdir(parents=True, exist_ok=True)
    drawn = run_tasks(_draw_one, [(job, folder) for job in jobs], workers=workers, executor=executor,
                      progress=progress)
    return [d for d in drawn if d is not None]
