"""Sobol sensitivity analysis on top of SALib (Saltelli sampling, Sobol/Jansen
estimators with bootstrap confidence intervals).

The pipeline is generic: a :class:`~uq.priors.PriorSet` describes the inputs
(non-uniform priors enter through their inverse CDF: SALib samples the unit
cube), ``evaluate`` maps a batch of input rows to outputs in one vectorized
call, and :func:`sobol_indices` doubles the base sample N until the widest
95% interval of any total index is below a tolerance.  Samples are nested
(the first N base rows of a 2N Saltelli sample are the N sample), so each
doubling evaluates only the new rows.

:func:`scene_sobol` applies it to one scene and QoI of the model, sampling
only the parameters that can reach that QoI.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from SALib.analyze import sobol as sobol_analyze
from scipy import stats
from scipy.stats import qmc

from silo_uq import model

from .curves import SETUP, scene_columns, setup_columns
from .executor import run_tasks
from .priors import PriorSet


@dataclass
class SobolResult:
    """Indices of one output: ``S1``, ``ST`` (and their 95% half-widths
    ``S1_conf``, ``ST_conf``), shape (n_params,) or (n_outputs, n_params);
    ``S2``/``S2_conf`` (n_params, n_params) when asked for."""

    names: tuple[str, ...]
    S1: np.ndarray
    S1_conf: np.ndarray
    ST: np.ndarray
    ST_conf: np.ndarray
    n_base: int
    evaluations: int
    converged: bool
    S2: np.ndarray | None = None
    S2_conf: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


class OutsideDomain(ValueError):
    """Model outputs that are NaN for some samples (outside the model's domain)."""


def saltelli_sample(n_params: int, n_base: int, second_order: bool, seed: int) -> np.ndarray:
    """Saltelli's sample of the unit cube, row for row what
    ``SALib.sample.sobol.sample`` returns (tested), built with array
    operations instead of SALib's Python loop over the N base points.

    Rows come in blocks of k + 2 (2k + 2 with second order) per base point:
    A, then A with column j taken from B for each j, [then B with column j
    from A], then B, where [A | B] is the scrambled Sobol sequence in 2k
    dimensions.  The first N blocks of a 2N sample are the N sample.
    """
    base = qmc.Sobol(d=2 * n_params, scramble=True, seed=seed).random(n_base)
    a, b = base[:, :n_params], base[:, n_params:]
    swap = np.eye(n_params, dtype=bool)  # row j: take column j from the other matrix
    blocks = [a[:, None, :], np.where(swap, b[:, None, :], a[:, None, :])]
    if second_order:
        blocks.append(np.where(swap, a[:, None, :], b[:, None, :]))
    blocks.append(b[:, None, :])
    return np.concatenate(blocks, axis=1).reshape(-1, n_params)


def _unit_problem(n_params):
    return {"num_vars": n_params, "names": [f"u{i}" for i in range(n_params)], "bounds": [[0.0, 1.0]] * n_params}


@lru_cache(maxsize=16)
def _bootstrap_counts(n, num_resamples, seed):
    """(resamples, n): how often each base sample is drawn in each bootstrap
    resample, from the same draws as SALib's ``analyze(..., seed=seed)``."""
    r = np.random.default_rng(seed).integers(n, size=(n, num_resamples))
    counts = np.bincount((r + n * np.arange(num_resamples)).ravel(order="F"), minlength=n * num_resamples)
    counts = counts.reshape(num_resamples, n).astype(float)
    counts.setflags(write=False)
    return counts


def _analyze(problem, y, second_order, seed, num_resamples):
    """Sobol indices of one output with 95% bootstrap half-widths.

    First order and total indices are SALib's estimators (Saltelli et al.
    2010, normalized by the sample variance) with SALib's bootstrap draws;
    each resample's sums are one row of ``counts @ terms`` (how often each
    sample was drawn, times the estimator's per-sample terms), one matrix
    product for all resamples and parameters.  The numbers equal
    ``SALib.analyze.sobol.analyze`` (tested) at a fraction of its cost.
    Second order goes to SALib itself.  A constant output gets NaN indices.
    """
    k = problem["num_vars"]
    if np.ptp(y) <= 1e-12 * max(np.abs(y).max(), 1e-300):
        nan = np.full(k, np.nan)
        out = {"S1": nan, "S1_conf": nan, "ST": nan, "ST_conf": nan}
        if second_order:
            out |= {"S2": np.full((k, k), np.nan), "S2_conf": np.full((k, k), np.nan)}
        return out
    if second_order:
        return sobol_analyze.analyze(problem, y, calc_second_order=True, num_resamples=num_resamples,
                                     conf_level=0.95, seed=seed + 1)
    n = y.size // (k + 2)
    y = (y - y.mean()) / y.std()
    A, B, AB, _ = sobol_analyze.separate_output_values(y, k, n, False)
    counts = _bootstrap_counts(n, num_resamples, seed + 1)
    a, b = A[:, None], B[:, None]
    terms = np.hstack([a, b, a * a, b * b, b * a, b * AB, a * AB, AB * AB])  # (n, 5 + 3k)
    sums = np.vstack([terms.sum(axis=0), counts @ terms]) / n  # row 0: the sample itself
    s_a, s_b, s_aa, s_bb, s_ba = sums[:, :5].T
    s_b_ab, s_a_ab, s_ab_ab = sums[:, 5:5 + k], sums[:, 5 + k:5 + 2 * k], sums[:, 5 + 2 * k:]
    var = ((s_aa + s_bb) / 2 - ((s_a + s_b) / 2) ** 2)[:, None]
    s1 = (s_b_ab - s_ba[:, None]) / var
    st = 0.5 * (s_aa[:, None] - 2 * s_a_ab + s_ab_ab) / var
    z = stats.norm.ppf(0.975)
    return {"S1": s1[0], "S1_conf": z * s1[1:].std(axis=0, ddof=1),
            "ST": st[0], "ST_conf": z * st[1:].std(axis=0, ddof=1)}


def _next_n(n, widest, tol, n_max):
    """The next base sample size: at least double, and straight to the power of
    two at which the CLT scaling (interval ∝ 1/√N) predicts the tolerance."""
    predicted = n * (widest / tol) ** 2 if tol > 0 else np.inf
    target = max(2 * n, 2 ** int(np.ceil(np.log2(max(predicted, 1.0)))))
    return int(min(target, n_max))


def sobol_indices(priors: PriorSet, evaluate, *, seed: int, n_start: int = 1024, n_max: int = 2**16,
                  tol: float = 0.02, second_order: bool = False, num_resamples: int = 100,
                  inverse_cdf=None) -> SobolResult:
    """First-order and total Sobol indices of ``evaluate`` under ``priors``.

    Parameters
    ----------
    priors : PriorSet
        The free parameters are the inputs (fixed ones are not sampled).
    evaluate : callable
        ``evaluate(X)`` with X (m, n_params) physical values → outputs (m,) or
        (m, n_outputs), vectorized; NaN outputs raise :class:`OutsideDomain`.
    seed : int
        Seeds the scrambled Sobol sequence and the bootstrap.
    n_start, n_max : int
        Powers of two: the first base sample and the cap.
    tol : float
        Stop once the widest ST 95% half-width (SALib's ``ST_conf``) of any
        output is ≤ tol.  N doubles until then, skipping the doublings that
        the 1/√N scaling of the interval shows cannot reach it; evaluations
        are reused (the samples are nested).  ``n_start == n_max`` fixes N.
    inverse_cdf : callable, optional
        Maps unit-cube rows to physical rows (default ``priors.ppf``).

    Output columns whose value is the same for every sample get NaN indices.
    """
    for n in (n_start, n_max):
        if n < 2 or n & (n - 1):
            raise ValueError(f"N must be a power of two >= 2, got {n}")
    if n_start > n_max:
        raise ValueError(f"starting N {n_start} exceeds the cap {n_max}")
    names = priors.names
    k = len(names)
    if k == 0:
        raise ValueError("no free parameter to analyse")
    to_physical = inverse_cdf or priors.ppf
    if k == 1:
        return _single_input(names, evaluate, to_physical, n_start, seed)
    Y = None
    n = n_start
    while True:
        problem, U = _unit_problem(k), saltelli_sample(k, n, second_order, seed)
        done = 0 if Y is None else Y.shape[0]
        fresh = np.asarray(evaluate(to_physical(U[done:])), dtype=float)
        fresh = fresh.reshape(fresh.shape[0], -1)
        if np.isnan(fresh).any():
            share = np.isnan(fresh).any(axis=1).mean()
            raise OutsideDomain(f"{share:.1%} of the samples are outside the model's domain")
        Y = fresh if Y is None else np.vstack([Y, fresh])
        results = [_analyze(problem, Y[:, j], second_order, seed, num_resamples) for j in range(Y.shape[1])]
        widest = float(np.nanmax([np.max(r["ST_conf"]) for r in results] + [0.0]))
        converged = widest <= tol
        if converged or n >= n_max:
            break
        n = _next_n(n, widest, tol, n_max)

    def stack(key):
        values = np.array([r[key] for r in results])
        return values[0] if len(results) == 1 else values

    out = SobolResult(names=names, S1=stack("S1"), S1_conf=stack("S1_conf"), ST=stack("ST"),
                      ST_conf=stack("ST_conf"), n_base=n, evaluations=Y.shape[0], converged=converged)
    if second_order:
        out.S2, out.S2_conf = stack("S2"), stack("S2_conf")
    if not converged and n_start != n_max:
        out.notes.append(f"not converged: widest ST interval {widest:.3f} > {tol} at the cap N = {n}")
    return out


def _single_input(names, evaluate, to_physical, n, seed) -> SobolResult:
    """With one input all variance is its own: S1 = ST = 1 exactly.  One base
    sample is still evaluated, to catch a constant or out-of-domain output."""
    y = np.asarray(evaluate(to_physical(saltelli_sample(1, n, False, seed))), dtype=float)
    y = y.reshape(y.shape[0], -1)
    if np.isnan(y).any():
        raise OutsideDomain(f"{np.isnan(y).any(axis=1).mean():.1%} of the samples are outside the model's domain")
    constant = np.ptp(y, axis=0) <= 1e-12 * np.maximum(np.abs(y).max(axis=0), 1e-300)
    one = np.where(constant, np.nan, 1.0)[:, None]
    zero = np.where(constant, np.nan, 0.0)[:, None]
    squeeze = (lambda a: a[0]) if y.shape[1] == 1 else (lambda a: a)
    result = SobolResult(names=names, S1=squeeze(one), S1_conf=squeeze(zero), ST=squeeze(one), ST_conf=squeeze(zero),
                         n_base=n, evaluations=y.shape[0], converged=True)
    result.notes.append("single active parameter: S1 = ST = 1 exactly")
    return result


@dataclass
class SceneSobol:
    """Sobol indices of one QoI (or time-resolved output) of one scene, or why
    there are none (``result`` None, ``reason`` set)."""

    scene: model.Scene
    qoi: str
    active: tuple[str, ...]
    result: SobolResult | None
    p_domain: float = 1.0
    reason: str = ""


def scene_inputs(priors: PriorSet, scene: model.Scene, names):
    """The priors of ``names`` for ``scene``, each conditioned on the scene's
    domain (``PriorSet.scene_bounds``: e.g. β below the value at which a = 0),
    the inverse CDF that does it, and the prior probability of the domain."""
    sub = priors.subset(names)
    bounds = priors.subset(scene.parameters).scene_bounds(scene)
    p_domain = float(np.prod([p for _, _, p in bounds.values()]))
    cut = {name: b for name, b in bounds.items() if name in sub.free and b[2] < 1.0}
    if p_domain == 0.0 or not cut:
        return sub, sub.ppf, p_domain
    columns = [(sub.names.index(name), float(sub.free[name].frozen.cdf(lo)), p) for name, (lo, _, p) in cut.items()]

    def inverse_cdf(U):
        U = np.array(U, dtype=float, copy=True)
        for j, below, p in columns:
            U[:, j] = below + U[:, j] * p
        return sub.ppf(U)

    return sub, inverse_cdf, p_domain


def _holding(priors: PriorSet, scene: model.Scene):
    """Values for the scene's parameters that are not sampled: fixed values,
    else prior medians (they cannot change the analysed output)."""
    held = {}
    for name in scene.parameters:
        if name in priors.fixed:
            held[name] = priors.fixed[name]
        elif name in priors.free:
            held[name] = float(priors.free[name].ppf(0.5))
        else:
            raise ValueError(f"the priors have no {name!r}, which {scene.label()} needs")
    return held


def scene_sobol(priors: PriorSet, scene: model.Scene, output: str, *, seed: int, times=None, **options) -> SceneSobol:
    """Sobol indices of one output of ``scene``.

    ``output`` is a QoI name (sampling only the parameters that can reach it),
    or "curve" with ``times`` [s] for time-resolved indices of M(t) and Q(t)
    (outputs [M(t_1..t_T), Q(t_1..t_T)]; all the scene's parameters).
    Options go to :func:`sobol_indices`.
    """
    if output in model.QOI_NAMES:
        reachable = model.qoi_parameters(scene, output)
        if not reachable:
            return SceneSobol(scene, output, (), None, reason=f"{output} is not defined for a {scene.kind} scene")
    else:
        reachable = scene.parameters
    held = _holding(priors, scene)
    sub, inverse_cdf, p_domain = scene_inputs(priors, scene, [n for n in reachable if n in priors.free])
    active = sub.names
    if p_domain == 0.0:
        return SceneSobol(scene, output, active, None, 0.0, "outside the model's domain for every prior draw ("
                          + priors.subset(scene.parameters).outside_reason(scene).split("; ", 1)[-1] + ")")
    if not active:
        return SceneSobol(scene, output, (), None, p_domain, "every parameter that reaches it is fixed")

    def evaluate(X):
        params = {**held, **sub.as_params(X)}
        if output in model.QOI_NAMES:
            return model.qoi(scene, params)[output]
        res = model.simulate(scene, params, times)
        return np.hstack([res.mass, res.flow_rate])

    try:
        result = sobol_indices(sub, evaluate, seed=seed, inverse_cdf=inverse_cdf, **options)
    except OutsideDomain as exc:
        return SceneSobol(scene, output, active, None, p_domain, str(exc))
    return SceneSobol(scene, output, active, result, p_domain)


#: Which QoIs each kind reports by default: the surge for mixtures, the
#: emptying and the initial rate for dry grains and water.
DEFAULT_QOIS = {"mixture": ("t_surge", "flow_ratio"), "dry": ("t_empty", "q_initial"),
                "water": ("t_empty", "q_initial")}


def default_tasks(qois, scenes=None, *, every_qoi: bool = False):
    """(scene, qoi) pairs: each QoI on each scene that defines it, by default
    on the paper's grid.  Unless ``every_qoi``, a kind reports only its
    ``DEFAULT_QOIS`` (t_surge and flow_ratio for mixtures, t_empty and
    q_initial for dry and water scenes).  A scene named twice is analysed once."""
    scenes = [s for kind in model.KINDS for s in model.paper_grid(kind)] if scenes is None else scenes
    scenes = list(dict.fromkeys(scenes))
    return [(scene, name) for name in qois for scene in scenes if model.qoi_parameters(scene, name)
            and (every_qoi or name in DEFAULT_QOIS.get(scene.kind, model.QOI_NAMES))]


def _run_one(priors, task):
    scene, output, seed, times, options = task
    return scene_sobol(priors, scene, output, seed=seed, times=times, **options)


#: Parcels of Sobol tasks per worker (:func:`uq.executor.run_tasks`): a QoI's run on one scene lasts ~10-100 ms.
PARCELS_PER_WORKER = 8


def sobol_jobs(tasks, seed: int, **options) -> list[tuple]:
    """What each task of :func:`run_many` ships (the priors go to each worker once)."""
    return [(t[0], t[1], seed, t[2] if len(t) > 2 else None, options) for t in tasks]


def run_many(priors: PriorSet, tasks, *, seed: int, workers: int = 1, executor=None, progress=None,
             **options) -> list[SceneSobol]:
    """:func:`scene_sobol` for each ``(scene, output[, times])`` task, in task
    order, on ``executor`` (or ``workers`` processes); ``progress`` is called
    once per task done."""
    return run_tasks(_run_one, sobol_jobs(tasks, seed, **options), workers=workers, executor=executor,
                     progress=progress, shared=priors, per_worker=PARCELS_PER_WORKER)


SOBOL_COLUMNS = ("kind", "aperture_mm", "grain_um", "qoi", "parameter", "S1", "S1_conf", "ST", "ST_conf",
                 *SETUP)


def indices_table(results: list[SceneSobol]):
    """The rows of sobol.csv (docs/commands.md): one per scene, QoI and active parameter."""
    import pandas as pd

    rows = []
    for r in results:
        if r.result is None:
            continue
        for j, name in enumerate(r.active):
            rows.append({**scene_columns(r.scene), "qoi": r.qoi, "parameter": name,
                         **{key: float(getattr(r.result, key)[j]) for key in ("S1", "S1_conf", "ST", "ST_conf")},
                         **setup_columns(r.scene)})
    return pd.DataFrame(rows, columns=SOBOL_COLUMNS)


def runs_table(results: list[SceneSobol]):
    """One row per scene and QoI: what was active, N reached, evaluations
    spent, the widest ST interval, the prior probability of the domain, notes."""
    import pandas as pd

    rows = []
    for r in results:
        res = r.result
        rows.append({**scene_columns(r.scene), "qoi": r.qoi, "active": " ".join(r.active),
                     "n_base": res.n_base if res else 0, "evaluations": res.evaluations if res else 0,
                     "max_ST_conf": float(np.nanmax(res.ST_conf)) if res else np.nan,
                     "converged": bool(res.converged) if res else False, "p_domain": r.p_domain,
                     "note": r.reason or ("; ".join(res.notes) if res else ""), **setup_columns(r.scene)})
    return pd.DataFrame(rows)


def second_order_table(results: list[SceneSobol]):
    import pandas as pd

    rows = []
    for r in results:
        if r.result is None or r.result.S2 is None:
            continue
        for i, a in enumerate(r.active):
            for j in range(i + 1, len(r.active)):
                rows.append({**scene_columns(r.scene), "qoi": r.qoi, "parameter_i": a, "parameter_j": r.active[j],
                             "S2": float(r.result.S2[i, j]), "S2_conf": float(r.result.S2_conf[i, j]),
                             **setup_columns(r.scene)})
    return pd.DataFrame(rows, columns=["kind", "aperture_mm", "grain_um", "qoi", "parameter_i", "parameter_j", "S2",
                                       "S2_conf", *SETUP])


def time_resolved_tasks(scenes, priors: PriorSet, n_times: int = 20):
    """(scene, "curve", times) for each scene: times over 1.1× the emptying
    time at the prior medians."""
    tasks = []
    for scene in scenes:
        held = _holding(priors, scene)
        t_end = 1.1 * float(model.qoi(scene, held)["t_empty"][0])
        if np.isfinite(t_end):
            tasks.append((scene, "curve", np.linspace(0.0, t_end, n_times + 1)[1:]))
    return tasks


def time_table(results: list[SceneSobol], tasks):
    """Rows of the time-resolved indices: output (mass, flow_rate), t_s."""
    import pandas as pd

    rows = []
    for r, task in zip(results, tasks):
        if r.result is None:
            continue
        times = task[2]
        n_t = times.size
        for o, output in enumerate(("mass", "flow_rate")):
            for i, t in enumerate(times):
                for j, name in enumerate(r.active):
                    rows.append({**scene_columns(r.scene), "output": output, "t_s": float(t), "parameter": name,
                                 **{key: float(getattr(r.result, key)[o * n_t + i, j])
                                    for key in ("S1", "S1_conf", "ST", "ST_conf")}, **setup_columns(r.scene)})
    return pd.DataFrame(rows, columns=["kind", "aperture_mm", "grain_um", "output", "t_s", "parameter", "S1", "S1_conf",
                                       "ST", "ST_conf", *SETUP])
