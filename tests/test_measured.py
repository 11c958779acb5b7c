"""Measured QoIs as data (``--measured``): a digitized Fig. 4a or a surge
measurement observed beside the curves.  The measured values come from
independent closed forms in ``model.reference`` (the instantaneous flow
ratio, Torricelli's water curve), never from the model code under test."""
import numpy as np
import pandas as pd
import pytest
from scipy import stats

import silo_uq as su
from silo_uq import model
from silo_uq.cli import main
from silo_uq.common import load_priors
from silo_uq.model import reference
from silo_uq.uq import measured as measured_qois
from silo_uq.uq.curves import DataError
from silo_uq.uq.study import Study

#: Mixture scenes (D [m], d [m]) with no curve, where the flow ratio is "measured".
SCENES = ((5.4e-3, 480e-6), (6.3e-3, 690e-6), (4.3e-3, 480e-6))


def instantaneous_ratio(D, d, Cd, phi, beta):
    """The closed form of the flow ratio (``model.reference.mixture_flow_ratio``)."""
    return reference.mixture_flow_ratio(model.Scene("mixture", D, d), {"Cd": Cd, "phi": phi, "beta": beta})


def test_the_closed_form_ratio_is_the_models_flow_ratio():
    truth = {"phi": 0.61, "Cd": 0.85, "kozeny": 180.0, "beta": 6.3}
    for D, d in SCENES:
        q = model.qoi(model.Scene("mixture", D, d), truth)["flow_ratio"][0]
        assert q == pytest.approx(instantaneous_ratio(D, d, 0.85, 0.61, 6.3), rel=1e-9)


def _water_curve(cd, seed=3):
    """A water curve of Torricelli's closed form with 2 g of noise, as a curve-file frame."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 120, 60)
    mass = reference.torricelli_mass(model.Scene("water", 4.3e-3), {"Cd": cd}, t) * 1e3 + 2 * rng.standard_normal(t.size)
    return pd.DataFrame({"curve": "water", "scene": "water", "aperture_mm": 4.3, "grain_um": np.nan, "time_s": t,
                         "mass_g": mass})


def _ratios(phi, seed=5, rel=0.01):
    rng = np.random.default_rng(seed)
    rows = []
    for D, d in SCENES:
        r = instantaneous_ratio(D, d, 0.85, phi, 6.0)
        rows.append({"curve": "", "kind": "mixture", "aperture_mm": D * 1e3, "grain_um": d * 1e6,
                     "qoi": "flow_ratio", "mean": r * (1 + rel * rng.standard_normal()), "sd": rel * r})
    return pd.DataFrame(rows)


@pytest.mark.parametrize("phi", [0.605, 0.665])
def test_measured_flow_ratios_at_scenes_without_a_curve_move_the_posterior_the_right_way(phi):
    """One water curve pins C_d; flow ratios measured at three mixture scenes
    with no curve (1% each) then pull φ from its prior (0.635 ± 0.018)
    towards the truth, on either side of the prior's centre."""
    fit = su.calibrate(_water_curve(0.85), measured=_ratios(phi), max_steps=3000, min_ess=300, progress=False,
                       workers=1)
    summary = fit.summary.set_index("parameter")
    assert fit.converged and {"phi", "kozeny", "beta"} <= set(summary.index)  # read by the measured QoIs only
    mean, sd = summary.loc["phi", ["mean", "sd"]]
    assert abs(mean - phi) < 3 * sd and abs(mean - phi) < 0.5 * abs(0.635 - phi), (mean, sd)
    assert sd < 0.018 / 2
    assert summary.loc["kozeny", "sd"] > 0.8 * (250 - 120) / np.sqrt(12) / 1.5  # no ratio tells K: near its prior
    fit_table = fit.measured_fit
    assert list(fit_table.columns) == measured_qois.FIT_COLUMNS and (fit_table.verdict == "ok").all()


def test_a_measured_value_the_model_cannot_reach_is_a_misfit_on_the_page(tmp_path):
    """The paper's measured Q_l/Q_m ≈ 4 at D 6.3 mm, d 690 µm: the model gives ≈ 1.7. The page says so first."""
    rows = pd.concat([_ratios(0.635), pd.DataFrame([{"curve": "fig4a", "kind": "mixture", "aperture_mm": 6.3,
                                                     "grain_um": 690, "qoi": "flow_ratio", "mean": 4.0,
                                                     "sd": 0.2}])])
    fit = su.calibrate(_water_curve(0.85), measured=rows, max_steps=2000, min_ess=200, progress=False, workers=1)
    table = fit.measured_fit.set_index("label")
    assert table.loc["fig4a", "verdict"] == "misfit" and table.loc["fig4a", "z"] > 5
    fit.write(tmp_path)
    html = (tmp_path / "calibration.html").read_text()
    verdict = html[html.index("Verdict"):html.index("What was run")]
    assert "does not reproduce 1 of the 4 measured QoIs: fig4a flow_ratio 4" in verdict
    assert pd.read_csv(tmp_path / "measured_fit.csv").label.tolist() == table.index.tolist()


