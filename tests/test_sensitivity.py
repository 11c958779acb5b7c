import math

import numpy as np
import pytest
from SALib.analyze import sobol as salib_analyze
from SALib.sample import sobol as salib_sample
from SALib.test_functions import Ishigami

from silo_uq import model
from silo_uq.uq import sensitivity as S
from silo_uq.uq.priors import Prior, PriorSet, load_priors, parse_priors


def ishigami_priors():
    free = {f"x{i}": Prior(f"x{i}", "uniform", {"lower": -math.pi, "upper": math.pi}, "Ishigami & Homma 1990")
            for i in (1, 2, 3)}
    return PriorSet(free, {}, {})


def ishigami_truth(a=7.0, b=0.1):
    v1 = 0.5 * (1 + b * math.pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = 8 * b**2 * math.pi**8 / 225
    v = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v


def test_ishigami_through_the_pipeline_matches_analytic_indices():
    result = S.sobol_indices(ishigami_priors(), Ishigami.evaluate, seed=11)
    s1, st = ishigami_truth()
    assert result.converged and np.max(result.ST_conf) <= 0.02
    assert np.all(np.abs(result.S1 - s1) <= result.S1_conf)
    assert np.all(np.abs(result.ST - st) <= result.ST_conf)
    assert result.evaluations == result.n_base * 5


def test_sample_and_analysis_equal_salibs_own():
    problem = S._unit_problem(3)
    for second in (False, True):
        np.testing.assert_array_equal(S.saltelli_sample(3, 256, second, 5),
                                      salib_sample.sample(problem, 256, calc_second_order=second, seed=5))
    U = S.saltelli_sample(3, 2048, False, 5)
    y = Ishigami.evaluate(2 * math.pi * U - math.pi)
    ours = S._analyze(problem, y, False, 5, 100)
    ref = salib_analyze.analyze(problem, y, calc_second_order=False, num_resamples=100, conf_level=0.95, seed=6)
    for key in ("S1", "S1_conf", "ST", "ST_conf"):
        np.testing.assert_allclose(ours[key], ref[key], atol=1e-12)


def test_samples_are_nested():
    small, big = S.saltelli_sample(4, 512, False, 3), S.saltelli_sample(4, 1024, False, 3)
    np.testing.assert_array_equal(big[: small.shape[0]], small)


def test_second_order_on_request():
    result = S.sobol_indices(ishigami_priors(), Ishigami.evaluate, seed=3, n_start=4096, n_max=4096, second_order=True)
    v = ishigami_truth()
    # S13 = ST1 - S1 (the only interaction of the Ishigami function).
    assert abs(result.S2[0, 2] - (v[1][0] - v[0][0])) <= max(result.S2_conf[0, 2], 0.05)
    assert abs(result.S2[0, 1]) <= max(result.S2_conf[0, 1], 0.05)


@pytest.fixture(scope="module")
def paper_priors():
    return load_priors()


def test_only_parameters_that_reach_a_qoi_are_sampled(paper_priors):
    mix = model.Scene("mixture", 4.3e-3, 250e-6)
    assert S.scene_sobol(paper_priors, mix, "flow_ratio", seed=1).active == ("phi", "Cd", "beta")
    assert S.scene_sobol(paper_priors, mix, "t_surge", seed=1).active == ("phi", "Cd", "kozeny", "beta")
    water = S.scene_sobol(paper_priors, model.Scene("water", 4.3e-3), "t_empty", seed=1)
    assert water.active == ("Cd",) and water.result.ST[0] == pytest.approx(1.0, abs=0.05)
    dry = S.scene_sobol(paper_priors, model.Scene("dry", 4.3e-3, 250e-6), "t_empty", seed=1)
    assert dry.active == ("C", "k")
    none = S.scene_sobol(paper_priors, model.Scene("dry", 4.3e-3, 250e-6), "t_surge", seed=1)
    assert none.result is None and "not defined" in none.reason


@pytest.mark.parametrize("qoi", ["t_surge", "flow_ratio"])
def test_indices_are_consistent(paper_priors, qoi):
    r = S.scene_sobol(paper_priors, model.Scene("mixture", 5.4e-3, 480e-6), qoi, seed=2).result
    assert r.converged and np.max(r.ST_conf) <= 0.02
    assert np.all(r.S1 <= r.ST + r.S1_conf + r.ST_conf)
    assert r.S1.sum() <= 1 + np.sqrt(np.sum(r.S1_conf**2))
    assert r.ST.sum() >= 1 - np.sqrt(np.sum(r.ST_conf**2))


def test_same_seed_same_indices(paper_priors):
    scene = model.Scene("mixture", 6.3e-3, 100e-6)
    a = S.scene_sobol(paper_priors, scene, "t_surge", seed=9).result
    b = S.scene_sobol(paper_priors, scene, "t_surge", seed=9).result
    c = S.scene_sobol(paper_priors, scene, "t_surge", seed=10).result
    np.testing.assert_array_equal(a.ST, b.ST)
    np.testing.assert_array_equal(a.S1_conf, b.S1_conf)
    assert not np.array_equal(a.ST, c.ST)


def test_fixed_parameter_is_dropped(paper_priors):
    text = open(load_priors().path).read().replace('[kozeny]\ndist = "uniform"\nlower = 120.0\nupper = 250.0',
                                                   '[kozeny]\ndist = "fixed"\nvalue = 180.0')
    fixed = parse_priors(text)
    assert fixed.fixed == {"kozeny": 180.0}
    r = S.scene_sobol(fixed, model.Scene("mixture", 4.3e-3, 250e-6), "t_surge", seed=1)
    assert r.active == ("phi", "Cd", "beta")


def test_domain_is_conditioned_on_beta(paper_priors):
    partial = S.scene_sobol(paper_priors, model.Scene("mixture", 4.3e-3, 690e-6), "t_surge", seed=1)
    assert 0.9 < partial.p_domain < 1 and partial.result is not None
    gone = S.scene_sobol(paper_priors, model.Scene("mixture", 3.1e-3, 690e-6), "t_surge", seed=1)
    assert gone.p_domain == 0 and gone.result is None and "liquid level reaches the grain bed first" in gone.reason


def test_time_resolved_indices(paper_priors):
    scene = model.Scene("water", 5.4e-3)
    (task,) = S.time_resolved_tasks([scene], paper_priors, n_times=5)
    (r,) = S.run_many(paper_priors, [task], seed=1, n_start=256, n_max=256)
    assert r.result.ST.shape == (10, 1)
    defined = np.isfinite(r.result.ST[:, 0])
    np.testing.assert_allclose(r.result.ST[defined, 0], 1.0, atol=0.1)
    mixture = S.time_resolved_tasks([model.Scene("mixture", 4.3e-3, 250e-6)], paper_priors, n_times=4)
    (m,) = S.run_many(paper_priors, mixture, seed=1, n_start=256, n_max=256)
    assert m.active == ("phi", "Cd", "kozeny", "beta") and m.result.ST.shape == (8, 4)
    # M(0+) is set by the fill: the packing fraction dominates early.
    assert np.argmax(m.result.ST[0]) == 0


def test_parallel_equals_serial(paper_priors):
    tasks = [(model.Scene("mixture", 4.3e-3, 250e-6), "flow_ratio"), (model.Scene("dry", 3.1e-3, 100e-6), "q_initial")]
    serial = S.run_many(paper_priors, tasks, seed=4, workers=1)
    parallel = S.run_many(paper_priors, tasks, seed=4, workers=2)
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a.result.ST, b.result.ST)


def test_the_findings_say_a_common_set_up_once_and_no_tiny_index_in_e_notation():
    import pandas as pd

    from silo_uq.reports.sensitivity import summary_sentences

    rows = []
    for D, d in ((4.3, 100.0), (6.3, 690.0)):
        scene = {"kind": "mixture", "aperture_mm": D, "grain_um": d, "silo_diameter_mm": 80.0, "qoi": "t_surge"}
        rows += [{**scene, "parameter": "phi", "S1": 0.6, "ST": 0.6},
                 {**scene, "parameter": "kozeny", "S1": 0.2, "ST": 0.3 if D == 4.3 else 0.15},
                 {**scene, "parameter": "Cd", "S1": 0.0, "ST": 7.52e-05 if D == 4.3 else 0.12}]
    runs = pd.DataFrame(columns=["kind", "qoi", "note", "converged"])
    (text,) = summary_sentences(pd.DataFrame(rows), runs)
    assert text.count("silo 80 mm") == 1 and text.startswith("surge time t_surge (mixture; set-up: silo 80 mm)")
    assert "e-05" not in text and "ST from below 0.001 at D=4.3 mm, d=100 µm to 0.12 at D=6.3 mm, d=690 µm" in text
