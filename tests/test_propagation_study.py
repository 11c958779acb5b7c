"""Propagation of draws into QoIs and bands, and the one-command study."""
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from silo_uq import model, paper
from silo_uq.cli import main

from conftest import image_sources
from silo_uq.uq import posterior as post_io
from silo_uq.uq import propagation
from silo_uq.uq.curves import Curve
from silo_uq.uq.study import paper_scenes

sys.path.insert(0, str(Path(__file__).parent))
from test_calibration import SCENES, TRUTH, synthetic_curves  # noqa: E402

NOISE = {f"sigma_{k}": 3.0 for k in ("dry", "water", "mixture")}


def spread(params, n, seed, rel=0.002):
    rng = np.random.default_rng(seed)
    return {k: v * (1 + rel * rng.standard_normal(n)) for k, v in params.items()}


@pytest.mark.parametrize("scene", [model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("dry", 3.1e-3, 480e-6),
                                   model.Scene("water", 6.3e-3)], ids=lambda s: s.kind)
def test_bands_are_nested_and_ordered(scene):
    bands = propagation.curve_bands(scene, spread({**TRUTH}, 300, 1, rel=0.02))
    probs = np.array(bands["probabilities"])
    assert np.all(np.diff(probs) > 0) and 0.5 in probs
    for key in ("mass", "flow_rate") + (("flow_at_level",) if scene.kind == "mixture" else ()):
        q = bands[key]
        assert np.all(np.diff(q, axis=0) >= -1e-15), key  # 2.5% <= 5% <= 25% <= 50% <= ... <= 97.5%
    assert bands["t"][0] == 0 and np.all(np.diff(bands["t"]) > 0)


def test_predictive_coverage_is_close_to_nominal():
    rng = np.random.default_rng(7)
    curves = []
    for i, scene in enumerate(SCENES):
        t = np.sort(rng.uniform(0, 0.8 * model.qoi(scene, TRUTH)["t_empty"][0], 60))
        mass = model.simulate(scene, TRUTH, t).mass[0] + rng.normal(0, 3e-3, t.size)
        curves.append(Curve(id=f"c{i}", scene=scene, time=t, mass=mass))
    n = 2000
    params = {k: np.full(n, v) for k, v in TRUTH.items()}
    noise = {k: np.full(n, v) for k, v in NOISE.items()}
    table = propagation.predictive_coverage(curves, params, noise, seed=3)
    weights = table.points / table.points.sum()
    for level in (50, 90, 95):
        share = float((table[f"inside_{level}%"] * weights).sum())
        assert abs(share - level / 100) < 0.06, (level, share)


def test_qoi_table_has_the_spec_columns_and_contains_the_truth():
    params = spread(TRUTH, 500, 2)
    table = propagation.qoi_table(paper_scenes(), params, spread(TRUTH, 500, 3, rel=0.05))
    assert list(table.columns) == propagation.QOI_COLUMNS
    assert set(table[table.kind == "water"].qoi) == {"t_empty", "q_initial"}
    mix = table[(table.kind == "mixture") & (table.aperture_mm == 4.3) & (table.grain_um == 250)].set_index("qoi")
    truth = model.qoi(model.Scene("mixture", 4.3e-3, 250e-6), TRUTH)
    for name in model.QOI_NAMES:
        assert mix.loc[name, "q2.5"] <= truth[name][0] <= mix.loc[name, "q97.5"]
    out = table[(table.kind == "mixture") & (table.aperture_mm == 3.1) & (table.grain_um == 690)]
    assert out[["mean", "q50"]].isna().all().all()


def test_claims_are_probabilities():
    params = spread(TRUTH, 200, 4)
    result = paper.claims(params)
    assert len(result) == 4 and all(0 <= c["probability"] <= 1 for c in result)
    assert result[1]["probability"] == 1.0  # β = 6.05: (1 + β d/D) within 5% of (1 + 6 d/D)
    assert result[3]["probability"] == 0.0 and result[3]["median"] < 2  # the model's ratio is ~1.4, not 4



@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    out = root / "out"
    assert main(["study", "--data", str(_small_data(root / "data.csv")), "--out", str(out), *STUDY_OPTIONS]) == 0
    return out


def test_study_writes_every_file_and_every_image_it_references(small_study):
    for name in ("sobol.csv", "posterior.nc", "summary.csv", "qoi.csv", "index.html", "sensitivity.html",
                 "calibration.html", "claims.csv", "coverage.csv", "chain.h5"):
        assert (small_study / name).is_file(), name
    html = (small_study / "index.html").read_text()
    assert "SYNTHETIC" in html
    sources = image_sources(html)
    assert len(sources) >= 8
    for src in sources:
        assert (small_study / src).is_file(), src


