"""Measured quantities of interest as observations of the model (docs/guide/measured.md).

A measured.csv (``silo-uq surge``'s output, or a table digitized from a
paper's Fig. 4a) given to ``calibrate``, ``study`` or ``compare`` as
``--measured`` adds one observation per row: the model's QoI at the row's
scene, compared with the row's mean under a Gaussian of the row's sd,

    log p(mean | θ) = log N(mean; q(scene, θ), sd²),

q computed without building a curve where the QoI allows it
(:func:`model.qoi`), and from the mass at three times where it is a mean
over windows (:func:`model_qois`).  Two flow ratios are told apart: the
model's instantaneous ``flow_ratio`` Q_l(t_surge⁺)/Q_m(t_surge⁻) and
``flow_ratio_window``, the ratio of the mean flow rates over ``window_s``
seconds either side of the break (what ``surge`` measures on a curve).

A row names its scene by ``kind``, ``aperture_mm``, ``grain_um`` and the
set-up columns of a curve file (empty: the paper's set-up); its ``curve``
may be empty.  A study (:class:`~uq.study.Study`) refuses a row whose
curve is also among its curves: it is the same data twice.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from silo_uq import model

from .curves import SETUP, DataError, scene_columns, scene_from_columns

#: QoI → (unit in the file, factor to SI): what a row may observe.
UNITS = {"t_surge": ("s", 1.0), "flow_ratio": ("", 1.0), "flow_ratio_window": ("", 1.0),
         "q_before": ("g/s", 1e-3), "q_after": ("g/s", 1e-3), "t_empty": ("s", 1.0), "q_initial": ("kg/s", 1.0)}
#: The QoIs that are means over windows either side of the break; their rows give the window (``window_s``).
WINDOWED = ("flow_ratio_window", "q_before", "q_after")
#: The QoIs of a measured.csv that are not quantities of the model (the data time of the opening).
DATA_ONLY = ("t_open",)
#: Window [s] of a windowed row without a ``window_s``: that of ``silo-uq surge``.
DEFAULT_WINDOW = 5.0
#: The columns a row must have.
REQUIRED = ("kind", "aperture_mm", "grain_um", "qoi", "mean", "sd")
_LOG_2PI = math.log(2 * math.pi)


def model_qois(scene: model.Scene, params, names, window: float = DEFAULT_WINDOW) -> dict[str, np.ndarray]:
    """The model's QoIs ``names`` at ``scene`` for a batch of parameter sets, (n,) each, in SI; NaN where
    undefined or outside the domain.

    ``flow_ratio_window``, ``q_before`` and ``q_after`` [kg/s] are the mean
    flow rates over ``window`` [s] before the break (or the whole mixture
    phase if shorter) and after it (or half the drain), as ``silo-uq
    surge`` measures them; the others are :func:`model.qoi`'s."""
    q = model.qoi(scene, params)
    out = {name: np.where(q.valid, q[name], np.nan) for name in names if name not in WINDOWED}
    windowed = [name for name in names if name in WINDOWED]
    if windowed:
        t_surge, t_empty = q["t_surge"], q["t_empty"]
        ok = q.valid & np.isfinite(t_surge) & np.isfinite(t_empty)
        t_surge, t_empty = np.where(ok, t_surge, 1.0), np.where(ok, t_empty, 2.0)
        before, after = np.minimum(window, t_surge), np.minimum(window, (t_empty - t_surge) / 2)
        mass = model.simulate(scene, params, np.column_stack([t_surge - before, t_surge, t_surge + after])).mass
        q_before, q_after = (mass[:, 0] - mass[:, 1]) / before, (mass[:, 1] - mass[:, 2]) / after
        values = {"q_before": q_before, "q_after": q_after, "flow_ratio_window": q_after / q_before}
        out |= {name: np.where(ok, values[name], np.nan) for name in windowed}
    return out


