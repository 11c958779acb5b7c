"""Simulation-based calibration (Talts et al. 2018, arXiv:1804.06788) of the
MCMC calibration: are its posteriors honest?

Each replication draws parameters from the prior (restricted, as the
likelihood is, to the model's domain for the scenes used), generates a reduced
dataset with the model and Gaussian noise of the drawn σ, calibrates with the
default sampler, and records the rank of each true value among L = 99 posterior
draws spread evenly over the kept samples.  If the posteriors are calibrated,
every parameter's ranks are uniform on 0..L: the figure shows their
histograms against the 99% band of a uniform histogram, the table the
chi-square uniformity p-values.

``--model full`` checks the full observation model instead (priors
``priors/gauge.toml`` with a correlation-time prior of lognormal(1 s, 0.5),
see FULL_TCORR): six curves of 80 points (three dry scenes of different D/d,
water, two mixtures) recorded past the end of the discharge (RECORDED), each
opening at its own t0 (a flat start before),
sitting on its own tare, holding grains at its own φ drawn around (phi_mu,
phi_sd), and carrying Ornstein–Uhlenbeck noise (σ, tcorr of its kind)
generated exactly on its irregular times; the ranks of t0, φ and tare are
pooled over the curves (one family each), the tare's posterior draws coming
from its exact conditional.  The ranks of one replication's curves are not
independent (they share its hyperparameters' and physics' posterior error),
so each family is also tested one curve at a time, one rank per replication
(``p_value_by_member``: the smallest over the curves, Bonferroni-corrected).
Its chains are held to what a user's are: split R-hat ≤ 1.01 and bulk ESS ≥
FULL_MIN_ESS within ``calibrate``'s default budget of steps (the paper
model's to R-hat ≤ 1.05 and ESS ≥ 150 within 3,000: the 99 draws of the
ranks).

    python -m benchmarks.sbc [--model paper|full] [--replications 100] [--workers 2] [--out benchmarks/results] [--stored]

Each replication's ranks are kept in ``<out>/sbc[_full]_replications/`` as it
finishes (the folder is committed: the full model's 100 replications take
hours), and a rerun takes them from there; ``--stored`` reports those stored
so far without computing more.  A folder made under another sampler is
refused (see :class:`ReplicationStore`).  The json's ``machine`` is that of
the run that wrote it, which computed ``computed_in_this_run`` of the
replications; each stored one's seconds are those of the machine that ran it.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from silo_uq.timing import machine
from silo_uq import model
from silo_uq.uq.sampler import Posterior, calibrate
from silo_uq.uq.curves import Curve
from silo_uq.uq.executor import run_tasks
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.priors import correlation_name, load_priors, noise_name, priors_from_tables, split_per_curve

SCENES = [model.Scene("dry", 3.1e-3, 250e-6), model.Scene("dry", 6.3e-3, 690e-6), model.Scene("water", 4.3e-3),
          model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("mixture", 6.3e-3, 100e-6)]
POINTS = 15
#: The full model's scenes: three dry ones whose D/d differ (k is known through the ratio of their flow rates,
#: which each fill's own φ also shifts), water, and two mixtures.
FULL_SCENES = [model.Scene("dry", 6.3e-3, 250e-6), model.Scene("dry", 4.3e-3, 690e-6),
               model.Scene("dry", 6.3e-3, 690e-6), model.Scene("water", 4.3e-3),
               model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("mixture", 6.3e-3, 100e-6)]
FULL_POINTS = 80
#: The full model's curves are recorded until this multiple of the discharge time, past the end as a gauge
#: records (and data/make_lablike.py): the empty silo's readings give the tare, so the initial mass gives each
#: fill's φ.  Cut at 0.9 of it the fills are pinned only loosely against their spread, and the posterior is a
#: funnel the sampler needs far more than 4,000 steps to cross (replication 0: R-hat of phi_sd 1.09 at 4,000).
RECORDED = 1.15
#: The bulk ESS the full model's chains must reach (with the default R-hat ≤ 1.01 and budget of steps).
FULL_MIN_ESS = 400
#: The SBC's correlation-time prior (gauge.toml's is lognormal(1 s, 1.5), which puts a third of the draws beyond
#: 4 s, where 80 points of one curve barely inform it): a gauge whose correlation time is known within a factor 3.
FULL_TCORR = {"dist": "lognormal", "median": 1.0, "sigma": 0.5, "unit": "s"}
RANK_DRAWS = 99
BINS = 10


def _ranks(result, truth, chosen, extra=None):
    """Rank of each true value among the chosen draws, per parameter family
    (per-curve coordinates pooled under their family's name)."""
    ranks = {}
    for j, name in enumerate(result.names):
        family = split_per_curve(name)[0] if split_per_curve(name) else name
        ranks.setdefault(family, []).append(int(np.sum(chosen[:, j] < truth[name])))
    for family, (draws, values) in (extra or {}).items():
        ranks[family] = [int(np.sum(draws[:, i] < v)) for i, v in enumerate(values)]
    return ranks


def _ou_noise(rng, t, sigma, tcorr):
    """Ornstein–Uhlenbeck noise of sd ``sigma`` and correlation time ``tcorr``
    at the times ``t``, exact (AR(1) with ρ = exp(−Δt/tcorr))."""
    e = np.empty(t.size)
    e[0] = rng.normal(0, sigma)
    rho = np.exp(-np.diff(t) / tcorr)
    for i in range(1, t.size):
        e[i] = rho[i - 1] * e[i - 1] + sigma * np.sqrt(1 - rho[i - 1] ** 2) * rng.standard_normal()
    return e


def full_priors():
    """priors/gauge.toml with the SBC's correlation-time prior (FULL_TCORR)."""
    from silo_uq import priors as bundled

    tables = load_priors(bundled.path("gauge.toml")).to_tables()
    tables |= {f"tcorr_{kind}": FULL_TCORR | {"source": "SBC design (benchmarks/sbc.py)"}
               for kind in ("dry", "water", "mixture")}
    return priors_from_tables(tables, "gauge.toml, SBC correlation-time prior")


def full_replication(r: int):
    """As :func:`replication`, with the full observation model (see the module docstring)."""
    priors = full_priors()
    rng = np.random.default_rng(5000 + r)
    ids = [f"c{i}" for i in range(len(FULL_SCENES))]
    expanded = priors.sampled_per_curve(ids)
    def needed(name):  # the water curve has no φ
        split = split_per_curve(name)
        return split is None or split[0] != "phi" or "phi" in FULL_SCENES[ids.index(split[1])].parameters

    prior = expanded.subset([n for n in expanded.names if needed(n)])
    while True:
        draw = dict(zip(prior.names, prior.sample(rng, 1)[0]))
        own = [{"phi": draw[f"phi[{cid}]"]} if f"phi[{cid}]" in draw else {} for cid in ids]
        if all(model.qoi(s, draw | o).valid[0] for s, o in zip(FULL_SCENES, own)):
            break
    curves, tares = [], []
    for cid, scene, o in zip(ids, FULL_SCENES, own):
        p = draw | o
        t0 = draw[f"t0[{cid}]"]
        t = np.sort(rng.uniform(0, max(t0, 0) + RECORDED * model.qoi(scene, p)["t_empty"][0], FULL_POINTS))
        tare = rng.normal(priors.per_curve["tare"].args["mean"], priors.per_curve["tare"].args["sd"])
        noise = _ou_noise(rng, t, draw[noise_name(scene.kind)], draw[correlation_name(scene.kind)])
        mass = model.simulate(scene, p, t - t0).mass[0] + 1e-3 * (tare + noise)
        curves.append(Curve(id=cid, scene=scene, time=t, mass=mass))
        tares.append(tare)
    posterior = Posterior(Likelihood(curves, priors), priors)
    start = time.perf_counter()
    # the criteria a user's chain is held to (R-hat ≤ 1.01) within the default budget of steps, at FULL_MIN_ESS
    checks = []
    result = calibrate(posterior, seed=r, min_ess=FULL_MIN_ESS, progress=lambda c: checks.append(_check_row(c)))
    flat = result.samples.reshape(-1, result.samples.shape[-1])
    pick = np.linspace(0, flat.shape[0] - 1, RANK_DRAWS).round().astype(int)
    chosen = flat[np.random.default_rng(r).permutation(flat.shape[0])][pick]
    mean, sd = posterior.likelihood.tare_posterior(posterior.priors.as_params(chosen))
    tare_draws = mean + sd * np.random.default_rng(r).standard_normal(mean.shape)
    ranks = _ranks(result, draw, chosen, {"tare": (tare_draws, tares)})
    return list(ranks), ranks, time.perf_counter() - start, result.converged, checks


def _check_row(check):
    """A convergence check as [step, τ, R-hat, ESS] (NaN right after a refit)."""
    return [check.step, check.tau, check.rhat, check.ess]


def _refits(checks) -> int:
    """How many times a chain's proposals were refitted: its checks right after a refit have no R-hat."""
    return sum(row[2] is None or not np.isfinite(row[2]) for row in checks)


def replication(r: int):
    """(names, ranks, seconds, converged, checks) of replication ``r`` (seeded by r): ``checks`` the chain's
    convergence checks as [step, τ, R-hat, ESS], NaN where a refit has just restarted the kept chain."""
    priors = load_priors()
    rng = np.random.default_rng(1000 + r)
    while True:  # a prior draw inside the domain of every scene
        draw = dict(zip(priors.names, priors.sample(rng, 1)[0]))
        if all(model.qoi(s, draw).valid[0] for s in SCENES):
            break
    curves = []
    for i, scene in enumerate(SCENES):
        t = np.sort(rng.uniform(0, 0.9 * model.qoi(scene, draw)["t_empty"][0], POINTS))
        sigma = draw[noise_name(scene.kind)] * 1e-3
        mass = model.simulate(scene, draw, t).mass[0] + rng.normal(0, sigma, POINTS)
        curves.append(Curve(id=f"c{i}", scene=scene, time=t, mass=mass))
    posterior = Posterior(Likelihood(curves, priors), priors)
    start = time.perf_counter()
    # 99 nearly independent draws are needed, not a publication-grade chain.
    checks = []
    result = calibrate(posterior, seed=r, max_steps=3000, min_ess=150, rhat_max=1.05,
                       progress=lambda c: checks.append(_check_row(c)))
    flat = result.samples.reshape(-1, result.samples.shape[-1])
    pick = np.linspace(0, flat.shape[0] - 1, RANK_DRAWS).round().astype(int)
    chosen = flat[np.random.default_rng(r).permutation(flat.shape[0])][pick]
    ranks = _ranks(result, draw, chosen)
    return list(ranks), ranks, time.perf_counter() - start, result.converged, checks


def uniformity(ranks):
    """Chi-square p-value of rank counts in BINS equal bins of 0..RANK_DRAWS."""
    from scipy import stats

    counts = np.histogram(ranks, bins=BINS, range=(0, RANK_DRAWS + 1))[0]
    return float(stats.chisquare(counts).pvalue), counts


def _pooled_p_value(results, name):
    """Uniformity p-value of ``name``'s ranks pooled over the stored
    ``results`` (NaN when there are none)."""
    if not results:
        return float("nan")
    return uniformity(np.concatenate([r[1][name] for r in results]))[0]


def _by_member_p_value(results, name):
    """Uniformity p-value of ``name``'s ranks taken one member (curve) at a time, one rank per replication,
    the smallest over the members, Bonferroni-corrected over them (NaN when there are no results).  Pooling a
    family's members (t0, φ, tare of every curve) is not a valid test: the ranks of one replication's curves
    share the error of its hyperparameters' posterior and of its physics, so they are not independent, and the
    chi-square of their pool is too small where they move together.  For a family of one member this is the
    pooled p-value."""
    if not results:
        return float("nan")
    members = np.array([r[1][name] for r in results])  # (replications, members)
    return _bonferroni([uniformity(ranks)[0] for ranks in members.T])


def _bonferroni(p_values):
    """The smallest of ``p_values``, Bonferroni-corrected over all of them."""
    return float(min(1.0, np.min(p_values) * len(p_values)))


def plot(names, ranks, path, title="SBC rank histograms"):
    import matplotlib.pyplot as plt
    from scipy import stats

    cols = 3
    rows = int(np.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.6 * rows + 0.6), squeeze=False)
    for ax, name in zip(axes.flat, names):
        p, counts = uniformity(ranks[name])
        lo, hi = stats.binom.ppf([0.005, 0.995], len(ranks[name]), 1 / BINS)
        ax.axhspan(lo, hi, color="0.85", lw=0)
        ax.bar(np.arange(BINS) + 0.5, counts, width=0.9, color="C0")
        ax.set_title(f"{name} ({len(ranks[name])} ranks): chi-square p = {p:.2g}", fontsize=9)
        ax.set_xticks([])
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    fig.suptitle(f"{title} (grey: 99% band of a uniform histogram)")
    fig.tight_layout(rect=(0, 0, 1, 0.97))  # the suptitle above the top row's titles
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


