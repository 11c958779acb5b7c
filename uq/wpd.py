"""WebPlotDigitizer exports, read into (name, x, y) datasets.

Three of WPD's formats are understood:

* a single dataset's CSV ("View Data → Download .CSV"): no header, one
  ``x, y`` line per point (the dataset takes the file's name);
* the "export all data" CSV: a first row of dataset names (each followed by
  an empty cell per extra axis), a second row of axis labels (``X,Y``), then
  one row per point with empty cells where a shorter dataset has ended;
* the JSON project file (version 4: ``datasetColl``, each point's calibrated
  ``value`` = [x, y]; version 3: ``wpd.dataSeries``).
"""
from __future__ import annotations

import csv
import io
import json
import math
import re
from pathlib import Path


class WPDError(ValueError):
    """An export that cannot be read, with where and why in one line."""


def _float(where, text):
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise WPDError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise WPDError(f"{where}: {text!r} is not a finite number")
    return value


def _single_dataset(path, rows):
    """The "View Data → Download .CSV" export of one dataset: no header,
    one ``x, y`` line per point (None if the first line is not two numbers)."""
    first = next((row for row in rows if any(c.strip() for c in row)), [])
    try:
        [float(c) for c in first]
    except ValueError:
        return None
    if len(first) != 2:
        return None
    xs, ys = [], []
    for lineno, row in enumerate(rows, start=1):
        if not any(c.strip() for c in row):
            continue
        if len(row) != 2:
            raise WPDError(f"{path}, line {lineno}: {len(row)} fields; a single-dataset export has x, y on each line")
        xs.append(_float(f"{path}, line {lineno}, x", row[0]))
        ys.append(_float(f"{path}, line {lineno}, y", row[1]))
    return [(Path(path).stem, xs, ys)]


def _read_csv(path, text):
    first = next((ln for ln in text.splitlines() if ln.strip()), "")
    if ";" in first:
        comma = any(re.search(r"\d,\d", part) for part in first.split(";"))
        raise WPDError(f"{path}, line 1: the fields are separated by ';'" + (" and the numbers have decimal commas"
                       if comma else "") + f" ({first.strip()[:40]!r}); export with ',' between fields and '.' as the "
                       "decimal point (WebPlotDigitizer's export settings), or convert the file")
    rows = list(csv.reader(io.StringIO(text)))
    single = _single_dataset(path, rows)
    if single is not None:
        return single
    if len(rows) < 3:
        raise WPDError(f"{path}: a WebPlotDigitizer CSV has a row of dataset names, a row of axis labels "
                       f"(X,Y) and data rows; found only {len(rows)} row(s)")
    names, labels = rows[0], rows[1]
    if not labels or labels[0].strip().upper() != "X":
        raise WPDError(f"{path}, line 2: expected axis labels X,Y,... (WebPlotDigitizer 'export all data' CSV)")
    datasets = []
    for col in range(0, len(labels) - 1, 2):
        if labels[col].strip().upper() != "X" or labels[col + 1].strip().upper() != "Y":
            raise WPDError(f"{path}, line 2, columns {col + 1}-{col + 2}: expected X,Y, got "
                           f"{labels[col]!r},{labels[col + 1]!r} (only XY axes are supported)")
        name = names[col].strip() if col < len(names) else ""
        xs, ys = [], []
        for lineno, row in enumerate(rows[2:], start=3):
            cell_x = row[col].strip() if col < len(row) else ""
            cell_y = row[col + 1].strip() if col + 1 < len(row) else ""
            if not cell_x and not cell_y:
                continue
            xs.append(_float(f"{path}, line {lineno}, column {col + 1}", cell_x))
            ys.append(_float(f"{path}, line {lineno}, column {col + 2}", cell_y))
        datasets.append((name or f"Dataset {col // 2 + 1}", xs, ys))
    return datasets


