"""Any silo, any subset of curves: the set-up of each curve carried through
every command, recovery on a silo that is not the paper's (curves from the
independent references), studies of one kind only, the resume fingerprint,
the pointwise log-likelihood and staged results."""
import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from silo_uq import model
from silo_uq import priors as bundled_priors
from silo_uq.data import make_lablike
from silo_uq.model import reference
from silo_uq.cli import main
from silo_uq.uq import posterior as post_io
from silo_uq.uq.sampler import Posterior, fingerprint
from silo_uq.uq.curves import load_curves, parse_curves
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.priors import load_priors, parse_priors

from conftest import html_tables, image_sources

#: A silo that is not the paper's: 50 mm inside, water to 40 cm, grains to 20
#: cm, glass beads of 2500 kg/m³.
SETUP = {"silo_diameter_mm": 50.0, "fill_liquid_cm": 40.0, "fill_grains_cm": 20.0, "rho_grain_kg_m3": 2500.0}
SETUP_SI = {"silo_diameter": 0.05, "fill_liquid": 0.40, "fill_grains": 0.20, "rho_grain": 2500.0}
TRUTH = {"phi": 0.62, "Cd": 0.85, "C": 0.60, "k": 1.8, "kozeny": 200.0, "beta": 6.0}
SIGMA_G = 3.0
SCENES = [("dry", 3.1, 250), ("dry", 6.3, 690), ("water", 4.3, None), ("mixture", 4.3, 250), ("mixture", 6.3, 480),
          ("mixture", 5.4, 100)]
COLUMNS = ["curve", "scene", "aperture_mm", "grain_um", "time_s", "mass_g", *SETUP]


def reference_mass(scene, p, t):
    """M(t) [kg] from the paper's equations, sharing no code with the model
    (the lab-like generator's references: closed forms, solve_ivp)."""
    return make_lablike.true_mass(scene, p, t)


def curve_rows(kinds=None, seed=5, points=30, setup=SETUP):
    rng = np.random.default_rng(seed)
    rows = []
    for kind, D, d in SCENES:
        if kinds and kind not in kinds:
            continue
        applies = {k: v for k, v in setup.items() if not (kind == "dry" and k == "fill_liquid_cm")
                   and not (kind == "water" and k in ("fill_grains_cm", "rho_grain_kg_m3"))}
        scene = model.Scene(kind, D * 1e-3, None if d is None else d * 1e-6,
                            **{k: v for k, v in SETUP_SI.items() if k in model.registry.physics(kind).SETUP})
        t_end = 0.9 * model.qoi(scene, TRUTH)["t_empty"][0]
        t = np.sort(rng.uniform(0, t_end, points))
        mass = reference_mass(scene, TRUTH, t) + rng.normal(0, SIGMA_G * 1e-3, points)
        for ti, mi in zip(t, mass):
            rows.append({"curve": f"{kind}-{D}-{d}", "scene": kind, "aperture_mm": D, "grain_um": d, "time_s": ti,
                         "mass_g": 1e3 * mi, **{k: applies.get(k) for k in SETUP}})
    return pd.DataFrame(rows, columns=COLUMNS)


def write_data(path, frame, note="# SYNTHETIC: curves of a 50 mm silo from the independent references\n"):
    path.write_text(note + frame.to_csv(index=False))
    return path


@pytest.fixture(scope="module")
def other_silo(tmp_path_factory):
    root = tmp_path_factory.mktemp("other_silo")
    data = write_data(root / "data.csv", curve_rows())
    out = root / "cal"
    assert main(["calibrate", "--data", str(data), "--out", str(out), "--max-steps", "4000", "--min-ess", "400",
                 "--workers", "1"]) == 0
    return root, data, out


def test_the_setup_columns_reach_the_scenes(other_silo):
    _, data, _ = other_silo
    curves = load_curves(data)
    by_kind = {c.scene.kind: c.scene for c in curves}
    assert by_kind["mixture"].silo_diameter == 0.05 and by_kind["mixture"].fill_liquid == 0.4
    assert by_kind["mixture"].fill_grains == 0.2 and by_kind["mixture"].rho_grain == 2500.0
    assert by_kind["dry"].fill_grains == 0.2 and by_kind["water"].fill_liquid == 0.4
    assert by_kind["mixture"].viscosity == 1e-3  # empty cell: the paper's default


def test_recovery_on_a_silo_that_is_not_the_papers(other_silo):
    _, _, out = other_silo
    table = pd.read_csv(out / "summary.csv").set_index("parameter")
    assert (table.r_hat <= 1.01).all() and (table.ess_bulk >= 400).all()
    for name, value in TRUTH.items():
        assert table.loc[name, "hdi_3%"] <= value <= table.loc[name, "hdi_97%"], (name, table.loc[name].to_dict())
    for name in ("sigma_dry", "sigma_water", "sigma_mixture"):
        assert 1.5 < table.loc[name, "mean"] < 5.0
    page = (out / "calibration.html").read_text()
    assert "Set-up of the scenes" in page and ">50<" in page and ">2500<" in page