def test_study_intervals_contain_the_generating_qois(small_study):
    table = pd.read_csv(small_study / "qoi.csv")
    checked = 0
    for scene in SCENES:
        truth = model.qoi(scene, TRUTH)
        rows = table[(table.kind == scene.kind) & np.isclose(table.aperture_mm, scene.aperture * 1e3)]
        if scene.grain is not None:
            rows = rows[np.isclose(rows.grain_um, scene.grain * 1e6)]
        for row in rows.itertuples():
            assert row._7 <= truth[row.qoi][0] <= row._9, (scene.label(), row.qoi)  # q2.5 <= truth <= q97.5
            checked += 1
    assert checked >= 20


def test_propagate_into_a_scene_the_user_names(small_study, tmp_path):
    out = tmp_path / "prop"
    assert main(["propagate", "--posterior", str(small_study / "posterior.nc"), "--scenes", "mixture:8:300,water:2",
                 "--draws", "100", "--band-draws", "50", "--workers", "1", "--out", str(out)]) == 0
    table = pd.read_csv(out / "qoi.csv")
    named = table[(table.kind == "mixture") & (table.aperture_mm == 8) & (table.grain_um == 300)]
    assert set(named.qoi) == set(model.QOI_NAMES) and named["q50"].notna().all()
    assert ((table.kind == "water") & (table.aperture_mm == 2)).sum() == 2


def test_propagate_refuses_a_file_that_is_not_a_posterior(tmp_path):
    import subprocess

    bogus = tmp_path / "posterior.nc"
    bogus.write_text("not netcdf")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "propagate", "--posterior", str(bogus), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "not a readable posterior file" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()


def _small_data(path):
    curves = synthetic_curves(TRUTH, seed=8, points=20)
    rows = [{"curve": c.id, "scene": c.scene.kind, "aperture_mm": f"{c.scene.aperture * 1e3:g}",
             "grain_um": "" if c.scene.grain is None else f"{c.scene.grain * 1e6:g}", "time_s": t, "mass_g": 1e3 * m}
            for c in curves for t, m in zip(c.time, c.mass)]
    path.write_text("# SYNTHETIC: test curves\n" + pd.DataFrame(rows).to_csv(index=False))
    return path


STUDY_OPTIONS = ["--sobol-n-max", "512", "--max-steps", "1500", "--min-ess", "200", "--draws", "300", "--workers", "2"]


