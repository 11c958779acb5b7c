"""silo-uq compare (SPEC §8.5): PSIS-LOO of the variants, and each curve's
measured surge against each variant's prediction."""
import re
import warnings

import numpy as np
import pandas as pd
import pytest

from silo_uq import model
from silo_uq.cli import main
from silo_uq.uq import compare, measured
from silo_uq.uq.curves import Curve

from conftest import NOMINAL

WINDOWED = ("t_surge", "flow_ratio_window")


def test_the_windowed_ratio_tends_to_the_flow_ratio_qoi():
    """Mean flows over a vanishing window either side of the break are the
    instantaneous Q_l(t_surge+)/Q_m(t_surge-) of the flow_ratio QoI; over 5 s
    the paper's fine-grain mixture (whose Q_m climbs in its last seconds)
    gives a larger ratio."""
    scene = model.Scene("mixture", 4.3e-3, 250e-6)
    qoi = model.qoi(scene, NOMINAL)
    narrow = measured.model_qois(scene, NOMINAL, WINDOWED, window=1e-4)
    assert narrow["t_surge"][0] == qoi["t_surge"][0]
    assert narrow["flow_ratio_window"][0] == pytest.approx(qoi["flow_ratio"][0], rel=1e-3)
    fine = model.Scene("mixture", 6.3e-3, 100e-6)
    assert measured.model_qois(fine, NOMINAL, WINDOWED)["flow_ratio_window"][0] > 1.2 * model.qoi(fine, NOMINAL)["flow_ratio"][0]
    outside = measured.model_qois(model.Scene("mixture", 3.1e-3, 690e-6), NOMINAL, WINDOWED)  # a <= 0
    assert np.isnan(outside["t_surge"][0]) and np.isnan(outside["flow_ratio_window"][0])


def _measured(curve, t_surge, ratio, rel=0.05):
    return pd.DataFrame([{"curve": curve, "qoi": q, "q2.5": v * (1 - 2 * rel), "q50": v, "q97.5": v * (1 + 2 * rel)}
                         for q, v in (("t_surge", t_surge), ("flow_ratio_window", ratio))])


def test_adequacy_flags_a_curve_whose_surge_the_model_misses():
    scene = model.Scene("mixture", 4.3e-3, 250e-6)
    curve = Curve(id="m", scene=scene, time=np.linspace(0, 100, 5), mass=np.ones(5))
    rng = np.random.default_rng(1)
    params = {k: v * (1 + 0.003 * rng.standard_normal(300)) for k, v in NOMINAL.items()}
    truth = measured.model_qois(scene, NOMINAL, WINDOWED)
    t, r = truth["t_surge"][0], truth["flow_ratio_window"][0]
    good = pd.DataFrame([{"curve": "m", "inside_95%": 0.95}])
    pk = {"m": 0.2}
    for rows, coverage, verdict in [(_measured("m", t, r), good, "ok"),
                                        (_measured("m", t, 3 * r), good, "misfit"),  # the paper's Q_l/Q_m ~ 4
                                        (_measured("m", 1.5 * t, r), good, "misfit"),
                                        (_measured("m", t, r), good.assign(**{"inside_95%": 0.5}), "misfit")]:
        row = compare.adequacy("paper", [curve], rows, params, coverage, pk).iloc[0]
        assert row.verdict == verdict, (rows, row)
    row = compare.adequacy("paper", [curve], _measured("m", t, 3 * r), params, good, pk).iloc[0]
    assert row.flow_ratio_z > compare.Z_MISFIT and abs(row.t_surge_z) < 1 and row.pareto_k_max == 0.2
    assert list(row.index[:len(compare.ADEQUACY_COLUMNS)]) == compare.ADEQUACY_COLUMNS
    assert row["flow_ratio_predicted_q2.5"] < row.flow_ratio_predicted < row["flow_ratio_predicted_q97.5"]
    assert row.flow_ratio_window_s == 5.0  # the flow_ratio_* columns are flow_ratio_window, over 5-s windows


