"""Write docs/_include/validation.md from the committed benchmark results
(``benchmarks/results/``): each benchmark's current figures and the command
that reproduces it.  Run by docs/conf.py at every build, so a rerun of a
benchmark updates the page and no number on it is typed by hand::

    python docs/make_validation.py
"""
from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
OUT = Path(__file__).resolve().parent / "_include"

#: (title, what it checks, the command, its result files: tables (CSV), figures (PNG), text, summaries (JSON)).
BENCHMARKS = [
    ("Speed against error of the forward model",
     "`model.qoi` on the prior box and on the hard cases against an mpmath reference, and its throughput against "
     "a `scipy.integrate.solve_ivp` loop at rtol 1e-6 on the same parameter sets (targets: relative error 1e-10 "
     "at 1000 times the throughput); `simulate` against M0.",
     "python -m benchmarks.work_precision",
     {"text": ["work_precision.txt", "work_precision_viscous_jet.txt", "work_precision_dilated_bed.txt"],
      "figures": ["work_precision.png", "work_precision_viscous_jet.png", "work_precision_dilated_bed.png"]}),
    ("Recovery per observable",
     "Each kind of observation alone (video levels of two mixture curves, a flow-meter record of a water silo, a dry "
     "table of Beverloo's Q at 4 apertures x 3 grain sizes against one dry M(t) curve), made by the independent "
     "references of `silo_uq.model.reference`, and the masses of two bundled mixture curves with and without their "
     "levels, and measured QoIs (flow ratios and surge times at three scenes without a curve, beside one water "
     "curve): the posterior mean, sd and 95% interval of each parameter against the truth; over 5 datasets of "
     "each kind, how often the 95% intervals hold the truth and their median width.",
     "python -m benchmarks.observables_recovery; python -m benchmarks.observables_recovery --seeds 5",
     {"tables": ["observables_recovery.csv", "observables_coverage.csv"]}),
    ("A long sensor record",
     "A SYNTHETIC 12,000-reading water record (12 Hz for 1,000 s, OU noise) calibrated under OU noise: the "
     "time of the MCMC, of the pointwise log-likelihood, and of writing its files (posterior.nc, the figures, "
     "the page), and the size of posterior.nc.",
     "python -m benchmarks.long_record",
     {"json": ["long_record.json"]}),
    ("Coverage of the observation model (noise)",
     "Recordings of the water curves by a lab-like process (not silo-uq's observation model), calibrated with "
     "independent and with Ornstein–Uhlenbeck noise: how often the 95% intervals hold the truth, and their width.",
     "python -m benchmarks.noise_coverage --replications 40",
     {"tables": ["noise_coverage.csv"]}),
    ("Coverage of the full observation model on lab-like data",
     "Lab-like datasets (a packing fraction per fill, an opening time, a tare and correlated gauge noise, made by "
     "another process than the model's own): coverage of every family of parameters.",
     "python -m benchmarks.lablike_coverage --seeds 3",
     {"json": ["lablike_coverage.json"]}),
    ("The sampler on the lab-like set",
     "Time to convergence and ESS per second of the default sampler on the 35 lab-like curves (79 coordinates), "
     "against emcee's stretch move, and the recovery of the generator's noise; the bundled set in the same run.",
     "python -m benchmarks.lablike_sampler",
     {"json": ["lablike_sampler.json"]}),
    ("Simulation-based calibration, the paper's model",
     "Parameters drawn from the prior, data simulated, the posterior sampled: the ranks of the truths among the "
     "draws are uniform when the inference is calibrated (chi-square p-values).",
     "python -m benchmarks.sbc --model paper",
     {"tables": ["sbc_uniformity.csv"], "figures": ["sbc_ranks.png"], "json": ["sbc.json"]}),
    ("Simulation-based calibration, the full observation model",
     "As above, with six-curve datasets under the full observation model (a packing fraction per fill, opening "
     "times, tares, OU noise). The ranks of a per-curve family (t0, phi, tare) are pooled over the curves, and "
     "also tested one curve at a time (`p_value_by_member`, Bonferroni-corrected over the curves): the curves of "
     "one dataset share its hyperparameters' posterior error, so their pooled ranks are not independent.",
     "python -m benchmarks.sbc --model full  # resumes from the committed sbc_full_replications/\n"
     "python -m benchmarks.sbc --model full --stored  # the figures of the replications stored so far",
     {"tables": ["sbc_full_uniformity.csv"], "figures": ["sbc_full_ranks.png"], "json": ["sbc_full.json"]}),
    ("Coverage of the surge measurement",
     "40 mixture curves of each of three processes (the paper's physics recorded as a lab gauge records it, a "
     "two-regime process with other physics and other noise, and the two-regime curves with the measurement's own "
     "noise): coverage of the 95% intervals of every measured QoI, and their median width.",
     "python -m benchmarks.surge_coverage",
     {"tables": ["surge_coverage.csv"], "json": ["surge_coverage.json"]}),
    ("The comparison of variants on data none of them made",
     "`compare` on curves of a slow-jet process that none of the variants contains, and on the paper's own "
     "physics: the LOO ranking and each curve's adequacy.",
     "python -m benchmarks.compare_validation",
     {"tables": ["compare_validation_slow-jet/compare.csv", "compare_validation_paper/compare.csv"],
      "figures": ["compare_validation_slow-jet/compare.png", "compare_validation_paper/compare.png"]}),
    ("Predictions at held-out scenes",
     "Leave one scene out on SYNTHETIC data of three processes (the paper's physics, which a variant contains; a "
     "slow jet and a resistant bed, which none does), made by the independent references: `compare` on the other "
     "scenes, then each method of `predict` at the held-out one. How often the 95% intervals of t_surge and of "
     "both flow ratios hold the process's truth, and their median width relative to the truth, for interpolation "
     "and extrapolation in D/d apart.",
     "python -m benchmarks.prediction_validation --folds 5 --process slow-jet resistant-bed; "
     "python -m benchmarks.prediction_validation --folds 3  # reports every fold computed",
     {"tables": ["prediction_validation_summary.csv"], "figures": ["prediction_validation.png"],
      "json": ["prediction_validation.json"]}),
    ("Predictions at held-out scenes, recorded as a gauge records",
     "As above, with the two processes no variant contains recorded as a tared gauge records them "
     "(`data/make_lablike.py`: a flat start before the opening, a tare, OU noise, a packing fraction per fill, "
     "rounding) and calibrated under `priors/gauge.toml`; each truth is at its own fill's packing fraction, which "
     "a prediction for a new fill does not know. The folds are costly (about an hour each on 2 cores); the "
     "command resumes from the fold cache, and `--cached` reports the folds computed so far.",
     "python -m benchmarks.prediction_validation --recording lablike --process slow-jet resistant-bed --folds 3; "
     "python -m benchmarks.prediction_validation --recording lablike --process slow-jet --folds 4; "
     "python -m benchmarks.prediction_validation --recording lablike --process slow-jet resistant-bed --cached",
     {"tables": ["prediction_validation_lablike_summary.csv"], "figures": ["prediction_validation_lablike.png"],
      "json": ["prediction_validation_lablike.json"]}),
    ("What the cross-validation of a comparison costs",
     "Every variant calibrated once on the bundled SYNTHETIC data, then the K-fold refits by scene behind "
     "compare.csv's elpd on `processes` and on `dask-local:2` and `:4` (2 workers each otherwise): wall time, its "
     "ratio to the comparison's own, and whether every scheduler gives the same numbers. The refit estimate's "
     "agreement with brute-force leave-one-out is a test (`tests/test_crossval.py`).",
     "python -m benchmarks.crossval_cost",
     {"json": ["crossval_cost.json"]}),
    ("`compare` with its defaults",
     "`compare --variants all` with the default settings (20,000 steps at most, ESS 1000, 5 folds, 2 workers) on "
     "five lab-like curves and on all 35 (SYNTHETIC) with the bundled priors: each variant's chain (seconds, "
     "steps, converged) and the cross-validation's refits (targets: 5 min in all on five curves, 8 min on 35).",
     "python -m benchmarks.compare_defaults --sets five all",
     {"json": ["compare_defaults.json"]}),
    ("ESS per second against a plain emcee run",
     "The calibration of the bundled data against emcee's default stretch move on the same posterior.",
     "python -m benchmarks.mcmc_ess",
     {"json": ["mcmc_ess.json"]}),
    ("What dask costs on one machine",
     "The same tasks on `processes` and on `dask-local:2`: wall time and the idle cluster's CPU.",
     "python -m benchmarks.scheduler_overhead",
     {"json": ["scheduler_overhead.json"]}),
]


