"""Do the predictions at scenes nobody measured hold the truth?  Leave one
scene out, for each prediction method (``silo-uq predict``).

SYNTHETIC data of three processes, made by the independent references of
``silo_uq.model.reference`` (``solve_ivp`` and closed forms), never by the
model code:

* ``paper``: the paper's equations (a variant contains it);
* ``slow-jet``: no variant contains it: during the mixture phase the
  orifice's discharge coefficient is C_d/(1 + (D/d)/33), after the surge the
  water drains with C_d (``benchmarks.compare_validation``);
* ``resistant-bed``: no variant contains it: the bed's Kozeny constant grows
  with the aperture over the grain, K·(D/d / 25)^0.5 (a resistance of the
  grains near the orifice that the bulk formula misses).

Each dataset: two water curves and the mixture scenes of the paper's grid
inside the domain, recorded every 1 s from the opening with independent
3 g Gaussian noise, or with ``--recording lablike`` as a tared gauge records
them (``data/make_lablike.py``: a flat start before the opening, a tare,
OU noise, a packing fraction per fill, rounding, every k-th reading kept;
calibrated under ``priors/gauge.toml``, each truth at its own fill's φ).
For each held-out mixture scene, ``compare`` runs on the others (every
variant; the surge measurement of the remaining curves) and each method
predicts the held-out scene; its 95% interval is checked against
the process's true t_surge, windowed flow ratio (mean flows 5 s either side
of the break) and instantaneous flow ratio.  A held-out scene extrapolates
when its D/d lies outside the others'.  Writes
``benchmarks/results/prediction_validation.csv`` (every fold) and
``prediction_validation_summary.csv`` (coverage and median width per
process, method, QoI, interpolation or extrapolation; the json gives the
longest ``predict`` of one scene after its compare) and
``prediction_validation.png`` (every held-out interval over its truth,
against D/d); each fold's
comparison is kept in ``prediction_validation_folds/`` (not committed), so a
rerun changes the methods without running the MCMC again::

    python -m benchmarks.prediction_validation [--process paper slow-jet resistant-bed] [--folds N]
        [--recording simple|lablike] [--cached]

(the lab-like recording writes ``prediction_validation_lablike*``; ``--cached`` reports the folds in the
cache only, without computing the missing ones).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.compare_validation import JET_SCALE
from benchmarks.surge_coverage import windowed
from data import make_lablike
from silo_uq import model
from silo_uq.model import reference

RESULTS = Path(__file__).resolve().parent / "results"
#: Each fold's comparison (regenerated on demand, not committed): a rerun of the methods reads them back.
FOLDS = RESULTS / "prediction_validation_folds"
SEED = 20261220
TRUTH = {"Cd": 0.885, "C": 0.58, "k": 1.5, "kozeny": 180.0, "beta": 5.9, "phi": 0.635}
#: resistant-bed: K grows as (D/d / BED_SCALE)^BED_POWER.
BED_SCALE, BED_POWER = 25.0, 0.5
NOISE_G = 3.0
WINDOW = 5.0


def _water_empty(scene, p, h0):
    s1 = np.pi * scene.silo_diameter**2 / 4
    s2 = p["Cd"] * np.pi * scene.aperture**2 / 4
    return 2 * np.sqrt(h0) / (s2 * np.sqrt(2 * scene.g / (s1**2 - s2**2)))


def mixture_truth(process: str, scene, truth=None):
    """(M(t) [kg] since the opening, t_surge [s], t_empty [s], instantaneous flow ratio) of ``process`` at the
    parameters ``truth`` (default :data:`TRUTH`; a lab-like fill brings its own φ)."""
    truth = TRUTH if truth is None else truth
    p, before = dict(truth), dict(truth)
    ratio_dd = scene.aperture / scene.grain
    if process == "slow-jet":
        before["Cd"] = p["Cd"] / (1 + ratio_dd / JET_SCALE)
    elif process == "resistant-bed":  # the bed's resistance acts while there is a bed: the ratio is the paper's
        before["kozeny"] = p["kozeny"] * (ratio_dd / BED_SCALE) ** BED_POWER
    _, b, a, _ = reference._mixture_ode(scene, truth)
    if a <= 0:
        raise ValueError("the liquid reaches the bed before the grains run out")
    t_surge = reference.mixture_t_surge_ivp(scene, before, rtol=1e-10)
    water = model.Scene("water", scene.aperture, fill_liquid=a, silo_diameter=scene.silo_diameter)

    def mass(t):
        t = np.asarray(t, dtype=float)
        early = reference.mixture_curve_ivp(scene, before, np.minimum(t, t_surge), rtol=1e-10)[0]
        late = make_lablike.true_mass(water, truth, np.maximum(t - t_surge, 0.0))
        return np.where(t < t_surge, early, late)

    q_after = reference.torricelli_flow(water, truth, 0.0)
    ratio = reference.mixture_flow_ratio(scene, before) * q_after / reference.torricelli_flow(water, before, 0.0)
    return mass, t_surge, t_surge + _water_empty(water, truth, a), float(ratio)


def _qoi_truths(mass, t_surge, t_empty, ratio) -> dict:
    """The held-out truths a prediction is checked against."""
    return {"t_surge": t_surge, "flow_ratio": ratio,
            "flow_ratio_window": windowed(lambda s: 1e3 * mass(s), t_surge, t_empty, WINDOW)["flow_ratio_window"]}


def _scenes():
    """(curve id, scene) of every curve: two water curves and the paper's grid of mixtures inside every model's domain."""
    out = [(f"water-D{D}", model.Scene("water", D * 1e-3)) for D in (4.3, 6.3)]
    for D in (3.1, 4.3, 5.4, 6.3):
        for d in (100, 250, 480, 690):
            scene = model.Scene("mixture", D * 1e-3, d * 1e-6)
            if reference._mixture_ode(scene, TRUTH)[2] > 0:  # else the liquid meets the bed first: no model's domain
                out.append((f"mixture-D{D}-d{d}", scene))
    return out


def dataset(process: str, seed: int = SEED, recording: str = "simple"):
    """(CSV text, {curve id: scene}, {curve id: {qoi: truth}}) of one process, labelled SYNTHETIC.

    ``recording`` "simple": 1-s readings from the opening with independent ``NOISE_G`` g noise; "lablike": as a
    tared gauge records (data/make_lablike.py: a flat start, a tare, OU noise, a packing fraction per fill,
    rounding, every k-th reading kept), each held-out truth at its own fill's φ."""
    rng = np.random.default_rng(seed)
    rows, scenes, truths, lines = [], {}, {}, []
    for cid, scene in _scenes():
        if recording == "lablike":
            held = {}

            def physics(scene, p, held=held):
                mass, t_surge, t_empty, ratio = mixture_truth(process, scene, TRUTH | p)
                held.update(_qoi_truths(mass, t_surge, t_empty, ratio))
                return mass, t_empty

            recorded, truth = make_lablike.curve(rng, cid, scene, physics if scene.kind == "mixture" else None)
            rows += [",".join(row) for row in recorded]
            phi = "" if truth["phi"] is None else f", phi={truth['phi']:.4f}"
            lines.append(f"# truth {cid}: t0={truth['t0']:.3f} s, tare={truth['tare']:.2f} g{phi}")
        elif scene.kind == "water":
            t = np.arange(0.0, _water_empty(scene, TRUTH, scene.fill_liquid) + 5.0, 1.0)
            m = 1e3 * make_lablike.true_mass(scene, TRUTH, t) + rng.normal(0, NOISE_G, t.size)
            rows += [f"{cid},water,{scene.aperture * 1e3:g},,{ti:g},{mi:.2f}" for ti, mi in zip(t, m)]
        else:
            mass, t_surge, t_empty, ratio = mixture_truth(process, scene)
            held = _qoi_truths(mass, t_surge, t_empty, ratio)
            t = np.arange(0.0, t_empty + 5.0, 1.0)
            m = 1e3 * mass(t) + rng.normal(0, NOISE_G, t.size)
            rows += [f"{cid},mixture,{scene.aperture * 1e3:g},{scene.grain * 1e6:g},{ti:g},{mi:.2f}"
                     for ti, mi in zip(t, m)]
        if scene.kind == "mixture":
            scenes[cid], truths[cid] = scene, held
    how = (f"1-s readings, {NOISE_G:g} g noise" if recording == "simple" else
           "recorded as a tared gauge records (data/make_lablike.py: t0, tare, OU noise, phi per fill)")
    header = [f"# SYNTHETIC DATA (process {process}): not measured. Made by benchmarks/prediction_validation.py "
              f"with the references of silo_uq.model.reference; seed {seed}; {how}", *lines,
              "curve,scene,aperture_mm,grain_um,time_s,mass_g"]
    return "\n".join(header + rows) + "\n", scenes, truths