class ReplicationStore:
    """Each finished replication as one JSON file in ``folder``, written by
    the caller as its result arrives (wherever it ran): a long SBC killed
    part-way resumes where it stopped, on this machine or, from the
    committed folder, on another.  The replications are seeded by their
    index, so a stored result is one a new run would compute under the same
    sampler: the folder's ``stamp.json`` holds :func:`sampler_stamp`, and a
    folder of another sampler is refused (remove it to start again)."""

    def __init__(self, folder: Path, stamp: dict):
        self.folder, self.stamp = folder, stamp
        path = folder / "stamp.json"
        unstamped = not path.is_file() and any(folder.glob("replication_*.json"))
        if unstamped or path.is_file() and json.loads(path.read_text()) != json.loads(json.dumps(stamp)):
            raise ValueError(f"{folder} holds replications of another sampler or design (its stamp.json "
                             f"{'is missing' if unstamped else 'differs from this code'}): remove the folder to run "
                             "them again")

    def _path(self, r: int) -> Path:
        return self.folder / f"replication_{r:04d}.json"

    def load(self, r: int):
        """The stored result of replication ``r``, or None."""
        path = self._path(r)
        if not path.is_file():
            return None
        names, ranks, seconds, converged, checks = json.loads(path.read_text())
        return names, ranks, seconds, converged, checks

    def save(self, r: int, result) -> None:
        from silo_uq.files import write_text

        names, ranks, seconds, converged, checks = result
        self.folder.mkdir(parents=True, exist_ok=True)
        if not (self.folder / "stamp.json").is_file():
            write_text(self.folder / "stamp.json", json.dumps(self.stamp, indent=1) + "\n")
        checks = [[int(row[0])] + [float(v) if v is not None and np.isfinite(v) else None for v in row[1:]]
                  for row in checks]
        write_text(self._path(r), json.dumps([names, {n: list(map(int, v)) for n, v in ranks.items()}, seconds,
                                             bool(converged), checks]) + "\n")


