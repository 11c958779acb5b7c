"""The sensitivity stage: Sobol indices (SALib) of the QoIs and of M(t), Q(t)
on the study's scenes, and their files (sobol*.csv, the figures and
sensitivity.html)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from silo_uq import model
from silo_uq.uq.study import Study, StudyError


@dataclass(frozen=True)
class SobolOptions:
    """How far the Sobol analysis goes (see :func:`silo_uq.uq.sensitivity.sobol_indices`).

    Parameters
    ----------
    qois : tuple of str
        The QoIs to analyse (of ``model.QOI_NAMES``).
    n, n_max : int
        Starting and largest base sample N (powers of two; N is doubled until ``tol`` is met).
    tol : float
        Target widest 95% half-width of any total index, >= 0.
    second_order : bool
        Also the second-order indices (sobol_s2.csv).
    time_n : int
        Base sample N of the time-resolved indices of M(t) and Q(t).
    times : int
        Times per curve of the time-resolved indices, at least 2.
    time_resolved : bool
        Compute the time-resolved indices.
    every_qoi : bool
        Every QoI of ``qois`` on every scene; else each kind's default QoIs
        (:data:`silo_uq.uq.sensitivity.DEFAULT_QOIS`).
    """

    qois: tuple = model.QOI_NAMES
    n: int = 1024
    n_max: int = 2**16
    tol: float = 0.02
    second_order: bool = False
    time_n: int = 256
    times: int = 20
    time_resolved: bool = True
    every_qoi: bool = False

    def __post_init__(self):
        unknown = [q for q in self.qois if q not in model.QOI_NAMES]
        if unknown or not self.qois:
            raise StudyError(f"--qoi {','.join(self.qois)!r}: unknown {', '.join(unknown) or 'empty list'}; "
                             f"expected some of {', '.join(model.QOI_NAMES)}")
        if not self.tol >= 0:
            raise StudyError(f"--tol must be >= 0, got {self.tol}")
        if self.n > self.n_max:
            raise StudyError(f"--n {self.n} exceeds --n-max {self.n_max}")
        if self.times < 2:
            raise StudyError("--times must be >= 2")


@dataclass(frozen=True)
class Sensitivity:
    """What :func:`run_sobol` computed.

    Attributes
    ----------
    study : Study
    options : SobolOptions
    tasks : list of (Scene, str)
        The (scene, QoI) pairs analysed.
    indices : DataFrame
        sobol.csv: S1, ST and their 95% half-widths per scene, QoI and parameter.
    runs : DataFrame
        sobol_runs.csv: active parameters, N reached and evaluations per task.
    second_order : DataFrame or None
        sobol_s2.csv.
    time_indices : DataFrame or None
        sobol_time.csv: the indices of M(t) and Q(t) against time.
    qoi_seconds, seconds : float
        Wall time of the QoIs' indices and of everything [s].

    Examples
    --------
    >>> result = su.sobol("mixture:4.3:250", qoi="t_surge")  # doctest: +SKIP
    >>> result.sentences  # what dominates, in words  # doctest: +SKIP
    >>> result.write("out/sobol")  # sobol.csv, figures, sensitivity.html  # doctest: +SKIP
    """

    study: Study
    options: SobolOptions
    tasks: list
    indices: pd.DataFrame
    runs: pd.DataFrame
    second_order: pd.DataFrame | None
    time_indices: pd.DataFrame | None
    qoi_seconds: float
    seconds: float

    @property
    def sentences(self) -> list[str]:
        """What dominates each QoI, and where that changes, in words."""
        from silo_uq.reports.sensitivity import summary_sentences

        return summary_sentences(self.indices, self.runs)

    def summary(self, out) -> str:
        """The one line ``silo-uq sobol`` prints, naming the files in ``out``."""
        done = self.runs[self.runs.evaluations > 0]
        return (f"sobol: {len(self.runs)} scene-QoI runs, N reached {done.n_base.max() if len(done) else 0}, "
                f"{int(self.runs.evaluations.sum()):,} evaluations, {self.seconds:.1f} s; wrote "
                f"{Path(out) / 'sobol.csv'} and {Path(out) / 'sensitivity.html'}")

    def write(self, out, executor=None) -> list:
        """The tables, figures and sensitivity.html into the folder ``out``; the figures drawn."""
        from silo_uq.files import write_csv, write_text
        from silo_uq.reports.figures import draw_figures
        from silo_uq.reports.pages import sensitivity as page

        out = Path(out)
        write_csv(out / "sobol.csv", self.indices)
        write_csv(out / "sobol_runs.csv", self.runs)
        if self.second_order is not None:
            write_csv(out / "sobol_s2.csv", self.second_order)
        if self.time_indices is not None:
            write_csv(out / "sobol_time.csv", self.time_indices)
        drawn = draw_figures(page.figure_jobs(self), out, self.study.workers, executor)
        write_text(out / "sensitivity.html", page.build(self, drawn))
        return drawn


def sobol_tasks(study: Study, options: SobolOptions) -> list:
    """The (scene, QoI) tasks on the study's scenes (those it names, else its
    data's, else the paper's grid); ``StudyError`` if no scene defines a QoI asked for."""
    from silo_uq.uq import sensitivity

    tasks = sensitivity.default_tasks(options.qois, study.report_scenes, every_qoi=options.every_qoi)
    if not tasks:
        raise StudyError(f"no scene of the study defines {', '.join(options.qois)}")
    return tasks


def run_sobol(study: Study, options: SobolOptions = SobolOptions(), *, executor=None,
              progress: bool = True) -> Sensitivity:
    """Sobol indices of the study's QoIs (and of M(t), Q(t)) on its scenes,
    under the priors of a new fill.

    Parameters
    ----------
    study : Study
        Priors, scenes, seed and workers.
    options : SobolOptions
    executor : optional
        Where the tasks run (``uq.executor``; default: ``study.workers`` processes).
    progress : bool
        Report progress on stderr.

    Returns
    -------
    Sensitivity
    """
    from silo_uq.progress import count_progress
    from silo_uq.uq import sensitivity

    tasks = sobol_tasks(study, options)
    started = time.perf_counter()
    priors = study.priors.for_new_fill()  # a packing fraction per fill: Sobol sees a new fill's
    with count_progress(len(tasks), "Sobol QoIs", shown=progress) as step:
        results = sensitivity.run_many(priors, tasks, seed=study.seed, workers=study.workers, executor=executor,
                                       progress=step, n_start=options.n, n_max=options.n_max, tol=options.tol,
                                       second_order=options.second_order)
    qoi_seconds = time.perf_counter() - started
    time_indices = None
    if options.time_resolved:
        chosen = list(dict.fromkeys(scene for scene, _ in tasks))
        timed_tasks = sensitivity.time_resolved_tasks(chosen, priors, n_times=options.times)
        with count_progress(len(timed_tasks), "Sobol M(t), Q(t)", shown=progress) as step:
            timed = sensitivity.run_many(priors, timed_tasks, seed=study.seed, workers=study.workers,
                                         executor=executor, progress=step, n_start=options.time_n,
                                         n_max=options.time_n)
        time_indices = sensitivity.time_table(timed, timed_tasks)
    return Sensitivity(study, options, tasks, sensitivity.indices_table(results), sensitivity.runs_table(results),
                       sensitivity.second_order_table(results) if options.second_order else None, time_indices,
                       qoi_seconds, time.perf_counter() - started)
