"""Predictions at scenes nobody measured (``silo-uq predict``): the three
methods, the discrepancy's Gaussian process against an independent
derivation, and the command's files and refusals."""
import dataclasses

import numpy as np
import pandas as pd
import pytest

import silo_uq as su
from silo_uq import model
from silo_uq.cli import main
from silo_uq.uq import prediction as stats

SPEC_COLUMNS = ["kind", "aperture_mm", "grain_um"]


def _explicit_basis_reference(x, y, noise, sigma, length, tau, scale, x_new):
    """The predictive mean and variance of δ(x_new) by the explicit-basis route
    (Rasmussen & Williams, eqs. 2.41–2.42): δ = h(x)ᵀβ + f(x), f ~ GP(0, k),
    β ~ N(0, B) with h = (1, x − x̄), solved for β first; an independent
    derivation of what the process integrates out in its covariance."""
    center = x.mean()
    H = np.column_stack([np.ones_like(x), x - center])
    B = np.diag([scale**2, (stats.SLOPE_RATIO * scale) ** 2])
    K = sigma**2 * np.exp(-0.5 * ((x[:, None] - x[None, :]) / length) ** 2) + np.diag(noise + tau**2)
    k_new = sigma**2 * np.exp(-0.5 * ((x - x_new) / length) ** 2)
    h_new = np.array([1.0, x_new - center])
    K_inv = np.linalg.inv(K)
    A = np.linalg.inv(B) + H.T @ K_inv @ H
    beta = np.linalg.solve(A, H.T @ K_inv @ y)
    mean = k_new @ K_inv @ (y - H @ beta) + h_new @ beta
    R = h_new - H.T @ K_inv @ k_new
    var = sigma**2 - k_new @ K_inv @ k_new + R @ np.linalg.solve(A, R) + tau**2
    return mean, var


def test_the_discrepancy_conditional_matches_the_explicit_basis_derivation():
    rng = np.random.default_rng(3)
    x = np.log([6.2, 9.0, 13.0, 17.0, 25.0, 43.0, 63.0])
    y = 0.2 * (x - x.mean()) + 0.05 * rng.standard_normal(x.size)
    noise = rng.uniform(0.01, 0.05, x.size) ** 2
    d = stats.Discrepancy(x, y, noise, np.array([[0.15, 0.8, 0.03, 0.4]]))
    for x_new in (np.log(20.0), np.log(120.0), np.log(3.0)):
        mean, var = d.conditional(x_new, d.hyper)
        ref_mean, ref_var = _explicit_basis_reference(x, y, noise, 0.15, 0.8, 0.03, 0.4, x_new)
        assert mean[0] == pytest.approx(ref_mean, rel=1e-9, abs=1e-12)
        assert var[0] == pytest.approx(ref_var, rel=1e-9)


def test_no_discrepancy_where_the_measurements_agree_with_the_model():
    """Points consistent with zero within their sd: the data favour δ ≡ 0
    and the correction's draws are (almost) all zero, so the model's
    intervals stay; a clear trend is learned and carried into an
    extrapolation, wider there than inside the measured range."""
    rng = np.random.default_rng(5)
    x = np.log([6.2, 9.0, 11.0, 13.0, 17.0, 25.0, 31.0, 43.0])
    sd = 0.03
    agree = stats.fit_discrepancy(x, sd * rng.standard_normal(x.size), np.full(x.size, sd**2), seed=1)
    assert agree.none > 0.95
    assert np.mean(agree.draw(np.log(20.0), 4000, rng) == 0.0) > 0.95
    trend = 0.3 * (x - x.mean())
    learned = stats.fit_discrepancy(x, trend + sd * rng.standard_normal(x.size), np.full(x.size, sd**2), seed=1)
    assert learned.none < 0.01
    inside, outside = learned.draw(np.log(20.0), 8000, rng), learned.draw(np.log(120.0), 8000, rng)
    truth_outside = 0.3 * (np.log(120.0) - x.mean())
    assert abs(np.mean(outside) - truth_outside) < 2 * np.std(outside)
    assert np.std(outside) > 1.5 * np.std(inside)
    assert learned.span == (x.min(), x.max())


