"""The figures of a :class:`~silo_uq.workflow.Propagation`: the QoIs across the
grid and the credible bands of every scene (propagate writes no page of its
own; a study's index.html shows them)."""
from __future__ import annotations

from silo_uq import model

from .. import propagation as plots
from ..figures import FigureJob

#: What each band figure shows, in words.
CAPTIONS = {"mass": "Mass in the silo M(t): posterior bands and the data",
            "flow_rate": "Flow rate Q(t): posterior bands",
            "flow_at_level": "Flow rate against the grain level, Q(h_s): posterior bands"}


def figure_jobs(propagation) -> list[FigureJob]:
    """The mixture's t_surge and flow_ratio across the grid (headlines), then
    the bands of M(t), Q(t) and, for mixtures, Q(h_s) of each kind."""
    qoi = propagation.qoi
    jobs = [FigureJob(f"{plots.QOI_LABELS[q]} across the grid", f"qoi_grid_{q}.png", plots.qoi_grid, (qoi, q),
                      headline=True) for q in ("t_surge", "flow_ratio") if (qoi.qoi == q).any()]
    for kind in model.KINDS:
        panels = propagation.bands.get(kind)
        if not panels:
            continue
        for what in ("mass", "flow_rate") + (("flow_at_level",) if kind == "mixture" else ()):
            jobs.append(FigureJob(f"{CAPTIONS[what]}, {kind} scenes", f"bands_{what}_{kind}.png", plots.band_plot,
                                  (kind, what, panels), headline=True))
    return jobs
