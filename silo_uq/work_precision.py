"""Speed against error of the forward model (docs/validation.md).

For a normal scene and each hard case of the physics (docs/physics.md), measures in one run the
relative error against the mpmath reference and the time per parameter set of

* ``model.qoi`` at several quadrature resolutions (Gauss–Legendre nodes), and
* ``scipy.integrate.solve_ivp`` (RK45, DOP853, LSODA, Radau) at rtol 1e-3 … 1e-12,
  integrating dh_s/dt = −v_s(h_s) to the event h_s = 0, one set at a time;

plus the error and time of ``model.simulate`` at 200 times per curve against
``solve_ivp`` (DOP853, rtol 1e-12).  Times are the fastest of several repeats
after a warm-up (7 for silo-uq, 3 for solve_ivp; ``silo_uq.timing``),
with the median beside them.  Writes ``work_precision.csv``, a log–log
work-precision figure ``work_precision.png`` and ``work_precision.txt``
(the machine, its BLAS kernel, and per case the error and the throughput
ratios from the fastest and from the median repeats).

    python -m benchmarks.work_precision [--out benchmarks/results] [--sets 10] [--variant NAME]

With ``--variant`` the mixture cases use that variant of the physics
(docs/guide/variants.md), its extra parameters drawn from their priors (``priors/paper.toml``),
and the files are named ``work_precision_<variant>.*``.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from silo_uq import model
from silo_uq.model.reference import mixture_curve_ivp, mixture_t_surge_ivp, qoi_mp
from silo_uq.uq.priors import load_priors

from .timing import machine, machine_line, time_calls

NODES = (2, 3, 4, 6, 8, 12, 16, 24, 32, 48)
RTOLS = tuple(10.0 ** -k for k in range(3, 13))
METHODS = ("RK45", "DOP853", "LSODA", "Radau")
TARGET_ERROR = 1e-10


def _thin_column_beta(scene, a):
    return (scene.fill_liquid - scene.fill_grains - a) / scene.fill_grains * scene.aperture / scene.grain


def cases(rng, n_sets, variant="paper"):
    """(name, scene, params) for the normal scene and each hard case."""
    box = {"phi": rng.uniform(0.55, 0.70, n_sets), "Cd": rng.uniform(0.6, 1.0, n_sets),
           "kozeny": rng.uniform(120, 250, n_sets), "beta": rng.uniform(5.3, 6.5, n_sets)}
    extra = [name for name in model.registry.physics("mixture", variant).PARAMETERS if name not in box]
    if extra:
        priors = load_priors().subset(extra)
        box |= priors.as_params(priors.sample(rng, n_sets))
    thin = model.Scene("mixture", 3.1e-3, 480e-6, variant=variant)
    wide = model.Scene("mixture", 43.9e-3, 250e-6, variant=variant)
    gap = np.logspace(-4, -10, n_sets)
    return [
        ("normal: mixture D=4.3 mm d=250 µm", model.Scene("mixture", 4.3e-3, 250e-6, variant=variant), box),
        ("a -> 0+ (a = 1e-3 ... 1e-8 m)", thin,
         {**box, "beta": _thin_column_beta(thin, np.logspace(-3, -8, n_sets))}),
        ("fine grains d = 1 µm", model.Scene("mixture", 6.3e-3, 1e-6, variant=variant), box),
        ("S2 -> S1 (D = 43.9 mm)", wide, {**box, "Cd": (0.044 / 43.9e-3) ** 2 * (1 - gap)}),
    ]


def measure(n_sets: int = 10, seed: int = 2018, batch: int = 20000, progress=print, variant="paper"):
    """All rows of the work-precision table, as dicts."""
    rng = np.random.default_rng(seed)
    rows = []
    for name, scene, params in cases(rng, n_sets, variant):
        progress(f"{name}: reference (mpmath)")
        sets = [{k: float(v[i]) for k, v in params.items()} for i in range(n_sets)]
        ref = np.array([qoi_mp(scene, s)["t_surge"] for s in sets])
        big = {k: np.resize(v, batch) for k, v in params.items()}
        for nodes in NODES:
            err = np.max(np.abs(model.qoi(scene, params, nodes=nodes)["t_surge"] / ref - 1))
            timing = time_calls(lambda: model.qoi(scene, big, nodes=nodes))
            rows.append(_row(name, "silo-uq qoi", f"nodes={nodes}", nodes, err, timing, batch))
        progress(f"{name}: solve_ivp")
        for method in METHODS:
            for rtol in RTOLS:
                values = np.array([mixture_t_surge_ivp(scene, s, rtol=rtol, method=method) for s in sets])
                timing = time_calls(lambda: [mixture_t_surge_ivp(scene, s, rtol=rtol, method=method) for s in sets],
                                    repeats=3, min_seconds=0.0)
                rows.append(_row(name, f"solve_ivp {method}", f"rtol={rtol:.0e}", rtol,
                                 np.max(np.abs(values / ref - 1)), timing, n_sets))
        progress(f"{name}: simulate, 200 times per curve")
        t_empty = model.qoi(scene, params)["t_empty"]
        t = np.linspace(0.0, 1.05 * float(np.max(t_empty)), 200)
        res = model.simulate(scene, params, t)
        m0 = res.mass[:, 0]
        err = max(np.max(np.abs(res.mass[i] - mixture_curve_ivp(scene, s, t)[0])) / m0[i] for i, s in enumerate(sets))
        rows.append(_row(name, "silo-uq simulate (200 times)", "default", np.nan, err,
                         time_calls(lambda: model.simulate(scene, params, t)), n_sets))
    return rows


def _row(case, method, setting, resolution, error, timing, sets):
    return dict(case=case, method=method, setting=setting, resolution=resolution, max_rel_error=error,
                seconds_per_set=timing.best / sets, median_seconds_per_set=timing.median / sets, repeats=timing.repeats)


def summary(rows):
    """Per case: error of the default qoi and its throughput ratio against each
    solve_ivp method at rtol 1e-6 (the target: ≤ 1e-10 at ≥ 1000×, docs/validation.md)."""
    lines = []
    default = f"nodes={model.mixture.QOI_NODES}"
    for case in dict.fromkeys(r["case"] for r in rows):
        ours = next(r for r in rows if r["case"] == case and r["setting"] == default)
        theirs = {r["method"].split()[-1]: r for r in rows if r["case"] == case and r["setting"] == "rtol=1e-06"}
        sim = next(r for r in rows if r["case"] == case and r["method"].startswith("silo-uq simulate"))
        lines.append(
            f"{case}: qoi ({default}) max rel error {ours['max_rel_error']:.1e}, "
            f"{ours['seconds_per_set'] * 1e6:.2f} us/set (median of repeats {ours['median_seconds_per_set'] * 1e6:.2f});"
            " throughput vs solve_ivp at rtol 1e-6, fastest repeats (median repeats): "
            + ", ".join(f"{m} {r['seconds_per_set'] / ours['seconds_per_set']:,.0f}x "
                        f"({r['median_seconds_per_set'] / ours['median_seconds_per_set']:,.0f}x)"
                        for m, r in theirs.items())
            + f"; simulate max |dM|/M0 {sim['max_rel_error']:.1e}"
        )
    return lines


def plot(rows, path, variant="paper"):
    import matplotlib.pyplot as plt

    cases_ = list(dict.fromkeys(r["case"] for r in rows))
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), layout="constrained", sharex=True, sharey=True)
    styles = {"silo-uq qoi": ("k", "o", "-")} | {f"solve_ivp {m}": (f"C{i}", "s^dv"[i], "--")
                                                  for i, m in enumerate(METHODS)}
    for ax, case in zip(axes.flat, cases_):
        for method, (color, marker, ls) in styles.items():
            sel = [r for r in rows if r["case"] == case and r["method"] == method]
            err = np.maximum([r["max_rel_error"] for r in sel], 1e-17)
            ax.loglog(err, [r["seconds_per_set"] for r in sel], color=color, marker=marker, ls=ls,
                      ms=4, label=method)
            if method == "silo-uq qoi":
                for r, e in zip(sel, err):
                    ax.annotate(str(r["resolution"]), (e, r["seconds_per_set"]), xytext=(0, 5),
                                textcoords="offset points", fontsize=7, ha="center")
        ax.axvline(TARGET_ERROR, color="0.5", lw=0.8, ls=":")
        ax.set_title(case, fontsize=10)
        ax.grid(alpha=0.3, which="both")
    for ax in axes[-1]:
        ax.set_xlabel("max relative error of t_surge")
    for ax in axes[:, 0]:
        ax.set_ylabel("seconds per parameter set")
    axes.flat[0].legend(fontsize=8)
    physics = "" if variant == "paper" else f", variant {variant}"
    fig.suptitle(f"Work-precision{physics}: silo-uq quadrature (nodes 2-48) vs solve_ivp (rtol 1e-3 ... 1e-12)")
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def run(out: Path, n_sets: int = 10, seed: int = 2018, progress=print, variant="paper"):
    """Measure, and write ``work_precision.csv``, ``work_precision.png`` and
    ``work_precision.txt`` (the summary) under ``out`` (with a variant's
    name after ``work_precision_``)."""
    import pandas as pd

    from silo_uq.files import atomic_path, write_text

    import json

    where = machine()
    progress(machine_line(where))
    rows = measure(n_sets=n_sets, seed=seed, progress=progress, variant=variant)
    out.mkdir(parents=True, exist_ok=True)
    stem = "work_precision" if variant == "paper" else f"work_precision_{variant}"
    with atomic_path(out / f"{stem}.csv") as tmp:
        pd.DataFrame(rows).to_csv(tmp, index=False, float_format="%.4g")
    with atomic_path(out / f"{stem}.png") as tmp:
        plot(rows, tmp, variant)
    lines = [machine_line(where)] + summary(rows)
    write_text(out / f"{stem}.txt", "\n".join(lines) + "\n")
    write_text(out / f"{stem}_machine.json", json.dumps(where, indent=1) + "\n")
    return lines


def main(argv=None) -> None:
    """The benchmark from a checkout: ``python -m benchmarks.work_precision``, into ``benchmarks/results``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks") / "results")
    parser.add_argument("--sets", type=int, default=10, help="parameter sets per case")
    parser.add_argument("--seed", type=int, default=2018)
    parser.add_argument("--variant", default="paper", help="variant of the mixture physics (docs/guide/variants.md)")
    args = parser.parse_args(argv)
    for line in run(args.out, args.sets, args.seed, variant=args.variant):
        print(line)


if __name__ == "__main__":
    main()