def test_measured_qois_are_observations_of_the_likelihood():
    """One log-likelihood entry per observation (curve points, then each
    measured QoI, named by its label and QoI), each measured one the
    Gaussian density of its value about the model's, and the curves' and
    the measured terms sum to the whole."""
    curves = su.read_curves(_water_curve(0.85))
    rows = su.read_measured(_ratios(0.62).assign(qoi=["flow_ratio", "t_surge", "flow_ratio_window"],
                                                 mean=[1.6, 50.0, 1.7], sd=[0.02, 3.0, 0.05]))
    like = Study(curves, load_priors(None), measured=rows).likelihood()
    assert like.n_points == len(curves.curves[0]) + 3
    assert list(like.point_curve[-3:]) == [r.label for r in rows] == ["measured mixture-D5.4-d480",
                                                                      "measured mixture-D6.3-d690",
                                                                      "measured mixture-D4.3-d480"]
    assert list(like.point_observable[-3:]) == ["flow_ratio", "t_surge", "flow_ratio_window"]
    params = {"Cd": np.array([0.85, 0.9]), "sigma_water": np.array([2.0, 2.0]), "phi": np.array([0.62, 0.64]),
              "kozeny": np.array([180.0, 200.0]), "beta": np.array([6.0, 5.8])}
    ll = like.pointwise(params)
    for j, (r, (D, d)) in enumerate(zip(rows, SCENES)):
        scene = model.Scene("mixture", D, d)
        if r.qoi == "flow_ratio_window":
            t_s = model.qoi(scene, params)["t_surge"]
            t_e = model.qoi(scene, params)["t_empty"]
            after = np.minimum(5.0, (t_e - t_s) / 2)
            m = np.array([model.simulate(scene, {k: v[i] for k, v in params.items()},
                                         [t_s[i] - 5.0, t_s[i], t_s[i] + after[i]]).mass[0] for i in range(2)])
            value = ((m[:, 1] - m[:, 2]) / after) / ((m[:, 0] - m[:, 1]) / 5.0)
        else:
            value = model.qoi(scene, params)[r.qoi]
        np.testing.assert_allclose(ll[:, -3 + j], stats.norm.logpdf(r.mean, value, r.sd), rtol=1e-10)
    total = like(params)
    np.testing.assert_allclose(like.per_curve(params).sum(axis=1) + like.measured_pointwise(params).sum(axis=1),
                               total, rtol=1e-12)


def test_a_fill_of_its_own_reads_the_populations_mean_packing_fraction():
    """Under a packing fraction per fill (priors/gauge.toml), a measured scene
    is a fill with no curve: its φ is the population's mean phi_mu, and the
    sampler's block of hyperparameters then moves the likelihood too."""
    from silo_uq.uq.sampler import Posterior

    lines = open(su.bundled_data_path(), encoding="utf-8").read().splitlines()
    keep = [x for x in lines if x.startswith(("#", "curve")) or x.startswith("mixture-D4.3-d250,")]
    curves = su.read_curves(pd.read_csv(pd.io.common.StringIO("\n".join(keep)), comment="#"))
    gauge = load_priors(__import__("pathlib").Path(su.__file__).parent.parent / "priors" / "gauge.toml")
    study = Study(curves, gauge, measured=su.read_measured(_ratios(0.62)))
    like = study.likelihood()
    assert like.measured_parameters == {"Cd", "phi_mu", "beta"} | {"kozeny"}
    posterior = Posterior(like, gauge)
    blocks = [{posterior.names[j] for j in block} for block in posterior.shared_blocks]
    with_mu = [i for i, names in enumerate(blocks) if "phi_mu" in names]
    assert with_mu and not any(posterior.hyper_only[i] for i in with_mu)
    p = {"phi_mu": np.array([0.60, 0.65])}
    np.testing.assert_array_equal(like.measured_params(p)["phi"], p["phi_mu"])


def _write(path, text):
    path.write_text(text)
    return path


def test_read_measured_converts_units_and_leaves_out_what_is_not_a_model_qoi(tmp_path):
    path = _write(tmp_path / "m.csv",
                  "# a surge measurement\ncurve,kind,aperture_mm,grain_um,qoi,mean,sd,q2.5,q50,q97.5,unit,window_s,"
                  "converged,note\n"
                  "a,mixture,4.3,250,t_open,3,1,1,3,5,s,,True,\n"
                  "a,mixture,4.3,250,q_before,12.5,0.5,,,,g/s,5,True,\n"
                  "a,mixture,4.3,250,flow_ratio_window,1.6,0.1,,,,,,True,\n"
                  "b,mixture,6.3,100,t_surge,,,,,,s,,False,too short\n"
                  ",dry,4.3,480,q_initial,0.02,0.001,,,,kg/s,,,\n")
    rows = measured_qois.read_measured(path)
    assert [(r.qoi, r.mean, r.window, r.line) for r in rows] == [("q_before", 12.5e-3, 5.0, 4),
                                                                 ("flow_ratio_window", 1.6, 5.0, 5),
                                                                 ("q_initial", 0.02, None, 7)]
    assert rows.rows[0].sd == pytest.approx(0.5e-3) and rows.rows[2].label == "measured dry-D4.3-d480"
    assert rows.left_out == ("line 3: t_open is a time of the data, not of the model",
                             "line 6: its measurement did not converge")


