from html.parser import HTMLParser

import numpy as np
import pytest

from silo_uq import model

#: The prior box of issue 2 (φ, C_d, Kozeny constant, β).
BOX = {"phi": (0.55, 0.70), "Cd": (0.6, 1.0), "kozeny": (120.0, 250.0), "beta": (5.3, 6.5)}
NOMINAL = {"phi": 0.635, "Cd": 0.9, "C": 0.58, "k": 1.5, "kozeny": 180.0, "beta": 5.9}


def full_silo_mass(scene, p):
    """M0 [kg] written out independently of the model: the reference for M(0)."""
    s1 = np.pi * scene.silo_diameter**2 / 4
    if scene.kind == "water":
        return scene.rho_liquid * s1 * scene.fill_liquid
    if scene.kind == "dry":
        return p["phi"] * scene.rho_grain * s1 * scene.fill_grains
    return s1 * (scene.fill_grains * (scene.rho_grain - scene.rho_liquid) * p["phi"] + scene.rho_liquid * scene.fill_liquid)


def draw_box(rng, n):
    return {k: rng.uniform(lo, hi, n) for k, (lo, hi) in BOX.items()}


def beta_for_a(scene, a):
    """β that leaves a liquid column of height ``a`` [m] at the surge."""
    return (scene.fill_liquid - scene.fill_grains - a) / scene.fill_grains * scene.aperture / scene.grain


@pytest.fixture
def rng():
    return np.random.default_rng(20181)


@pytest.fixture
def mixture_scene():
    return model.Scene("mixture", aperture=4.3e-3, grain=250e-6)


class _ImageSources(HTMLParser):
    def __init__(self):
        super().__init__()
        self.sources = []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.sources.append(dict(attrs)["src"])


def image_sources(html: str) -> list[str]:
    """The ``src`` of every <img> of an HTML page."""
    parser = _ImageSources()
    parser.feed(html)
    return parser.sources


class _Tables(HTMLParser):
    """Each <table> of a page as (caption: the heading before it, rows of cell texts)."""

    def __init__(self):
        super().__init__()
        self.tables, self._heading, self._text, self._cell = [], "", None, None

    def handle_starttag(self, tag, attrs):
        if tag in ("h1", "h2", "h3"):
            self._text = ""
        elif tag == "table":
            self.tables.append((self._heading, []))
        elif tag == "tr":
            self.tables[-1][1].append([])
        elif tag in ("td", "th"):
            self._cell = ""

    def handle_endtag(self, tag):
        if tag in ("h1", "h2", "h3"):
            self._heading, self._text = self._text, None
        elif tag in ("td", "th"):
            self.tables[-1][1][-1].append(self._cell.strip())
            self._cell = None

    def handle_data(self, data):
        if self._text is not None:
            self._text += data
        if self._cell is not None:
            self._cell += data


def html_tables(html: str) -> dict:
    """caption → DataFrame (strings; the first row is the header) of every table of an HTML page."""
    import pandas as pd

    parser = _Tables()
    parser.feed(html)
    return {caption: pd.DataFrame(rows[1:], columns=rows[0]) for caption, rows in parser.tables}


_CHECK_PAGE = """<!doctype html><html><body><pre id="result">pending</pre>
<iframe id="page" src="{page}" width="1200" height="900"></iframe>
<script>
const frame = document.getElementById("page");
frame.onload = () => {{
  const images = [...frame.contentDocument.images];
  Promise.all(images.map(i => i.complete ? null : new Promise(r => {{ i.onload = i.onerror = r; }}))).then(() => {{
    const broken = images.filter(i => !(i.naturalWidth > 0)).map(i => i.getAttribute("src"));
    const boxes = [...frame.contentDocument.querySelectorAll("h1, h2, h3, img, table, li, p")]
      .map(e => [e.tagName + ": " + (e.textContent || e.getAttribute("src") || "").slice(0, 40), e.getBoundingClientRect()]);
    const overlaps = [];
    boxes.forEach(([a, p], i) => boxes.slice(i + 1).forEach(([b, q]) => {{
      const area = Math.max(0, Math.min(p.right, q.right) - Math.max(p.left, q.left))
                 * Math.max(0, Math.min(p.bottom, q.bottom) - Math.max(p.top, q.top));
      const nested = (p.top <= q.top && p.bottom >= q.bottom && p.left <= q.left && p.right >= q.right)
                  || (q.top <= p.top && q.bottom >= p.bottom && q.left <= p.left && q.right >= p.right);
      if (area > 1 && !nested && (a.startsWith("H") || b.startsWith("H"))) overlaps.push([a, b]);
    }}));
    document.getElementById("result").textContent = JSON.stringify(
      {{title: frame.contentDocument.title, images: images.length, broken: broken, overlaps: overlaps}});
  }});
}};
</script></body></html>"""


def chromium_render(folder, page, screenshot):
    """Render ``folder/page`` in headless Chromium: {title, images, broken
    (the src of every image that did not load), overlaps (pairs of a heading
    and another element whose boxes overlap on the rendered page), console
    (the page's console messages)}, and a screenshot of the page at
    ``screenshot``."""
    import json
    import re
    import shutil
    import subprocess

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    base = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--allow-file-access-from-files"]
    check = folder / f".check-{page}"
    check.write_text(_CHECK_PAGE.format(page=page))
    try:
        proc = subprocess.run(base + ["--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000", "--dump-dom",
                                      check.as_uri()], capture_output=True, text=True, timeout=120)
    finally:
        check.unlink()
    found = re.search(r'<pre id="result">(.*?)</pre>', proc.stdout, re.S)
    result = json.loads(found.group(1)) if found and found.group(1) != "pending" else {"title": None, "broken": None}
    result["console"] = [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]
    subprocess.run(base + ["--window-size=1200,2400", f"--screenshot={screenshot}", (folder / page).as_uri()],
                   capture_output=True, timeout=120)
    return result
