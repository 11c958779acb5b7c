"""Digitized discharge curves: the tidy CSV of docs/guide/curves.md, loaded into one
:class:`Curve` per curve id, each carrying its :class:`model.Scene`.

Units are converted once, here, at the boundary (mm, µm, g, cm → m, kg); bad
input raises :class:`DataError` naming the file, the line and the column.
"""
from __future__ import annotations

import csv
import dataclasses
import difflib
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from silo_uq import model

from .observables import OBSERVABLES

#: The columns of docs/guide/curves.md (``mass_g`` or another of MASS_COLUMNS).
REQUIRED = ("curve", "scene", "aperture_mm", "grain_um", "time_s", "mass_g")
#: A row gives its mass in exactly one of these (docs/guide/curves.md): the mass in the
#: silo [g], M/M0 (normalized by the model's own M0), or the mass that has
#: left the silo [g]; a file may mix them by curve.
MASS_COLUMNS = ("mass_g", "mass_frac", "discharged_g")
#: The set-up of each curve (docs/guide/curves.md): column → (Scene field, factor to SI,
#: plausible range in the column's unit, what a value off by 10³ suggests).
#: Empty cells take the paper's set-up; cells where the field does not apply
#: (e.g. fill_liquid_cm of a dry curve) must stay empty.
SETUP = {
    "silo_diameter_mm": ("silo_diameter", 1e-3, (3.0, 3000.0), ("m", "µm")),
    "fill_liquid_cm": ("fill_liquid", 1e-2, (0.3, 3000.0), ("m", "µm")),
    "fill_grains_cm": ("fill_grains", 1e-2, (0.3, 3000.0), ("m", "µm")),
    "rho_grain_kg_m3": ("rho_grain", 1.0, (50.0, 25000.0), ("g/cm3", "g/m3")),
    "rho_liquid_kg_m3": ("rho_liquid", 1.0, (50.0, 25000.0), ("g/cm3", "g/m3")),
    "viscosity_mpa_s": ("viscosity", 1e-3, (0.005, 1e7), ("Pa s", "µPa s")),
}
OPTIONAL = ("mass_sd_g", "time_sd_s", "flow_rate_g_s", "flow_rate_sd_g_s", "level_liquid_cm", "level_grains_cm",
            "level_sd_cm") + tuple(SETUP)
#: A row observes at least one of these: its mass (in one of MASS_COLUMNS), the flow rate, a level.
OBSERVED_COLUMNS = MASS_COLUMNS + ("flow_rate_g_s", "level_liquid_cm", "level_grains_cm")
COLUMNS = REQUIRED + MASS_COLUMNS[1:] + OPTIONAL
_NUMERIC = ("aperture_mm", "grain_um", "time_s") + MASS_COLUMNS + OPTIONAL
#: Each mass column's factor to SI (kg, or M/M0 itself) and the unit its values are quoted in.
_MASS_UNITS = {"mass_g": (1e-3, "g"), "mass_frac": (1.0, ""), "discharged_g": (1e-3, "g")}
#: Noise is data: a curve may dip below zero mass by this many noise widths,
#: but at least this share of a full silo and at most ten times it ...
_NEGATIVE_NOISE_WIDTHS = 5.0
_NEGATIVE_SHARE = 0.01
#: ... and start this share of its time span before t = 0 (digitizing jitter).
_EARLY_SHARE = 0.01
#: Digitized curves, even raw 5 Hz records of every curve of a study, stay far
#: below this; a larger file is almost surely the wrong one.
MAX_BYTES = 20 * 2**20
#: A recording may last this many times longer than the scene takes to empty
#: at the paper's nominal parameters (a flat start, a long empty tail); one
#: 10³ times too long is in ms.
_TIME_SPAN_FACTOR = 30.0
#: A curve's largest mass must lie within these factors of a full silo's
#: nominal mass; outside, the mass column is almost surely in the wrong unit.
_MASS_RANGE = (0.01, 3.0)


class DataError(ValueError):
    """A curve file that cannot be used, with where and why in one line."""


