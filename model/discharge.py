"""The public entry points: :func:`simulate` (curves) and :func:`qoi`
(quantities of interest without a curve), vectorized over parameter batches."""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .batch import Domain, as_batch
from .scene import Scene
from .stack import stack_of

QOI_NAMES = ("t_surge", "flow_ratio", "t_empty", "q_initial")
#: The unit of each QoI (docs/api.rst; "" for the dimensionless ratio).
QOI_UNITS = {"t_surge": "s", "flow_ratio": "", "t_empty": "s", "q_initial": "kg/s"}


@dataclass(frozen=True)
class SimulationResult:
    """Discharge curves of a batch of n parameter sets at times ``t``.

    ``mass`` [kg], ``flow_rate`` [kg/s] = −dM/dt, ``level_grains`` h_s and
    ``level_liquid`` h_l [m] are (n, len(t)); ``t_surge`` and ``t_empty`` [s]
    are (n,), ``t_surge`` NaN for dry and water scenes.  Entries outside the
    model's domain are NaN with ``valid`` False and a one-line ``reason``.
    """

    scene: Scene
    t: np.ndarray
    mass: np.ndarray
    flow_rate: np.ndarray
    level_grains: np.ndarray
    level_liquid: np.ndarray
    t_surge: np.ndarray
    t_empty: np.ndarray
    valid: np.ndarray
    reason: np.ndarray


class QoIResult(dict):
    """``{"t_surge", "flow_ratio", "t_empty", "q_initial"}`` → (n,) arrays,
    NaN where not defined, with the batch's ``valid`` and ``reason``."""

    def __init__(self, values, valid, reason):
        super().__init__(values)
        self.valid = valid
        self.reason = reason


def qoi_parameters(scene: Scene, name: str) -> tuple[str, ...]:
    """The parameters that can change QoI ``name`` of ``scene``; () where the
    QoI is not defined for the scene's kind (t_surge and flow_ratio of dry
    and water scenes)."""
    if name not in QOI_NAMES:
        raise ValueError(f"unknown quantity of interest {name!r}; expected one of {', '.join(QOI_NAMES)}")
    return scene.physics.QOI_PARAMETERS.get(name, ())


def _domain(scene, p, n):
    domain = Domain(n)
    domain.require_within(p, scene.physics.LIMITS)
    with np.errstate(all="ignore"):  # the kind's checks see the non-finite entries already refused
        scene.physics.check(scene, p, domain)
    return domain


def initial_mass(scene: Scene, params) -> np.ndarray:
    """M(0) [kg] of a full silo, (n,): set by the fill alone, so it is
    defined even where the discharge itself is outside the domain."""
    p, n = as_batch(scene, params)
    return np.broadcast_to(scene.physics.initial_mass(scene, p), (n,)).copy()


def _refuse_non_finite(domain, arrays) -> None:
    """Entries inside the domain whose results still over- or underflow
    (e.g. C_d = 1e-300) are refused too: never a NaN or inf marked valid."""
    bad = np.zeros(domain.valid.shape, dtype=bool)
    for a in arrays:
        a = np.asarray(a)
        bad |= ~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)
    domain.refuse(bad, lambda i: "the parameters drive the model out of floating-point range (overflow or underflow)")


def qoi(scene: Scene, params, *, nodes: int | None = None) -> QoIResult:
    """The quantities of interest of ``scene`` for a batch of parameter sets.

    Parameters
    ----------
    scene : Scene
    params : mapping of str to float or (n,) array
        At least ``scene.parameters``; extra names are ignored.
    nodes : int, optional
        Gauss–Legendre nodes of the mixture's t_surge quadrature (default
        ``mixture.QOI_NODES``, ~1e-14 relative error); dry and water are exact.

    Returns
    -------
    QoIResult
        ``t_surge`` [s], ``flow_ratio`` [–], ``t_empty`` [s], ``q_initial``
        [kg/s], each (n,); no curve is built.
    """
    p, n = as_batch(scene, params)
    domain = _domain(scene, p, n)
    out = {name: np.full(n, np.nan) for name in QOI_NAMES}
    if domain.valid.any():
        with np.errstate(all="ignore"):
            values = scene.physics.qoi(scene, domain.substitute_invalid(p), nodes)
        _refuse_non_finite(domain, values.values())
        for name, value in values.items():
            out[name] = np.where(domain.valid, value, np.nan)
    return QoIResult(out, domain.valid, domain.reason)


