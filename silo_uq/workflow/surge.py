"""The surge measurement: each curve's opening and, for mixtures, its surge
and the flow rates either side of it, from the data alone (measured.csv and
surge.png)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from silo_uq.uq.study import Study, StudyError


@dataclass(frozen=True)
class SurgeMeasurement:
    """What :func:`run_surge` measured.

    Attributes
    ----------
    study : Study
        The curves and the observation model measured under.
    measured : DataFrame
        measured.csv: per curve and QoI (t_open [s], t_surge [s] from the
        opening, q_before, q_after [g/s], flow_ratio) the median and 95% interval.
    fits : dict
        curve id → (t [s], M [g]) of the fit at the posterior median, or None.
    seconds : float
        Wall time [s].

    Examples
    --------
    >>> surge = su.measure_surge("data/lablike_paper.csv", "priors/gauge.toml")  # doctest: +SKIP
    >>> surge.measured.query("qoi == 't_surge'")[["curve", "q2.5", "q50", "q97.5"]]  # doctest: +SKIP
    >>> surge.write("out/surge")  # measured.csv, surge.png  # doctest: +SKIP
    """

    study: Study
    measured: pd.DataFrame
    fits: dict
    seconds: float

    @property
    def noted(self) -> list[str]:
        """The curves whose measurement carries a note (e.g. not converged)."""
        return sorted(set(self.measured.loc[self.measured.note.fillna("") != "", "curve"]))

    def write(self, out, executor=None) -> list:
        """measured.csv and surge.png into the folder ``out``; the figures drawn."""
        from silo_uq.files import write_csv
        from silo_uq.reports.figures import FigureJob, draw_figures
        from silo_uq.reports.surge import surge_figure

        out = Path(out)
        write_csv(out / "measured.csv", self.measured)
        curves = self.study.curves
        job = FigureJob("The surge measured from the data alone", "surge.png", surge_figure,
                        (curves, self.measured, self.fits, curves.synthetic))
        return draw_figures([job], out, 1, executor)


def run_surge(study: Study, *, window: float | None = None, executor=None, progress: bool = True) -> SurgeMeasurement:
    """Measure the surge of every curve of ``study`` under its observation model.

    Parameters
    ----------
    study : Study
        Curves, priors (noise model, ``t0`` and ``tcorr_<kind>`` priors) and seed (curve i is seeded ``seed + i``).
    window : float, optional
        Width [s] of the mean flow rates before and after the surge (default 5).
    executor : optional
        Where the curves are measured (default: ``study.workers`` processes).
    progress : bool
        Report progress on stderr.

    Returns
    -------
    SurgeMeasurement
    """
    from silo_uq.progress import count_progress
    from silo_uq.uq import surge

    curves = study.curves
    if curves is None:
        raise StudyError("the study has no curves to measure")
    try:
        surge.check_priors(study.priors, {c.scene.kind for c in curves})
    except ValueError as exc:
        raise StudyError(f"{study.priors.path}: {exc}") from None
    weighed = [c for c in curves if c.mass is not None]  # the break is measured on a mass record
    if not weighed:
        raise StudyError(f"{curves.path}: no curve has a mass; the surge is measured on M(t)")
    started = time.perf_counter()
    with count_progress(len(weighed), "surge", "curve", shown=progress) as step:
        measured, fits = surge.measure_all(weighed, study.priors, study.seed, window=window, workers=study.workers,
                                           executor=executor, progress=step)
    return SurgeMeasurement(study, measured, fits, time.perf_counter() - started)