def test_propagate_reads_the_study_back_with_its_setup(other_silo, tmp_path):
    _, _, out = other_silo
    idata = post_io.load(out / "posterior.nc")
    study = post_io.study_of(idata)
    assert {c.scene.silo_diameter for c in study.curves} == {0.05}
    prop = tmp_path / "prop"
    assert main(["propagate", "--posterior", str(out / "posterior.nc"), "--draws", "300", "--band-draws", "50",
                 "--workers", "1", "--out", str(prop)]) == 0
    qoi = pd.read_csv(prop / "qoi.csv")
    assert (qoi.silo_diameter_mm == 50).all() and len(qoi.groupby(["kind", "aperture_mm", "grain_um"],
                                                                   dropna=False)) == len(SCENES)
    assert qoi[qoi.kind == "dry"].fill_liquid_cm.isna().all() and (qoi[qoi.kind == "mixture"].fill_liquid_cm == 40).all()
    for row in qoi[(qoi.kind == "mixture") & (qoi.qoi == "t_surge")].itertuples():
        scene = model.Scene("mixture", row.aperture_mm * 1e-3, row.grain_um * 1e-6, **SETUP_SI)
        truth = reference.qoi_mp(scene, TRUTH)["t_surge"]
        assert row._7 <= truth <= row._9, (row.aperture_mm, row.grain_um, truth)  # q2.5 <= truth <= q97.5
    # A scene the user names takes the set-up its kind's curves share.
    named = tmp_path / "named"
    assert main(["propagate", "--posterior", str(out / "posterior.nc"), "--scenes", "mixture:5:300", "--draws", "50",
                 "--band-draws", "20", "--workers", "1", "--out", str(named)]) == 0
    assert (pd.read_csv(named / "qoi.csv").silo_diameter_mm == 50).all()


def test_arviz_loo_works_on_the_posterior_file(other_silo):
    import arviz as az

    _, _, out = other_silo
    idata = post_io.load(out / "posterior.nc")
    ll = idata.log_likelihood["obs"]
    assert ll.dims == ("chain", "draw", "point") and ll.shape[2] == 6 * 30
    assert ll.shape[:2] == idata.posterior["phi"].shape
    # The pointwise values sum to the likelihood the sampler used.
    curves = post_io.study_of(idata).curves
    priors = load_priors()
    like = Likelihood(curves.curves, priors)
    draw = {n: np.array([float(idata.posterior[n][0, 0])]) for n in like.parameters}
    np.testing.assert_allclose(float(ll[0, 0].astype(float).sum()), like(draw)[0], rtol=1e-6)  # stored as float32
    loo = az.loo(idata, pointwise=True)
    assert np.isfinite(loo.elpd_loo) and loo.pareto_k.shape == (6 * 30,)
    assert float(np.max(loo.pareto_k)) < 0.7


@pytest.mark.parametrize("change", ["aperture", "mass_sd", "priors", "setup"])
def test_a_changed_input_never_resumes_a_stale_chain(change):
    curves = parse_curves(write_text_of(curve_rows(kinds=("water", "dry"), points=8)), "a.csv").curves
    priors = load_priors()
    base = fingerprint(Posterior(Likelihood(curves, priors), priors), 32, 1, "map")
    frame = curve_rows(kinds=("water", "dry"), points=8)
    if change == "aperture":
        frame.loc[frame.scene == "water", "aperture_mm"] = 4.4
    elif change == "mass_sd":
        frame["mass_sd_g"] = 3.0
    elif change == "setup":
        frame.loc[frame.scene == "water", "silo_diameter_mm"] = 51.0
    elif change == "priors":
        text = Path(str(bundled_priors.path())).read_text().replace("median = 3.0", "median = 3.5", 1)
        priors = parse_priors(text)
    other = parse_curves(write_text_of(frame), "a.csv").curves
    changed = fingerprint(Posterior(Likelihood(other, priors), priors), 32, 1, "map")
    assert changed != base
    assert (changed["data"] != base["data"]) == (change != "priors")


def write_text_of(frame):
    return frame.to_csv(index=False)


def test_calibrate_starts_a_new_chain_when_the_data_changed(tmp_path, capsys):
    data = write_data(tmp_path / "d.csv", curve_rows(kinds=("water",), points=10))
    out = tmp_path / "out"
    args = ["calibrate", "--data", str(data), "--out", str(out), "--max-steps", "300", "--min-ess", "1e9",
            "--workers", "1"]
    assert main(args) == 0
    frame = curve_rows(kinds=("water",), points=10)
    frame["aperture_mm"] = 4.4
    write_data(data, frame)
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "holds a chain of another run (differs in data)" in err and "starting a new chain" in err
    assert "resumed from 0" in (out / "calibration.html").read_text()