def sampler_stamp(full: bool) -> dict:
    """What a stored replication depends on besides its seed: the default move schedule
    (:func:`~uq.sampler.schedule.describe_moves`), the refit steps and rule, and the design (scenes, points,
    criteria)."""
    from silo_uq.uq.sampler import run as sampler_run
    from silo_uq.uq.sampler.schedule import describe_moves

    design = ({"scenes": [repr(s) for s in FULL_SCENES], "points": FULL_POINTS, "recorded": RECORDED,
               "min_ess": FULL_MIN_ESS, "tcorr": FULL_TCORR} if full else
              {"scenes": [repr(s) for s in SCENES], "points": POINTS})
    adapt_at = sampler_run.ADAPT_AT_PER_CURVE if full else sampler_run.ADAPT_AT
    return {"moves": describe_moves(per_curve=full), "adapt_at": list(adapt_at), "refit_rule": sampler_run.REFIT_RULE,
            "design": design}


def run(out: Path, replications: int = 100, workers: int = 2, progress=print, full: bool = False,
        scheduler: str = "processes", stored: bool = False):
    """The SBC: ``replications`` seeded calibrations as tasks on the executor
    of ``workers`` and ``scheduler`` (``uq.executor``), each saved as it
    arrives; the rank tables, histograms and uniformity p-values.  With
    ``stored``, of the replications already stored only (none computed):
    the figures of a run still under way."""
    import pandas as pd

    from silo_uq.files import atomic_path, write_text
    from silo_uq.uq.executor import open_executor

    started = time.perf_counter()
    done = 0

    def tick():
        nonlocal done
        done += 1
        if done % 10 == 0:
            progress(f"{done}/{replications} replications, {time.perf_counter() - started:.0f} s", flush=True)

    suffix = "_full" if full else ""
    store = ReplicationStore(out / f"sbc{suffix}_replications", sampler_stamp(full))
    results = [store.load(r) for r in range(replications)]
    todo = [] if stored else [r for r, result in enumerate(results) if result is None]
    for _ in range(sum(result is not None for result in results) if stored else replications - len(todo)):
        tick()
    if todo:
        with open_executor(workers if len(todo) > 1 else 1, scheduler) as executor:
            computed = run_tasks(full_replication if full else replication, todo, executor=executor, progress=tick,
                                 done=lambda i, result: store.save(todo[i], result))
        for r, result in zip(todo, computed):
            results[r] = result
    indices = [r for r, result in enumerate(results) if result is not None]
    if not indices:
        raise ValueError(f"no replication stored in {store.folder}")
    results = [results[r] for r in indices]
    names = results[0][0]
    ranks = {n: np.concatenate([r[1][n] for r in results]) for n in names}
    converged = [r for r in results if r[3]]
    seconds = [r[2] for r in results]
    steps = [r[4][-1][0] for r in results if r[4]]  # where each chain stopped
    unconverged = [r for r in results if not r[3]]
    table = pd.DataFrame([{"parameter": n, "ranks": ranks[n].size, "chi2_p_value": _pooled_p_value(results, n),
                           "p_value_converged": _pooled_p_value(converged, n),
                           "p_value_unconverged": _pooled_p_value(unconverged, n),
                           "p_value_by_member": _by_member_p_value(results, n),
                           "mean_rank": ranks[n].mean(), "expected_mean_rank": RANK_DRAWS / 2} for n in names])
    with atomic_path(out / f"sbc{suffix}_ranks.csv") as tmp:
        pd.DataFrame([{"replication": i, "parameter": n, "rank": rank} for i, r in zip(indices, results)
                      for n in names for rank in r[1][n]]).to_csv(tmp, index=False)
    with atomic_path(out / f"sbc{suffix}_uniformity.csv") as tmp:
        table.to_csv(tmp, index=False, float_format="%.4g")
    with atomic_path(out / f"sbc{suffix}_ranks.png") as tmp:
        plot(names, ranks, tmp, f"SBC rank histograms, {len(results)} replications"
             + (", full observation model" if full else ""))
    summary = {"model": "full" if full else "paper", "replications": len(results),
               **({} if len(results) == replications else
                  {"of": replications, "stored": f"replications {_ranges(indices)} (the others not yet run)"}),
               "converged": len(converged),
               "unconverged_replications": [r for r, result in zip(indices, results) if not result[3]],
               "criteria": ({"rhat_max": 1.01, "min_ess": FULL_MIN_ESS, "max_steps": "default"} if full else
                            {"rhat_max": 1.05, "min_ess": 150, "max_steps": 3000}),
               "median_seconds_per_calibration": float(np.median(seconds)),
               **({"median_steps": float(np.median(steps)),
                   "median_refits": float(np.median([_refits(r[4]) for r in results if r[4]]))} if steps else {}),
               "mean_seconds_per_calibration": float(np.mean(seconds)),
               "calibration_seconds_total": float(np.sum(seconds)),
               "workers": workers,
               "wall_seconds": time.perf_counter() - started,  # of this run (the stored replications cost none)
               "p_values": dict(zip(table.parameter, table.chi2_p_value.round(4))),
               "p_values_converged": dict(zip(table.parameter, table.p_value_converged.round(4))),
               "p_values_unconverged": dict(zip(table.parameter, table.p_value_unconverged.round(4))),
               "smallest_p_value_bonferroni": _bonferroni(table.chi2_p_value),
               "p_values_by_member": dict(zip(table.parameter, table.p_value_by_member.round(4))),
               "smallest_p_value_by_member_bonferroni": _bonferroni(table.p_value_by_member),
               "scheduler": scheduler,
               # the machine of this run, which computed these of the replications (the others were stored)
               "computed_in_this_run": len(todo), "machine": machine()}
    write_text(out / f"sbc{suffix}.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _ranges(indices) -> str:
    """Sorted integers as runs: [0, 1, 2, 5] → "0-2, 5"."""
    runs, start = [], None
    for i, r in enumerate(indices):
        if start is None:
            start = r
        if i + 1 == len(indices) or indices[i + 1] != r + 1:
            runs.append(f"{start}-{r}" if r > start else f"{r}")
            start = None
    return ", ".join(runs)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=("paper", "full"), default="paper",
                        help="the paper's iid model, or the full observation model (OU, t0, tare, phi per fill)")
    parser.add_argument("--replications", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scheduler", default="processes", help="processes | dask-local:N | tcp://host:port")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    parser.add_argument("--stored", action="store_true",
                        help="report the replications stored so far, computing none (a run still under way)")
    args = parser.parse_args()
    print(json.dumps(run(args.out, args.replications, args.workers, full=args.model == "full",
                         scheduler=args.scheduler, stored=args.stored), indent=2))