def test_loo_ranks_the_variant_that_predicts_the_points_best():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import arviz as az
    rng = np.random.default_rng(2)
    points = rng.normal(0, 1, 200)
    sets = {}
    for name, shift in (("near", 0.0), ("far", 0.8)):  # log N(y | mu, 1) with mu around the truth or off it
        mu = shift + 0.05 * rng.standard_normal((4, 250, 1))
        ll = -0.5 * (points - mu) ** 2 - 0.5 * np.log(2 * np.pi)
        sets[name] = az.from_dict(posterior={"mu": mu[..., 0]}, log_likelihood={"mass": ll},
                                  coords={"point": ["a"] * 100 + ["b"] * 100}, dims={"mass": ["point"]})
    table = compare.loo_table(sets)
    assert list(table.columns) == compare.COMPARE_COLUMNS
    assert compare.preferred(table) == "near" and table.elpd_diff.iloc[1] > 4 * table.dse.iloc[1]
    assert set(compare.pareto_k_by_curve(sets["near"])) == {"a", "b"}


def test_the_verdict_names_the_estimate_and_the_curves_it_cannot_weigh():
    from silo_uq.reports.verdict import comparison as verdict_lines, next_step

    table = pd.DataFrame({"variant": ["paper", "viscous_jet"], "rank": [0, 1], "elpd_loo": [10.0, 4.0],
                          "elpd_diff": [0.0, 6.0], "dse": [0.0, 1.0], "warning": [True, False],
                          "estimate": ["psis-loo by curve"] * 2, "refits": [0, 0], "refits_converged": [0, 0]})
    adequacy = pd.DataFrame({"variant": ["paper"] * 3 + ["viscous_jet"] * 3, "curve": ["a", "b", "c"] * 2,
                             "pareto_k_max": [0.75, 1.31, 0.2, 0.3, 0.4, 0.5], "verdict": ["ok"] * 6})
    by_curve = adequacy.rename(columns={"pareto_k_max": "pareto_k"})[["variant", "curve", "pareto_k"]].assign(
        elpd=[5.0, 30.0, 2.0, 6.0, 3.0, 4.0])
    runs = pd.DataFrame({"variant": ["paper", "viscous_jet"], "converged": [True, True], "steps": [10, 10]})
    lines = verdict_lines(table, adequacy, runs, by_curve=by_curve)
    # only curve c is weighed reliably under both variants, and there viscous_jet is ahead
    assert (None, "On the 1 of 3 curves that every variant's estimate can weigh (Pareto k ≤ 0.7), the ranking is "
                  "viscous_jet, paper (another order than the table's; viscous_jet by 2 above paper).") in lines
    assert lines[0] == (True, "The data prefer paper: its elpd (psis-loo by curve) is 6 above viscous_jet's "
                              "(se of the difference 1).")
    bad = [text for ok, text in lines if ok is False]
    assert len(bad) == 1 and bad[0].startswith("The psis-loo by curve of paper is unreliable: 2 of 3 curves")
    assert "(the largest 1.31, b)" in bad[0]
    assert "--folds 5" in next_step(table, adequacy, runs)
    kfold = table.assign(estimate="5-fold by scene", refits=[5, 5], refits_converged=[3, 5])
    kfold_lines = verdict_lines(kfold, adequacy, runs, by_curve=by_curve)
    assert any(ok is None and "biased low" in text for ok, text in kfold_lines)
    bad = [text for ok, text in kfold_lines if ok is False]
    assert bad[0].startswith("The 5-fold by scene of paper is unreliable: 2 of its 5 refits did not converge; 2 of 3")
    assert "larger --max-steps, so that every refit converges" in next_step(kfold, adequacy, runs)
    reliable = by_curve.assign(pareto_k=0.1)  # every estimate reliable: no second ranking
    assert not any("every variant's estimate can weigh" in text
                   for _, text in verdict_lines(table.assign(warning=False), adequacy, runs, by_curve=reliable))


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """One mixture and one water curve of the bundled SYNTHETIC data, and a
    measured.csv for them (as `silo-uq surge` writes it)."""
    root = tmp_path_factory.mktemp("compare")
    lines = open(str(__import__("silo_uq").bundled_data_path()), encoding="utf-8").read().splitlines()
    keep = [x for x in lines if x.startswith(("#", "curve")) or x.startswith(("mixture-D4.3-d250,", "water-D4.3,"))]
    (root / "d.csv").write_text("\n".join(keep) + "\n")
    rows = _measured("mixture-D4.3-d250", 95.0, 1.6, rel=0.1).assign(kind="mixture")
    rows.to_csv(root / "measured.csv", index=False)
    (root / "fig4a.csv").write_text("kind,aperture_mm,grain_um,qoi,mean,sd\nmixture,6.3,480,flow_ratio,1.7,0.05\n")
    return root


