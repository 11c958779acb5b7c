"""``silo-uq compare``: which variant of the mixture physics the data prefer,
and, curve by curve, where each fails (SPEC §8.5)."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..common import UsageError, add_study_arguments, load_study, opened_executor, progress_bar, write_csv
from ..files import Staging, atomic_path, write_text
from .calibrate import add_sampler_arguments, calibration_stage, sampler_options, synthetic_banner

#: Posterior draws per variant for the predictions and the coverage.
DRAWS = 400
#: At most this many draws of each variant calibrated here in its PSIS-LOO and posterior_<variant>.nc (a longer
#: chain is thinned further; a study's own variant keeps its posterior.nc whole, its log-likelihood already
#: paid): on the lab-like set (paper physics, 18,356 draws) every draw's pointwise log-likelihood took 181 s and
#: 245 MB, 3,692 of them 21 s and 60 MB, with elpd_loo 0.2 apart at an se of 47.5 (README, compare).
LOO_DRAWS = 4000
#: Columns of measured.csv that compare reads (SPEC §8.4).
MEASURED_COLUMNS = ("curve", "qoi", "q2.5", "q50", "q97.5")


def add(sub):
    """Register the command."""
    p = sub.add_parser("compare", help="which variant of the mixture physics the data prefer, and where each fails",
                       description="Calibrate each variant on the curves, rank them by PSIS-LOO (OUT/compare.csv), "
                                   "and judge each curve's measured surge time and flow ratio against each "
                                   "variant's prediction (OUT/adequacy.csv, OUT/compare.html). The measurements "
                                   "are those of `silo-uq surge` (run here unless --measured gives them).")
    add_study_arguments(p, scenes=False, variant=False)
    p.add_argument("--variants", default="all", help="comma-separated variants of the mixture physics, or all "
                                                     "(default: all registered)")
    p.add_argument("--measured", type=Path, help="measured.csv of `silo-uq surge` on the same data (default: "
                                                 "measure the curves here)")
    add_sampler_arguments(p)
    p.set_defaults(run=_run_compare)


def parse_variants(text: str) -> tuple[str, ...]:
    from silo_uq import model

    known = model.registry.variants("mixture")
    names = known if text.strip() == "all" else tuple(dict.fromkeys(v.strip() for v in text.split(",") if v.strip()))
    unknown = [v for v in names if v not in known]
    if unknown:
        raise UsageError(f"--variants: unknown variant {unknown[0]!r} of the mixture physics; known: "
                         f"{', '.join(known)} (or all)")
    if len(names) < 2:
        raise UsageError(f"--variants: a comparison needs at least two variants, got {', '.join(names) or 'none'}")
    return names


def read_measured(path: Path, curves):
    """measured.csv of ``silo-uq surge`` (SPEC §8.4), checked against the curves."""
    import pandas as pd

    try:
        frame = pd.read_csv(path, comment="#")
    except (OSError, ValueError) as exc:
        raise UsageError(f"--measured {path}: cannot read ({exc})") from None
    missing = [c for c in MEASURED_COLUMNS if c not in frame.columns]
    if missing:
        raise UsageError(f"--measured {path}: not a measured.csv of `silo-uq surge` (no column {missing[0]})")
    frame["curve"] = frame["curve"].astype(str)
    absent = [c.id for c in curves if c.scene.kind == "mixture" and c.id not in set(frame.curve)]
    if absent:
        raise UsageError(f"--measured {path}: no measurement of curve {absent[0]}; run `silo-uq surge` on this --data")
    return frame


def check_comparable(study, variants) -> None:
    """A comparison needs mixture curves and every variant's priors (checked before anything runs)."""
    if not any(c.scene.kind == "mixture" for c in study.curves):
        raise UsageError(f"{study.curves.path}: no mixture curve; the variants differ only in the mixture physics")
    for variant in variants:
        study.replace(variant=variant).check_priors()


def _run_compare(args) -> None:
    variants = parse_variants(args.variants)
    options = sampler_options(args)
    study = load_study(args)
    check_comparable(study, variants)
    measured = read_measured(args.measured, study.curves) if args.measured else None
    with opened_executor(args) as executor:
        staging = Staging(args.out, "compare")
        started = time.perf_counter()
        result = compare_stage(study, variants, options, staging, executor, measured)
        write_compare(study, staging, result, time.perf_counter() - started)
    staging.publish()
    best = result["table"].variant.iloc[0]
    misfits = result["adequacy"].groupby("variant").verdict.apply(lambda v: int((v == "misfit").sum()))
    print(f"compare: LOO prefers {best}; misfit curves: "
          + ", ".join(f"{v} {misfits.get(v, 0)}" for v in variants) + f"; open {args.out / 'compare.html'}")