def flow_at_level(scene: Scene, params, levels) -> np.ndarray:
    """Mixture flow rate Q [kg/s] as a function of the grain level h_s [m]
    (paper Fig. 7c), (n, len(levels)); NaN where the parameter set is outside
    the domain.  Only defined for mixture scenes."""
    if not hasattr(scene.physics, "flow_at_level"):
        raise ValueError(f"Q(h_s) is defined for mixture scenes, not {scene.kind}")
    levels = np.asarray(levels, dtype=float)
    if levels.ndim != 1 or np.any(levels < 0) or np.any(levels > scene.fill_grains):
        raise ValueError(f"levels must be a 1-D array within [0, {scene.fill_grains}] m")
    p, n = as_batch(scene, params)
    domain = _domain(scene, p, n)
    if not domain.valid.any():
        return np.full((n, levels.size), np.nan)
    with np.errstate(all="ignore"):
        q = scene.physics.flow_at_level(scene, domain.substitute_invalid(p), np.broadcast_to(levels, (n, levels.size)))
    return np.where(domain.valid[:, None], q, np.nan)


def simulate_many(scenes, params, times, *, own=None, nodes: int | None = None) -> list[SimulationResult]:
    """:func:`simulate` of each scene at its own times, for one batch of
    parameter sets shared by all scenes, as few vectorized calls (one per
    kind) instead of one per scene.

    Parameters
    ----------
    scenes : sequence of Scene
    params : mapping of str to float or (n,) array
        At least the parameters of every kind present.
    times : sequence of arrays
        Times [s] of each scene, (m_i,) or (n, m_i) (one row per parameter
        set, e.g. shifted by each set's opening time).
    own : sequence of mappings, optional
        Per scene, parameters that scene has of its own (e.g. the packing
        fraction of its fill), taking the place of those in ``params``.

    Returns
    -------
    list of SimulationResult, one per scene, each (n, len(times[i])).
    """
    if len(scenes) != len(times):
        raise ValueError(f"{len(scenes)} scenes but {len(times)} time arrays")
    times = [np.asarray(t, dtype=float) for t in times]
    results: list = [None] * len(scenes)
    for of_kind in _same_physics(scenes):
        for idx in _width_groups(tuple(of_kind), tuple(times[i].shape[-1] for i in of_kind)):
            _simulate_stacked(scenes, params, times, own, nodes, idx, results)
    return results


#: The fixed cost of one stacked call, in evaluated points per parameter set
#: (a few milliseconds of Python and numpy overhead): what a split must save.
CALL_OVERHEAD_POINTS = 60


def width_groups(indices, widths):
    """``indices`` (scenes of one kind) split into groups of similar width,
    each simulated as one stack padded to its widest: the split that
    minimizes the padded points plus :data:`CALL_OVERHEAD_POINTS` per group
    (dynamic programming over the widths in order).  One stack of a long
    curve and many short ones would evaluate every short one at the long
    one's width."""
    order = np.argsort(widths, kind="stable")
    w = np.asarray(widths)[order]
    best, cut = [0.0] + [np.inf] * len(w), [0] * (len(w) + 1)
    for end in range(1, len(w) + 1):  # best[end]: the cheapest split of the first `end` (by width)
        for begin in range(end):
            cost = best[begin] + (end - begin) * w[end - 1] + CALL_OVERHEAD_POINTS
            if cost < best[end]:
                best[end], cut[end] = cost, begin
    groups, end = [], len(w)
    while end:
        groups.append(sorted(indices[j] for j in order[cut[end]:end]))
        end = cut[end]
    return groups[::-1]


@functools.lru_cache(maxsize=256)
def _width_groups(indices: tuple, widths: tuple) -> tuple:
    """:func:`width_groups`, remembered: a sampler asks the same split at every evaluation."""
    return tuple(tuple(group) for group in width_groups(indices, widths))


def _stacked(scenes, params, own, idx):
    """The scenes ``idx`` (one kind and variant) as one :class:`~.stack.SceneStack`
    with the batch's parameters (each scene's ``own`` in place of the
    shared ones) repeated for each: (stack, stacked params, n)."""
    names = scenes[idx[0]].parameters

    def of_scene(i):  # the stack's parameters for scene i, its own in place of the shared
        mine = own[i] if own else {}
        return {name: mine[name] if name in mine else params[name] for name in names if name in mine or name in params}

    batches = [as_batch(scenes[i], of_scene(i)) for i in idx]
    n = batches[0][1]
    return (stack_of(tuple(scenes[i] for i in idx), n),
            {k: np.concatenate([p[k] for p, _ in batches]) for k in names}, n)