def _compare(small, out, *extra):
    return main(["compare", "--data", str(small / "d.csv"), "--surge-measured", str(small / "measured.csv"),
                 "--measured", str(small / "fig4a.csv"), "--variants", "paper,dilated_bed", "--max-steps", "300",
                 "--min-ess", "50", "--workers", "1", *extra, "--out", str(out)])


@pytest.fixture(scope="module")
def compared(small):
    assert _compare(small, small / "out") == 0
    return small / "out"


def test_compare_writes_the_loo_table_the_adequacy_and_the_page(compared):
    out = compared
    table = pd.read_csv(out / "compare.csv")
    assert list(table.columns) == compare.COMPARE_COLUMNS + compare.ESTIMATE_COLUMNS
    assert set(table.variant) == {"paper", "dilated_bed"}
    adequacy = pd.read_csv(out / "adequacy.csv")
    assert list(adequacy.columns[:len(compare.ADEQUACY_COLUMNS)]) == compare.ADEQUACY_COLUMNS
    assert len(adequacy) == 4 and set(adequacy.verdict) <= {"ok", "misfit"}
    mixture = adequacy[adequacy.kind == "mixture"]
    assert mixture.t_surge_predicted.notna().all() and mixture.flow_ratio_z.notna().all()
    html = (out / "compare.html").read_text()
    assert "Verdict" in html and "The data prefer" in html and "SYNTHETIC" in html and "compare.png" in html
    for name in ("posterior_paper.nc", "posterior_dilated_bed.nc", "compare.png"):
        assert (out / name).is_file(), name
    runs = pd.read_csv(out / "runs.csv")
    assert list(runs.variant) == ["paper", "dilated_bed"] and (runs.steps <= 300).all() and (runs.seconds > 0).all()
    assert runs.converged.dtype == bool
    assert runs.domain_edge.isna().all()  # the nominal set's posteriors lie well inside the domain
    from silo_uq.uq import posterior as post_io

    idata = post_io.load(out / "posterior_dilated_bed.nc")
    study = post_io.study_of(idata)
    assert study.variant == "dilated_bed" and study.measured.rows[0].scene.variant == "dilated_bed"
    assert idata.log_likelihood.observable.values[-1] == "flow_ratio"  # the measured QoI, an observation of each
    by_curve = pd.read_csv(out / "elpd_by_curve.csv")  # which estimate each elpd came from, curve by curve
    assert len(by_curve) == 4 and set(by_curve.curve) == {"mixture-D4.3-d250", "water-D4.3"}
    assert set(by_curve.estimate) == set(table.estimate)
    if table.estimate.iloc[0] != "psis-loo by curve":  # the refits' folds: two scenes, left out one at a time
        assert set(by_curve.fold) == {1, 2} and (table.refits == 2).all()
    assert "elpd of each curve:" in html and "elpd_by_curve.csv" in html


