"""The Ornstein–Uhlenbeck observation model (SPEC §8.2): exact against a dense
Gaussian, O(n) along each curve, and checked on data from another process
(the lab-like generator's gauge: OU on a 5 Hz grid, rounded, subsampled)."""
import dataclasses

import numpy as np
import pytest
from scipy import stats

from silo_uq import model
from silo_uq.data import make_lablike
from silo_uq.uq.curves import Curve, parse_curves
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.priors import PriorsError, load_priors, parse_priors

TRUTH = {"phi": 0.62, "Cd": 0.86, "C": 0.60, "k": 1.9, "kozeny": 205.0, "beta": 6.05}
OU_TABLES = '''
[noise]
model = "ou"
[tcorr_water]
dist = "lognormal"
median = 1.0
sigma = 1.5
source = "SPEC 8.2"
[tcorr_dry]
dist = "lognormal"
median = 1.0
sigma = 1.5
source = "SPEC 8.2"
[tcorr_mixture]
dist = "lognormal"
median = 1.0
sigma = 1.5
source = "SPEC 8.2"
'''


def ou_priors():
    from pathlib import Path

    from silo_uq import priors

    return parse_priors(Path(str(priors.path())).read_text() + OU_TABLES, "ou.toml")


def two_curves(rng, sd=None):
    curves = []
    for i, scene in enumerate([model.Scene("water", 4.3e-3), model.Scene("dry", 4.3e-3, 250e-6)]):
        t = np.sort(rng.uniform(0, 0.8 * model.qoi(scene, TRUTH)["t_empty"][0], 12))
        mass = model.simulate(scene, TRUTH, t).mass[0] + rng.normal(0, 3e-3, t.size)
        curves.append(Curve(id=f"c{i}", scene=scene, time=t, mass=mass,
                            mass_sd=None if sd is None else rng.uniform(1e-3, 5e-3, t.size)))
    return curves


def dense_log_density(curve, sigma_kg, tcorr):
    """log N(r; 0, Σ) with Σ_ij = s_i s_j exp(-|t_i - t_j| / tcorr), from a dense matrix."""
    r = curve.mass - model.simulate(curve.scene, TRUTH, curve.time).mass[0]
    s = curve.mass_sd if curve.mass_sd is not None else np.full(r.size, sigma_kg)
    cov = np.outer(s, s) * np.exp(-np.abs(curve.time[:, None] - curve.time[None, :]) / tcorr)
    return r, cov