@dataclass(frozen=True, eq=False)
class Curve:
    """One digitized discharge curve, in SI units, sorted by time.

    ``time`` [s] (data time; a digitizing jitter may put the first points a
    little below 0) and ``mass`` [kg] (noise may put the last ones a little
    below 0) are 1-D; ``mass`` is None for a curve without a mass (levels
    from video, flow rates); ``mass_sd`` [kg] and ``time_sd``
    [s] are per-point uncertainties or None; ``flow_rate`` [kg/s] and
    ``level_liquid``, ``level_grains`` [m] are NaN where a point has no such
    reading, or None when the curve has none at all, with their own
    standard deviations ``flow_rate_sd`` [kg/s] and ``level_sd`` [m] (NaN
    where a row gives none).  A ``steady`` curve is a dry flow-rate table:
    rows of Q without a time (Beverloo's form), its ``time`` all zero.

    ``measured`` names the column the mass was read in (docs/guide/curves.md): for
    ``mass_frac`` (M/M0) and ``discharged_g`` [kg in ``reading``] the
    readings are in ``reading``, and ``mass`` holds them converted with the
    full silo's mass at the paper's nominal parameters (for tables and
    plots; the likelihood compares each parameter set's own M0 with what was
    measured, see :func:`to_reading`).
    """

    id: str
    scene: model.Scene
    time: np.ndarray
    mass: np.ndarray | None
    mass_sd: np.ndarray | None = None
    time_sd: np.ndarray | None = None
    level_liquid: np.ndarray | None = None
    level_grains: np.ndarray | None = None
    lines: tuple[int, int] = (0, 0)
    measured: str | None = "mass_g"
    reading: np.ndarray | None = None
    flow_rate: np.ndarray | None = None
    flow_rate_sd: np.ndarray | None = None
    level_sd: np.ndarray | None = None
    steady: bool = False

    def __len__(self):
        return self.time.size

    @property
    def observables(self) -> tuple[str, ...]:
        """What the curve observes, by :data:`~uq.observables.OBSERVABLES` name (``("mass", "level_liquid")``)."""
        return tuple(o.name for o in OBSERVABLES if getattr(self, o.name) is not None)

    def observed(self, name: str):
        """(rows, values [SI], own sd [SI], NaN where none) of observable
        ``name``: the rows that read it, what they read and their own
        standard deviation (the mass as read: M/M0 or the discharged mass
        for such curves)."""
        if name == "mass":
            rows = np.arange(len(self))
            sd = self.mass_sd if self.mass_sd is not None else np.full(len(self), np.nan)
            return rows, (self.mass if self.reading is None else self.reading), sd
        values = getattr(self, name)
        rows = np.flatnonzero(np.isfinite(values))
        own = self.flow_rate_sd if name == "flow_rate" else self.level_sd
        return rows, values[rows], (own[rows] if own is not None else np.full(rows.size, np.nan))


@dataclass(frozen=True, eq=False)
class CurveSet:
    """All curves of one file, in the order they first appear, and the file's
    ``#`` comment lines (its provenance)."""

    path: str
    curves: tuple[Curve, ...]
    comments: tuple[str, ...] = field(default=())

    @property
    def synthetic(self) -> bool:
        """True when the file's own header says its data are synthetic."""
        return any("synthetic" in line.lower() for line in self.comments)

    def __iter__(self):
        return iter(self.curves)

    def __len__(self):
        return len(self.curves)


def scene_from_columns(kind: str, aperture_mm: float, grain_um: float | None, setup: dict | None = None,
                       variant: str = "paper") -> model.Scene:
    """The :class:`model.Scene` of a curve given in the file's units: the set-up
    columns (``SETUP``; None or absent = the paper's) converted to SI.
    ``ValueError`` as :class:`model.Scene` raises it."""
    overrides = {SETUP[col][0]: value * SETUP[col][1] for col, value in (setup or {}).items() if value is not None}
    grain = None if grain_um is None else grain_um * 1e-6
    return model.Scene(kind, aperture=aperture_mm * 1e-3, grain=grain, variant=variant, **overrides)


def scene_columns(scene: model.Scene) -> dict:
    """The columns that name a scene in every result table: kind, aperture_mm, grain_um."""
    return {"kind": scene.kind, "aperture_mm": round(scene.aperture * 1e3, 9),
            "grain_um": None if scene.grain is None else round(scene.grain * 1e6, 9)}


def setup_columns(scene: model.Scene) -> dict:
    """The set-up columns of ``scene`` in the file's units (docs/guide/curves.md), None
    where the field does not apply to its kind: the inverse of
    :func:`scene_from_columns`, and the set-up columns of every result table."""
    return {col: (round(getattr(scene, field) / factor, 9) if field in scene.physics.SETUP else None)
            for col, (field, factor, _, _) in SETUP.items()}


