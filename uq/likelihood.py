"""The joint likelihood of a set of digitized curves.

Each curve is simulated at its own times for every parameter set of a batch
(all curves of a kind in one vectorized call, :func:`model.simulate_many`).
The mass residuals follow the priors file's noise model (:mod:`uq.noise`:
independent Gaussian, "iid", the default; an Ornstein–Uhlenbeck process
along each curve, "ou", correlation exp(−Δt/tcorr_<kind>), docs/guide/priors.md; or a
registered one), with standard deviation

* the point's own ``mass_sd`` where the file gives one, else the noise
  parameter of the curve's scene kind (``sigma_dry``, ``sigma_water``,
  ``sigma_mixture``, in grams in the priors file);
* with ``errors_in_variables``, and a ``time_sd`` on the point, inflated to
  σ² + (Q·σ_t)², Q the model's flow rate there (digitized points err in time
  as well as in mass).

A curve read as M/M0 (``mass_frac``) or as the mass that has left the silo
(``discharged_g``, docs/guide/curves.md) is compared with what was read: each parameter
set's own full-silo mass M0 turns its readings y into the mass they mean
(M0·y, M0 − y), so its residuals are in kg like the others', and the
density of M/M0 readings carries the Jacobian log M0 per point.

With a per-curve opening time (``t0`` in the priors, docs/guide/priors.md) the model is
evaluated at each curve's data time minus its ``t0[<curve id>]``: before the
opening the silo is full and still.  With a packing fraction per fill (a
per-curve ``phi``) each curve that has grains uses its own ``phi[<curve id>]``.  A Gaussian per-curve ``tare`` is
integrated out exactly (see :meth:`Likelihood._sequential`).

A parameter set outside the model's domain for any curve has log-likelihood
−inf; it never raises.
"""
from __future__ import annotations

import itertools
import warnings

import numpy as np

from silo_uq import model

from .curves import to_mass
from . import noise as noise_models
from .observables import OBSERVABLES
from .priors import PriorSet, per_curve_name

NOISE_UNIT_KG = 1e-3  # noise parameters are given in grams


def simulate_curves(curves, params, times=None):
    """:class:`model.SimulationResult` of each curve at its own data times
    (or at ``times``, one array per curve), for a batch of parameter sets:
    where ``params`` holds a curve's opening time
    ``t0[<curve id>]`` [s] the model runs at the data times less it (before
    it, the silo is full and still), and a curve's own packing fraction
    ``phi[<curve id>]`` takes the place of the shared ``phi``."""
    data_times = [c.time for c in curves] if times is None else times
    times, own = [], []
    for c, t in zip(curves, data_times):
        t0 = params.get(per_curve_name("t0", c.id))
        times.append(t if t0 is None else t - np.reshape(np.asarray(t0, dtype=float), (-1, 1)))
        own.append(own_params(c, params))
    return model.simulate_many([c.scene for c in curves], params, times, own=own)


def own_params(curve, params) -> dict:
    """A curve's own physical parameters in ``params`` under their model
    names (``phi`` from ``phi[<curve id>]``, where it has one)."""
    return {name: params[per_curve_name(name, curve.id)] for name in curve.scene.parameters
            if per_curve_name(name, curve.id) in params}


def curve_params(curve, params):
    """``params`` with a curve's own physical parameters in place of the shared ones."""
    own = own_params(curve, params)
    return params | own if own else params


def curve_initial_mass(curve, params):
    """M0 [kg] of a curve's full silo for a batch of parameter sets, (n,)."""
    return model.initial_mass(curve.scene, curve_params(curve, params))


def mass_as_read(curve, params):
    """A curve's readings as the mass in the silo [kg] (its ``mass``), for
    a curve read as M/M0 or as discharged mass converted with the median of
    the draws' own M0 rather than the nominal one: the data to show against
    the model's mass bands."""
    if curve.reading is None:
        return curve.mass
    return to_mass(curve.measured, curve.reading, float(np.nanmedian(curve_initial_mass(curve, params))))


def _batch_column(value, n):
    """A parameter's values as an (n,) float array."""
    value = np.asarray(value, dtype=float)
    return value if value.shape == (n,) else np.broadcast_to(value, (n,))


