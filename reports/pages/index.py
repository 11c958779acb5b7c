"""index.html: the page a person reads first, from a :class:`~silo_uq.workflow.StudyResult`."""
from __future__ import annotations

from pathlib import Path

from .. import verdict as verdicts
from ..page import (SETUP_CAPTION, number, observations_fact, page, priors_fact, priors_table, setup_table,
                    synthetic_banner)
from .calibration import SUMMARY_CAPTION, summary_table

#: The QoIs whose widening by a new fill's packing fraction the findings name.
WIDENED_QOIS = ("t_surge", "flow_ratio", "t_empty")


def links(folder: Path) -> list:
    """(label, file, note) of the pages and every table of a study's folder, for the top of index.html."""
    pages = [("sensitivity.html", "Sobol indices"), ("calibration.html", "posterior fit"),
             ("compare.html", "model variants compared"), ("prediction.html", "predictions by the validated method")]
    found = [(name, name, what) if (folder / name).is_file() else
             (name, None, "not written: run the study with --variants to compare variants of the physics")
             for name, what in pages]
    return found + [(path.name, path.name, "") for path in sorted(folder.glob("*.csv"))] + [
        ("posterior.nc", "posterior.nc", "ArviZ")]


def build(result, drawn: dict, folder: Path) -> str:
    """The page, given each stage's figures ``drawn`` (stage → list of
    :class:`~silo_uq.reports.figures.Drawn`) in ``folder``: each stage's
    headline figures, in the order of the stages."""
    from importlib.metadata import version

    study, calibration, propagation = result.study, result.calibration, result.propagation
    run, curves = calibration.result, study.curves
    table = summary_table(calibration)
    qoi = propagation.qoi
    headline = qoi[(qoi.kind == "mixture") & qoi.qoi.isin(["t_surge", "flow_ratio"])]
    headline_caption = f"Posterior t_surge [s] and flow_ratio across the scenes ({propagation.study.variant})"
    if result.prediction is not None:  # the method the validation supports, not one variant's posterior
        predicted = result.prediction.table
        headline = predicted[predicted.kind == "mixture"]
        headline_caption = (f"t_surge [s] and the flow ratios across the scenes by the {result.prediction.method} "
                            "method (prediction.csv)")
    coverage = propagation.coverage
    mean_coverage = coverage.groupby(["kind", "observable"], sort=False)[
        [c for c in coverage if c.startswith("inside")]].mean()
    which_scenes = "as asked" if study.scenes else "the data's own"
    facts = synthetic_banner(curves)
    facts += [f"data: {curves.path}: {len(curves)} curves; {observations_fact(curves)}"]
    facts += [f"data header: {line.lstrip('# ')}" for line in curves.comments[:6]]
    if study.measured is not None:
        facts.append(f"measured QoIs: {study.measured.path}: {len(study.measured)} observed beside the curves")
    reported = propagation.study.variant
    facts += [f"{priors_fact(study.priors_in_use())}; model variant: {study.variant}"
              + (f" (QoIs, bands and claims from {reported}, which the comparison prefers)" if reported != study.variant
                 else "") + f"; noise model: {study.noise}",
              f"scenes reported: {len(study.report_scenes)} ({which_scenes}); their set-up is in the table at the end",
              "versions: " + ", ".join(f"{name} {version(name)}" for name in
                                       ("silo-uq", "numpy", "scipy", "SALib", "emcee", "arviz", "pandas")),
              f"seed {study.seed} for every stage; MCMC {run.steps} steps x {run.samples.shape[1]} walkers "
              f"(resumed from step {run.resumed_from}), {'converged' if run.converged else 'NOT converged'}",
              "computing time of each stage (drawing the figures and writing the files come after and are not "
              "counted, so the command's wall time is longer): " + ", ".join(f"{k} {v:.1f} s"
                                                                             for k, v in result.times.items())]
    claims = propagation.claims
    comparison = result.comparison
    edge = verdicts.domain_edge(study.variant, calibration.domain_edge) if comparison is None else []  # else below
    verdict = ([verdicts.convergence(table, run.converged, run.steps)] + edge + verdicts.fit(coverage)
               + verdicts.measured(calibration.measured_fit) + verdicts.claims(claims))
    if comparison is not None:  # which physics the data prefer, and where the study's own variant misses, first
        from .prediction import verdict as prediction_lines

        whose = (f"{reported}'s posterior: the comparison rejects the study's own variant, {study.variant}"
                 if reported != study.variant else f"the study's own variant's posterior ({study.variant}), which "
                                                    "the comparison does not reject")
        own = (None, f"The bands, grid figures and claims below are {whose}; the QoI table gives the report scenes "
                     f"by the {result.prediction.method} method (prediction.csv, prediction.html), the one the "
                     "validation supports.")
        verdict = (verdicts.comparison(comparison.table, comparison.adequacy, comparison.runs, first=study.variant,
                                       by_curve=comparison.crossval.by_curve)
                   + prediction_lines(result.prediction) + [own] + verdict)
        verdict = list(dict.fromkeys(verdict))  # a posterior against the domain's edge is named by both
    findings = result.sensitivity.sentences + [
        f"{row.claim}: probability {number(row.prior_probability)} under the prior, "
        f"{number(row.posterior_probability)} under the posterior" for row in claims.itertuples()
        if row.posterior_probability is not None and row.posterior_probability == row.posterior_probability]
    fills = propagation.fills
    if not fills.empty:
        for name, rows in fills.groupby("qoi", sort=False):
            if name in WIDENED_QOIS:
                findings.append(f"A new fill's packing fraction widens the 95% interval of {name} of the calibrated "
                                f"scenes {number(rows.widening.median())}-fold (median; {number(rows.widening.min())} "
                                f"to {number(rows.widening.max())}) over the fill's own (qoi_fills.csv)")
    images = [(d.caption, d.file) for figures in drawn.values() for d in figures if d.headline]
    return page(
        "silo-uq study: surge timing and flow-rate ratio of a silo discharging grains and water", facts, findings,
        images, [("The paper's claims: probability under prior and posterior", claims,
                  "not evaluated (the row says why)" if claims.posterior_probability.isna().any()
                  else "the claim is a probability only; (iii-b) also gives the posterior median of the ratio"),
                 (SUMMARY_CAPTION, table, "a fixed parameter: not sampled, so no ESS or R-hat"),
                 (headline_caption, headline,
                  "no posterior draw lies inside the model's domain for this scene (e.g. the liquid reaches the "
                  "grain bed before the grains run out)"),
                 ("Posterior-predictive coverage (share of data points inside each band), mean per kind and observable",
                  mean_coverage.reset_index()),
                 *([("QoIs of each calibrated fill: 95% interval at its own φ and at a new fill's", fills)]
                   if not fills.empty else []),
                 ("Priors", priors_table(study.priors_in_use())),
                 (SETUP_CAPTION, setup_table(study.report_scenes))],
        verdict=verdict, links=links(folder))