#: Set-up column → (short word, unit) for labels.
SETUP_WORDS = {"silo_diameter_mm": ("silo", "mm"), "fill_liquid_cm": ("liquid", "cm"),
                "fill_grains_cm": ("grains", "cm"), "rho_grain_kg_m3": ("rho_s", "kg/m3"),
                "rho_liquid_kg_m3": ("rho_l", "kg/m3"), "viscosity_mpa_s": ("eta", "mPa s")}


def setup_difference(kind: str, columns) -> str:
    """In words, where a set-up (its columns, in the file's units; a mapping
    or a table row) differs from the paper's, e.g. ``silo 50 mm, liquid 40
    cm``; "" for the paper's set-up."""
    paper = setup_columns(model.Scene(kind, 1e-3, None if kind == "water" else 1e-4))
    get = columns.get if hasattr(columns, "get") else (lambda k: getattr(columns, k, None))
    parts = []
    for col, default in paper.items():
        value = get(col)
        if default is not None and value is not None and value == value and abs(value - default) > 1e-9 * default:
            word, unit = SETUP_WORDS[col]
            parts.append(f"{word} {value:g} {unit}")
    return ", ".join(parts)


def _check_setup(path, lineno, kind, column, value):
    """A set-up value that applies to the kind and lies in its plausible range."""
    field, factor, (lo, hi), (big_unit, small_unit) = SETUP[column]
    physics = model.registry.physics(kind)
    if field not in physics.SETUP:
        raise DataError(f"{path}, line {lineno}, column {column}: a {kind} curve has no {field.replace('_', ' ')} "
                        "(leave it empty)")
    if value <= 0:
        raise DataError(f"{path}, line {lineno}, column {column}: {value:g} must be positive")
    if not (lo <= value <= hi):
        hint = ""
        if lo <= value * 1e3 <= hi:
            hint = f"; is it in {big_unit}? ({value:g} {big_unit} = {value * 1e3:g} in this column's unit)"
        elif lo <= value * 1e-3 <= hi:
            hint = f"; is it in {small_unit}?"
        raise DataError(f"{path}, line {lineno}, column {column}: {value:g} is outside the plausible range "
                        f"{lo:g}-{hi:g}{hint}")


def curves_digest(curves) -> str:
    """SHA-256 of everything the curves say: each id, its whole scene (set-up
    and variant) and every number of every point."""
    digest = hashlib.sha256()
    for c in curves:
        digest.update(json.dumps([c.id, dataclasses.asdict(c.scene)], sort_keys=True).encode())
        digest.update(str(c.measured).encode())
        for array in (c.time, c.mass, c.reading, c.mass_sd, c.time_sd, c.level_liquid, c.level_grains, c.flow_rate,
                      c.flow_rate_sd, c.level_sd):
            digest.update(b"-" if array is None else np.ascontiguousarray(array, dtype=float).tobytes())
    return digest.hexdigest()


def nominal_initial_mass(scene: model.Scene) -> float:
    """Mass [kg] of a full silo at the paper's nominal parameters."""
    return float(model.initial_mass(scene, model.NOMINAL)[0])


def _decode(path: Path) -> str:
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise DataError(f"{path}: {size / 2**20:.0f} MB is far larger than digitized curves "
                            f"(limit {MAX_BYTES // 2**20} MB); is this the right file?")
        raw = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror})") from None
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise DataError(f"{path}: UTF-16 text; save the file as UTF-8")
    if b"\x00" in raw:
        raise DataError(f"{path}: contains NUL bytes: a binary file, not a CSV")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DataError(f"{path}, line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x}); save the file as UTF-8") from None


def _check_header(path, lineno, names):
    if len(names) == 1 and any(sep in names[0] for sep in ";\t|"):
        sep = next(s for s in ";\t|" if s in names[0])
        raise DataError(f"{path}, line {lineno}: columns are separated by {sep!r}; the tidy CSV uses commas")
    seen = set()
    for name in names:
        if name in seen:
            raise DataError(f"{path}, line {lineno}, column {name}: appears twice in the header")
        seen.add(name)
        if name not in COLUMNS:
            hint = difflib.get_close_matches(name, COLUMNS, n=1, cutoff=0.5)
            advice = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise DataError(f"{path}, line {lineno}, column {name!r}: unknown column{advice}; "
                            f"expected {', '.join(REQUIRED)} (or {' or '.join(MASS_COLUMNS[1:])} for mass_g, or "
                            f"no mass with flow_rate_g_s or a level) [+ {', '.join(OPTIONAL)}]")
    missing = [c for c in REQUIRED if c not in seen and c != "mass_g"]
    if not seen & set(OBSERVED_COLUMNS):
        missing.append("mass_g" if not missing else "mass_g (or mass_frac, discharged_g)")
    if missing:
        raise DataError(f"{path}, line {lineno}: missing column(s) {', '.join(missing)}")


