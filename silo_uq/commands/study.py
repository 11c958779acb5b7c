"""``silo-uq study``: sobol, calibrate and propagate, summarized in OUT/index.html."""
from __future__ import annotations

from pathlib import Path

from ..common import add_study_arguments, load_study, opened_executor, power_of_two
from ..files import Staging, write_text
from .calibrate import (add_sampler_arguments, calibration_stage, prepare_posterior, sampler_options,
                        synthetic_banner, write_calibration)
from .compare import check_comparable, compare_stage, parse_variants, write_compare
from .compare import verdict_lines as compare_verdict
from .propagate import PropagationOptions, check_evaluable, propagation_stage, write_propagation
from .sobol import SobolOptions, sobol_stage, tasks_of

#: The commands whose files a study replaces when it publishes.
_REPLACES = ("sobol", "calibrate", "propagate", "compare", "surge")


def add(sub):
    """Register the command."""
    p = sub.add_parser("study", help="sobol + calibrate + propagate, and OUT/index.html: the page to read first",
                       description="The whole study: Sobol sensitivity, MCMC calibration (resumed if interrupted) and "
                                   "posterior propagation, summarized in OUT/index.html. Every input is checked "
                                   "before anything is written, and OUT keeps the previous study whole until this "
                                   "one is complete.")
    add_study_arguments(p)
    add_sampler_arguments(p)
    p.add_argument("--sobol-n-max", type=power_of_two, default=2**16, help="cap on the Sobol N (default 65536)")
    p.add_argument("--draws", type=int, default=1000, help="posterior and prior draws propagated (default 1000)")
    p.add_argument("--variants", help="also compare these variants of the mixture physics (comma-separated, or all; "
                                      "SPEC section 8.5): compare.csv, adequacy.csv, measured.csv, compare.html, and "
                                      "index.html opens with the verdict")
    p.set_defaults(run=_run_study)