@pytest.mark.parametrize("with_sd", [False, True], ids=["sigma", "mass_sd"])
def test_ou_equals_the_dense_gaussian_and_its_conditionals(with_sd):
    rng = np.random.default_rng(4)
    curves = two_curves(rng, sd=with_sd or None)
    like = Likelihood(curves, ou_priors())
    assert like.parameters[-2:] == ("tcorr_dry", "tcorr_water") or "tcorr_water" in like.parameters
    tcorr = np.array([0.5, 3.0, 40.0])
    params = {**{k: np.full(3, v) for k, v in TRUTH.items()}, "sigma_water": np.full(3, 2.5),
              "sigma_dry": np.full(3, 3.5), "tcorr_water": tcorr, "tcorr_dry": 2 * tcorr}
    pointwise = like.pointwise(params)
    for j in range(3):
        start = 0
        for c, sigma, tc in zip(curves, (2.5e-3, 3.5e-3), (tcorr[j], 2 * tcorr[j])):
            r, cov = dense_log_density(c, sigma, tc)
            mine = pointwise[j, start:start + len(c)]
            np.testing.assert_allclose(mine.sum(), stats.multivariate_normal(cov=cov).logpdf(r), rtol=1e-10)
            # each term is log p(r_i | r_1..r_{i-1}) of the dense Gaussian
            for i in (1, len(c) // 2, len(c) - 1):
                whole = stats.multivariate_normal(cov=cov[:i + 1, :i + 1]).logpdf(r[:i + 1])
                part = stats.multivariate_normal(cov=cov[:i, :i]).logpdf(r[:i])
                np.testing.assert_allclose(mine[i], whole - part, rtol=1e-8, atol=1e-9)
            start += len(c)


def test_ou_tends_to_iid_as_the_correlation_time_vanishes():
    rng = np.random.default_rng(5)
    curves = two_curves(rng)
    base = {**TRUTH, "sigma_water": 3.0, "sigma_dry": 3.0}
    iid = Likelihood(curves, load_priors())(base)
    ou = Likelihood(curves, ou_priors())({**base, "tcorr_water": 1e-6, "tcorr_dry": 1e-6})
    np.testing.assert_allclose(ou, iid, rtol=1e-12)


def test_noise_tables_and_their_errors():
    assert ou_priors().noise_model == "ou" and load_priors().noise_model == "iid"
    assert "noise" in ou_priors().to_tables()
    with pytest.raises(PriorsError, match=r"\[noise\] model: unknown noise model 'ar2'"):
        parse_priors('[noise]\nmodel = "ar2"\n[phi]\ndist = "fixed"\nvalue = 0.6\nsource = "x"\n')
    with pytest.raises(PriorsError, match=r"\[noise\] lag: unknown key"):
        parse_priors('[noise]\nmodel = "ou"\nlag = 2\n[phi]\ndist = "fixed"\nvalue = 0.6\nsource = "x"\n')
    curves = two_curves(np.random.default_rng(6))
    from pathlib import Path

    from silo_uq import priors

    lacking = parse_priors(Path(str(priors.path())).read_text() + '[noise]\nmodel = "ou"\n')
    with pytest.raises(ValueError, match="lack tcorr_dry, tcorr_water, which the ou noise model needs"):
        Likelihood(curves, lacking)
    twice = dataclasses.replace(curves[0], time=np.repeat(curves[0].time[:6], 2), mass=np.repeat(curves[0].mass[:6], 2))
    with pytest.raises(ValueError, match="two points at t ="):
        Likelihood([twice], ou_priors())


def test_the_lablike_dataset_is_labelled_reproducible_and_loads():
    text = make_lablike.generate()
    assert text == make_lablike.generate() and text.startswith("# SYNTHETIC DATA (lab-like)")
    from importlib.resources import files

    assert (files("silo_uq.data") / "lablike_paper.csv").read_text() == text
    curves = parse_curves(text, "lablike")
    truths = make_lablike.truths(text)
    assert len(curves) == 35 and set(truths) == {c.id for c in curves}
    assert min(c.mass.min() for c in curves) < 0  # the tared gauge reads below zero once empty
    flat = 0
    for c in curves:  # a flat start: the readings before the opening are the full silo
        before = c.time < truths[c.id]["t0"]
        if before.any():
            flat += 1
            assert np.ptp(c.mass[before]) < 0.03  # noise of ~3 g only
    assert flat >= len(curves) // 2


def test_ou_recovers_the_lablike_gauge_noise():
    """On the lab-like water curves at their known opening, tare and physics,
    the OU maximum-likelihood σ and tcorr land near the generator's 3 g and 2 s
    (the generator rounds and subsamples: it is not the model's process), and
    the iid model's σ is what the issue saw go wrong."""
    from importlib.resources import files

    text = (files("silo_uq.data") / "lablike_paper.csv").read_text()
    truths = make_lablike.truths(text)
    water = []
    for c in parse_curves(text, "lablike"):
        if c.scene.kind == "water":
            t0, tare = truths[c.id]["t0"], truths[c.id]["tare"]
            water.append(dataclasses.replace(c, time=c.time - t0, mass=c.mass - tare * 1e-3))
    like = Likelihood(water, ou_priors())
    sig, tc = np.meshgrid(np.linspace(1.5, 6.0, 46), np.exp(np.linspace(np.log(0.2), np.log(20), 61)))
    params = {"Cd": np.full(sig.size, make_lablike.TRUTH["Cd"]), "sigma_water": sig.ravel(), "tcorr_water": tc.ravel()}
    ll = like(params)
    best = np.argmax(ll)
    assert abs(sig.ravel()[best] / make_lablike.OU_SIGMA_G - 1) <= 0.3
    assert 0.5 <= tc.ravel()[best] / make_lablike.OU_TCORR_S <= 2.0
    # the OU model is decisively preferred to independent noise on these data
    iid = Likelihood(water, load_priors())({"Cd": np.full(46, make_lablike.TRUTH["Cd"]),
                                           "sigma_water": np.linspace(1.5, 6.0, 46)})
    assert ll.max() - iid.max() > 10


TARE = '\n[tare]\nper = "curve"\ndist = "normal"\nmean = 1.0\nsd = 4.0\nsource = "a tared gauge: a few grams"\n'


@pytest.mark.parametrize("noise", ["iid", "ou"])
def test_the_tare_is_integrated_out_exactly(noise):
    """With a Gaussian tare per curve the likelihood is the dense Gaussian
    N(μ·1, Σ + s²·11ᵀ) of each curve, point by point, and the tare's
    conditional posterior is the dense one."""
    from pathlib import Path

    from silo_uq import priors

    text = Path(str(priors.path())).read_text() + (OU_TABLES if noise == "ou" else "") + TARE
    rng = np.random.default_rng(8)
    curves = two_curves(rng)
    like = Likelihood(curves, parse_priors(text))
    assert "tare" not in like.parameters  # no dimension added to the sampler
    params = {**{k: np.full(2, v) for k, v in TRUTH.items()}, "sigma_water": np.array([2.5, 4.0]),
              "sigma_dry": np.array([3.5, 2.0]), "tcorr_water": np.array([3.0, 0.7]),
              "tcorr_dry": np.array([6.0, 1.5])}
    pointwise = like.pointwise(params)
    tare_mean, tare_sd = like.tare_posterior(params)
    mu, s = 1e-3, 4e-3
    for j in range(2):
        start = 0
        for i_curve, (c, sigma, tc) in enumerate(zip(curves, ("sigma_water", "sigma_dry"), ("tcorr_water", "tcorr_dry"))):
            tcorr = params[tc][j] if noise == "ou" else 1e-300
            r, cov = dense_log_density(c, params[sigma][j] * 1e-3, tcorr)
            full = cov + s**2
            mine = pointwise[j, start:start + len(c)]
            np.testing.assert_allclose(mine.sum(), stats.multivariate_normal(mean=np.full(r.size, mu), cov=full).logpdf(r),
                                       rtol=1e-10)
            for i in (1, len(c) - 1):
                whole = stats.multivariate_normal(mean=np.full(i + 1, mu), cov=full[:i + 1, :i + 1]).logpdf(r[:i + 1])
                part = stats.multivariate_normal(mean=np.full(i, mu), cov=full[:i, :i]).logpdf(r[:i])
                np.testing.assert_allclose(mine[i], whole - part, rtol=1e-8, atol=1e-9)
            inv = np.linalg.inv(cov)
            precision = 1 / s**2 + inv.sum()
            np.testing.assert_allclose(tare_mean[j, i_curve], 1e3 * (mu / s**2 + (inv @ r).sum()) / precision, rtol=1e-9)
            np.testing.assert_allclose(tare_sd[j, i_curve], 1e3 / np.sqrt(precision), rtol=1e-9)
            start += len(c)


def test_the_tare_prior_must_be_per_curve_and_gaussian():
    base = '[Cd]\ndist = "fixed"\nvalue = 0.9\nsource = "x"\n'
    with pytest.raises(PriorsError, match=r'\[tare\] per: tare has one value per curve'):
        parse_priors(base + '[tare]\ndist = "normal"\nmean = 0.0\nsd = 5.0\nsource = "x"\n')
    with pytest.raises(PriorsError, match="needs dist = 'normal'"):
        parse_priors(base + '[tare]\nper = "curve"\ndist = "uniform"\nlower = -5.0\nupper = 5.0\nsource = "x"\n')
    with pytest.raises(PriorsError, match=r"\[Cd\] per: one value per curve is supported for tare"):
        parse_priors('[Cd]\nper = "curve"\ndist = "fixed"\nvalue = 0.9\nsource = "x"\n')


def test_the_tare_of_the_lablike_curves_is_recovered():
    """At the lab-like generator's physics and opening times, the conditional
    posterior of each curve's tare (OU noise at the generator's 3 g, 2 s)
    covers the true tare: the 95% intervals hold it for (nearly) every curve."""
    from importlib.resources import files
    from pathlib import Path

    from silo_uq import priors

    text = (files("silo_uq.data") / "lablike_paper.csv").read_text()
    truths = make_lablike.truths(text)
    chosen = [c for c in parse_curves(text, "lablike") if c.scene.kind == "water"]
    curves = [dataclasses.replace(c, time=c.time - truths[c.id]["t0"]) for c in chosen]
    prior_text = Path(str(priors.path())).read_text() + OU_TABLES + TARE.replace("mean = 1.0", "mean = 0.0")
    like = Likelihood(curves, parse_priors(prior_text))
    mean, sd = like.tare_posterior({"Cd": make_lablike.TRUTH["Cd"], "sigma_water": 3.0, "tcorr_water": 2.0})
    truth = np.array([truths[c.id]["tare"] for c in chosen])
    z = (mean[0] - truth) / sd[0]
    assert np.all(np.abs(z) < 3), z
    assert np.all(sd[0] < 2.5)  # the data say much more than the 4 g prior


def test_calibrate_reports_the_tare_of_each_curve(tmp_path):
    """A priors file with a per-curve tare: calibrate integrates it out, and
    summary.csv and posterior.nc report tare[<curve id>] (drawn from its exact
    conditional for every posterior draw), holding each true offset."""
    import pandas as pd
    from pathlib import Path

    from silo_uq import priors
    from silo_uq.cli import main
    from silo_uq.uq import posterior as post_io

    rng = np.random.default_rng(12)
    scene = model.Scene("water", 4.3e-3)
    tares = {"w1": -4.0, "w2": 2.0, "w3": 6.0}
    rows = []
    for cid, tare in tares.items():
        t = np.sort(rng.uniform(0, 300, 30))
        m = 1e3 * model.simulate(scene, TRUTH, t).mass[0] + tare + rng.normal(0, 3.0, t.size)
        rows += [{"curve": cid, "scene": "water", "aperture_mm": 4.3, "grain_um": None, "time_s": ti, "mass_g": mi}
                 for ti, mi in zip(t, m)]
    pd.DataFrame(rows).to_csv(tmp_path / "d.csv", index=False)
    (tmp_path / "p.toml").write_text(Path(str(priors.path())).read_text() + TARE.replace("mean = 1.0", "mean = 0.0"))
    out = tmp_path / "out"
    assert main(["calibrate", "--data", str(tmp_path / "d.csv"), "--priors", str(tmp_path / "p.toml"),
                 "--max-steps", "3000", "--min-ess", "300", "--workers", "1", "--out", str(out)]) == 0
    summary = pd.read_csv(out / "summary.csv").set_index("parameter")
    for cid, tare in tares.items():
        row = summary.loc[f"tare[{cid}]"]
        assert row["hdi_3%"] <= tare <= row["hdi_97%"], (cid, row.to_dict())
    assert summary.loc["Cd", "hdi_3%"] <= TRUTH["Cd"] <= summary.loc["Cd", "hdi_97%"]
    idata = post_io.load(out / "posterior.nc")
    assert idata.posterior["tare"].dims == ("chain", "draw", "tare_curve")
    prop = tmp_path / "prop"  # propagation draws only the model's parameters
    assert main(["propagate", "--posterior", str(out / "posterior.nc"), "--draws", "50", "--band-draws", "20",
                 "--workers", "1", "--out", str(prop)]) == 0


def test_a_noise_model_registered_from_a_test_file_calibrates(tmp_path):
    """The noise interface: a Student-t model plugs in without touching
    silo-uq, the likelihood is its density (checked against scipy), and the
    fit recovers the generator's C_d."""
    from pathlib import Path

    import silo_uq as su
    from silo_uq.uq import noise
    from silo_uq.uq.likelihood import Likelihood
    from toy_noise import NU, SCALE, StudentT

    noise.register(StudentT())
    try:
        priors_file = tmp_path / "t.toml"
        priors_file.write_text(Path(su.load_priors(None).path).read_text(encoding="utf-8")
                               + '\n[noise]\nmodel = "student_t"\nsource = "a test"\n', encoding="utf-8")
        priors = su.load_priors(priors_file)
        assert priors.noise_model == "student_t"
        curves = su.read_curves(su.bundled_data_path())
        water = [c for c in curves if c.id == "water-D4.3"]
        likelihood = Likelihood(water, priors)
        params = {"Cd": np.array([0.9, 0.88]), "sigma_water": np.array([3.0, 5.0])}
        r = water[0].mass - model.simulate(water[0].scene, params, water[0].time).mass  # kg
        sigma = params["sigma_water"][:, None] * 1e-3
        expected = stats.t.logpdf(r / sigma, NU, scale=SCALE).sum(axis=1) - r.shape[1] * np.log(sigma[:, 0])
        np.testing.assert_allclose(likelihood(params), expected, rtol=1e-12)
        frame = su.curves_frame(curves)
        fit = su.calibrate(frame[frame.curve == "water-D4.3"], priors, seed=3, max_steps=2000, min_ess=200,
                           progress=False)
        cd = fit.summary.set_index("parameter").loc["Cd"]
        assert fit.converged and abs(cd["mean"] - 0.9) < 4 * cd["sd"] + 0.005  # the generator's C_d is 0.9
        fit.write(tmp_path / "out")
        assert "noise student_t" in (tmp_path / "out" / "calibration.html").read_text(encoding="utf-8")
    finally:
        noise.unregister("student_t")
    with pytest.raises(Exception, match="unknown noise model 'student_t'"):
        su.load_priors(priors_file)