# A study that stops at 600 steps, converged or not: these tests check what it writes, not its chain.
STUDY = ["--sobol-n-max", "256", "--max-steps", "600", "--min-ess", "150", "--draws", "100", "--workers", "2"]


def _partial_priors(path, kinds):
    """A priors file with only what ``kinds`` need (taken from paper.toml)."""
    tables = tomllib.loads(Path(str(bundled_priors.path())).read_text())
    names = {n for k in kinds for n in model.registry.physics(k).PARAMETERS} | {f"sigma_{k}" for k in kinds}
    lines = []
    for name in names:
        lines.append(f"[{name}]")
        lines += [f"{key} = {json.dumps(value)}" for key, value in tables[name].items()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("kind", ["mixture", "dry", "water"])
def test_a_study_of_one_kind_runs_end_to_end(tmp_path, kind):
    data = write_data(tmp_path / "d.csv", curve_rows(kinds=(kind,), points=20))
    priors = _partial_priors(tmp_path / "p.toml", [kind])
    out = tmp_path / "study"
    assert main(["study", "--data", str(data), "--priors", str(priors), "--out", str(out), *STUDY]) == 0
    needs = set(model.registry.physics(kind).PARAMETERS)
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary.parameter) == needs | {f"sigma_{kind}"}
    for name in ("sobol.csv", "qoi.csv", "coverage.csv"):
        assert set(pd.read_csv(out / name).kind) == {kind}, name
    assert set(pd.read_csv(out / "sobol.csv").parameter) <= needs
    assert (pd.read_csv(out / "qoi.csv").silo_diameter_mm == 50).all()
    claims = pd.read_csv(out / "claims.csv")
    assert claims.claim.str.startswith("not evaluated").all()
    html = (out / "index.html").read_text()
    assert "Set-up of the scenes" in html and "SYNTHETIC" in html
    for src in image_sources(html):
        assert (out / src).is_file(), src
    assert not any(p.name.startswith(".staging") for p in out.iterdir())


def test_a_study_that_stops_leaves_the_previous_one_whole(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    data = write_data(tmp_path / "d.csv", curve_rows(kinds=("water", "dry"), points=15))
    out = tmp_path / "study"
    assert main(["study", "--data", str(data), "--out", str(out), *STUDY]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    other = tmp_path / "other.toml"
    other.write_text(Path(str(bundled_priors.path())).read_text().replace("median = 3.0", "median = 4.0", 1))
    proc = subprocess.Popen([sys.executable, "-m", "silo_uq", "study", "--data", str(data), "--priors", str(other),
                             "--out", str(out), *STUDY[:-2], "--max-steps", "20000", "--min-ess", "1e9"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (out / ".staging-study" / "chain.h5").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)  # well into the calibration
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == before  # the previous study, whole, and nothing of the stopped one
    assert str(other) not in (out / "index.html").read_text()
    assert main(["study", "--data", str(data), "--priors", str(other), "--out", str(out), *STUDY]) == 0
    assert str(other) in (out / "index.html").read_text()
    assert not (out / ".staging-study").exists()


def test_a_partial_priors_file_and_a_fixed_parameter_are_reported(tmp_path):
    data = write_data(tmp_path / "d.csv", curve_rows(kinds=("mixture",), points=20))
    priors = tmp_path / "mine.toml"
    priors.write_text('[phi]\ndist = "uniform"\nlower = 0.58\nupper = 0.66\nsource = "my lab"\n'
                      '[kozeny]\ndist = "fixed"\nvalue = 200.0\nsource = "Carman, rounded"\n')
    out = tmp_path / "cal"
    assert main(["calibrate", "--data", str(data), "--priors", str(priors), "--out", str(out), "--max-steps", "1500", "--min-ess", "150", "--workers", "2"]) == 0
    summary = pd.read_csv(out / "summary.csv").set_index("parameter")
    assert set(summary.index) == {"phi", "Cd", "beta", "sigma_mixture", "kozeny"}
    fixed = summary.loc["kozeny"]
    assert fixed["mean"] == fixed["hdi_3%"] == fixed["hdi_97%"] == 200.0 and fixed["sd"] == 0
    assert np.isnan(fixed["r_hat"]) and summary.drop("kozeny").r_hat.notna().all()
    html = (out / "calibration.html").read_text()
    bundled = str(bundled_priors.path())
    assert f"Cd, beta, sigma_mixture not in it, taken from {bundled}" in html and "fixed: kozeny = 200" in html
    table = html_tables(html)["Priors"].set_index("parameter")
    assert table.loc["phi", "from"] == str(priors) and table.loc["Cd", "from"] == bundled
    assert table.loc["kozeny", "arguments"] == "value=200" and "C" not in table.index  # a dry parameter: unused