def test_compare_tables_are_byte_identical_on_a_dask_cluster(small, compared, tmp_path):
    """--scheduler (SPEC §8.6): the pointwise log-likelihood of each variant
    runs on the cluster; the tables are the same bytes."""
    assert _compare(small, tmp_path / "dask", "--scheduler", "dask-local:2") == 0
    for name in ("compare.csv", "adequacy.csv"):
        assert (tmp_path / "dask" / name).read_bytes() == (compared / name).read_bytes(), name


@pytest.mark.parametrize("extra, words", [
    (["--variants", "paper"], "at least two variants"),
    (["--variants", "paper,honey"], "unknown variant 'honey'"),
    (["--variants", "all", "--surge-measured", "MISSING_CURVE"], "no measurement of curve mixture-D4.3-d250"),
    (["--variants", "all", "--folds", "-1"], "--folds must be 0 or more, got -1"),
])
def test_bad_compare_input_exits_2_and_writes_nothing(small, tmp_path, capsys, extra, words):
    if "MISSING_CURVE" in extra:
        pd.DataFrame([{"curve": "other", "qoi": "t_surge", "q2.5": 1, "q50": 2, "q97.5": 3}]).to_csv(
            tmp_path / "m.csv", index=False)
        extra = [x.replace("MISSING_CURVE", str(tmp_path / "m.csv")) for x in extra]
    out = tmp_path / "out"
    assert main(["compare", "--data", str(small / "d.csv"), *extra, "--out", str(out)]) == 2
    assert words in capsys.readouterr().err
    assert not out.exists()


def test_study_with_variants_opens_with_which_physics_the_data_prefer(small):
    """study --variants: the comparison's files beside the study's, and the
    verdict of index.html starts with the LOO preference and, for the study's
    own variant first, whether it reproduces each curve's surge."""
    out = small / "study"
    assert main(["study", "--data", str(small / "d.csv"), "--variants", "paper,viscous_jet", "--sobol-n-max", "512",
                 "--max-steps", "300", "--min-ess", "50", "--draws", "100", "--workers", "2", "--folds", "0",
                 "--out", str(out)]) == 0  # ranked by PSIS: the refits are test_crossval's
    for name in ("compare.csv", "adequacy.csv", "measured.csv", "compare.html", "posterior_viscous_jet.nc",
                 "posterior.nc", "index.html", "prediction.csv", "prediction.html", "prediction.png"):
        assert (out / name).is_file(), name
    assert not (out / "posterior_paper.nc").exists()  # the study's own posterior is posterior.nc
    prediction = pd.read_csv(out / "prediction.csv")
    assert set(prediction.method) == {"discrepancy"} and set(prediction.aperture_mm) == {4.3}  # the report scenes'
    assert main(["predict", "--from", str(out), "--scenes", "mixture:5:300", "--method", "model",
                 "--out", str(small / "predicted")]) == 0  # a study's folder serves predict too
    html = (out / "index.html").read_text()
    verdict = html[html.index("<div class='verdict'>"):html.index("</div>")]
    items = re.findall(r"<li class='(good|bad|plain)'>(.*?)</li>", verdict)
    assert items[0][1].startswith("The data prefer")
    paper_line = next(i for i, (_, text) in enumerate(items) if text.startswith("paper "))
    jet_line = next(i for i, (_, text) in enumerate(items) if text.startswith("viscous_jet "))
    assert paper_line < jet_line
    assert any(text.startswith("Method: discrepancy") for _, text in items)
    reported = pd.read_csv(out / "compare.csv").set_index("variant")
    own_kept = not (reported.index[0] != "paper" and reported.loc["paper", "elpd_diff"] > 2 * reported.loc["paper", "dse"])
    whose = ("the study&#x27;s own variant&#x27;s posterior (paper), which the comparison does not reject" if own_kept
             else "viscous_jet&#x27;s posterior: the comparison rejects the study&#x27;s own variant, paper")
    assert any(f"The bands, grid figures and claims below are {whose}" in text for _, text in items)
    assert "by the discrepancy method (prediction.csv)" in html  # the QoI table is the prediction's
    assert "<a href='compare.html'>" in html and "<a href='prediction.html'>" in html and "prediction.png" in html


