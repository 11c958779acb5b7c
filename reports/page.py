"""The HTML page every report is written as."""
from __future__ import annotations

import html

import numpy as np
import pandas as pd


def number(x) -> str:
    """A number as every page writes it, in text and tables alike: 3
    significant digits, whole numbers from 1,000 on (4,031, not 4.03e+03)."""
    return f"{x:,.0f}" if abs(x) >= 1000 else f"{x:.3g}"


#: What a page writes in a cell that has no value (and says why beside the table).
MISSING = "—"

#: Columns of a table that make an interval: (low, high, the columns inside it).  A page writes each
#: row's interval, and its centre, to the interval's own precision (:func:`interval_cells`).
INTERVALS = (("q2.5", "q97.5", ("mean", "q50")), ("hdi_3%", "hdi_97%", ("mean",)),
             ("prior_q2.5", "prior_q97.5", ()), ("own_q2.5", "own_q97.5", ("own_q50",)))


def to_precision(x: float, width: float) -> str:
    """``x`` written to two significant digits of ``width`` (an interval's
    width, in x's units), so an interval's bounds differ where they differ:
    460.11 and 460.92, not 460 and 460; :func:`number` without a width."""
    if not (width > 0 and np.isfinite(width)) or not np.isfinite(x):
        return number(x)
    decimals = max(0, 1 - int(np.floor(np.log10(width))))
    if decimals > 8:
        return f"{x:.{max(3, int(np.floor(np.log10(abs(x) or 1))) + decimals + 1)}g}"
    return f"{x:,.{decimals}f}"


def interval_cells(frame):
    """``frame`` with each interval of :data:`INTERVALS` (and what lies
    inside it) written as text to the row's own interval width."""
    out, done = frame.copy(), set()
    for low, high, inside in INTERVALS:
        if low not in frame or high not in frame:
            continue
        width = frame[high] - frame[low]
        for column in (low, high, *inside):
            if column in frame and column not in done and pd.api.types.is_float_dtype(frame[column]):
                out[column] = [None if v != v else to_precision(v, w) for v, w in zip(frame[column], width)]
                done.add(column)
    return out


