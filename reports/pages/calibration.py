"""calibration.html: the posterior fit of a :class:`~silo_uq.workflow.Calibration`."""
from __future__ import annotations

import numpy as np
import pandas as pd

from .. import calibration as plots
from .. import verdict
from ..figures import FigureJob
from ..page import (OBSERVABLE_NOUNS, SETUP_CAPTION, observations_fact, page, priors_fact, priors_table,
                    setup_table, synthetic_banner)

#: Posterior draws behind the fit bands [draws].
FIT_DRAWS = 200


def figure_jobs(calibration, draws: int = FIT_DRAWS) -> list[FigureJob]:
    """The shared parameters' traces, pairs and priors, each curve's own
    parameters as intervals, every curve against its band as the gauge
    reads it (its own t0, φ and tare included), with residuals, and each
    flow rate and level against the model's band.  The pairs
    and the mixture fits are a study's headlines."""
    from silo_uq.uq.priors import noise_name, split_per_curve
    from silo_uq.uq.propagation import draws_from, mass_bands

    result = calibration.result
    shared = [j for j, n in enumerate(result.names) if split_per_curve(n) is None]
    names, samples = tuple(result.names[j] for j in shared), result.samples[:, :, shared]
    jobs = [FigureJob("Traces", "calibration_trace.png", plots.trace_plot, (names, samples)),
            FigureJob("Pairs of the physical parameters", "calibration_corner.png", plots.corner_plot,
                      (names, samples), headline=True),
            FigureJob("Prior against posterior", "calibration_prior_posterior.png", plots.prior_posterior_plot,
                      (names, samples, calibration.posterior.priors))]
    if len(shared) < len(result.names):
        jobs.append(FigureJob("Each curve's own parameters", "calibration_per_curve.png", plots.per_curve_plot,
                              (result.names, result.samples)))
    everything = calibration.curves
    curves = [c for c in everything if c.mass is not None]
    params = draws_from(calibration.idata, "posterior", draws, seed=0)
    panels = plots.fit_panels(curves, params)
    at_data = mass_bands(curves, params, [c.time for c in curves], (0.5,))
    for kind in dict.fromkeys(c.scene.kind for c in curves):
        fits, residuals = [], []
        noise = noise_name(kind)
        for c, panel, median in zip(curves, panels, at_data):
            if c.scene.kind != kind:
                continue
            fits.append(panel)
            sigma = float(np.median(params[noise])) if noise in params else np.nan
            residuals.append((c.id, c.time, 1e3 * (panel[2] - median[0]), sigma))
        jobs.append(FigureJob(f"Posterior fits, {kind}", f"calibration_fit_{kind}.png", plots.fit_plot, (kind, fits),
                              headline=kind == "mixture"))
        jobs.append(FigureJob(f"Residuals, {kind}", f"calibration_residuals_{kind}.png", plots.residual_plot,
                              (kind, residuals)))
    for kind in dict.fromkeys(c.scene.kind for c in everything):
        for name, (what, _) in OBSERVABLE_NOUNS.items():
            shown = name != "mass" and plots.observable_panels([c for c in everything if c.scene.kind == kind],
                                                               params, name)
            if shown:
                jobs.append(FigureJob(f"Posterior fits, {kind}: the {what}", f"calibration_fit_{kind}_{name}.png",
                                      plots.fit_plot, (kind, shown, None, name)))
                residuals = plots.observable_residuals([c for c in everything if c.scene.kind == kind], params, name)
                jobs.append(FigureJob(f"Residuals, {kind}: the {what}", f"calibration_residuals_{kind}_{name}.png",
                                      plots.residual_plot, (kind, residuals, None, name)))
    return jobs


#: Above this |r|, two parameters are ones the data hardly tell apart: the page writes it in bold.
STRONG_CORRELATION = 0.5

#: The caption of the posterior summary on every page.
SUMMARY_CAPTION = ("Posterior summary: mean, sd and the 95% interval q2.5 to q97.5, as every interval on these pages "
                   "(summary.csv gives ArviZ's 94% HDI instead)")


def summary_table(calibration) -> pd.DataFrame:
    """summary.csv with its 94% HDI replaced by the 95% equal-tailed
    interval (q2.5, q97.5) that every other table and band of the pages
    shows; a fixed parameter's interval is its value."""
    import arviz as az

    table = calibration.summary
    quantiles = {"q2.5": lambda x: np.quantile(x, 0.025), "q97.5": lambda x: np.quantile(x, 0.975)}
    stats = az.summary(calibration.idata, stat_funcs=quantiles, extend=False, round_to="none")
    interval = stats.reindex(table.parameter)
    value = table.set_index("parameter")["mean"]  # a fixed parameter's
    table = table.drop(columns=["hdi_3%", "hdi_97%"])
    for position, column in ((3, "q2.5"), (4, "q97.5")):
        table.insert(position, column, interval[column].fillna(value).to_numpy())
    return table


