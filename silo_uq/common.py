"""Helpers shared by the commands: the usage error, argument types, progress bars, figure drawing and atomic CSV writing."""
from __future__ import annotations

import argparse
import sys

import numpy as np

import model
from uq.curves import bundled_data_path, load_curves
from uq.priors import load_priors

from .files import atomic_path


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit code 2."""


def positive_number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite positive number")
    return value


def power_of_two(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 2 or value & (value - 1):
        raise argparse.ArgumentTypeError(f"{value} is not a power of two >= 2")
    return value


def parse_scenes(text: str) -> list:
    """``mixture`` (the kind's paper grid) or ``mixture:4.3:250``, comma-separated."""
    scenes = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        kind, *sizes = item.split(":")
        if kind not in model.KINDS:
            raise UsageError(f"--scenes {item!r}: unknown kind {kind!r}; expected one of {', '.join(model.KINDS)}")
        if not sizes:
            scenes += model.paper_grid(kind)
            continue
        try:
            values = [float(s) for s in sizes]
            scenes.append(model.Scene(kind, values[0] * 1e-3, values[1] * 1e-6 if len(values) > 1 else None))
        except (ValueError, IndexError) as exc:
            raise UsageError(f"--scenes {item!r}: {exc}; write kind:D_mm[:d_um], e.g. mixture:4.3:250") from None
    if not scenes:
        raise UsageError("--scenes names no scene")
    return scenes


def parse_scenes_argument(text: str) -> list:
    """:func:`parse_scenes` as an argparse type (its errors become usage errors)."""
    try:
        return parse_scenes(text)
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def progress_bar(total, what):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=what, unit="run", disable=None, file=sys.stderr, leave=False)
    return bar.update, bar.close


def figure_saver(out):
    import matplotlib.pyplot as plt

    def save(fig, name):
        with atomic_path(out / name) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
        plt.close(fig)
        return name

    return save


def _draw_one(job):
    caption, draw, arguments, out = job
    return caption, draw(*arguments, figure_saver(out))


def draw_figures(jobs, out, workers):
    """Draw the report's figures (each job one figure) on ``workers``
    processes; [(caption, file name)] in job order."""
    jobs = [(*job, out) for job in jobs]
    if workers <= 1 or len(jobs) <= 1:
        return [_draw_one(job) for job in jobs]
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(workers) as pool:
        return pool.map(_draw_one, jobs, chunksize=1)


def write_csv(path, frame) -> None:
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")


def load_inputs(args):
    curves = load_curves(args.data or bundled_data_path())
    prior_set = load_priors(args.priors)
    return curves, prior_set