def table_html(frame) -> str:
    """``frame`` as an HTML table: numbers by :func:`number`, intervals to
    their own precision (:func:`interval_cells`), empty cells as
    :data:`MISSING`, and the cells of ``frame.attrs["strong"]`` (a boolean
    frame of the same shape, if given) in bold."""
    esc = html.escape
    cells = interval_cells(frame)
    strong = frame.attrs.get("strong")

    def cell(value, bold):
        if value is None or (isinstance(value, float) and value != value):
            text = MISSING
        elif isinstance(value, (float, np.floating)):
            text = number(value)
        else:
            text = str(value)
        return f"<td><b>{esc(text)}</b></td>" if bold else f"<td>{esc(text)}</td>"

    head = "".join(f"<th>{esc(str(c))}</th>" for c in frame.columns)
    rows = ["<tr>" + "".join(cell(v, strong is not None and bool(strong.iat[i, j])) for j, v in enumerate(row))
            + "</tr>" for i, row in enumerate(cells.itertuples(index=False, name=None))]
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def page(title, facts, sentences, images, tables=(), *, verdict=(), links=()):
    """One self-contained report page (HTML; images beside it).

    ``verdict``: (ok, text) lines the page opens with (ok False: a warning a
    reader must see; None: a plain statement, neither ticked nor a warning); ``links``: (label, file name or None, note): the other
    pages and the tables (None: not written, the note says why); ``facts``:
    lines of what was run (a line starting "SYNTHETIC" is shown as a warning
    box); ``sentences``: the findings in words; ``images``: (caption, file
    name); ``tables``: (caption, DataFrame) or (caption, DataFrame, why a
    cell shows "—").  Numbers are written with :func:`number`, an
    interval's to its own precision (:func:`interval_cells`)."""
    esc = html.escape
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{esc(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.45}"
             "img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}"
             "table{border-collapse:collapse;font-size:0.85em}td,th{border:1px solid #ccc;padding:2px 6px}"
             "td{white-space:nowrap}.wide{overflow-x:auto}"
             ".warn{background:#fff3cd;padding:0.5em;border:1px solid #e0c36a}"
             ".verdict{border:2px solid #888;padding:0.3em 1em;margin:1em 0}.verdict li.bad{color:#8a1c00;"
             "font-weight:bold}.verdict li.bad::marker{content:'⚠ '}.verdict li.good::marker{content:'✓ '}"
             ".verdict li.plain::marker{content:'• '}"
             ".note{font-size:0.85em;color:#444}</style></head><body>",
             f"<h1>{esc(title)}</h1>"]
    for warn in [f for f in facts if f.startswith("SYNTHETIC")]:
        parts.append(f"<p class='warn'>{esc(warn)}</p>")
    if verdict:
        parts.append("<div class='verdict'><h2>Verdict</h2><ul>" + "".join(
            f"<li class='{'plain' if ok is None else 'good' if ok else 'bad'}'>{esc(text)}</li>"
            for ok, text in verdict) + "</ul></div>")
    if links:
        parts.append("<p>" + " · ".join(
            f"<a href='{esc(name)}'>{esc(label)}</a>" + (f" ({esc(note)})" if note else "") if name
            else f"{esc(label)}: {MISSING} ({esc(note)})" for label, name, note in links) + "</p>")
    parts.append("<h2>What was run</h2><ul>" + "".join(f"<li>{esc(f)}</li>" for f in facts
                                                       if not f.startswith("SYNTHETIC")) + "</ul>")
    if sentences:
        parts.append("<h2>Findings</h2><ul>" + "".join(f"<li>{esc(s)}</li>" for s in sentences) + "</ul>")
    for caption, name in images:
        parts.append(f"<h3>{esc(caption)}</h3><img src='{esc(name)}' alt='{esc(caption)}'>")
    for caption, frame, *why in tables:
        parts.append(f"<h3>{esc(caption)}</h3><div class='wide'>{table_html(frame)}</div>")
        if why and frame.isna().any().any():
            parts.append(f"<p class='note'>{MISSING}: {esc(why[0])}</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


#: How the pages name each observable: (one, many).
OBSERVABLE_NOUNS = {"mass": ("mass", "masses"), "flow_rate": ("flow rate", "flow rates"),
                    "level_liquid": ("liquid level", "liquid levels"), "level_grains": ("grain level", "grain levels")}


def observations_fact(curves) -> str:
    """How many observations of each kind ``curves`` hold, in words: ``1,224 masses, 409 liquid levels``."""
    counts = {}
    for c in curves:
        for name in c.observables:
            counts[name] = counts.get(name, 0) + c.observed(name)[0].size
    return ", ".join(f"{n:,} {OBSERVABLE_NOUNS[name][1]}" for name, n in counts.items())


def setup_table(scenes, *, listed: int = 8):
    """One row per distinct set-up of ``scenes`` (the fields each kind reads,
    in the file's units; "—" where a field does not apply) with the scenes
    that use it: what every page shows of the silo it models."""
    import pandas as pd

    from silo_uq.uq.curves import setup_columns

    groups: dict[tuple, list] = {}
    for scene in scenes:
        key = (scene.kind, *setup_columns(scene).items(), ("g_m_s2", scene.g), ("variant", scene.variant))
        groups.setdefault(key, []).append(scene)
    rows = []
    for (kind, *fields), members in groups.items():
        labels = [s.label() for s in members]
        shown = "; ".join(labels[:listed]) + (f"; ... ({len(labels)} in all)" if len(labels) > listed else "")
        rows.append({"kind": kind, **{name: "—" if v is None else (f"{v:g}" if not isinstance(v, str) else v)
                                      for name, v in fields}, "scenes": shown})
    return pd.DataFrame(rows)


def priors_table(prior_set):
    """One row per prior of ``prior_set`` (shared, per curve, fixed): its
    distribution, arguments, source and the file it came from."""
    import pandas as pd

    def arguments(p):
        return ", ".join(f"{k}={v}" if isinstance(v, str) else f"{k}={v:g}" for k, v in p.args.items())

    rows = [{"parameter": n, "dist": p.dist, "arguments": arguments(p), "source": p.source, "from": prior_set.origin(n)}
            for n, p in prior_set.free.items()]
    rows += [{"parameter": f"{n}[<each curve>]", "dist": p.dist, "arguments": arguments(p), "source": p.source,
              "from": prior_set.origin(n)} for n, p in prior_set.per_curve.items()]
    rows += [{"parameter": n, "dist": "fixed", "arguments": f"value={v:g}", "source": prior_set.sources[n],
              "from": prior_set.origin(n)} for n, v in prior_set.fixed.items()]
    return pd.DataFrame(rows)


def priors_fact(prior_set) -> str:
    """The line of a page that says where its priors came from."""
    names = [*prior_set.free, *prior_set.per_curve, *prior_set.fixed]
    line = f"priors: {prior_set.path}"
    for source in sorted({prior_set.origin(n) for n in names} - {prior_set.path}):
        taken = [n for n in names if prior_set.origin(n) == source]
        line += f"; {', '.join(taken)} not in it, taken from {source}"
    if prior_set.fixed:
        line += "; fixed: " + ", ".join(f"{n} = {v:g}" for n, v in prior_set.fixed.items())
    return line


SETUP_CAPTION = ("Set-up of the scenes (each kind reads only its own fields: a dry silo has no liquid, "
                 "a water silo no grains)")


def synthetic_banner(curves) -> list[str]:
    """The warning line of a page whose data say they are synthetic (none otherwise)."""
    if curves is None or not curves.synthetic:
        return []
    lines = [c.lstrip("# ").strip() for c in curves.comments]
    first = next(i for i, c in enumerate(lines) if "synthetic" in c.lower())
    sentence = lines[first]
    for more in lines[first + 1:]:  # the sentence may run on over the next header lines
        if sentence.endswith((".", ")", ";")) or not more:
            break
        sentence += " " + more
    return [f"SYNTHETIC data: {curves.path} says of itself \"{sentence}\"; every result is a test of the method, "
            "not of the physics"]