def folds(scenes: dict, n: int) -> list[str]:
    """The held-out curves: the extremes of D/d (extrapolations) and ``n`` − 2 spread between them."""
    order = sorted(scenes, key=lambda c: scenes[c].aperture / scenes[c].grain)
    inner = order[1:-1]
    pick = [inner[i] for i in np.linspace(0, len(inner) - 1, max(n - 2, 0)).round().astype(int)] if n > 2 else []
    return [order[0], order[-1]] + list(dict.fromkeys(pick))


def comparison_of(case, held, curves, priors, surge, max_steps, min_ess):
    """The comparison of the curves but ``held``, read from its folder under :data:`FOLDS` / ``case`` if an
    earlier run left it there, else run and written there (so the methods can be rerun without the MCMC)."""
    from silo_uq import workflow
    from silo_uq.uq.executor import open_executor
    from silo_uq.uq.study import Study

    folder = FOLDS / case / held
    if (folder / "compare.csv").is_file():  # the surge measurement is this run's (it may be newer than the MCMC)
        return dataclasses.replace(workflow.read_comparison(folder), measured=surge[surge.curve != held])
    kept = [c for c in curves if c.id != held]
    study = Study(type(curves)(curves.path, tuple(kept), curves.comments), priors, workers=2)
    with open_executor(2) as executor:  # as `compare --workers 2`: the refits two at a time
        comparison = workflow.run_comparison(study, "all", workflow.SamplerOptions(max_steps, min_ess),
                                             surge=surge[surge.curve != held], executor=executor, progress=False)
    folder.mkdir(parents=True, exist_ok=True)
    comparison.write(folder)
    (folder / "measured.csv").write_text(surge[surge.curve != held].to_csv(index=False))
    return workflow.read_comparison(folder)