def compare_stage(study, variants, options, staging, executor, measured=None, calibrated=None) -> dict:
    """Measure the surges (unless given), calibrate each variant, and build
    compare.csv, adequacy.csv and runs.csv (each variant's MCMC: steps,
    converged, seconds); every file goes into ``staging``.
    ``calibrated`` (a study's comparison): the study's own calibration, as
    ``calibration_stage`` returned it, used for its variant instead of a new
    one (its posterior is the study's posterior.nc)."""
    import pandas as pd

    from silo_uq.uq import compare, surge
    from silo_uq.uq.propagation import draws_from, predictive_coverage

    if measured is None:
        step, close = progress_bar(len(study.curves), "compare: surge", "curve")
        measured, _ = surge.measure_all(study.curves, study.priors, study.seed, executor=executor, progress=step)
        close()
        write_csv(staging.path("measured.csv"), measured)
    posteriors, rows, runs = {}, [], {}
    for variant in variants:
        print(f"compare: calibrating {variant}")
        if calibrated is not None and variant == study.variant:
            run, posterior, idata, seconds = calibrated
        else:
            run, posterior, idata, seconds = calibration_stage(study.replace(variant=variant), options, staging,
                                                               executor=executor, chain=f"chain_{variant}.h5",
                                                               max_draws=LOO_DRAWS)
            with atomic_path(staging.path(f"posterior_{variant}.nc")) as tmp:
                idata.to_netcdf(str(tmp))
        curves = posterior.likelihood.curves
        params = draws_from(idata, "posterior", DRAWS, seed=study.seed)
        noise = {n: params[n] for n in params if n.startswith("sigma_")}
        coverage = predictive_coverage(curves, params, noise, study.seed)
        rows.append(compare.adequacy(variant, curves, measured, params, coverage, compare.pareto_k_by_curve(idata)))
        posteriors[variant] = idata
        runs[variant] = {"steps": run.steps, "converged": run.converged, "seconds": seconds}
    table = compare.loo_table(posteriors)
    adequacy = pd.concat(rows, ignore_index=True)
    write_csv(staging.path("compare.csv"), table)
    write_csv(staging.path("adequacy.csv"), adequacy)
    write_csv(staging.path("runs.csv"), pd.DataFrame([{"variant": v, **r} for v, r in runs.items()]))
    return {"table": table, "adequacy": adequacy, "measured": measured, "runs": runs}


def verdict_lines(table, adequacy, runs, first=None) -> list[tuple[bool, str]]:
    """(ok, text): which variant LOO prefers and by how much, the Pareto-k
    warnings, and for each variant (``first`` first) the curves whose
    surge it misses."""
    from silo_uq.reports.page import number

    best, second = table.iloc[0], table.iloc[1]
    gap = second.elpd_diff
    clear = gap > 2 * second.dse
    lines = [(True, f"The data prefer {best.variant}: its PSIS-LOO elpd is {number(gap)} above {second.variant}'s "
                    f"(se of the difference {number(second.dse)}" + ("" if clear else "; not a clear preference")
                    + ").")]
    for row in table.itertuples():
        if str(row.warning).lower() == "true":
            lines.append((False, f"PSIS-LOO of {row.variant} is unreliable: "
                                 + _high_pareto_k(adequacy[adequacy.variant == row.variant]) + "."))
    for variant, runs_of in runs.items():
        if not runs_of["converged"]:
            lines.append((False, f"The MCMC of {variant} did NOT converge in {runs_of['steps']:,} steps: its LOO and "
                                 "predictions are unreliable."))
    order = sorted(dict.fromkeys(adequacy.variant), key=lambda v: v != first)
    for variant, rows in ((v, adequacy[adequacy.variant == v]) for v in order):
        bad = rows[rows.verdict == "misfit"]
        if len(bad):
            lines.append((False, f"{variant} does not reproduce {len(bad)} of {len(rows)} curves: "
                                 + ", ".join(bad.curve) + "."))
        else:
            lines.append((True, f"{variant} reproduces the measured surge time and flow ratio of every curve."))
    return lines


def _high_pareto_k(rows) -> str:
    """Which curves of one variant's adequacy rows hold points whose Pareto
    k exceeds 0.7, and the largest."""
    high = rows[rows.pareto_k_max > 0.7].sort_values("pareto_k_max", ascending=False)
    if not len(high):  # ArviZ's threshold is below 0.7 for fewer than ~2,200 draws
        return "some points have Pareto k above ArviZ's threshold for this many draws"
    top = high.iloc[0]
    return (f"points of {len(high)} of {len(rows)} curves have Pareto k > 0.7 (the largest {top.pareto_k_max:.2f}, "
            f"{top.curve}); leaving one of them out moves the posterior more than the draws can weigh")


def write_compare(study, staging, result, seconds) -> None:
    """compare.png and compare.html into the staging folder."""
    from silo_uq.common import figure_saver
    from silo_uq.reports.compare import ratio_figure
    from silo_uq.reports.page import page
    from silo_uq.uq import compare

    table, adequacy = result["table"], result["adequacy"]
    images = [("Measured flow ratio against D/d, with each variant's prediction (the paper's Fig. 4a)",
               ratio_figure(adequacy, result["measured"], figure_saver(staging.dir), synthetic=study.curves.synthetic))]
    facts = synthetic_banner(study.curves) + [
        f"silo-uq {__version__} compare; data: {study.curves.path} ({len(study.curves)} curves); variants "
        f"{', '.join(result['runs'])}; noise {study.noise}; {seconds:.0f} s",
        "; ".join(f"{v}: {r['steps']:,} steps, {'converged' if r['converged'] else 'NOT converged'}, "
                  f"{r['seconds']:.0f} s" for v, r in result["runs"].items()),
        f"verdict per curve: misfit when |z| > {compare.Z_MISFIT:g} for t_surge or the flow ratio (z: difference of "
        f"the medians over the combined spread of both 95% intervals), or when fewer than "
        f"{compare.MISFIT_COVERAGE:.0%} of its points lie inside their 95% posterior-predictive band; the flow "
        "ratios are the mean flow rates 5 s either side of the break, measured and predicted alike",
    ]
    shown = adequacy[compare.ADEQUACY_COLUMNS]
    write_text(staging.path("compare.html"), page(
        "silo-uq: which physics the data prefer", facts, [], [i for i in images if i[1]],
        [("PSIS-LOO (arviz.compare): higher elpd_loo predicts new points better", table),
         ("Adequacy: each curve's measured surge against each variant's prediction", shown,
          "not defined for this curve (no surge in a dry or water curve, or no measurement)")],
        verdict=verdict_lines(table, adequacy, result["runs"])))