#: How many figures of a summary the page shows, where not 40: the sampler's gives each seed's run.
SUMMARY_ROWS = {"lablike_sampler.json": 100}


def _table(path: Path, limit: int = 30) -> str:
    with path.open(encoding="utf-8") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:limit + 1]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in body]
    if len(rows) - 1 > limit:
        lines.append(f"\n({len(rows) - 1 - limit} more rows in `{path.relative_to(ROOT)}`)")
    return "\n".join(lines)


def _cell(text: str) -> str:
    try:
        value = float(text)
    except ValueError:
        return text.replace("|", "\\|")
    return f"{value:.4g}"


def _scalars(data, prefix="") -> list[tuple[str, str]]:
    """The numbers and words of a summary, flattened (lists of numbers shown whole, a list of runs as a list per
    number they give, longer structures skipped)."""
    out = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            if key != "machine":
                out += _scalars(value, f"{name}.")
        elif isinstance(value, (int, float)):
            out.append((name, f"{value:.4g}" if isinstance(value, float) else f"{value:,}"))
        elif isinstance(value, str) and len(value) < 80:
            out.append((name, value))
        elif isinstance(value, list) and len(value) <= 20 and all(isinstance(v, (int, float)) for v in value):
            out.append((name, ", ".join(f"{v:g}" for v in value) or "none"))
        elif isinstance(value, list) and 0 < len(value) <= 20 and all(isinstance(v, dict) for v in value):
            # runs of one kind (a row per seed, say): each number they all give, as one list
            for field in value[0]:
                column = [run.get(field) for run in value]
                if all(isinstance(v, (int, float)) for v in column):
                    out.append((f"{name}.{field}", ", ".join(f"{v:.4g}" for v in column)))
    return out