def run(process: str, recording: str, n_folds: int, max_steps: int, min_ess: float, cached: bool = False) -> list[dict]:
    import silo_uq as su
    from silo_uq import priors as bundled
    from silo_uq import workflow
    from silo_uq.uq.prediction import METHODS
    from silo_uq.uq.study import Study

    text, scenes, truths = dataset(process, recording=recording)
    rows = []
    case = process if recording == "simple" else f"{process}-{recording}"
    FOLDS.joinpath(case).mkdir(parents=True, exist_ok=True)
    path = FOLDS / case / "data.csv"
    path.write_text(text)
    curves = su.read_curves(path)
    # a lab-like recording needs the gauge's observation model: OU noise, each curve's t0 and tare, φ per fill
    priors = su.load_priors(bundled.path("gauge.toml") if recording == "lablike" else None)
    started = time.perf_counter()
    measured = FOLDS / case / "measured.csv"
    if measured.is_file():
        surge = pd.read_csv(measured).astype({"curve": str})
    else:
        surge = workflow.run_surge(Study(curves, priors, workers=2), progress=False).measured
        surge.to_csv(measured, index=False)
    print(f"{case}: surge of {len(curves)} curves in {time.perf_counter() - started:.0f} s", flush=True)
    done = sorted(p.name for p in (FOLDS / case).iterdir() if (p / "compare.csv").is_file())
    # every fold computed before is reported too; with ``cached`` only those
    for held in dict.fromkeys(([] if cached else folds(scenes, n_folds)) + done):
        started = time.perf_counter()
        comparison = comparison_of(case, held, curves, priors, surge, max_steps, min_ess)
        others = np.log([scenes[c].aperture / scenes[c].grain for c in scenes if c != held])
        x = np.log(scenes[held].aperture / scenes[held].grain)
        where = "interpolation" if others.min() <= x <= others.max() else "extrapolation"
        preferred, unconverged = str(comparison.table.variant.iloc[0]), _unconverged(comparison)
        steps = max(int(idata.attrs["steps"]) for idata in comparison.posteriors.values())
        for method in METHODS:
            began = time.perf_counter()
            table = workflow.run_prediction(comparison.study, comparison, [scenes[held]], method).table.set_index(
                "qoi")
            seconds = time.perf_counter() - began
            for qoi, truth in truths[held].items():
                lo, mid, hi = table.loc[qoi, ["q2.5", "q50", "q97.5"]]
                rows.append({"process": process, "recording": recording, "held_out": held,
                             "D_over_d": float(np.exp(x)), "where": where, "qoi": qoi, "method": method, "truth": truth, "q2.5": lo, "q50": mid, "q97.5": hi,
                             "inside": bool(lo <= truth <= hi), "relative_width": (hi - lo) / truth,
                             "preferred": preferred, "converged": not unconverged, "steps": steps,
                             "predict_s": seconds})
        print(f"{case}: {held} held out ({where}), {time.perf_counter() - started:.0f} s, preferred "
              f"{preferred}, unconverged {unconverged}", flush=True)
    return rows


def _unconverged(comparison) -> list[str]:
    """The variants whose chain did not converge, from the comparison's posteriors."""
    return [v for v, idata in comparison.posteriors.items() if not int(idata.attrs["converged"])]