def _read_json(path, text):
    try:
        project = json.loads(text)
    except json.JSONDecodeError as exc:
        raise WPDError(f"{path}: not valid JSON ({exc})") from None
    if isinstance(project, dict) and "datasetColl" in project:
        series = project["datasetColl"]
    elif isinstance(project, dict) and isinstance(project.get("wpd"), dict) and "dataSeries" in project["wpd"]:
        series = project["wpd"]["dataSeries"]
    else:
        raise WPDError(f"{path}: not a WebPlotDigitizer project (no datasetColl or wpd.dataSeries)")
    datasets = []
    for i, ds in enumerate(series):
        name = str(ds.get("name", f"Dataset {i + 1}"))
        xs, ys = [], []
        for j, point in enumerate(ds.get("data", [])):
            value = point.get("value") if isinstance(point, dict) else None
            where = f"{path}, dataset {name!r}, point {j + 1}"
            if not isinstance(value, list) or len(value) < 2:
                raise WPDError(f"{where}: no calibrated value (are the axes calibrated in WebPlotDigitizer?)")
            xs.append(_float(where, value[0]))
            ys.append(_float(where, value[1]))
        datasets.append((name, xs, ys))
    return datasets


def read_export(path) -> list[tuple[str, list[float], list[float]]]:
    """The datasets of a WebPlotDigitizer CSV or JSON export, in file order."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise WPDError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise WPDError(f"{path}: not UTF-8 text") from None
    datasets = _read_json(path, text) if text.lstrip().startswith("{") else _read_csv(path, text)
    if not datasets:
        raise WPDError(f"{path}: no datasets")
    return datasets


def with_curve(existing: str, columns: dict, times, readings: dict, note: str, *, replace: bool = False,
               where="the curve file"):
    """A tidy curve file's text with one curve's points appended.

    Parameters
    ----------
    existing : str
        The file's text ("" for a new file).
    columns : dict
        The columns every row of the curve shares (curve, scene,
        aperture_mm [mm], grain_um [µm], set-up columns), as text.
    times : list of str
        Each point's ``time_s`` [s].
    readings : dict
        Reading column (``mass_g`` [g] or ``mass_frac``) → each point's value, as text.
    note : str
        The ``#`` line of provenance written before the rows.
    replace : bool
        Replace the points of a curve of the same id; else such a curve is
        refused (appending would add its points a second time).
    where : str or Path
        How errors name the file.

    Returns
    -------
    (str, str)
        The whole new text, and the new curve alone with its header (to
        check it against its source first).  The file gains the columns the
        curve needs, empty on the rows before.
    """
    from .curves import REQUIRED, SETUP

    curve = columns["curve"]
    lines = existing.splitlines()
    at = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    header = [c.strip() for c in lines[at].split(",")] if at is not None else list(REQUIRED)
    if at is not None:
        lines = _without_curve(lines, at, header, curve, replace, where)
    needed = [*readings, *SETUP]
    widened = header + [c for c in needed if (c in columns or c in readings) and c not in header]
    if at is not None and widened != header:  # the file gains the columns this curve needs
        pad = "," * (len(widened) - len(header))
        lines = [ln if i < at or not ln.strip() or ln.lstrip().startswith("#") else ln + pad
                 for i, ln in enumerate(lines)]
        lines[at] = ",".join(widened)
    rows = [",".join({**columns, "time_s": t, **{c: v[k] for c, v in readings.items()}}.get(c, "") for c in widened)
            for k, t in enumerate(times)]
    alone = note + "\n" + ",".join(widened) + "\n" + "\n".join(rows) + "\n"
    if at is None:  # a new file, or one of comments only
        return (existing.rstrip("\n") + "\n" + alone if existing.strip() else alone), alone
    return "\n".join(lines).rstrip("\n") + "\n" + note + "\n" + "\n".join(rows) + "\n", alone


def _without_curve(lines, at, header, curve, replace, where):
    """The file's lines without the rows (and the import note) of ``curve``
    when ``replace``; ``WPDError`` if the file has the curve otherwise."""
    column = header.index("curve") if "curve" in header else 0
    rows = [i for i, ln in enumerate(lines) if i > at and ln.strip() and not ln.lstrip().startswith("#")
            and next(csv.reader([ln]))[column].strip() == curve]
    if not rows:
        return lines
    if not replace:
        raise WPDError(f"{where} already has a curve {curve!r} ({len(rows)} points, line {rows[0] + 1}); "
                       "choose another --curve, or give --replace to replace its points")
    note = f"# {curve}: imported by silo-uq import-wpd"
    return [ln for i, ln in enumerate(lines) if i not in set(rows) and not ln.startswith(note)]