def _summary(path: Path, limit: int = 40) -> str:
    data = json.loads(path.read_text(encoding="utf-8"))
    pairs = _scalars(data)[:limit]
    return "\n".join(["| figure | value |", "|---|---|"] + [f"| `{k}` | {v} |" for k, v in pairs])


def build() -> Path:
    """Write the page (and copy its figures beside it); its path."""
    OUT.mkdir(exist_ok=True)
    parts = ["<!-- generated by docs/make_validation.py from benchmarks/results; do not edit -->\n"]
    for title, what, command, files in BENCHMARKS:
        parts.append(f"## {title}\n\n{what}\n\n```bash\n{command}\n```\n")
        for name in files.get("tables", []):
            if (RESULTS / name).is_file():
                parts.append(f"`{name}`:\n\n{_table(RESULTS / name)}\n")
        for name in files.get("json", []):
            if (RESULTS / name).is_file():
                parts.append(f"`{name}`:\n\n{_summary(RESULTS / name, SUMMARY_ROWS.get(name, 40))}\n")
        for name in files.get("text", []):
            if (RESULTS / name).is_file():
                parts.append(f"`{name}`:\n\n```text\n{(RESULTS / name).read_text(encoding='utf-8').rstrip()}\n```\n")
        for name in files.get("figures", []):
            if (RESULTS / name).is_file():
                copy = OUT / name.replace("/", "_")
                shutil.copyfile(RESULTS / name, copy)
                parts.append(f"![{name}](_include/{copy.name})\n")
        missing = [n for kind in files.values() for n in kind if not (RESULTS / n).is_file()]
        if missing:
            parts.append(f"Not yet run here: {', '.join(f'`{n}`' for n in missing)}.\n")
    target = OUT / "validation.md"
    text = "\n".join(parts)
    if not target.is_file() or target.read_text(encoding="utf-8") != text:
        target.write_text(text, encoding="utf-8")
    return target


if __name__ == "__main__":
    print(build())