class SimulationMemo:
    """Each curve's model mass (and flow rate) at the parameter sets it was
    last evaluated at, to look up instead of simulating again: a Metropolis
    move of the noise parameters alone (σ, tcorr) proposes the current
    state's physics, opening times and fills, whose curves were simulated
    when the state was reached.  Keyed per curve by the exact bytes of its
    model inputs (its scene's parameters, its own φ, its t0), so a hit is the
    same computation; least recently used entries go first, beyond
    ``size`` per curve.  Shared by the likelihoods of one posterior (one
    per set of curves a move touches) through ``Likelihood.memo``.  Each
    curve's entries are rows of arrays, looked up and stored a batch at once."""

    def __init__(self, size: int = 512):
        self.size = size
        self._curves: dict[str, _CurveMemo] = {}

    def lookup(self, curve_id, keys, *, with_flow: bool = False) -> np.ndarray:
        """The slot of each key (−1 where there is none, or, ``with_flow``,
        none with the flow rate), marking them used."""
        memo = self._curves.get(curve_id)
        return np.full(len(keys), -1) if memo is None else memo.lookup(keys, with_flow)

    def rows(self, curve_id, slots):
        """(model observations (len(slots), points), flow rates or None, valid (len(slots),)) at ``slots``."""
        memo = self._curves[curve_id]
        return (memo.predicted[slots], None if memo.flow is None else memo.flow[slots], memo.valid[slots])

    def store(self, curve_id, keys, predicted, flow, valid) -> None:
        """Keep a batch of a curve's evaluations (``flow`` None without the flow rate)."""
        memo = self._curves.get(curve_id)
        if memo is None:
            memo = self._curves[curve_id] = _CurveMemo(self.size, predicted.shape[1])
        memo.store(keys, predicted, flow, valid)


class _CurveMemo:
    """One curve's entries of a :class:`SimulationMemo`: ``size`` rows of arrays and the slot of each key."""

    def __init__(self, size, points):
        self.slot_of: dict[bytes, int] = {}
        self.key_of: list = [None] * size
        self.last_used = np.full(size, -1)  # the lookup or store that last touched each slot; −1 for a free one
        self.clock = 0
        self.predicted = np.empty((size, points))
        self.flow = None
        self.has_flow = np.zeros(size, dtype=bool)
        self.valid = np.zeros(size, dtype=bool)

    def lookup(self, keys, with_flow):
        slots = np.fromiter(map(self.slot_of.get, keys, itertools.repeat(-1)), dtype=int, count=len(keys))
        if with_flow:
            slots = np.where((slots >= 0) & self.has_flow[slots], slots, -1)
        self.clock += 1
        self.last_used[slots[slots >= 0]] = self.clock
        return slots

    def store(self, keys, predicted, flow, valid):
        size = self.last_used.size
        keys, predicted, valid = keys[-size:], predicted[-size:], valid[-size:]  # a batch larger than the memo
        self.clock += 1
        slots = np.argsort(self.last_used, kind="stable")[:len(keys)]  # the free, then the least recently used
        slot_of, key_of = self.slot_of, self.key_of
        for slot, key in zip(slots.tolist(), keys):
            old = key_of[slot]
            if slot_of.get(old) == slot:  # the slot's key, unless stored again since (never None's)
                del slot_of[old]
            slot_of[key], key_of[slot] = slot, key
        self.last_used[slots] = self.clock
        self.predicted[slots], self.valid[slots] = predicted, valid
        self.has_flow[slots] = flow is not None
        if flow is not None:
            if self.flow is None:
                self.flow = np.zeros_like(self.predicted)
            self.flow[slots] = flow[-size:]