# Slow (80 s: three more studies): tests/test_any_silo.py kills a study and finds the previous one whole, and
# tests/test_calibration.py resumes a killed chain to the same numbers; this one does both for a whole study.
@pytest.mark.slow
def test_a_killed_study_leaves_complete_files_and_resumes_to_the_same_numbers(small_study, tmp_path):
    """Killed twice and run again, the study finishes with the tables of an
    uninterrupted run of the same seed, byte for byte (so this is also the
    test that the same seed gives the same numbers)."""
    import signal
    import subprocess
    import time

    import h5py

    data = _small_data(tmp_path / "data.csv")
    out = tmp_path / "out"
    args = [sys.executable, "-m", "silo_uq", "study", "--data", str(data), "--out", str(out), *STUDY_OPTIONS]
    for delay in (np.random.default_rng(12).uniform(4, 16), 25.0):
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        for path in out.iterdir():  # whatever exists under its own name is complete
            if path.name.startswith("."):
                continue
            if path.suffix == ".csv":
                pd.read_csv(path)
            elif path.suffix == ".png":
                assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.read_bytes()[-8:-4] == b"IEND"
            elif path.suffix == ".h5":
                with h5py.File(path) as f:
                    assert f["chain"].shape[0] == f.attrs["iteration"]
            elif path.suffix == ".html":
                assert path.read_text().rstrip().endswith("</html>")
    store = out / ".staging-study" / "chain.h5"  # the interrupted study's chain, not yet published
    resumed_from = h5py.File(store).attrs["iteration"] if store.exists() else 0
    proc = subprocess.run(args, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert f"resumed from step {resumed_from}" in (out / "index.html").read_text()
    for name in ("sobol.csv", "summary.csv", "qoi.csv"):
        assert (out / name).read_bytes() == (small_study / name).read_bytes(), name


def test_the_mass_bands_show_a_new_reading_with_its_noise():
    scene = model.Scene("water", 4.3e-3)
    params = {**spread(TRUTH, 2000, 9, rel=1e-4), "sigma_water": np.full(2000, 3.0)}
    bands = propagation.curve_bands(scene, params)
    probs = [round(p, 10) for p in bands["probabilities"]]
    lo, hi = probs.index(0.025), probs.index(0.975)
    model_width = bands["mass"][hi] - bands["mass"][lo]
    reading_width = bands["mass_predictive"][hi] - bands["mass_predictive"][lo]
    middle = slice(10, 100)  # while the silo drains
    assert np.all(reading_width[middle] > model_width[middle])
    np.testing.assert_allclose(np.median(reading_width[middle]), 2 * 1.96 * 3e-3, rtol=0.1)


def test_predictive_coverage_adds_each_curves_tare():
    rng = np.random.default_rng(17)
    scene = model.Scene("water", 4.3e-3)
    curves, tares = [], {"a": -8.0, "b": 9.0}
    for cid, tare in tares.items():
        t = np.sort(rng.uniform(0, 300, 200))
        mass = model.simulate(scene, TRUTH, t).mass[0] + (tare + rng.normal(0, 3.0, t.size)) * 1e-3
        curves.append(Curve(id=cid, scene=scene, time=t, mass=mass))
    n = 2000
    params = {k: np.full(n, v) for k, v in TRUTH.items()}
    noise = {"sigma_water": np.full(n, 3.0)}
    without = propagation.predictive_coverage(curves, params, noise, seed=1)
    with_tare = propagation.predictive_coverage(curves, {**params, **{f"tare[{c}]": np.full(n, v) for c, v in
                                                                     tares.items()}}, noise, seed=1)
    assert (with_tare["inside_95%"] > 0.9).all() and (without["inside_95%"] < 0.5).all()


def _page_text(html):
    import html as html_module
    import re

    return html_module.unescape(re.sub(r"<[^>]+>", " ", html))


def test_the_study_page_opens_with_its_verdict_and_links_every_page_and_table(small_study):
    from conftest import html_tables

    html = (small_study / "index.html").read_text()
    verdict, what_was_run, findings = (html.index(h) for h in ("<h2>Verdict</h2>", "<h2>What was run</h2>",
                                                             "<h2>Findings</h2>"))
    assert verdict < what_was_run < findings
    box = _page_text(html[verdict:what_was_run])
    converged = bool(post_io.load(small_study / "posterior.nc").attrs["converged"])
    assert ("The MCMC converged in" in box) == converged and ("did NOT converge" in box) == (not converged)
    assert "The model fits the data" in box
    assert "The model cannot reproduce the paper's claim (iii-b)" in box  # the ratio of almost 4: read first
    links = set(re.findall(r"<a href='([^']+)'>", html))
    assert {"sensitivity.html", "calibration.html", "posterior.nc"} <= links
    assert {p.name for p in small_study.glob("*.csv")} <= links
    assert "compare.html: — (not written" in _page_text(html)
    for name in ("index.html", "calibration.html", "sensitivity.html"):  # no NaN anywhere a person reads
        text = _page_text((small_study / name).read_text())
        assert not re.search(r"\bnan\b", text, re.I), name
    claims = html_tables(html)["The paper's claims: probability under prior and posterior"]
    for row in claims.itertuples():  # the text rounds as the table does
        assert f"{row.claim}: probability {row.prior_probability} under the prior, " \
               f"{row.posterior_probability} under the posterior" in _page_text(html)


def test_a_users_synthetic_file_is_quoted_not_described(small_study):
    html = (small_study / "index.html").read_text()
    assert "says of itself &quot;SYNTHETIC: test curves&quot;" in html
    assert "make_synthetic" not in html and "own model" not in html


def test_the_verdict_warns_where_the_model_does_not_fit():
    from silo_uq.reports import verdict

    coverage = pd.DataFrame({"kind": ["water", "water", "mixture"], "curve": ["w1", "w2", "m1"],
                             "points": [40, 60, 50], "inside_95%": [0.95, 0.5, 0.96]})
    lines = verdict.fit(coverage)
    assert lines[0] == (True, "The model fits the data: the 95% posterior-predictive band holds mixture 96% of the "
                              "points.")
    ok, text = lines[1]
    assert not ok and text.startswith("The model does not fit the water curves: only 68% of their 100 points")
    assert "worst: w2, 50%" in text


@pytest.mark.skipif(not __import__("shutil").which("chromium"), reason="headless Chromium (Debian's chromium) absent")
def test_the_pages_render_in_a_browser_with_every_image(small_study, tmp_path):
    from conftest import chromium_render

    for name in ("index.html", "calibration.html", "sensitivity.html"):
        shot = tmp_path / f"{name}.png"
        result = chromium_render(small_study, name, shot)
        assert result["title"] and result["title"].startswith("silo-uq"), (name, result)
        assert result["images"] >= 3 and result["broken"] == [], (name, result)
        assert result["overlaps"] == [], (name, result["overlaps"])  # no heading runs into anything
        assert result["console"] == [], (name, result["console"])
        assert shot.is_file() and shot.stat().st_size > 20_000, name
    bare = tmp_path / "bare"  # the same page without its figures: the check sees every one missing
    bare.mkdir()
    (bare / "index.html").write_bytes((small_study / "index.html").read_bytes())
    missing = chromium_render(bare, "index.html", tmp_path / "bare.png")
    assert missing["broken"] and len(missing["broken"]) == missing["images"]
    (bare / "overlap.html").write_text("<html><head><title>silo-uq t</title></head><body><p>a long paragraph</p>"
                                       "<h3 style='margin-top:-1.2em'>a heading pulled onto it</h3></body></html>")
    assert chromium_render(bare, "overlap.html", tmp_path / "overlap.png")["overlaps"]  # the check sees one