def _number(path, lineno, column, text):
    """A finite float, or None for an empty cell."""
    text = text.strip()
    if text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        raise DataError(f"{path}, line {lineno}, column {column}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise DataError(f"{path}, line {lineno}, column {column}: {text!r} is not a finite number")
    return value


def _read_rows(path, text):
    """Header-checked rows as (line number, {column: str or float or None})."""
    comments, rows, header = [], [], None
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith("#"):
            comments.append(stripped)
            continue
        if not stripped:
            continue
        cells = next(csv.reader([line]))
        if header is None:
            header = [c.strip() for c in cells]
            _check_header(path, lineno, header)
            continue
        if len(cells) != len(header):
            raise DataError(f"{path}, line {lineno}: {len(cells)} fields where the header has {len(header)}")
        row = {}
        for name, cell in zip(header, cells):
            row[name] = _number(path, lineno, name, cell) if name in _NUMERIC else cell.strip()
        rows.append((lineno, row))
    if header is None:
        raise DataError(f"{path}: no header line (expected {', '.join(REQUIRED)})")
    if not rows:
        raise DataError(f"{path}: no data rows")
    return header, rows, comments


def _check_row(path, lineno, row):
    for column in ("curve", "scene"):
        if not row[column]:
            raise DataError(f"{path}, line {lineno}, column {column}: empty")
    if row["scene"] not in model.KINDS:
        raise DataError(f"{path}, line {lineno}, column scene: unknown scene {row['scene']!r}; "
                        f"expected one of {', '.join(model.KINDS)}")
    if row["aperture_mm"] is None:
        raise DataError(f"{path}, line {lineno}, column aperture_mm: empty")
    steady = row["scene"] == "dry" and row.get("flow_rate_g_s") is not None
    if row["time_s"] is None and not steady:
        raise DataError(f"{path}, line {lineno}, column time_s: empty" + (
            " (only a dry row of flow_rate_g_s, a steady flow rate, has no time)" if "flow_rate_g_s" in row else ""))
    given = [column for column in MASS_COLUMNS if row.get(column) is not None]
    present = [column for column in MASS_COLUMNS if column in row]
    others = [column for column in OBSERVED_COLUMNS[len(MASS_COLUMNS):] if row.get(column) is not None]
    if not given and not others:
        if present and not [c for c in OBSERVED_COLUMNS[len(MASS_COLUMNS):] if c in row]:
            raise DataError(f"{path}, line {lineno}, column "
                            f"{present[0] if len(present) == 1 else ' / '.join(present)}: "
                            "empty" + ("" if len(present) == 1 else " (give the mass in one of them)"))
        raise DataError(f"{path}, line {lineno}: observes nothing (give a mass, flow_rate_g_s, level_liquid_cm or "
                        "level_grains_cm)")
    if len(given) > 1:
        raise DataError(f"{path}, line {lineno}: gives the mass twice ({' and '.join(given)}); give it in one column")
    for column in SETUP:
        if row.get(column) is not None:
            _check_setup(path, lineno, row["scene"], column, row[column])
    for column in ("level_liquid_cm", "level_grains_cm", "flow_rate_g_s"):  # mass and time: see _check_signs
        if row.get(column) is not None and row[column] < 0:
            raise DataError(f"{path}, line {lineno}, column {column}: {row[column]:g} is negative"
                            + ("; Q = -dM/dt is positive while the silo empties" if column == "flow_rate_g_s" else ""))
    for column, kind, what in (("level_liquid_cm", "dry", "a dry silo has no liquid"),
                               ("level_grains_cm", "water", "a water silo has no grains")):
        if row["scene"] == kind and row.get(column) is not None:
            raise DataError(f"{path}, line {lineno}, column {column}: {what} (leave it empty)")
    for column in ("aperture_mm", "grain_um", "mass_sd_g", "time_sd_s", "flow_rate_sd_g_s", "level_sd_cm"):
        if row.get(column) is not None and row[column] <= 0:
            raise DataError(f"{path}, line {lineno}, column {column}: {row[column]:g} must be positive")
    if row["scene"] == "water" and row["grain_um"] is not None:
        raise DataError(f"{path}, line {lineno}, column grain_um: a water curve has no grain size (leave it empty)")
    if row["scene"] != "water" and row["grain_um"] is None:
        raise DataError(f"{path}, line {lineno}, column grain_um: a {row['scene']} curve needs a grain size")


def _column(path, curve_id, rows, name, scale, all_or_none):
    values = [r.get(name) for _, r in rows]
    given = [v is not None for v in values]
    if not any(given):
        return None
    if all_or_none and not all(given):
        lineno = rows[given.index(False)][0]
        raise DataError(f"{path}, line {lineno}, column {name}: empty, but other points of curve "
                        f"{curve_id!r} have it (give it for every point or for none)")
    return np.array([np.nan if v is None else v * scale for v in values])


def _build_curve(path, curve_id, rows):
    first_line, first = rows[0]
    for lineno, row in rows[1:]:
        for column in ("scene", "aperture_mm", "grain_um", *SETUP):
            if row.get(column) != first.get(column):
                what = "appears with two scenes" if column == "scene" else f"has two values of {column}"
                raise DataError(f"{path}, line {lineno}, column {column}: curve {curve_id!r} {what} "
                                f"({first.get(column)!r} on line {first_line}, {row.get(column)!r} here); "
                                "curve ids must be unique and a curve's metadata must agree on all its rows")
    try:
        scene = scene_from_columns(first["scene"], first["aperture_mm"], first["grain_um"],
                                   {col: first.get(col) for col in SETUP})
    except ValueError as exc:
        raise DataError(f"{path}, line {first_line}: curve {curve_id!r}: {exc}") from None
    lines = (first_line, rows[-1][0])
    where = f"{path}, curve {curve_id!r} (lines {lines[0]}-{lines[1]})"
    if scene.kind == "dry":  # a dry orifice that cannot flow has no discharge curve
        nominal = model.qoi(scene, model.NOMINAL)
        if not nominal.valid[0]:
            raise DataError(f"{where}: D = {first['aperture_mm']:g} mm, d = {first['grain_um']:g} µm: "
                            f"{nominal.reason[0]}; are aperture_mm and grain_um in mm and µm?")
    timed = [r["time_s"] is not None for _, r in rows]
    if any(timed) and not all(timed):
        lineno = rows[timed.index(False)][0]
        raise DataError(f"{path}, line {lineno}, column time_s: empty, but other rows of curve {curve_id!r} have a "
                        "time; a steady flow-rate table has no time in any row")
    steady = not any(timed)
    if steady and any(r.get(c) is not None for _, r in rows for c in OBSERVED_COLUMNS if c != "flow_rate_g_s"):
        raise DataError(f"{where}: a steady flow-rate row (no time_s) observes flow_rate_g_s only")
    if len(rows) < 2 and not steady:
        raise DataError(f"{where}: has {len(rows)} point; a curve needs at least 2")
    time = np.zeros(len(rows)) if steady else np.array([r["time_s"] for _, r in rows])
    if not steady and np.all(time == time[0]):
        raise DataError(f"{where}: all {time.size} points have the same time {time[0]:g} s")
    order = np.argsort(time, kind="stable")
    line_of = np.array([n for n, _ in rows])[order]
    measured = _mass_column(path, curve_id, rows)
    full = nominal_initial_mass(scene)
    mass = reading = mass_sd = None
    if measured is not None:
        reading = (np.array([r[measured] for _, r in rows]) * _MASS_UNITS[measured][0])[order]
        mass_sd = _column(path, curve_id, rows, "mass_sd_g", 1e-3, True)
        mass_sd = None if mass_sd is None else mass_sd[order]
        _check_signs(path, curve_id, measured, line_of, time[order], reading, mass_sd, full)
        _check_direction(where, measured, reading, full)
        _check_size(where, measured, scene, reading, full)
        mass = to_mass(measured, reading, full)
    if not steady:
        _check_time_unit(where, scene, time)
    optional = {
        "time_sd": _column(path, curve_id, rows, "time_sd_s", 1.0, True),
        "level_liquid": _column(path, curve_id, rows, "level_liquid_cm", 1e-2, False),
        "level_grains": _column(path, curve_id, rows, "level_grains_cm", 1e-2, False),
        "flow_rate": _column(path, curve_id, rows, "flow_rate_g_s", 1e-3, False),
        "flow_rate_sd": _column(path, curve_id, rows, "flow_rate_sd_g_s", 1e-3, False),
        "level_sd": _column(path, curve_id, rows, "level_sd_cm", 1e-2, False),
    }
    optional = {k: (None if v is None else v[order]) for k, v in optional.items()}
    _check_levels(where, scene, line_of, optional["level_liquid"], optional["level_grains"])
    return Curve(id=curve_id, scene=scene, time=time[order], mass=mass, mass_sd=mass_sd, lines=lines,
                 measured=measured, reading=None if measured in (None, "mass_g") else reading, steady=steady,
                 **optional)


#: A level may read this much above the fill before it is refused (a meniscus, a reading error) [m].
_LEVEL_MARGIN = 0.02


def _check_levels(where, scene, line_of, level_liquid, level_grains):
    """No level reads above the silo's fill of its kind (with a margin for the reading)."""
    for values, fill, column in ((level_liquid, scene.fill_liquid, "level_liquid_cm"),
                                 (level_grains, scene.fill_grains, "level_grains_cm")):
        if values is None or fill is None:
            continue
        above = np.flatnonzero(values > fill * 1.05 + _LEVEL_MARGIN)
        if above.size:
            i = above[0]
            raise DataError(f"{where}, line {line_of[i]}, column {column}: {values[i] * 1e2:g} cm is above the fill of "
                            f"{fill * 1e2:g} cm (set-up: {scene.setup_label()}); levels are heights above the orifice "
                            "plane, in cm")


def to_mass(measured: str, reading, initial_mass):
    """The mass in the silo [kg] from readings of column ``measured`` (SI:
    kg, or M/M0) given the full silo's mass ``initial_mass`` [kg]."""
    if measured == "mass_frac":
        return reading * initial_mass
    if measured == "discharged_g":
        return initial_mass - reading
    return reading


def to_reading(measured: str, mass, initial_mass):
    """What column ``measured`` reads (SI) for the mass in the silo ``mass`` [kg]: the inverse of :func:`to_mass`."""
    if measured == "mass_frac":
        return mass / initial_mass
    if measured == "discharged_g":
        return initial_mass - mass
    return mass


def _mass_column(path, curve_id, rows) -> str | None:
    """The one mass column every row of a curve uses (None: the curve has no mass)."""
    used = [next((c for c in MASS_COLUMNS if r.get(c) is not None), None) for _, r in rows]
    if all(column is None for column in used):
        return None
    if None in used:
        lineno = rows[used.index(None)][0]
        column = next(c for c in used if c is not None)
        raise DataError(f"{path}, line {lineno}, column {column}: empty, but other points of curve {curve_id!r} have "
                        "it (give the mass for every point or for none)")
    for (lineno, _), column in zip(rows, used):
        if column != used[0]:
            raise DataError(f"{path}, line {lineno}, column {column}: curve {curve_id!r} gives its mass in {used[0]} "
                            f"on line {rows[0][0]} and in {column} here; one curve, one mass column")
    return used[0]


def _quoted(measured, value) -> str:
    """A reading (SI) in its column's unit, e.g. ``-300 g`` or ``1.2``."""
    factor, unit = _MASS_UNITS[measured]
    return f"{value / factor:.4g}" + (f" {unit}" if unit else "")


def _check_size(where, measured, scene, reading, full):
    """The largest reading against a full silo of the scene's set-up: a
    column in the wrong unit (kg, mg, percent) is refused with a hint."""
    largest = reading.max() * (full if measured == "mass_frac" else 1.0)
    if _MASS_RANGE[0] * full <= largest <= _MASS_RANGE[1] * full:
        return
    if measured == "mass_frac":
        hint = "is it in percent? (M/M0 is 1 for a full silo)" if 30 <= reading.max() <= 300 else "is it M/M0?"
        raise DataError(f"{where}, column mass_frac: largest value {reading.max():.4g}; {hint}")
    unit = "kg" if largest < _MASS_RANGE[0] * full else "mg, or includes the container"
    raise DataError(f"{where}, column {measured}: largest {'mass' if measured == 'mass_g' else 'value'} "
                    f"{_quoted(measured, reading.max())}, but a full silo holds about {full * 1e3:.0f} g "
                    f"(set-up: {scene.setup_label()}): is the column in {unit}?")


def _check_direction(where, measured, reading, full):
    """The mass in a silo falls as it empties (the discharged mass rises): a
    curve whose last tenth differs from its first the other way by over half
    its range, and by over a tenth of a full silo (not noise), was given in
    the wrong column."""
    tenth = max(1, reading.size // 10)
    first, last = np.median(reading[:tenth]), np.median(reading[-tenth:])
    rise = (last - first) * (-1 if measured == "discharged_g" else 1)
    if rise <= max(0.5 * (reading.max() - reading.min()), 0.1 * (1.0 if measured == "mass_frac" else full)):
        return
    if measured == "discharged_g":
        what, hint = "falls", "is this the mass in the silo? give it as mass_g"
    else:
        what = "rises"
        hint = ("is this the discharged mass (the mass that has left the silo)? give it as discharged_g"
                if measured == "mass_g" else "is this the discharged share 1 - M/M0? give M/M0")
    direction = "rises as the silo empties" if measured == "discharged_g" else "falls as the silo empties"
    raise DataError(f"{where}, column {measured}: the curve {what} (about {_quoted(measured, first)} over its first "
                    f"tenth, {_quoted(measured, last)} over its last), but {measured} {direction}: {hint}")


def _check_time_unit(where, scene, time):
    """A recording far longer than the scene takes to empty, which in s/10³
    would be plausible, is in ms."""
    nominal = model.qoi(scene, model.NOMINAL)
    if not nominal.valid[0]:
        return
    emptying = float(nominal["t_empty"][0])
    span = float(time.max() - max(time.min(), 0.0))
    if span > _TIME_SPAN_FACTOR * emptying and span * 1e-3 < _TIME_SPAN_FACTOR * emptying:
        raise DataError(f"{where}, column time_s: the curve spans {span:.6g} s, but this set-up "
                        f"({scene.setup_label()}) empties in about {emptying:.3g} s at the paper's nominal parameters: "
                        f"is the column in ms? ({span:.6g} ms = {span * 1e-3:.4g} s)")


def noise_width(mass, mass_sd=None) -> float:
    """A robust estimate of a curve's noise [kg]: its largest ``mass_sd`` if
    given, else the median absolute second difference of consecutive points
    divided by 0.6745·√6 (Gaussian noise; a smooth curve adds little)."""
    if mass_sd is not None:
        return float(np.max(mass_sd))
    if mass.size < 3:
        return 0.0
    return float(np.median(np.abs(np.diff(mass, 2))) / (0.6745 * np.sqrt(6.0)))


def _empty_reading_width(mass) -> float:
    """How far below zero the readings of an emptied silo may go [kg]: the
    offset of the lowest tenth of the readings (a tare) plus five times
    their robust spread (correlated gauge noise, which the point-to-point
    differences of :func:`noise_width` underestimate)."""
    low = np.sort(mass)[:max(5, mass.size // 10)]
    centre = np.median(low)
    return float(abs(centre) + _NEGATIVE_NOISE_WIDTHS * 1.4826 * np.median(np.abs(low - centre)))


def _check_signs(path, curve_id, measured, line_of, time, reading, mass_sd, full):
    """Noise is data: readings a few noise widths below zero and times a
    little below zero are accepted; a clearly negative curve is refused with
    a hint.  ``line_of`` gives each point's line."""
    mass = reading * (full if measured == "mass_frac" else 1.0)  # what must not go below zero, in kg
    floor = float(np.clip(max(_NEGATIVE_NOISE_WIDTHS * noise_width(mass, mass_sd), _empty_reading_width(mass)),
                          _NEGATIVE_SHARE * full, 10 * _NEGATIVE_SHARE * full))
    if mass.min() < -floor:
        if measured == "discharged_g":
            hint = "is the sign convention inverted, or the gauge tared at the empty silo?"
        elif np.median(mass) < 0:
            hint = "is the sign convention inverted (mass read as negative)?"
        else:
            hint = "is the gauge tared at the full silo, or is this the mass that has left the silo?"
        noise = _quoted(measured, floor / (full if measured == "mass_frac" else 1.0))
        raise DataError(f"{path}, line {line_of[np.argmin(mass)]}, column {measured}: curve {curve_id!r}: "
                        f"{_quoted(measured, reading.min())} is far below zero (noise may reach about -{noise}); {hint}")
    span = time.max() - max(time.min(), 0.0)
    if time.min() < -_EARLY_SHARE * span:
        raise DataError(f"{path}, line {line_of[np.argmin(time)]}, column time_s: {time.min():g} is negative (beyond a digitizing "
                        f"jitter of {_EARLY_SHARE * span:.2g} s); times count from the start of the recording")


def parse_curves(text: str, path="<text>") -> CurveSet:
    """Curves from the text of a tidy CSV (see :func:`load_curves`)."""
    _, rows, comments = _read_rows(path, text)
    by_curve: dict[str, list] = {}
    for lineno, row in rows:
        _check_row(path, lineno, row)
        by_curve.setdefault(row["curve"], []).append((lineno, row))
    curves = tuple(_build_curve(path, cid, r) for cid, r in by_curve.items())
    return CurveSet(path=str(path), curves=curves, comments=tuple(comments))


def load_curves(path) -> CurveSet:
    """Load and validate a tidy CSV of digitized curves (docs/guide/curves.md).

    Raises
    ------
    DataError
        With the file, line and column of the first problem: missing or
        unknown columns, non-numeric or non-finite values, times or masses
        clearly below zero (noise and digitizing jitter just below it are
        accepted), a set-up value that does not apply to the kind or is
        implausible (with a hint when its unit is off by 10³), metadata or
        set-up that disagree within a curve, a curve id reused across
        scenes, a dry or mixture curve without a grain size, an unknown scene,
        a curve of fewer than 2 points or with all-equal times, a mass column
        in the wrong unit.  Points out of order are sorted, not refused.
    """
    path = Path(path)
    return parse_curves(_decode(path), path)


def curves_frame(curves) -> "pd.DataFrame":
    """The tidy table of curves in the curve file's columns and units (docs/guide/curves.md).

    Parameters
    ----------
    curves : CurveSet or sequence of Curve

    Returns
    -------
    DataFrame
        Each curve's mass in the column it was measured in (``mass_g`` [g],
        ``mass_frac`` or ``discharged_g`` [g]), its flow rates and levels,
        its set-up, and the sd columns where given; ``attrs["comments"]``
        holds the file's comment lines (its provenance: a SYNTHETIC label
        travels with the frame and its subsets);
        :func:`silo_uq.api.read_curves` reads it back.

    Examples
    --------
    >>> frame = su.curves_frame(su.read_curves(su.bundled_data_path()))
    >>> list(frame.columns[:6])
    ['curve', 'scene', 'aperture_mm', 'grain_um', 'time_s', 'mass_g']
    """
    import pandas as pd

    frames = []
    for c in curves:
        columns = {"curve": c.id, "scene": c.scene.kind, "aperture_mm": scene_columns(c.scene)["aperture_mm"],
                   "grain_um": scene_columns(c.scene)["grain_um"], "time_s": np.nan if c.steady else c.time}
        if c.mass is not None:
            columns[c.measured] = (c.mass if c.reading is None else c.reading) / _MASS_UNITS[c.measured][0]
        for name, column, factor in (("mass_sd", "mass_sd_g", 1e3), ("time_sd", "time_sd_s", 1.0),
                                     ("flow_rate", "flow_rate_g_s", 1e3), ("flow_rate_sd", "flow_rate_sd_g_s", 1e3),
                                     ("level_liquid", "level_liquid_cm", 1e2), ("level_grains", "level_grains_cm", 1e2),
                                     ("level_sd", "level_sd_cm", 1e2)):
            if getattr(c, name) is not None:
                columns[column] = factor * getattr(c, name)
        frames.append(pd.DataFrame(columns | setup_columns(c.scene)))
    frame = pd.concat(frames, ignore_index=True)
    frame = frame[[name for name in COLUMNS if name in frame and frame[name].notna().any()]]
    frame.attrs["comments"] = list(getattr(curves, "comments", ()))  # the provenance: a SYNTHETIC label stays
    return frame


def bundled_data_path():
    """The path of the bundled SYNTHETIC curve file, ``data/synthetic_paper.csv``.

    Returns
    -------
    importlib.resources.abc.Traversable
        A path-like object (``str()`` of it is the file's path).
    """
    from importlib.resources import files

    return files("silo_uq.data") / "synthetic_paper.csv"
