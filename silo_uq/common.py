"""Helpers shared by the commands: the usage error, argument types, progress bars, figure drawing and atomic CSV writing."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from silo_uq import model
from silo_uq.uq.curves import bundled_data_path, load_curves
from silo_uq.uq.priors import load_priors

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


SCENES_HELP = ("scenes to report: 'paper' (the paper's grid), a kind (its paper grid) or kind:D_mm[:d_um] "
               "(e.g. mixture:8:300, water:5), comma-separated; a named scene takes the set-up of the data's curves "
               "of its kind when they share one (default: the data's own scenes)")


def parse_scenes(text: str, study=None) -> list:
    """Scenes from ``--scenes``: ``paper``, a kind, or ``kind:D_mm[:d_um]``,
    comma-separated.  With a ``study``, ``paper`` keeps the kinds its priors
    cover, and a named scene takes the set-up its kind's curves share."""
    from silo_uq.uq.curves import scene_from_columns
    from silo_uq.uq.study import paper_scenes

    scenes = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        kind, *sizes = item.split(":")
        if kind == "paper" and not sizes:
            covered = [k for k in model.KINDS if study is None
                       or all(n in study.priors for n in model.registry.physics(k).PARAMETERS)]
            scenes += paper_scenes(covered)
            continue
        if kind not in model.KINDS:
            raise UsageError(f"--scenes {item!r}: unknown kind {kind!r}; expected paper or one of {', '.join(model.KINDS)}")
        if not sizes:
            scenes += model.paper_grid(kind)
            continue
        expected = 1 if kind == "water" else 2
        if len(sizes) != expected:
            form = "water:D_mm" if kind == "water" else f"{kind}:D_mm:d_um"
            raise UsageError(f"--scenes {item!r}: a {kind} scene is written {form}")
        try:
            values = [float(s) for s in sizes]
            scenes.append(scene_from_columns(kind, values[0], values[1] if len(values) > 1 else None,
                                             _shared_setup(study, kind)))
        except ValueError as exc:
            raise UsageError(f"--scenes {item!r}: {exc}") from None
    if not scenes:
        raise UsageError("--scenes names no scene")
    return scenes


def _shared_setup(study, kind) -> dict | None:
    """The set-up columns shared by every curve of ``kind`` in the study, if one."""
    from silo_uq.uq.curves import setup_columns

    if study is None or study.curves is None:
        return None
    setups = {tuple(setup_columns(c.scene).items()) for c in study.curves if c.scene.kind == kind}
    return dict(setups.pop()) if len(setups) == 1 else None


def add_study_arguments(p, *, data: bool = True, scenes: bool = True, variant: bool = True) -> None:
    """The arguments every stage shares: data, priors, variant, scenes, seed, workers, out."""
    if data:
        p.add_argument("--data", type=Path, help="tidy CSV of curves (default: the bundled SYNTHETIC dataset)")
    p.add_argument("--priors", type=Path, help="priors file (default: the bundled priors/paper.toml)")
    if variant:
        p.add_argument("--variant", default="paper",
                       help="model variant of the physics (default: paper, SPEC section 2; others: section 8.5)")
    if scenes:
        p.add_argument("--scenes", help=SCENES_HELP)
    p.add_argument("--seed", type=int, default=2018, help="seed of every random step (default 2018)")
    p.add_argument("--workers", type=positive_int, default=2, help="processes (default 2)")
    add_scheduler_argument(p)
    p.add_argument("--out", required=True, type=Path, help="output directory")


def add_scheduler_argument(p) -> None:
    """``--scheduler`` (SPEC §8.6): where the tasks of a stage run."""
    from silo_uq.uq.executor import SCHEDULERS

    p.add_argument("--scheduler", type=scheduler_name, default="processes",
                   help=f"where the tasks run: {SCHEDULERS}; the MCMC itself runs on --workers processes of this "
                        "machine (results are identical whichever is used)")


def scheduler_name(text: str) -> str:
    from silo_uq.uq.executor import check_scheduler

    try:
        return check_scheduler(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix(f"--scheduler {text!r}: ")) from None


def opened_executor(args):
    """The executor of ``--workers`` and ``--scheduler``, opened (a scheduler
    that does not answer is a usage error, before anything is written)."""
    from silo_uq.uq.executor import open_executor

    try:
        return open_executor(args.workers, args.scheduler)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def load_study(args, *, need_data: bool = True, sampler=None):
    """The :class:`~uq.study.Study` the arguments describe, validated before
    anything is written (bad input raises and is reported with exit 2)."""
    from silo_uq.uq.study import Study

    curves = load_curves(args.data or bundled_data_path()) if need_data or getattr(args, "data", None) else None
    study = Study(curves, load_priors(args.priors), variant=getattr(args, "variant", "paper"), seed=args.seed,
                  workers=args.workers,
                  sampler=sampler or {})
    if getattr(args, "scenes", None):
        study = study.replace(scenes=tuple(parse_scenes(args.scenes, study)))
    return study


def progress_bar(total, what, unit="run"):
    """(step, close) of a count of ``total`` ``unit`` items on stderr (:class:`~silo_uq.progress.Progress`)."""
    from .progress import Progress

    bar = Progress(what, total, unit)
    count = iter(range(1, total + 1))
    return lambda: bar.update(next(count)), bar.close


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


def draw_figures(jobs, out, workers=1, executor=None):
    """Draw the report's figures (each job one figure) into the folder
    ``out``, on ``executor`` or ``workers`` processes; [(caption, file
    name)] in job order."""
    from silo_uq.uq.executor import run_tasks

    Path(out).mkdir(parents=True, exist_ok=True)
    return run_tasks(_draw_one, [(*job, out) for job in jobs], workers=workers, executor=executor)


def write_csv(path, frame) -> None:
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")