def test_a_study_reports_the_preferred_variant_where_the_comparison_rejects_its_own():
    from types import SimpleNamespace

    from silo_uq.workflow import Comparison

    def table(diff, dse):
        return pd.DataFrame({"variant": ["viscous_jet", "paper"], "elpd_diff": [0.0, diff], "dse": [0.0, dse]})

    def reported(t, own="paper"):
        return Comparison.reported(SimpleNamespace(table=t, preferred=t.variant.iloc[0]), own)

    assert reported(table(39.4, 12.0)) == "viscous_jet"  # clearly better: the study's own is rejected
    assert reported(table(3.0, 2.0)) == "paper"  # within two standard errors: not rejected
    assert reported(table(39.4, 12.0), own="viscous_jet") == "viscous_jet"
    assert reported(table(39.4, 12.0), own="dilated_bed") == "dilated_bed"  # not compared: nothing rejects it


def test_the_slow_jet_process_has_the_papers_rising_ratio():
    """benchmarks/compare_validation's process that no variant contains: its
    windowed flow ratio rises with D/d to ~3.6 where the paper measured ~4,
    and its mass is continuous at the surge."""
    from benchmarks.compare_validation import slow_jet
    from data.make_lablike import TRUTH
    from silo_uq.model import reference

    ratios = {}
    for d in (100e-6, 690e-6):
        scene = model.Scene("mixture", 6.3e-3, d)
        p = {**TRUTH, "phi": 0.635}
        mass, t_empty = slow_jet(scene, p)
        jet = {**p, "Cd": p["Cd"] / (1 + scene.aperture / scene.grain / 33.0)}
        ts = reference.mixture_t_surge_ivp(scene, jet, rtol=1e-10)
        after = min(5.0, (t_empty - ts) / 2)
        m = mass(np.array([ts - 5.0, ts * (1 - 1e-12), ts, ts + after]))
        assert abs(m[1] - m[2]) < 1e-6 * m[0]
        ratios[d] = ((m[2] - m[3]) / after) / ((m[0] - m[1]) / 5.0)
    assert ratios[100e-6] > 3.3 and ratios[690e-6] < 1.8


def test_no_clear_preference_gets_no_tick_and_the_page_shows_it_plain():
    from silo_uq.reports.page import page
    from silo_uq.reports.verdict import comparison

    table = pd.DataFrame({"variant": ["viscous_jet", "paper"], "rank": [0, 1], "elpd_loo": [10.0, 9.0],
                          "elpd_diff": [0.0, 1.0], "dse": [0.0, 1.2], "warning": [False, False]})
    adequacy = pd.DataFrame({"variant": ["paper", "viscous_jet"], "curve": ["a", "a"], "pareto_k_max": [0.1, 0.1],
                             "verdict": ["ok", "ok"]})
    runs = pd.DataFrame({"variant": ["paper", "viscous_jet"], "converged": [True, True], "steps": [10, 10]})
    first = comparison(table, adequacy, runs)[0]
    assert first[0] is None and "not a clear preference" in first[1]
    html = page("t", [], [], [], verdict=[first])
    assert "<li class='plain'>The data prefer viscous_jet" in html and "li class='good'" not in html
    assert comparison(table.assign(dse=[0.0, 0.3]), adequacy, runs)[0][0] is True  # 1 > 2 x 0.3: clear