def correlations(result) -> pd.DataFrame:
    """Posterior correlations of the shared parameters of a chain (each curve's own are in the per-curve figure)."""
    from silo_uq.uq.priors import split_per_curve

    shared = [j for j, n in enumerate(result.names) if split_per_curve(n) is None]
    names = [result.names[j] for j in shared]
    flat = result.samples[:, :, shared].reshape(-1, len(shared))
    r = np.atleast_2d(np.corrcoef(flat, rowvar=False))  # (k, k), k = 1 too
    frame = pd.DataFrame(r, columns=names)
    frame.insert(0, "parameter", names)
    strong = (np.abs(r) > STRONG_CORRELATION) & ~np.eye(len(names), dtype=bool)
    frame.attrs["strong"] = pd.DataFrame(np.column_stack([np.zeros(len(names), bool), strong]))
    return frame


def build(calibration, drawn, measured_fit=None) -> str:
    """The page, given the figures ``drawn`` (and measured_fit.csv with measured QoIs)."""
    from silo_uq import __version__

    study, result, likelihood = calibration.study, calibration.result, calibration.posterior.likelihood
    table = summary_table(calibration)
    facts = synthetic_banner(study.curves) + [
        f"silo-uq {__version__} calibrate; data: {study.curves.path} ({len(likelihood.curves)} curves, "
        f"{observations_fact(likelihood.curves)}); variant {study.variant}; noise {study.noise} (of the masses; "
        "flow rates and levels are independent readings)",
        priors_fact(study.priors_in_use()),
        f"emcee: {result.samples.shape[1]} walkers, {result.steps} steps (resumed from {result.resumed_from}), "
        f"burn-in {result.burn}, thin {result.thin}, acceptance {result.acceptance:.2f}, "
        f"max tau {np.max(result.tau):.1f} steps; {'converged' if result.converged else 'NOT converged'}; "
        f"{calibration.seconds:.1f} s",
    ] + [f"left out: {cid}: {why}" for cid, why in likelihood.excluded]
    if likelihood.measured is not None:
        facts.insert(2, f"measured QoIs: {likelihood.measured.path}: {len(likelihood.measured)} observed beside the "
                        "curves" + "".join(f"; not used: {why}" for why in likelihood.measured.left_out))
    tables = [] if measured_fit is None else [(MEASURED_CAPTION, measured_fit_table(measured_fit),
                                               "no posterior draw inside the model's domain for this scene")]
    return page(
        "silo-uq posterior fit", facts, [], [(d.caption, d.file) for d in drawn],
        [(SUMMARY_CAPTION, table, "a fixed parameter: not sampled, so no ESS or R-hat")] + tables +
        [(f"Posterior correlations (in bold: |r| > {STRONG_CORRELATION:g}, pairs the data hardly tell apart)",
          correlations(result)),
         ("Priors", priors_table(study.priors_in_use())),
         (SETUP_CAPTION, setup_table([c.scene for c in likelihood.curves]))],
        verdict=[verdict.convergence(table, result.converged, result.steps)]
        + verdict.domain_edge(study.variant, calibration.domain_edge) + verdict.measured(measured_fit)
        + [(False, f"Left out of the fit: {cid}: {why}") for cid, why in likelihood.excluded])


#: The caption of the measured QoIs' table.
MEASURED_CAPTION = ("Measured QoIs (--measured) against the posterior: the measurement and its sd, the model's "
                    "median and 95% interval (q2.5–q97.5), z (the difference over the combined sd) and the "
                    "verdict (in bold: not reproduced)")


def measured_fit_table(fit):
    """measured_fit.csv as the page shows it, the rows the model does not reproduce in bold."""
    windows = [f" ({w:g} s windows)" if isinstance(w, float) and w == w else "" for w in fit.window_s]
    frame = pd.DataFrame({"QoI": fit.qoi + windows, "where": fit.label, "unit": fit.unit.replace("", "–"),
                          "measured": fit.measured, "sd": fit.measured_sd, "q2.5": fit["predicted_q2.5"],
                          "q50": fit.predicted_q50, "q97.5": fit["predicted_q97.5"], "z": fit.z,
                          "verdict": fit.verdict})
    frame.attrs["strong"] = pd.DataFrame({c: frame["verdict"] != "ok" for c in frame.columns})
    return frame