@dataclass(frozen=True)
class MeasuredQoi:
    """One measured QoI: the model's ``qoi`` at ``scene`` observed as ``mean`` ± ``sd`` (SI units).

    Attributes
    ----------
    label : str
        How tables and the pointwise log-likelihood name it: the row's curve, else ``measured <scene label>``.
    curve : str
        The row's curve ("" where it names none).
    scene : model.Scene
    qoi : str
        One of :data:`UNITS`.
    mean, sd : float
        The measurement and its standard deviation [SI: s, kg/s, or 1 for a ratio].
    window : float or None
        Width of the windows [s] of a windowed QoI (:data:`WINDOWED`), else None.
    line : int
        Its line in the file.
    """

    label: str
    curve: str
    scene: model.Scene
    qoi: str
    mean: float
    sd: float
    window: float | None
    line: int

    @property
    def unit(self) -> tuple[str, float]:
        """(unit in the file, factor to SI)."""
        return UNITS[self.qoi]

    def to_record(self) -> dict:
        """The row as plain values (the study's JSON)."""
        from .study import scene_to_dict

        return {"label": self.label, "curve": self.curve, "scene": scene_to_dict(self.scene), "qoi": self.qoi,
                "mean": self.mean, "sd": self.sd, "window": self.window, "line": self.line}

    @classmethod
    def from_record(cls, record: dict) -> MeasuredQoi:
        from .study import scene_from_dict

        return cls(**(record | {"scene": scene_from_dict(record["scene"])}))


@dataclass(frozen=True)
class MeasuredQois:
    """The measured QoIs of a file, observations of the model beside the curves.

    Attributes
    ----------
    path : str
        The file read.
    rows : tuple of MeasuredQoi
    left_out : tuple of str
        What was read but is not an observation of the model, one line each (``t_open`` rows, rows without a
        value).
    """

    path: str
    rows: tuple[MeasuredQoi, ...]
    left_out: tuple[str, ...] = ()

    def __len__(self):
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    @property
    def values(self) -> np.ndarray:
        """Each row's mean [SI], (rows,)."""
        return np.array([r.mean for r in self.rows])

    @property
    def sds(self) -> np.ndarray:
        """Each row's sd [SI], (rows,)."""
        return np.array([r.sd for r in self.rows])

    def with_scenes(self, scene_of) -> MeasuredQois:
        """The same rows with ``scene_of(scene)`` in place of each scene (a study's variant)."""
        import dataclasses

        return dataclasses.replace(self, rows=tuple(dataclasses.replace(r, scene=scene_of(r.scene)) for r in self.rows))

    def predict(self, params) -> np.ndarray:
        """The model's value of every row [SI], (n, rows), for a batch of parameter sets (name → (n,) array);
        each scene's QoIs computed once per window."""
        n = max((np.size(v) for v in params.values()), default=1)
        out = np.full((n, len(self.rows)), np.nan)
        groups: dict = {}
        for j, r in enumerate(self.rows):
            groups.setdefault((r.scene, r.window or DEFAULT_WINDOW), []).append(j)
        for (scene, window), members in groups.items():
            values = model_qois(scene, params, {self.rows[j].qoi for j in members}, window)
            for j in members:
                out[:, j] = values[self.rows[j].qoi]
        return out

    def pointwise(self, params) -> np.ndarray:
        """log N(mean; model, sd²) of every row, (n, rows); −inf where the model's value is undefined."""
        predicted = self.predict(params)
        z = (self.values - predicted) / self.sds
        ll = -0.5 * z**2 - np.log(self.sds) - 0.5 * _LOG_2PI
        return np.where(np.isfinite(ll), ll, -np.inf)

    def to_records(self) -> dict:
        return {"path": self.path, "rows": [r.to_record() for r in self.rows], "left_out": list(self.left_out)}

    @classmethod
    def from_records(cls, records: dict) -> MeasuredQois:
        return cls(records["path"], tuple(MeasuredQoi.from_record(r) for r in records["rows"]),
                   tuple(records["left_out"]))


def _cell(row, column):
    value = row.get(column)
    return None if value is None or (isinstance(value, float) and math.isnan(value)) or value == "" else value


def _number(where, row, column, *, positive=False):
    text = _cell(row, column)
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise DataError(f"{where}, column {column}: {text!r} is not a number") from None
    if not math.isfinite(value) or (positive and not value > 0):
        raise DataError(f"{where}, column {column}: {text} must be a {'positive' if positive else 'finite'} number")
    return value