def _run_study(args) -> None:
    import time
    from importlib.metadata import version

    from silo_uq.reports import verdict as verdict_lines
    from silo_uq.reports.page import SETUP_CAPTION, number, page, priors_fact, priors_table, setup_table
    from silo_uq.uq import posterior as post_io

    # Every input is validated before the first write.
    study = load_study(args)
    sobol_options = SobolOptions(n=min(1024, args.sobol_n_max), n_max=args.sobol_n_max)
    tasks = tasks_of(study, sobol_options, every_qoi=bool(args.scenes))
    sampler = sampler_options(args)
    posterior = prepare_posterior(study)
    propagation = PropagationOptions(draws=args.draws)
    variants = parse_variants(args.variants) if args.variants else ()
    if variants:
        check_comparable(study, variants)

    times = {}
    started = time.perf_counter()
    with opened_executor(args) as executor:
        staging = Staging(args.out, "study", replaces=_REPLACES)
        sensitivity = sobol_stage(study, sobol_options, tasks, staging, executor)
        times["sensitivity (sobol)"] = time.perf_counter() - started
        mark = time.perf_counter()
        result, posterior, idata, seconds = calibration_stage(study, sampler, staging, posterior, executor)
        calibration_images = write_calibration(study, staging, result, posterior, idata, seconds, executor)
        times["calibration (MCMC + report)"] = time.perf_counter() - mark
        mark = time.perf_counter()
        check_evaluable(study, idata)
        summary = propagation_stage(study, idata, propagation)
        write_propagation(staging, summary, study.workers, executor)
        times["propagation (QoIs, bands, claims)"] = time.perf_counter() - mark
        if variants:
            mark = time.perf_counter()
            comparison = compare_stage(study, variants, sampler, staging, executor,
                                       calibrated=(result, posterior, idata, seconds))
            write_compare(study, staging, comparison, time.perf_counter() - mark)
            times["comparison of the variants (surge, MCMC of each, LOO)"] = time.perf_counter() - mark
    times["total"] = time.perf_counter() - started

    curves = study.curves
    table = post_io.summary(idata)
    qoi = summary["qoi"]
    headline = qoi[(qoi.kind == "mixture") & qoi.qoi.isin(["t_surge", "flow_ratio"])]
    coverage = summary["coverage"]
    mean_coverage = coverage.groupby("kind")[[c for c in coverage if c.startswith("inside")]].mean()
    facts = synthetic_banner(curves)
    which_scenes = "as asked" if study.scenes else "the data's own"
    facts += [f"data: {curves.path}: {len(curves)} curves, {sum(len(c) for c in curves)} points"]
    facts += [f"data header: {line.lstrip('# ')}" for line in curves.comments[:6]]
    facts += [f"{priors_fact(study.priors_in_use())}; model variant: {study.variant}; noise model: {study.noise}",
              f"scenes reported: {len(summary['scenes'])} ({which_scenes}); "
              "their set-up is in the table at the end",
              "versions: " + ", ".join(f"{name} {version(name)}" for name in
                                       ("silo-uq", "numpy", "scipy", "SALib", "emcee", "arviz", "pandas")),
              f"seed {study.seed} for every stage; MCMC {result.steps} steps x {result.samples.shape[1]} walkers "
              f"(resumed from step {result.resumed_from}), {'converged' if result.converged else 'NOT converged'}",
              "stage times: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items())]
    claims = summary["claims"]
    verdict = ([verdict_lines.convergence(table, result.converged, result.steps)] + verdict_lines.fit(coverage)
               + verdict_lines.claims(claims))
    if variants:  # which physics the data prefer, and where the study's own variant misses the surge, first
        verdict = compare_verdict(comparison["table"], comparison["adequacy"], comparison["runs"],
                                  first=study.variant) + verdict
    findings = sensitivity["sentences"] + [
        f"{row.claim}: probability {number(row.prior_probability)} under the prior, "
        f"{number(row.posterior_probability)} under the posterior" for row in claims.itertuples()
        if row.posterior_probability is not None and row.posterior_probability == row.posterior_probability]
    fills = summary["fills"]
    if not fills.empty:
        for name, rows in fills.groupby("qoi", sort=False):
            if name in ("t_surge", "flow_ratio", "t_empty"):
                findings.append(f"A new fill's packing fraction widens the 95% interval of {name} of the calibrated "
                                f"scenes {number(rows.widening.median())}-fold (median; {number(rows.widening.min())} "
                                f"to {number(rows.widening.max())}) over the fill's own (qoi_fills.csv)")
    images = (summary["images"][:2] + [img for img in sensitivity["images"] if "heatmap_mixture" in img[1]]
              + [img for img in calibration_images if "fit_mixture" in img[1] or "corner" in img[1]]
              + summary["images"][2:])
    write_text(staging.path("index.html"), page(
        "silo-uq study: surge timing and flow-rate ratio of a silo discharging grains and water", facts, findings,
        images, [("The paper's claims: probability under prior and posterior", claims,
                  "not evaluated (the row says why)"),
                 ("Posterior summary (94% HDI)", table, "a fixed parameter: not sampled, so no ESS or R-hat"),
                 ("Posterior t_surge [s] and flow_ratio across the scenes", headline,
                  "no posterior draw lies inside the model's domain for this scene (e.g. the liquid reaches the "
                  "grain bed before the grains run out)"),
                 ("Posterior-predictive coverage (share of data points inside each band), mean per kind",
                  mean_coverage.reset_index()),
                 *([("QoIs of each calibrated fill: 95% interval at its own φ and at a new fill's", fills)]
                   if not fills.empty else []),
                 ("Priors", priors_table(study.priors_in_use())),
                 (SETUP_CAPTION, setup_table(summary["scenes"]))],
        verdict=verdict, links=study_links(staging.dir)))
    staging.publish()
    print(f"study: {times['total']:.1f} s ({', '.join(f'{k} {v:.1f} s' for k, v in times.items() if k != 'total')});"
          f" open {Path(args.out) / 'index.html'}")


def study_links(folder: Path) -> list:
    """(label, file, note) of the pages and every table of a study's folder, for the top of index.html."""
    pages = [("sensitivity.html", "Sobol indices"), ("calibration.html", "posterior fit"),
             ("compare.html", "model variants compared")]
    links = [(name, name, what) if (folder / name).is_file() else
             (name, None, "not written: run the study with --variants to compare variants of the physics (SPEC §8.5)")
             for name, what in pages]
    return links + [(path.name, path.name, "") for path in sorted(folder.glob("*.csv"))] + [
        ("posterior.nc", "posterior.nc", "ArviZ")]