def test_the_comparison_verdict_ends_with_what_to_do_next():
    from silo_uq.reports.verdict import comparison, next_step

    table = pd.DataFrame({"variant": ["viscous_jet", "paper"], "elpd_diff": [0.0, 10.0], "dse": [0.0, 2.0],
                          "warning": [False, False]})
    runs = pd.DataFrame({"variant": ["paper", "viscous_jet"], "converged": [True, True], "steps": [10, 10]})

    def adequacy(paper, jet):
        return pd.DataFrame({"variant": ["paper"] * 2 + ["viscous_jet"] * 2, "curve": ["a", "b"] * 2,
                             "pareto_k_max": 0.1, "verdict": paper + jet})

    both_fit = adequacy(["ok", "ok"], ["ok", "ok"])
    assert comparison(table, both_fit, runs)[-1] == (None, next_step(table, both_fit, runs))
    assert "use viscous_jet (--variant viscous_jet)" in next_step(table, both_fit, runs)
    unclear = table.assign(dse=[0.0, 8.0])
    assert "the paper's physics suffices here" in next_step(unclear, both_fit, runs)
    assert "curves at the scenes where the variants disagree" in next_step(unclear, adequacy(["misfit", "ok"],
                                                                                             ["ok", "ok"]), runs)
    assert "(b defeats them all)" in next_step(table, adequacy(["misfit", "misfit"], ["ok", "misfit"]), runs)
    assert "--folds 5" in next_step(table.assign(warning=[True, False]), both_fit, runs)
    stuck = runs.assign(converged=[False, True])
    assert "larger --max-steps" in next_step(table, both_fit, stuck) and "of paper have" in next_step(
        table, both_fit, stuck)