def summarize(table: pd.DataFrame) -> pd.DataFrame:
    """Per process, interpolation or extrapolation, and method: the held-out scenes, and for each QoI the coverage
    of the 95% intervals and their median width relative to the truth."""
    keys = ["process", "recording", "where", "method"]
    grouped = table.groupby(keys + ["qoi"], sort=False)
    cells = grouped.agg(coverage=("inside", "mean"), width=("relative_width", "median")).unstack("qoi")
    cells.columns = [f"{qoi} {what}" for what, qoi in cells.columns]
    order = [f"{qoi} {what}" for qoi in ("t_surge", "flow_ratio_window", "flow_ratio") for what in ("coverage", "width")]
    scenes = table.groupby(keys, sort=False).held_out.nunique().rename("scenes")
    return pd.concat([scenes, cells[order]], axis=1).reset_index()


#: The figure's colours and horizontal offsets (a factor on D/d) of the methods.
METHOD_STYLE = {"model": ("tab:blue", 0.93), "stacked": ("tab:orange", 1.0), "discrepancy": ("tab:green", 1.07)}
QOI_LABELS = {"t_surge": "t_surge", "flow_ratio_window": "flow ratio, 5-s windows",
              "flow_ratio": "flow ratio, instantaneous"}


def plot(table: pd.DataFrame, path: Path) -> None:
    """Each held-out scene's 95% interval and median of every method, over the process's truth, against D/d:
    a row per process, a column per QoI; an open marker is an extrapolation in D/d."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    processes = list(dict.fromkeys(table.process))
    fig, axes = plt.subplots(len(processes), len(QOI_LABELS), figsize=(4.2 * len(QOI_LABELS), 2.9 * len(processes)),
                             squeeze=False, sharex=True)
    for row, process in zip(axes, processes):
        for ax, (qoi, label) in zip(row, QOI_LABELS.items()):
            cells = table[(table.process == process) & (table.qoi == qoi)]
            ax.axhline(1.0, color="k", lw=0.8)
            for method, (colour, offset) in METHOD_STYLE.items():
                m = cells[cells.method == method]
                x = m.D_over_d * offset
                ax.vlines(x, m["q2.5"] / m.truth, m["q97.5"] / m.truth, color=colour, lw=2,
                          label=method if ax is axes[0, 0] else None)
                for where, face in (("interpolation", colour), ("extrapolation", "white")):
                    pick = m["where"] == where
                    ax.plot(x[pick], (m.q50 / m.truth)[pick], "o", ms=4, mfc=face, mec=colour)
            ax.set_xscale("log")
            ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xticks([5, 10, 20, 50])
            ax.set_title(f"{process}: {label}", fontsize=9)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("prediction / truth")
    for ax in axes[-1]:
        ax.set_xlabel("D/d of the held-out scene")
    axes[0, 0].legend(fontsize=8, title="95% interval", title_fontsize=8)
    recorded = "recorded as a gauge records, " if set(table.recording) == {"lablike"} else ""
    fig.suptitle(f"Predictions at held-out scenes (SYNTHETIC data, {recorded}open marker: extrapolation in D/d)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--process", nargs="+", default=["paper", "slow-jet", "resistant-bed"])
    parser.add_argument("--folds", type=int, default=5,
                        help="held-out scenes per process (the two extremes first); folds kept from an earlier run "
                             "are reported too")
    parser.add_argument("--recording", choices=("simple", "lablike"), default="simple",
                        help="1-s readings with independent noise, or as a tared gauge records (the gauge priors)")
    parser.add_argument("--cached", action="store_true",
                        help="report the folds already in the cache only (no new MCMC)")
    parser.add_argument("--max-steps", type=int, default=4000)
    parser.add_argument("--min-ess", type=float, default=300)
    args = parser.parse_args(argv)
    started = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = [row for process in args.process
                for row in run(process, args.recording, args.folds, args.max_steps, args.min_ess, args.cached)]
    table = pd.DataFrame(rows)
    RESULTS.mkdir(exist_ok=True)
    name = "prediction_validation" + ("" if args.recording == "simple" else f"_{args.recording}")
    table.to_csv(RESULTS / f"{name}.csv", index=False, float_format="%.5g")
    summary = summarize(table)
    summary.to_csv(RESULTS / f"{name}_summary.csv", index=False, float_format="%.4g")
    plot(table, RESULTS / f"{name}.png")
    (RESULTS / f"{name}.json").write_text(json.dumps(
        {"seconds": round(time.perf_counter() - started, 1), "folds": args.folds, "max_steps": args.max_steps,
         "min_ess": args.min_ess, "processes": args.process, "recording": args.recording,
         "predict_seconds_max": round(float(table.predict_s.max()), 2)}, indent=1) + "\n")
    print(summary.to_string(index=False))


if __name__ == "__main__":
    main()