def _same_physics(scenes):
    """The indices of ``scenes`` grouped by (kind, variant), in first-seen order."""
    physics = [(s.kind, s.variant) for s in scenes]
    return [[i for i, p in enumerate(physics) if p == key] for key in dict.fromkeys(physics)]


def qoi_many(scenes, params, *, own=None, nodes: int | None = None) -> list[QoIResult]:
    """:func:`qoi` of each scene for one batch of parameter sets shared by
    all scenes (``own``: per scene, parameters of its own, as in
    :func:`simulate_many`), one vectorized call per kind."""
    results: list = [None] * len(scenes)
    for idx in _same_physics(scenes):
        stack, stacked_params, n = _stacked(scenes, params, own, idx)
        stacked = qoi(stack, stacked_params, nodes=nodes)
        for j, i in enumerate(idx):
            rows = slice(j * n, (j + 1) * n)
            results[i] = QoIResult({name: value[rows] for name, value in stacked.items()}, stacked.valid[rows],
                                   stacked.reason[rows])
    return results


def _simulate_stacked(scenes, params, times, own, nodes, idx, results):
    """Simulate the scenes ``idx`` (one kind) as one stack into ``results``."""
    stack, stacked_params, n = _stacked(scenes, params, own, idx)
    width = max(times[i].shape[-1] for i in idx)
    padded = np.empty((n * len(idx), width))
    for j, i in enumerate(idx):  # each scene's times, its last repeated out to the stack's width
        block, m = padded[j * n:(j + 1) * n], times[i].shape[-1]
        block[:, :m] = times[i]
        block[:, m:] = times[i][..., -1:]
    stacked = simulate(stack, stacked_params, padded, nodes=nodes)
    for j, i in enumerate(idx):
        rows, cols = slice(j * n, (j + 1) * n), slice(0, times[i].shape[-1])
        results[i] = SimulationResult(
            scene=scenes[i], t=times[i], mass=stacked.mass[rows, cols], flow_rate=stacked.flow_rate[rows, cols],
            level_grains=stacked.level_grains[rows, cols], level_liquid=stacked.level_liquid[rows, cols],
            t_surge=stacked.t_surge[rows], t_empty=stacked.t_empty[rows], valid=stacked.valid[rows],
            reason=stacked.reason[rows])


def simulate(scene: Scene, params, t, *, nodes: int | None = None) -> SimulationResult:
    """Discharge curves M(t), Q(t), h_s(t), h_l(t) for a batch of parameter sets.

    Parameters
    ----------
    scene : Scene
    params : mapping of str to float or (n,) array
        At least ``scene.parameters``; extra names are ignored.
    t : array of float, (m,) or (n, m)
        Times [s] since the orifice opened, shared by the batch or one row
        per parameter set; any order, repeats allowed.
        Before the opening (t < 0) the silo is full and still: M = M0, Q = 0.
    nodes : int, optional
        Gauss–Legendre nodes per panel of the mixture's time table.

    Raises
    ------
    ValueError
        For a missing parameter or times that are not finite.  A
        parameter set outside the domain does not raise: it is NaN, not valid.
    """
    t = np.asarray(t, dtype=float)
    p, n = as_batch(scene, params)
    if t.ndim not in (1, 2) or (t.ndim == 2 and t.shape[0] != n):
        raise ValueError(f"t must be an array of times (m,) or one row per parameter set ({n}, m), got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t must hold finite times [s]")
    given, waiting = t, t < 0  # before the opening
    t = np.maximum(t, 0.0)
    domain = _domain(scene, p, n)
    t_grid = np.broadcast_to(t, (n, t.shape[-1]))
    nan_curve = np.full(t_grid.shape, np.nan)
    out = {
        "mass": nan_curve,
        "flow_rate": nan_curve,
        "level_grains": nan_curve,
        "level_liquid": nan_curve,
        "t_surge": np.full(n, np.nan),
        "t_empty": np.full(n, np.nan),
    }
    if domain.valid.any():
        with np.errstate(all="ignore"):
            values = scene.physics.curve(scene, domain.substitute_invalid(p), t_grid, nodes)
        _refuse_non_finite(domain, [values["t_empty"], values["mass"], values["flow_rate"]])
        if waiting.any():
            values["flow_rate"] = np.where(waiting, 0.0, values["flow_rate"])
        keep = domain.valid
        out = values if keep.all() else {k: np.where(keep[:, None] if v.ndim == 2 else keep, v, np.nan)
                                         for k, v in values.items()}
    return SimulationResult(scene=scene, t=given, valid=domain.valid, reason=domain.reason, **out)