def read_measured(source) -> MeasuredQois:
    """The measured QoIs of a file or a DataFrame in measured.csv's form (docs/guide/measured.md).

    Parameters
    ----------
    source : str, Path or DataFrame
        One row per measured QoI, with the columns ``kind``,
        ``aperture_mm`` [mm], ``grain_um`` [µm], ``qoi``, ``mean``, ``sd`` (in
        the QoI's unit: s, g/s, kg/s for ``q_initial``, or none for a ratio),
        and optionally ``curve``, ``unit``, ``window_s`` [s], ``converged``
        and the set-up columns of a curve file.

    Returns
    -------
    MeasuredQois

    Raises
    ------
    DataError
        Naming the file (or ``<DataFrame>``), the line (row) and the column of what cannot be used.

    Examples
    --------
    >>> import pandas as pd
    >>> rows = pd.DataFrame({"kind": ["mixture"], "aperture_mm": [5.4], "grain_um": [250], "qoi": ["flow_ratio"],
    ...                      "mean": [1.5], "sd": [0.05]})
    >>> [(r.label, r.qoi, r.mean) for r in read_measured(rows)]
    [('measured mixture-D5.4-d250', 'flow_ratio', 1.5)]
    """
    import pandas as pd

    if isinstance(source, pd.DataFrame):
        path, table = "<DataFrame>", source.astype(object).where(source.notna(), "").astype(str)
        lines, line_word = list(range(1, len(table) + 1)), "row"
    else:
        path, line_word = str(source), "line"
        try:
            table = pd.read_csv(source, comment="#", dtype=str, keep_default_na=False, skip_blank_lines=True)
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            raise DataError(f"{path}: cannot read ({exc})") from None
        lines = _data_lines(source)
    table.columns = [str(c).strip().lstrip("\ufeff") for c in table.columns]
    missing = [c for c in REQUIRED if c not in table.columns]
    if missing:
        raise DataError(f"{path}: no column {missing[0]} (a measured QoI needs {', '.join(REQUIRED)}; "
                        "docs/guide/measured.md)")
    rows, left_out = [], []
    for index, row in enumerate(table.to_dict("records")):
        line = lines[index] if index < len(lines) else index + 2
        where = f"{path}, {line_word} {line}"
        curve, qoi = (_cell(row, "curve") or "").strip(), (_cell(row, "qoi") or "").strip()
        if qoi in DATA_ONLY:
            left_out.append(f"{line_word} {line}: {qoi} is a time of the data, not of the model")
            continue
        if qoi not in UNITS:
            raise DataError(f"{where}, column qoi: unknown QoI {qoi!r}; known: {', '.join(UNITS)}")
        if str(_cell(row, "converged") or "True").strip().lower() in ("false", "0"):
            left_out.append(f"{line_word} {line}: its measurement did not converge")
            continue
        mean = _number(where, row, "mean")
        if mean is None:
            left_out.append(f"{line_word} {line}: no value ({_cell(row, 'note') or 'mean is empty'})")
            continue
        sd = _number(where, row, "sd", positive=True)
        if sd is None:
            raise DataError(f"{where}, column sd: a measured {qoi} needs its sd (> 0) in {UNITS[qoi][0] or 'ratio'}")
        unit, factor = UNITS[qoi]
        given = _cell(row, "unit")
        if given is not None and given.strip() != unit:
            raise DataError(f"{where}, column unit: {qoi} is in {unit or 'no unit (a ratio)'}, not {given!r}")
        window = _number(where, row, "window_s", positive=True)
        if qoi in WINDOWED:
            window = DEFAULT_WINDOW if window is None else window
        elif window is not None:
            raise DataError(f"{where}, column window_s: {qoi} is not a mean over windows; leave window_s empty "
                            "(flow_ratio_window is)")
        scene = _scene(where, row)
        if qoi in ("t_surge", "flow_ratio", "flow_ratio_window", "q_before", "q_after") and scene.kind != "mixture":
            raise DataError(f"{where}, column qoi: {qoi} is a mixture's; this row is a {scene.kind} scene")
        rows.append(MeasuredQoi(curve or f"measured {_scene_id(scene)}", curve, scene, qoi, mean * factor, sd * factor,
                                window, line))
    if not rows:
        raise DataError(f"{path}: no measured QoI the model can be compared with"
                        + (f" ({'; '.join(left_out)})" if left_out else ""))
    return MeasuredQois(str(path), tuple(rows), tuple(left_out))