class Likelihood:
    """Log-likelihood of ``curves`` as a function of a batch of parameter sets.

    Curves whose scene lies outside the model's domain for every prior draw
    are left out with a warning (``excluded`` lists them with the reason).
    With a :class:`SimulationMemo` as ``memo``, curves already simulated at
    a parameter set are looked up.
    """

    memo: SimulationMemo | None = None

    def __init__(self, curves, priors: PriorSet, *, errors_in_variables: bool = False, measured=None):
        self.priors = priors
        self.errors_in_variables = errors_in_variables
        self.excluded: list[tuple[str, str]] = []
        kept = []
        for curve in curves:
            reason = priors.outside_reason(curve.scene)
            if reason:
                self.excluded.append((curve.id, reason))
                warnings.warn(f"curve {curve.id!r} left out: {reason}", stacklevel=2)
            else:
                kept.append(curve)
        if not kept:
            raise ValueError("no curve left to calibrate against (every scene is outside the model's domain)")
        self.curves = kept
        self._setup_measured(measured, priors)
        needed = sorted({name for c in kept for name in c.scene.parameters} | self.measured_parameters)
        missing = [name for name in needed if name not in priors]
        if missing:
            raise ValueError(f"the priors lack {', '.join(missing)}, which the curves' scenes need")
        #: Per curve, (observable name, the rows of the curve that read it), in the order of the observations.
        self._gather = [[(name, c.observed(name)[0]) for name in c.observables] for c in kept]
        blocks = [(i, c, name, *c.observed(name)) for i, c in enumerate(kept) for name in c.observables]
        #: What each observation read (SI: kg, or M/M0 for ``mass_frac``; kg/s; m; docs/guide/curves.md).
        self.observed = np.concatenate([values for *_, values, _ in blocks])
        self.known_variance = np.concatenate([sd for *_, sd in blocks]) ** 2
        #: For each observation, the id of its curve and its observable (the ``point`` axis of the
        #: pointwise log-likelihood and its ``observable`` coordinate).
        self.point_curve = np.concatenate([[c.id] * rows.size for _, c, _, rows, _, _ in blocks])
        self.point_observable = np.concatenate([[name] * rows.size for _, _, name, rows, _, _ in blocks])
        kinds = np.concatenate([[c.scene.kind] * rows.size for _, c, _, rows, _, _ in blocks])
        own_sd = np.isfinite(self.known_variance)
        is_mass = self.point_observable == "mass"
        #: Each σ the observations without their own sd need (``sigma_<kind>``, ``sigma_flow_<kind>``, ...), with
        #: its observations and its factor to SI.
        self._noise_of_point = {}
        for o in OBSERVABLES:
            for k in model.KINDS:
                points = (self.point_observable == o.name) & (kinds == k) & ~own_sd
                if points.any():  # both levels share one σ (one camera)
                    earlier = self._noise_of_point.get(o.noise_name(k), (False, o.to_si))[0]
                    self._noise_of_point[o.noise_name(k)] = (points | earlier, o.to_si)
        self.noise_names = list(self._noise_of_point)
        missing = [n for n in self.noise_names if n not in priors]
        if missing:
            raise ValueError(f"the priors lack the noise parameter(s) {', '.join(missing)} (observations without "
                             "their own sd column need one per observable and scene kind)")
        #: The observation model of the masses (:mod:`uq.noise`) and the priors-file names of its own parameters;
        #: flow rates and levels are independent Gaussian readings.
        self.noise = noise_models.get(priors.noise_model)
        gaps = [np.concatenate([[np.inf], np.diff(c.time[rows])]) if name == "mass" else np.full(rows.size, np.inf)
                for _, c, name, rows, _, _ in blocks]
        self._gap = np.concatenate(gaps)
        self._setup_noise(kept, kinds, is_mass, priors)
        #: The Gaussian prior of each curve's tare [kg] (mean, sd), integrated out; None without one.
        tare = priors.per_curve.get("tare")
        self.tare = None if tare is None else (tare.args["mean"] * NOISE_UNIT_KG, tare.args["sd"] * NOISE_UNIT_KG)
        #: The coordinate of each timed curve's opening time, ``t0[<curve id>]``; () without a t0 prior
        #: (a steady flow-rate table has no opening).
        self._t0 = ({i: per_curve_name("t0", c.id) for i, c in enumerate(kept) if not c.steady}
                    if "t0" in priors.per_curve else {})
        self.t0_names = tuple(self._t0.values())
        #: Per curve, its own physical parameters (name → coordinate, e.g. phi → ``phi[<curve id>]``).
        self.own = [{name: per_curve_name(name, c.id) for name in c.scene.parameters if name in priors.per_curve}
                    for c in kept]
        # per curve, the coordinates its model reads (the memo's key)
        self._inputs = [[own.get(name, name) for name in c.scene.parameters] + ([self._t0[i]] if i in self._t0 else [])
                        for i, (c, own) in enumerate(zip(kept, self.own))]
        lengths = np.array([sum(rows.size for _, rows in gather) for gather in self._gather])
        self._lengths = lengths.tolist()  # observations of each curve
        self._starts = np.cumsum(lengths) - lengths  # first observation of each curve
        time_sd = np.concatenate([c.time_sd[rows] if name == "mass" and c.time_sd is not None else np.zeros(rows.size)
                                  for _, c, name, rows, _, _ in blocks])
        self.time_variance = time_sd**2 if errors_in_variables else None
        self.n_curve_points = self.observed.size
        if self.measured is not None:
            self.point_curve = np.concatenate([self.point_curve, [r.label for r in self.measured]])
            self.point_observable = np.concatenate([self.point_observable, [r.qoi for r in self.measured]])
        #: Observations in all: the curves' points, then the measured QoIs.
        self.n_points = self.point_curve.size
        #: The curves read as M/M0 or as discharged mass, with their mass observations (each curve's first):
        #: compared through each parameter set's own full-silo mass M0.
        self._converted = [(i, slice(start, start + len(c))) for i, (c, start) in enumerate(zip(kept, self._starts))
                           if c.measured not in (None, "mass_g")]
        #: How a tare on the reading enters an observation: +1 on a mass, −1 where the discharged mass was read,
        #: 0 on a flow rate or a level.
        self._tare_sign = np.concatenate([np.full(rows.size, 0.0 if name != "mass" else
                                                  -1.0 if c.measured == "discharged_g" else 1.0)
                                          for _, c, name, rows, _, _ in blocks])

    def _setup_measured(self, measured, priors):
        """Keep the measured QoIs (:class:`~uq.measured.MeasuredQois`) whose
        scene lies inside the model's domain for some prior draw, and find
        the coordinate of their packing fraction: the shared ``phi``, or with
        a packing fraction per fill the population's mean (a measured scene
        is a fill of its own, taken at the average fill)."""
        import dataclasses

        #: The measured QoIs observed beside the curves (None without any).
        self.measured = None
        self._measured_phi = "phi"
        self.measured_parameters: set = set()
        if measured is None or not len(measured):
            return
        kept = []
        for row in measured:
            reason = priors.outside_reason(row.scene)
            if reason:
                self.excluded.append((row.label, reason))
                warnings.warn(f"measured {row.qoi} of {row.label!r} left out: {reason}", stacklevel=3)
            else:
                kept.append(row)
        if not kept:
            return
        self.measured = dataclasses.replace(measured, rows=tuple(kept))
        names = {name for row in kept for name in row.scene.parameters}
        fill = priors.per_curve.get("phi")
        if "phi" in names and fill is not None:
            self._measured_phi = fill.hyper["mean"] if "mean" in fill.hyper else float(fill.args["mean"])
            names = (names - {"phi"}) | ({self._measured_phi} if isinstance(self._measured_phi, str) else set())
        #: The parameters the measured QoIs read.
        self.measured_parameters = names

    def measured_params(self, params):
        """``params`` with the packing fraction of the measured scenes as ``phi``."""
        if self._measured_phi == "phi" or not any("phi" in r.scene.parameters for r in self.measured):
            return params
        phi = self._measured_phi
        return params | {"phi": params[phi] if isinstance(phi, str) else phi}

    def measured_pointwise(self, params) -> np.ndarray:
        """Log-density of each measured QoI, (n, rows); (n, 0) without any."""
        if self.measured is None:
            n = max((np.size(v) for v in params.values()), default=1)
            return np.zeros((n, 0))
        return self.measured.pointwise(self.measured_params(params))

    def _setup_noise(self, kept, kinds, is_mass, priors):
        """Check that the noise model describes every curve's masses and that
        the priors hold its parameters; per parameter, the masses it applies to."""
        for c in kept:
            if c.mass is not None:
                self.noise.check(c)
        if "tare" in priors.per_curve and not self.noise.gaussian:
            raise ValueError(f"the tare is integrated out under Gaussian noise only; the noise model "
                             f"{self.noise.name!r} is not Gaussian (remove the tare prior or choose iid or ou)")
        present = [k for k in model.KINDS if np.any(is_mass & (kinds == k))]
        #: The noise model's own parameters the masses need (``tcorr_<kind>``, ...), and their observations.
        self.noise_model_parameters = [n for k in present for n in noise_models.parameter_names(self.noise, k)]
        missing = [n for n in self.noise_model_parameters if n not in priors]
        if missing:
            raise ValueError(f"the priors lack {', '.join(missing)}, which the {self.noise.name} noise model needs "
                             "(one per scene kind; priors/gauge.toml has the OU model's tcorr_<kind> in s)")
        #: Per base name of the noise model's parameters: their priors-file names, and which of them each point
        #: takes (0 a point it does not apply to, which takes 1; i for the i-th name).
        self._noise_parameter_of_point = {}
        for base in self.noise.PARAMETERS:
            which = np.zeros(kinds.size, dtype=int)
            for i, k in enumerate(present, start=1):
                which[is_mass & (kinds == k)] = i
            self._noise_parameter_of_point[base] = ([f"{base}_{k}" for k in present], which)

    def noise_parameters(self, kind: str) -> tuple[str, ...]:
        """The noise parameters of the curves of ``kind``: each observable's σ and the noise model's own
        (``tcorr_<kind>``, ...)."""
        return tuple(o.noise_name(kind) for o in OBSERVABLES) + noise_models.parameter_names(self.noise, kind)

    @property
    def parameters(self) -> tuple[str, ...]:
        """Every parameter the likelihood depends on (physical, in the
        registry's order, then noise, then each curve's t0)."""
        used = {name for c, own in zip(self.curves, self.own) for name in c.scene.parameters if name not in own}
        used |= self.measured_parameters
        per_fill = tuple(coordinate for own in self.own for coordinate in own.values())
        return (tuple(n for n in model.registry.parameter_limits() if n in used) + tuple(self.noise_names)
                + tuple(self.noise_model_parameters) + self.t0_names + per_fill)

    def simulate(self, params):
        """:class:`model.SimulationResult` of every kept curve, in order."""
        return simulate_curves(self.curves, params)

    def _model_inputs(self, params, n):
        """Per curve, per row, the bytes of what the curve's model reads (its
        scene's parameters, its own φ where it has one, its t0)."""
        columns = {name: _batch_column(params[name], n) for names in self._inputs for name in names}
        keys = []
        for names in self._inputs:
            rows = np.ascontiguousarray(np.column_stack([columns[name] for name in names]))
            keys.append(rows.view(np.dtype((np.void, rows.dtype.itemsize * len(names)))).ravel().tolist())
        return keys

    def _predicted(self, i, result):
        """Curve ``i``'s observations as the model predicts them from its
        simulation ``result`` (n, its observations), and its flow rate at its
        masses (0 at the others: the time error enters the masses only)."""
        gather = self._gather[i]
        predicted = np.concatenate([getattr(result, name)[:, rows] for name, rows in gather], axis=1)
        if self.time_variance is None:
            return predicted, None
        flow = np.concatenate([result.flow_rate[:, rows] if name == "mass" else np.zeros((result.valid.size, rows.size))
                               for name, rows in gather], axis=1)
        return predicted, flow

    def _model(self, params, n):
        """The model's prediction of every observation, (n, n_points), its
        flow rate [kg/s] at the masses (None unless ``time_variance`` needs
        it), and which rows are inside the domain (n,); through ``memo`` if set."""
        flows = self.time_variance is not None
        if self.memo is None:
            results = self.simulate(params)
            parts = [self._predicted(i, r) for i, r in enumerate(results)]
            return (np.concatenate([p[0] for p in parts], axis=1),
                    np.concatenate([p[1] for p in parts], axis=1) if flows else None,
                    np.all([r.valid for r in results], axis=0))
        keys = self._model_inputs(params, n)
        slots = [self.memo.lookup(c.id, k, with_flow=flows) for c, k in zip(self.curves, keys)]
        found = np.min(slots, axis=0) >= 0  # a row any curve lacks is simulated for all
        missing = np.flatnonzero(~found)
        parts = []
        simulated = self.simulate({name: v[missing] if np.ndim(v) else v for name, v in params.items()}) \
            if missing.size else None
        for i, (c, curve_keys, curve_slots) in enumerate(zip(self.curves, keys, slots)):
            if simulated is None:  # every row found
                parts.append(self.memo.rows(c.id, curve_slots))
                continue
            predicted, flow = np.empty((n, self._lengths[i])), np.zeros((n, self._lengths[i])) if flows else None
            valid = np.empty(n, dtype=bool)
            if found.any():
                predicted[found], memo_flow, valid[found] = self.memo.rows(c.id, curve_slots[found])
                if flows:
                    flow[found] = memo_flow
            predicted[missing], new_flow = self._predicted(i, simulated[i])
            valid[missing] = simulated[i].valid
            if flows:
                flow[missing] = new_flow
            self.memo.store(c.id, [curve_keys[row] for row in missing], predicted[missing],
                            flow[missing] if flows else None, valid[missing])
            parts.append((predicted, flow, valid))
        return (np.concatenate([p[0] for p in parts], axis=1),
                np.concatenate([p[1] for p in parts], axis=1) if flows else None,
                np.all([p[2] for p in parts], axis=0))

    def _residuals(self, params):
        """Data minus model [kg] and each point's noise variance [kg²], both
        (n, n_points), which parameter sets are inside the domain, and the
        log-Jacobian [per point] of the readings given as M/M0 (residuals of
        readings y are M0·y − M, in kg; 0 for the others)."""
        n = max((np.size(v) for v in params.values()), default=1)
        mass, flow, valid = self._model(params, n)
        data = np.broadcast_to(self.observed, mass.shape)
        log_jacobian = 0.0
        if self._converted:
            data, log_jacobian = data.copy(), np.zeros(mass.shape)
            for i, points in self._converted:
                measured, m0 = self.curves[i].measured, curve_initial_mass(self.curves[i], params)
                data[:, points] = to_mass(measured, self.observed[points], m0[:, None])
                if measured == "mass_frac":
                    log_jacobian[:, points] = np.log(m0)[:, None]
        variance = np.broadcast_to(self.known_variance, mass.shape).copy()
        for name, (points, to_si) in self._noise_of_point.items():
            sigma = np.broadcast_to(np.asarray(params[name], dtype=float), (n,)) * to_si
            with np.errstate(over="ignore"):  # a σ proposed far out: an infinite variance, density 0
                variance[:, points] = (sigma**2)[:, None]
        if self.time_variance is not None:
            variance = variance + flow**2 * self.time_variance
        return data - mass, variance, valid, log_jacobian

    def pointwise(self, params, *, with_tare: bool = False):
        """Log-density of each observation (n, n_points) for a batch of
        parameter sets (name → (n,) array): each curve's points given the
        earlier points of its curve, then the measured QoIs; −inf where a
        set is outside the domain of any curve or measured scene.  With
        ``with_tare``, also the mean and sd [g] of each curve's tare given
        the parameters, (n, curves) each (see :meth:`tare_posterior`)."""
        out = self._curves_pointwise(params, with_tare=with_tare)
        ll = out[0] if with_tare else out
        if self.measured is not None:
            ll = np.concatenate([ll, self.measured_pointwise(params)], axis=1)
            ll = np.where(np.all(np.isfinite(ll), axis=1, keepdims=True), ll, -np.inf)
        return (ll, *out[1:]) if with_tare else ll

    def _curves_pointwise(self, params, *, with_tare: bool = False):
        """The curves' part of :meth:`pointwise` (n, n_curve_points), with the tares' as there."""
        residual, variance, valid, reading_jacobian = self._residuals(params)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            e, a, log_jacobian = self._whitened(residual, variance, params)
            a = None if a is None else a * self._tare_sign
            ll = self._sequential(e, a, log_jacobian + reading_jacobian)
        ok = valid & np.all(np.isfinite(ll), axis=1)
        ll = np.where(ok[:, None], ll, -np.inf)
        return (ll, *self._tare_given(e, a)) if with_tare else ll

    def _whitened(self, residual, variance, params):
        """The residuals whitened along each curve by the noise model: ``e``
        (n, N), independent with the model's unit density given the tare;
        ``a``, how a unit tare enters ``e`` (the whitening is linear; None
        without a tare); and log|de/dr| per point."""
        scale = np.sqrt(variance)
        n = residual.shape[0]
        values = {}
        for base, (names, which) in self._noise_parameter_of_point.items():
            columns = np.ones((n, len(names) + 1))
            for i, name in enumerate(names, start=1):
                columns[:, i] = params[name]
            values[base] = columns[:, which]
        if self.tare is None:  # no tare to enter e: a is never read
            e, log_jacobian = self.noise.whiten(residual / scale, self._gap, values)
            return e, None, log_jacobian - np.log(scale)
        # the residuals and a unit tare whitened in one call: the noise model's coefficients are computed once
        both = np.empty((2,) + residual.shape)
        np.divide(residual, scale, out=both[0])
        np.divide(1.0, scale, out=both[1])
        both, log_jacobian = self.noise.whiten(both, self._gap, values)
        return both[0], both[1], log_jacobian[0] - np.log(scale)

    def _sequential(self, e, a, log_jacobian):
        """log p(r_i | r_1..r_{i−1}) of each point along its curve (docs/guide/priors.md).

        With a Gaussian tare T ~ N(μ, s²) per curve, e = a·T + η (η i.i.d.
        N(0, 1)) is a Bayesian linear regression in T along the curve: the
        predictive of e_i given the earlier points of its curve is
        N(a_i m_{i−1}, a_i²/P_{i−1} + 1) with precision P = 1/s² + Σ a_j² and
        mean m = (μ/s² + Σ a_j e_j)/P over the earlier points, both running
        sums: T is integrated out exactly, in O(n)."""
        if self.tare is None:
            return self.noise.logpdf(e) + log_jacobian
        a = np.broadcast_to(a, e.shape)
        precision, m = self._tare_update(self._earlier_in_curve(a * a), self._earlier_in_curve(a * e))
        predictive = a * a / precision + 1.0
        return -0.5 * ((e - a * m) ** 2 / predictive + np.log(2 * np.pi * predictive)) + log_jacobian

    def _earlier_in_curve(self, x):
        """Σ of x over the earlier points of each point's curve, (n, N)."""
        total = np.empty((x.shape[0], x.shape[1] + 1))
        total[:, 0] = 0.0
        np.cumsum(x, axis=1, out=total[:, 1:])
        return total[:, :-1] - np.repeat(total[:, self._starts], self._lengths, axis=1)

    def __call__(self, params) -> np.ndarray:
        """Log-likelihood (n,) of a batch of parameter sets (name → (n,) array)."""
        return self.pointwise(params).sum(axis=1)

    def per_curve(self, params) -> np.ndarray:
        """Log-likelihood of each kept curve, (n, curves): the curves and the
        measured QoIs are independent given the parameters, so these and
        :meth:`measured_pointwise` sum to :meth:`__call__`."""
        return np.add.reduceat(self._curves_pointwise(params), self._starts, axis=1)

    def tare_posterior(self, params):
        """Mean and sd [g] of each curve's tare given the other parameters,
        each (n, curves): the exact Gaussian conditional, from which the tare
        of every posterior draw is drawn for the report."""
        return self._curves_pointwise(params, with_tare=True)[1:]

    def _tare_given(self, e, a):
        if self.tare is None:
            raise ValueError("the priors give no tare")
        a = np.broadcast_to(a, e.shape)
        precision, m = self._tare_update(np.add.reduceat(a * a, self._starts, axis=1),
                                         np.add.reduceat(a * e, self._starts, axis=1))
        return m / NOISE_UNIT_KG, 1.0 / np.sqrt(precision) / NOISE_UNIT_KG

    def _tare_update(self, sum_aa, sum_ae):
        """Precision [kg⁻²] and mean [kg] of the tare given the points summed
        (Σ a², Σ a·e), from its N(μ, s²) prior: the conjugate update."""
        mean, sd = self.tare
        precision = 1.0 / sd**2 + sum_aa
        return precision, (mean / sd**2 + sum_ae) / precision