def test_compare_says_which_chains_did_not_converge_and_why(small, tmp_path, capsys):
    assert main(["compare", "--data", str(small / "d.csv"), "--surge-measured", str(small / "measured.csv"),
                 "--variants", "paper,dilated_bed", "--max-steps", "100", "--min-ess", "1e6", "--workers", "1",
                 "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert "NOT converged: paper, dilated_bed (2 of 2 chains)" in captured.out
    assert "compare: Next: rerun with a larger --max-steps" in captured.out
    assert "MCMC paper: " in captured.err and "MCMC dilated_bed: " in captured.err  # the progress names the variant
    assert "not converged within 100 steps: " in captured.err
    # before it starts, what it will run and which flag trades what
    assert "compare: 2 variants (paper, dilated_bed), one after another: each an MCMC of at most 100 steps" in captured.err
    assert "(--min-ess;" in captured.err and "(--folds 0: none" in captured.err
    assert "the smallest bulk ESS" in captured.err and "is below 1e+06 (--min-ess)" in captured.err


def test_stacking_weights_do_not_depend_on_the_scale_of_whole_curves_elpd():
    """Two variants, each the better one on half of 20 curves (by 3 nats), a third worse on all: the weights
    are ArviZ's where its exponentials are finite (a few nats per entry), about half and half; shifting every
    entry by 900 nats (a whole curve of precise readings) leaves them as they are (arviz.compare's overflow
    there and stay at their start, 1/3 each)."""
    import xarray as xr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import arviz as az
    rng = np.random.default_rng(4)
    elpd = rng.normal(0, 0.3, (20, 3))
    elpd[:10, 0] += 3.0
    elpd[10:, 1] += 3.0
    elpd[:, 2] -= 2.0

    def arviz_weights(values):
        data = {f"v{k}": az.ELPDData(data=[values[:, k].sum(), 1.0, 1.0, 400, 20, False,
                                           xr.DataArray(values[:, k], dims=["curve"]),
                                           xr.DataArray(np.zeros(20), dims=["curve"]), "log", 0.7],
                                     index=["elpd_loo", "se", "p_loo", "n_samples", "n_data_points", "warning",
                                            "loo_i", "pareto_k", "scale", "good_k"]) for k in range(3)}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return az.compare(data, ic="loo", method="stacking").weight.reindex(list(data)).values

    weights = compare.stacking_weights(elpd)
    assert 0.35 < weights[0] < 0.65 and 0.35 < weights[1] < 0.65 and weights[2] < 0.01
    np.testing.assert_allclose(weights, arviz_weights(elpd), atol=1e-3)
    np.testing.assert_allclose(compare.stacking_weights(elpd + 900.0), weights, atol=1e-6)


def test_a_posterior_against_the_edge_of_the_domain_is_named_with_the_curve_that_sets_it():
    """β piled against the largest value the coarsest curve allows (a → 0) is named, with that curve and why;
    a posterior whose tail stops well short of it is not, and a curve whose limit lies below the draws (one the
    fit left out) is passed over."""
    from types import SimpleNamespace

    import arviz as az

    from silo_uq.reports.verdict import comparison as verdict_lines
    from silo_uq.uq.domain_edge import describe, domain_edges

    def curve(name, aperture, grain):
        return SimpleNamespace(id=name, scene=model.Scene("mixture", aperture=aperture, grain=grain))

    coarse, fine, outside = curve("coarse", 4.3e-3, 690e-6), curve("fine", 6.3e-3, 100e-6), curve("left-out", 4.3e-3,
                                                                                                   2e-3)
    limit = model.mixture.beta_limit(coarse.scene)
    assert model.mixture.beta_limit(outside.scene) < limit < model.mixture.beta_limit(fine.scene)
    rng = np.random.default_rng(3)
    piled = limit - np.abs(rng.normal(0.0, 0.05, (4, 1000)))  # a posterior cut at its mode by the limit
    short = limit - 0.3 + rng.normal(0.0, 0.05, (4, 1000))     # 6 sd short of it
    curves = [fine, outside, coarse]
    edges = domain_edges(az.from_dict(posterior={"beta": piled}), curves)
    assert list(edges.parameter) == ["beta"] and list(edges.curve) == ["coarse"]
    assert edges.limit.iloc[0] == pytest.approx(limit) and 0.03 < edges.share.iloc[0] < 0.07
    assert "the liquid level reaches the grain bed first" in describe(edges)
    assert domain_edges(az.from_dict(posterior={"beta": short}), curves).empty
    assert describe(domain_edges(az.from_dict(posterior={"beta": short}), curves)) == ""

    table = pd.DataFrame({"variant": ["viscous_jet", "paper"], "elpd_diff": [0.0, 9.0], "dse": [0.0, 2.0],
                          "warning": [False, False]})
    adequacy = pd.DataFrame({"variant": ["viscous_jet", "paper"], "curve": ["coarse"] * 2, "verdict": ["ok"] * 2})
    runs = pd.DataFrame({"variant": ["viscous_jet", "paper"], "converged": [True, False], "steps": [10, 10],
                         "domain_edge": [np.nan, describe(edges)]})  # runs.csv read back: NaN where none
    bad = [text for ok, text in verdict_lines(table, adequacy, runs) if ok is False]
    named = [text for text in bad if "edge of the model's domain" in text]
    assert len(named) == 1 and named[0].startswith("The posterior of paper lies against the edge")
    assert f"beta against {limit:.4g}, the largest coarse allows" in named[0]


def test_the_page_names_a_failed_refit_and_why():
    """A refit that failed (its fold's curves keep their PSIS-LOO estimate) is named on compare.html's facts
    with its message; a run whose refits all ran names none."""
    from types import SimpleNamespace

    from silo_uq.reports.pages.compare import _crossval_fact
    from silo_uq.workflow.crossval import REFIT_COLUMNS

    rows = [["paper", 1, "w1", 900, True, 20.0, ""],
            ["viscous_jet", 1, "m2 m3", 0, False, 3.0, "At least one parameter value was NaN"]]
    cv = SimpleNamespace(estimate="leave-one-scene-out", seconds=23.0, refits=pd.DataFrame(rows, columns=REFIT_COLUMNS))
    fact = _crossval_fact(cv)
    assert "2 refits (1 converged" in fact
    assert "1 failed, their curves kept at PSIS-LOO: viscous_jet without m2 m3: At least one parameter value" in fact
    cv.refits = cv.refits.iloc[:1]
    assert "failed" not in _crossval_fact(cv)