def _scene_id(scene: model.Scene) -> str:
    """A scene's short name, as the bundled curves name theirs (``mixture-D4.3-d250``)."""
    columns = scene_columns(scene)
    grain = "" if columns["grain_um"] is None else f"-d{columns['grain_um']:g}"
    return f"{scene.kind}-D{columns['aperture_mm']:g}{grain}"


def _scene(where, row) -> model.Scene:
    kind = (_cell(row, "kind") or "").strip()
    if kind not in model.KINDS:
        raise DataError(f"{where}, column kind: {kind!r} is not one of {', '.join(model.KINDS)}")
    aperture = _number(where, row, "aperture_mm", positive=True)
    if aperture is None:
        raise DataError(f"{where}, column aperture_mm: empty")
    grain = _number(where, row, "grain_um", positive=True)
    setup = {col: _number(where, row, col, positive=True) for col in SETUP}
    try:
        return scene_from_columns(kind, aperture, grain, setup)
    except ValueError as exc:
        raise DataError(f"{where}: {exc}") from None


def _data_lines(path) -> list[int]:
    """The file's line number of each data row (after the header; ``#`` and blank lines skipped)."""
    try:
        text = open(path, encoding="utf-8-sig").read().splitlines()
    except (OSError, UnicodeDecodeError):
        return []
    numbered = [i + 1 for i, line in enumerate(text) if line.strip() and not line.lstrip().startswith("#")]
    return numbered[1:]



#: The standard normal's 97.5% quantile: a 95% interval spans ±Z95 sd.
Z95 = 1.959964


def interval_sd(low, high):
    """The sd of a Gaussian whose 95% interval is [low, high]."""
    return (high - low) / (2 * Z95)


#: |z| above which a measured QoI is not reproduced (and, in ``uq.compare``, a curve's measured surge): 3 leaves
#: ~0.3% false alarms per quantity where the model is right.
Z_MISFIT = 3.0
#: measured_fit.csv's columns (docs/guide/measured.md).
FIT_COLUMNS = ["label", "curve", "kind", "aperture_mm", "grain_um", "qoi", "unit", "window_s", "measured",
               "measured_sd", "predicted_q2.5", "predicted_q50", "predicted_q97.5", "z", "inside_95%", "verdict"]


def fit_table(measured: MeasuredQois, predicted, seed: int = 0):
    """measured_fit.csv: each measured QoI against the model's posterior.

    Parameters
    ----------
    measured : MeasuredQois
    predicted : ndarray
        The model's value of every row under each posterior draw, (draws, rows), SI (:meth:`MeasuredQois.predict`).
    seed : int
        Seeds the measurement noise added to the predictive.

    Returns
    -------
    DataFrame
        In the file's units: the measurement and its sd, the model's 95% interval and median, ``z`` (the
        difference of the medians over the combined sd of both), whether the measurement lies inside the 95%
        posterior-predictive interval (model plus the row's sd), and the verdict (ok, misfit, or outside where no
        draw is inside the model's domain).
    """
    import pandas as pd

    rng = np.random.default_rng(seed)
    rows = []
    for j, r in enumerate(measured):
        unit, factor = r.unit
        draws = predicted[:, j][np.isfinite(predicted[:, j])]
        row = {"label": r.label, "curve": r.curve, **scene_columns(r.scene), "qoi": r.qoi, "unit": unit,
               "window_s": r.window, "measured": r.mean / factor, "measured_sd": r.sd / factor}
        if not draws.size:
            rows.append(row | {"verdict": "outside"})
            continue
        lo, mid, hi = np.quantile(draws, [0.025, 0.5, 0.975])
        predictive = draws + r.sd * rng.standard_normal(draws.size)
        p_lo, p_hi = np.quantile(predictive, [0.025, 0.975])
        z = (r.mean - mid) / math.hypot(r.sd, interval_sd(lo, hi))
        inside = bool(p_lo <= r.mean <= p_hi)
        rows.append(row | {"predicted_q2.5": lo / factor, "predicted_q50": mid / factor, "predicted_q97.5": hi / factor,
                           "z": z, "inside_95%": inside,
                           "verdict": "ok" if inside and abs(z) <= Z_MISFIT else "misfit"})
    return pd.DataFrame(rows).reindex(columns=FIT_COLUMNS)