BAD = [
    ("curve,kind,aperture_mm,grain_um,qoi,mean\n,mixture,4.3,250,t_surge,90\n", "no column sd"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd\nmixture,4.3,250,t_surge_s,90,2\n", "line 2, column qoi: unknown QoI"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd\nmixture,4.3,250,t_surge,90,\n", "line 2, column sd: a measured t_surge "
                                                                            "needs its sd"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd\nmixture,4.3,250,t_surge,90,-1\n", "column sd: -1 must be a positive"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd\nmixture,4.3,250,t_surge,nan,2\n", "column mean: nan must be a finite"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd,unit\nmixture,4.3,250,q_before,0.012,0.001,kg/s\n",
     "column unit: q_before is in g/s, not 'kg/s'"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd,window_s\nmixture,4.3,250,t_surge,90,2,5\n",
     "column window_s: t_surge is not a mean over windows"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd\nwater,4.3,,flow_ratio,1.5,0.1\n", "flow_ratio is a mixture's; this "
                                                                             "row is a water scene"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd\nhoney,4.3,,t_empty,100,1\n", "column kind: 'honey' is not one of"),
    ("kind,aperture_mm,grain_um,qoi,mean,sd\nmixture,4.3,250,t_open,3,1\n", "no measured QoI the model can be "
                                                                           "compared with"),
]


@pytest.mark.parametrize("text, words", BAD)
def test_a_bad_measured_file_is_one_clear_message(tmp_path, text, words):
    with pytest.raises(DataError, match=None) as caught:
        measured_qois.read_measured(_write(tmp_path / "m.csv", text))
    assert words in str(caught.value) and str(tmp_path / "m.csv") in str(caught.value)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("measured")
    lines = open(su.bundled_data_path(), encoding="utf-8").read().splitlines()
    keep = [x for x in lines if x.startswith(("#", "curve")) or x.startswith(("water-D4.3,", "mixture-D4.3-d250,"))]
    (root / "d.csv").write_text("\n".join(keep) + "\n")
    return root


@pytest.mark.parametrize("command", ["calibrate", "study", "compare"])
def test_a_measured_row_of_a_curve_in_the_data_is_refused_with_exit_2(small, tmp_path, capsys, command):
    _write(tmp_path / "m.csv", "curve,kind,aperture_mm,grain_um,qoi,mean,sd\n"
                               "mixture-D4.3-d250,mixture,4.3,250,t_surge,95,3\n")
    out = tmp_path / "out"
    assert main([command, "--data", str(small / "d.csv"), "--measured", str(tmp_path / "m.csv"),
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "line 2: curve 'mixture-D4.3-d250' is also in --data (the same data twice)" in err
    assert not out.exists()


def test_calibrate_with_measured_writes_the_fit_and_the_study_carries_them(small, tmp_path):
    """The command and the API give the same measured_fit.csv; posterior.nc
    keeps the measured QoIs (its study, and one log-likelihood entry each)."""
    rows = _ratios(0.635).assign(curve=["fig4a-1", "", ""])
    rows.to_csv(tmp_path / "m.csv", index=False)
    args = ["--data", str(small / "d.csv"), "--measured", str(tmp_path / "m.csv"), "--max-steps", "400",
            "--min-ess", "50", "--workers", "1"]
    assert main(["calibrate", *args, "--out", str(tmp_path / "cli")]) == 0
    fit = su.calibrate(small / "d.csv", measured=tmp_path / "m.csv", max_steps=400, min_ess=50, progress=False)
    fit.write(tmp_path / "api")
    assert (tmp_path / "cli" / "measured_fit.csv").read_bytes() == (tmp_path / "api" / "measured_fit.csv").read_bytes()
    from silo_uq.uq import posterior as post_io

    idata = post_io.load(tmp_path / "cli" / "posterior.nc")
    study = post_io.study_of(idata)
    assert [r.label for r in study.measured] == ["fig4a-1", "measured mixture-D6.3-d690",
                                                 "measured mixture-D4.3-d480"]
    ll = idata.log_likelihood[post_io.LOG_LIKELIHOOD]
    assert ll.sizes["point"] == fit.posterior.likelihood.n_points
    assert list(ll.observable.values[-3:]) == ["flow_ratio"] * 3 and list(ll.point.values[-3:])[0] == "fig4a-1"
    html = (tmp_path / "cli" / "calibration.html").read_text()
    assert "measured QoIs: " in html and "Measured QoIs (--measured) against the posterior" in html


def test_a_chain_is_not_resumed_under_other_measured_qois():
    curves = su.read_curves(_water_curve(0.85))
    one, other = (Study(curves, load_priors(None), measured=su.read_measured(_ratios(phi))) for phi in (0.62, 0.63))
    assert one.fingerprint() != other.fingerprint() != Study(curves, load_priors(None)).fingerprint()
