"""Every observation is data: levels from video, flow rates, a dry table of
Beverloo's Q, each with its own noise.  The data are made by independent
references (closed forms and the reference ODE solved by ``solve_ivp``),
never by the model code under test; the recovery is checked against the
known truth."""
import numpy as np
import pandas as pd
import pytest

import silo_uq as su
from silo_uq import model
from silo_uq.cli import main
from silo_uq.model import reference

TRUTH = {"phi": 0.635, "Cd": 0.9, "kozeny": 180.0, "beta": 5.9, "C": 0.58, "k": 1.5}
RHO_GRAIN = 2660.0


def _summary(fit):
    return fit.summary.set_index("parameter")


def _holds(summary, name, truth, spread=3.0):
    row = summary.loc[name]
    return row["hdi_3%"] <= truth <= row["hdi_97%"] or abs(row["mean"] - truth) < spread * row["sd"]


def _write(path, header, rows):
    path.write_text("# SYNTHETIC: made by an independent reference for a test\n" + header + "\n"
                    + "\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    """Two mixture curves read from video only (both levels every 5 s, 0.2 cm noise), no mass."""
    rng = np.random.default_rng(11)
    rows = []
    for D, d in ((4.3, 250.0), (6.3, 100.0)):
        scene = model.Scene("mixture", D * 1e-3, d * 1e-6)
        t_surge = reference.mixture_t_surge_ivp(scene, TRUTH, rtol=1e-10)
        t = np.arange(0.0, 0.95 * t_surge, 5.0)
        h_s, h_l = reference.mixture_levels_ivp(scene, TRUTH, t)
        for ti, s, l in zip(t, h_s + rng.normal(0, 0.002, t.size), h_l + rng.normal(0, 0.002, t.size)):
            rows.append(f"video-{D}-{d:g},mixture,{D},{d:g},{ti:g},{100 * l:.3f},{100 * s:.3f}")
    return _write(tmp_path_factory.mktemp("video") / "levels.csv",
                  "curve,scene,aperture_mm,grain_um,time_s,level_liquid_cm,level_grains_cm", rows)


def test_levels_alone_recover_the_mixture_physics_and_pin_beta(video):
    curves = su.read_curves(video)
    assert all(c.mass is None and c.observables == ("level_liquid", "level_grains") for c in curves)
    fit = su.calibrate(curves, max_steps=4000, min_ess=150, workers=1, progress=False)
    summary = _summary(fit)
    # φ, C_d and K lie on a ridge the levels cannot resolve (they fix the bed's resistance, not its parts):
    # the chain mixes slowly along it, so R-hat, not the ESS target, is what is asked of it here
    assert summary.r_hat.max() < 1.03 and "sigma_mixture" not in summary.index  # no mass, no mass noise
    for name in ("phi", "Cd", "kozeny", "beta"):
        assert _holds(summary, name, TRUTH[name]), (name, summary.loc[name].to_dict())
    assert summary.loc["beta", "sd"] < 0.2 / 2.5  # the prior's sd is 0.2: the levels pin β far tighter
    assert abs(summary.loc["sigma_level_mixture", "mean"] - 0.2) < 0.04  # the camera's 0.2 cm
    points = sum(c.observed(n)[0].size for c in curves for n in c.observables)
    assert fit.idata.log_likelihood["obs"].sizes["point"] == points  # one entry per observation
    assert set(fit.idata.log_likelihood["observable"].values) == {"level_liquid", "level_grains"}


def test_a_dry_flow_rate_table_pins_k_twice_as_tightly_as_one_dry_curve(tmp_path):
    rng = np.random.default_rng(3)
    flow = {(D, d): reference.beverloo_flow(model.Scene("dry", D * 1e-3, d * 1e-6), TRUTH) for D in (3.1, 4.3, 5.4, 6.3)
            for d in (100.0, 250.0, 480.0)}
    rows = [f"tab-D{D}-d{d:g},dry,{D},{d:g},,{1e3 * q + rng.normal(0, 0.05):.4f}" for (D, d), q in flow.items()]
    table = _write(tmp_path / "table.csv", "curve,scene,aperture_mm,grain_um,time_s,flow_rate_g_s", rows)
    curves = su.read_curves(table)
    assert all(c.steady and c.observables == ("flow_rate",) for c in curves) and len(curves) == 12
    from_table = _summary(su.calibrate(curves, max_steps=6000, min_ess=300, workers=1, progress=False))

    q = flow[(4.3, 250.0)]
    m0 = TRUTH["phi"] * RHO_GRAIN * np.pi * 0.044**2 / 4 * 0.26
    t = np.arange(0.0, 0.9 * m0 / q, 2.0)
    mass = 1e3 * (m0 - q * t) + rng.normal(0, 3.0, t.size)
    one = _write(tmp_path / "one.csv", "curve,scene,aperture_mm,grain_um,time_s,mass_g",
                 [f"dry-one,dry,4.3,250,{ti:g},{mi:.2f}" for ti, mi in zip(t, mass)])
    from_curve = _summary(su.calibrate(one, max_steps=6000, min_ess=300, workers=1, progress=False))
    assert _holds(from_table, "k", TRUTH["k"])
    assert from_table.loc["k", "sd"] <= 0.5 * from_curve.loc["k", "sd"], (from_table.loc["k", "sd"],
                                                                            from_curve.loc["k", "sd"])


def test_a_flow_rate_record_alone_recovers_the_discharge_coefficient(tmp_path):
    """Q(t) of a water silo (Torricelli's -dM/dt in closed form), 0.3 g/s noise, no mass."""
    scene = model.Scene("water", 5.4e-3)
    t = np.arange(0.0, 21.0, 0.5)  # the silo empties in 24 s
    flow = 1e3 * reference.torricelli_flow(scene, {"Cd": 0.9}, t) + np.random.default_rng(4).normal(0, 0.3, t.size)
    data = _write(tmp_path / "q.csv", "curve,scene,aperture_mm,grain_um,time_s,flow_rate_g_s",
                  [f"meter,water,5.4,,{ti:g},{qi:.3f}" for ti, qi in zip(t, flow)])
    summary = _summary(su.calibrate(data, max_steps=4000, min_ess=300, workers=1, progress=False))
    assert _holds(summary, "Cd", 0.9) and summary.loc["Cd", "sd"] < 0.01


def test_adding_the_levels_to_the_masses_never_widens_the_posterior(tmp_path):
    lines = su.bundled_data_path().read_text(encoding="utf-8").splitlines()
    keep = [x for x in lines if x.startswith(("#", "curve")) or x.startswith(("mixture-D4.3-d250,",
                                                                               "mixture-D6.3-d100,"))]
    both = tmp_path / "both.csv"
    both.write_text("\n".join(keep) + "\n", encoding="utf-8")
    frame = su.curves_frame(su.read_curves(both))
    assert {"level_liquid_cm", "level_grains_cm"} <= set(frame.columns)
    masses = tmp_path / "masses.csv"
    frame.drop(columns=["level_liquid_cm", "level_grains_cm"]).to_csv(masses, index=False)
    masses.write_text("# SYNTHETIC (the bundled curves without their levels)\n" + masses.read_text())
    options = dict(max_steps=6000, min_ess=300, workers=1, progress=False)
    with_levels, without = _summary(su.calibrate(both, **options)), _summary(su.calibrate(masses, **options))
    for name in ("phi", "Cd", "kozeny", "beta"):
        assert with_levels.loc[name, "sd"] <= 1.1 * without.loc[name, "sd"], name  # 10%: Monte Carlo error
    assert with_levels.loc["beta", "sd"] < without.loc["beta", "sd"]


@pytest.mark.parametrize("row, header, words", [
    ("m,mixture,4.3,250,10,900,60", "mass_g,level_liquid_cm", "60 cm is above the fill of 52 cm"),
    ("d,dry,4.3,250,,-3", "flow_rate_g_s", "-3 is negative; Q = -dM/dt is positive"),
    ("d,dry,4.3,250,10,900,20", "mass_g,level_liquid_cm", "a dry silo has no liquid"),
    ("w,water,4.3,,10,900,20", "mass_g,level_grains_cm", "a water silo has no grains"),
    ("m,mixture,4.3,250,,900", "mass_g", "column time_s: empty"),
    ("m,mixture,4.3,250,10,", "mass_g", "column mass_g: empty"),
])
def test_bad_observations_exit_2_with_one_line(tmp_path, capsys, row, header, words):
    data = tmp_path / "bad.csv"
    data.write_text(f"curve,scene,aperture_mm,grain_um,time_s,{header}\n{row}\n{row.replace(',10,', ',20,')}\n")
    assert main(["check-data", str(data)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1, err


def test_check_data_lists_each_curves_observables(video, capsys):
    assert main(["check-data", str(video)]) == 0
    out = capsys.readouterr().out
    assert "level_liquid (" in out and "level_grains (" in out and "all valid" in out


def test_the_calibration_page_draws_each_observables_fit(video, tmp_path):
    fit = su.calibrate(video, max_steps=300, min_ess=20, workers=1, progress=False)
    drawn = [d.file for d in fit.write(tmp_path)]
    assert {"calibration_fit_mixture_level_liquid.png", "calibration_fit_mixture_level_grains.png",
            "calibration_residuals_mixture_level_liquid.png", "calibration_residuals_mixture_level_grains.png"} <= set(drawn)
    assert "calibration_fit_mixture.png" not in drawn  # no mass, no mass fit
    html = (tmp_path / "calibration.html").read_text()
    assert "Posterior fits, mixture: the liquid level" in html and "calibration_fit_mixture_level_grains.png" in html
