"""Helpers shared by the commands: the usage error, argument types, the study and options of the arguments."""
from __future__ import annotations

import argparse
from pathlib import Path

from silo_uq import model

import numpy as np

from silo_uq.uq.curves import bundled_data_path, load_curves
from silo_uq.uq.priors import load_priors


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


def add_study_arguments(p, *, data: bool = True, scenes: bool = True, variant: bool = True) -> None:
    """The arguments every stage shares: data, priors, variant, scenes, seed, workers, out."""
    if data:
        p.add_argument("--data", type=Path, help="tidy CSV of curves (default: the bundled SYNTHETIC dataset)")
    p.add_argument("--priors", type=Path, help="priors file (default: the bundled priors/paper.toml)")
    if variant:
        p.add_argument("--variant", default="paper",
                       help="model variant of the physics (default: paper; others: docs/guide/variants.md)")
    if scenes:
        p.add_argument("--scenes", help=SCENES_HELP)
    p.add_argument("--seed", type=int, default=2018, help="seed of every random step (default 2018)")
    p.add_argument("--workers", type=positive_int, default=2, help="processes (default 2)")
    add_scheduler_argument(p)
    p.add_argument("--out", required=True, type=Path, help="output directory")


def add_scheduler_argument(p) -> None:
    """``--scheduler`` (docs/guide/dask.md): where the tasks of a stage run."""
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


def load_study(args, *, need_data: bool = True, sampler=None, physics: bool = True):
    """The :class:`~uq.study.Study` the arguments describe, validated before
    anything is written (bad input raises and is reported with exit 2);
    ``physics`` False for a measurement from the data alone."""
    from silo_uq.uq.measured import read_measured
    from silo_uq.uq.study import Study, parse_scenes

    curves = load_curves(args.data or bundled_data_path()) if need_data or getattr(args, "data", None) else None
    measured = read_measured(args.measured) if getattr(args, "measured", None) else None
    study = Study(curves, load_priors(args.priors), variant=getattr(args, "variant", "paper"), seed=args.seed,
                  workers=args.workers, sampler=sampler or {}, physics=physics, measured=measured)
    if getattr(args, "scenes", None):
        study = study.replace(scenes=tuple(parse_scenes(args.scenes, study)))
    return study


def add_measured_argument(p) -> None:
    """``--measured FILE``: measured QoIs observed beside the curves (docs/guide/measured.md)."""
    p.add_argument("--measured", type=Path,
                   help="measured QoIs (measured.csv's form: kind, aperture_mm, grain_um, qoi, mean, sd; e.g. a "
                        "digitized Fig. 4a) calibrated against beside the curves; a row of a curve in --data is "
                        "refused (docs/guide/measured.md)")


def add_sampler_arguments(p) -> None:
    """``--max-steps`` and ``--min-ess``: when the MCMC stops."""
    p.add_argument("--max-steps", type=int, default=20000, help="MCMC step budget (default 20000)")
    p.add_argument("--min-ess", type=float, default=1000.0, help="bulk ESS every parameter must reach (default 1000)")


def add_folds_argument(p) -> None:
    """``--folds``: the cross-validation of a comparison (docs/guide/variants.md)."""
    from .workflow.crossval import FOLDS

    p.add_argument("--folds", type=int, default=FOLDS,
                   help=f"folds of scenes refitted where PSIS-LOO by curve is unreliable (default {FOLDS}; at least "
                        "the scenes: leave one scene out; 0: never refit)")


def check_folds(folds: int) -> int:
    """``folds`` if it is a count of folds (``StudyError`` otherwise)."""
    from silo_uq.uq.study import StudyError

    if folds < 0:
        raise StudyError(f"--folds must be 0 or more, got {folds}")
    return folds


def sampler_options(args):
    """The :class:`~silo_uq.workflow.SamplerOptions` of the arguments."""
    from .workflow import SamplerOptions

    return SamplerOptions(max_steps=args.max_steps, min_ess=args.min_ess)


def add_setup_arguments(p) -> None:
    """One option per set-up column of the curve file (docs/guide/curves.md), same names
    and units; unset = the paper's set-up."""
    from silo_uq.uq.curves import SETUP, SETUP_WORDS

    for column, (field, factor, _, _) in SETUP.items():
        default = getattr(model.Scene("mixture", 1e-3, 1e-4), field) / factor
        p.add_argument(f"--{column.replace('_', '-')}", dest=column, type=positive_number,
                       help=f"{field.replace('_', ' ')} [{SETUP_WORDS[column][1]}] (default {default:g}, the paper's)")


def setup_from_args(args, kind) -> dict:
    """The set-up columns given on the command line for a scene of ``kind``
    (refusing those that do not apply to it)."""
    from silo_uq.uq.curves import SETUP

    given = {col: getattr(args, col) for col in SETUP if getattr(args, col, None) is not None}
    for col in given:
        if SETUP[col][0] not in model.registry.physics(kind).SETUP:
            raise UsageError(f"--{col.replace('_', '-')} does not apply to a {kind} scene")
    return given


def variant_names(text: str):
    """The variants of ``--variants``: comma-separated, or ``all``."""
    return "all" if text.strip() == "all" else tuple(v.strip() for v in text.split(",") if v.strip())