def test_the_flow_ratios_decide_together_whether_the_model_is_right():
    """A precise measurement that agrees with the model (the windowed
    ratio) and a noisy one that agrees too (the instantaneous ratio): alone
    the noisy one cannot rule a discrepancy out, and the few draws that
    carry one widen an extrapolation; decided together the odds of "no
    discrepancy" multiply, and the noisy QoI's 95% interval at the
    extrapolation is the model's (δ = 0)."""
    rng = np.random.default_rng(11)
    x = np.log([6.2, 9.0, 11.0, 13.0, 17.0, 25.0, 31.0, 43.0])
    precise = stats.fit_discrepancy(x, 0.02 * rng.standard_normal(x.size), np.full(x.size, 0.02**2), seed=1)
    noisy = stats.fit_discrepancy(x, 0.3 * rng.standard_normal(x.size), np.full(x.size, 0.3**2), seed=2)
    assert 0.5 < noisy.none < 0.975  # alone: a discrepancy keeps more than 2.5% of the draws
    odds = [d.none / (1 - d.none) for d in (precise, noisy)]
    joint = stats.probability_none(precise.log_bayes + noisy.log_bayes)
    assert joint / (1 - joint) == pytest.approx(odds[0] * odds[1], rel=1e-9)  # prior odds 1: the odds multiply
    assert joint > 0.995
    far = np.log(80.0)
    alone = noisy.draw(far, 20000, np.random.default_rng(3))
    together = dataclasses.replace(noisy, none=joint).draw(far, 20000, np.random.default_rng(3))
    assert np.quantile(np.abs(alone), 0.95) > 0.05
    assert np.quantile(np.abs(together), 0.975) == 0.0


def test_a_discrepancy_needs_three_scenes():
    with pytest.raises(ValueError, match="at least 3 measured scenes"):
        stats.fit_discrepancy([1.0, 2.0], [0.0, 0.1], [0.01, 0.01])


def test_stacking_shares_the_draws_by_the_weights():
    assert list(stats.stacked_counts([0.7, 0.2, 0.1], 1000)) == [700, 200, 100]
    assert list(stats.stacked_counts([1.0, 5e-11, 0.0], 7)) == [7, 0, 0]
    assert stats.stacked_counts([0.5, 0.25, 0.25], 3).sum() == 3


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """A comparison of two variants on four bundled SYNTHETIC curves, written to its folder."""
    root = tmp_path_factory.mktemp("predict")
    frame = su.curves_frame(su.read_curves(su.bundled_data_path()))
    keep = ["water-D4.3", "mixture-D4.3-d250", "mixture-D6.3-d250", "mixture-D5.4-d480", "mixture-D4.3-d100"]
    comparison = su.compare(frame[frame.curve.isin(keep)], variants=["paper", "viscous_jet"], max_steps=600,
                            min_ess=100, folds=0, progress=False)  # ranked by PSIS (the refits: test_crossval)
    comparison.write(root / "cmp")
    return comparison, root / "cmp"


SCENES = "mixture:8:300,mixture:6.3:100,water:5"


def test_a_measured_value_enters_the_discrepancy_at_its_median(compared):
    """Each measured 95% interval is read as a Gaussian in log q about its
    median: scaling the median by f shifts the learned point by log f, and
    moving the interval's ends about it (a skewed ratio's upper end far up)
    does not move the point."""
    from silo_uq.uq.propagation import draws_from

    comparison, _ = compared
    variant = str(comparison.table.variant.iloc[0])
    params = draws_from(comparison.posteriors[variant], "posterior", 400, 1)
    measured = comparison.measured[comparison.measured.qoi.isin(stats.LEARNED)].copy()

    def points(table):
        learned = stats.learn(comparison.study.curves, table, params, variant, 5.0, seed=1)
        return {qoi: d.y for qoi, d in learned.items()}

    base = points(measured)
    assert "t_surge" in base and all(y.size >= stats.MIN_SCENES for y in base.values())
    shifted = measured.assign(q50=measured.q50 * 1.05, **{"q97.5": measured["q97.5"] * 1.1})
    for qoi, y in points(shifted).items():
        np.testing.assert_allclose(y, base[qoi] + np.log(1.05), atol=1e-12)
    skewed = measured.assign(**{"q97.5": measured.q50 + 3 * (measured["q97.5"] - measured.q50)})
    for qoi, y in points(skewed).items():
        np.testing.assert_allclose(y, base[qoi], atol=1e-12)



@pytest.mark.parametrize("method", stats.METHODS)
def test_predict_writes_the_prediction_of_each_method(compared, tmp_path, method):
    comparison, folder = compared
    assert main(["predict", "--from", str(folder), "--scenes", SCENES, "--method", method,
                 "--out", str(tmp_path / "out")]) == 0
    table = pd.read_csv(tmp_path / "out" / "prediction.csv")
    setup = [c for c in table.columns[3:] if c != "qoi"][:6]
    assert list(table.columns[:3]) == SPEC_COLUMNS and list(table.columns[3 + len(setup):]) == stats.COLUMNS
    assert (table.method == method).all() and len(table) == 5 + 5 + 2  # two mixtures, one water scene
    mix = table[(table.aperture_mm == 6.3)].set_index("qoi")
    assert bool(mix.loc["t_surge", "extrapolates"])  # D/d 63: beyond the measured 17-43
    assert not bool(table[(table.aperture_mm == 8) & (table.qoi == "t_surge")].extrapolates.iloc[0])  # D/d 27
    assert (table["q2.5"] <= table.q50).all() and (table.q50 <= table["q97.5"]).all()
    assert mix.loc["flow_ratio_window", "window_s"] == 5 and mix.loc["q_initial", "unit"] == "kg/s"
    learned = table.p_no_discrepancy.notna()
    if method == "discrepancy":
        assert learned.any() and set(table.qoi[learned]) <= set(stats.LEARNED)
        assert table.p_no_discrepancy[learned].between(0, 1).all()
    else:
        assert not learned.any()
    html = (tmp_path / "out" / "prediction.html").read_text()
    assert "Method: " + method in html and "prediction.png" in html and "SYNTHETIC" in html
    found_none = bool((mix.p_no_discrepancy.fillna(0) >= 0.5).any())  # D/d 63 extrapolates
    assert ("the measured scenes show no discrepancy" in html) == found_none
    assert (tmp_path / "out" / "prediction.png").is_file()


def test_the_page_warns_where_an_extrapolation_rests_on_no_discrepancy_found(compared):
    """An extrapolated QoI whose measured scenes show no discrepancy has the
    model's own intervals there: the page's verdict says so, naming the QoI;
    where a discrepancy was found it does not."""
    from silo_uq.reports.pages.prediction import verdict

    comparison, _ = compared
    prediction = su.predict(comparison, "mixture:6.3:100", "discrepancy")
    table = prediction.table
    for p_none, warned in ((0.97, True), (0.02, False)):
        marked = table.assign(p_no_discrepancy=np.where(table.qoi == "flow_ratio_window", p_none, np.nan))
        text = " ".join(line for _, line in verdict(dataclasses.replace(prediction, table=marked)))
        assert ("flow_ratio_window: the measured scenes show no discrepancy (probability of none "
                f"{p_none:.2f})" in text) == warned
        assert "t_surge: the measured scenes show no discrepancy" not in text


def test_the_model_method_is_the_preferred_variants_posterior(compared):
    """model: the t_surge quantiles of the preferred variant's draws with a new fill, recomputed here."""
    from silo_uq.uq.propagation import draws_from, with_new_fill

    comparison, _ = compared
    scene = model.Scene("mixture", 8e-3, 300e-6)
    table = su.predict(comparison, scene, "model").table.set_index("qoi")
    study, preferred = comparison.study, comparison.preferred
    params = with_new_fill(draws_from(comparison.posteriors[preferred], "posterior", 2000, study.seed), study.priors,
                           study.seed + 1)
    t = model.qoi(scene.with_variant(preferred), params)["t_surge"]
    assert table.loc["t_surge", "q50"] == pytest.approx(np.quantile(t[np.isfinite(t)], 0.5), rel=1e-12)
    assert table.loc["t_surge", "source"] == preferred


def test_the_api_and_the_folder_give_the_same_prediction(compared, tmp_path):
    comparison, folder = compared
    from_memory = su.predict(comparison, SCENES, "stacked").table
    from_folder = su.predict(folder, SCENES, "stacked").table
    pd.testing.assert_frame_equal(from_memory, from_folder)


@pytest.mark.parametrize("argv, words", [
    (["--from", "NOWHERE", "--scenes", "mixture:8:300"], "no compare.csv"),
    (["--from", "FOLDER", "--scenes", "mixture:8"], "a mixture scene is written mixture:D_mm:d_um"),
    (["--from", "FOLDER", "--scenes", "mixture:8:300", "--method", "oracle"], "invalid choice: 'oracle'"),
    (["--from", "FOLDER", "--scenes", "dry:4.3:250"], "needs C, k, which the comparison's posterior of paper lacks"),
])
def test_bad_predict_input_exits_2_and_writes_nothing(compared, tmp_path, capsys, argv, words):
    _, folder = compared
    argv = [a.replace("NOWHERE", str(tmp_path / "none")).replace("FOLDER", str(folder)) for a in argv]
    assert main(["predict", *argv, "--out", str(tmp_path / "out")]) == 2
    assert words in capsys.readouterr().err and not (tmp_path / "out").exists()
