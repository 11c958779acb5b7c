"""simulate against solve_ivp (mixture) and the closed forms (dry, water)."""
import warnings

import numpy as np
import pytest

from silo_uq import model
from silo_uq.model.reference import mixture_curve_ivp

from conftest import NOMINAL, beta_for_a, draw_box, full_silo_mass



MIXTURE_CASES = [
    ("nominal 4.3/250", model.Scene("mixture", 4.3e-3, 250e-6), NOMINAL),
    ("6.3/100", model.Scene("mixture", 6.3e-3, 100e-6), {**NOMINAL, "phi": 0.58, "Cd": 0.7}),
    ("3.1/480 high K", model.Scene("mixture", 3.1e-3, 480e-6), {**NOMINAL, "kozeny": 250.0, "beta": 5.3}),
    ("5.4/690", model.Scene("mixture", 5.4e-3, 690e-6), {**NOMINAL, "phi": 0.7, "Cd": 1.0}),
    ("fine grains 1 µm", model.Scene("mixture", 6.3e-3, 1e-6), NOMINAL),
]
_thin = model.Scene("mixture", 3.1e-3, 480e-6)
MIXTURE_CASES.append(("a = 1e-6 m", _thin, {**NOMINAL, "beta": beta_for_a(_thin, 1e-6)}))


@pytest.mark.parametrize("label, scene, params", MIXTURE_CASES, ids=[c[0] for c in MIXTURE_CASES])
def test_mixture_mass_against_solve_ivp(label, scene, params):
    t_empty = model.qoi(scene, params)["t_empty"][0]
    t = np.linspace(0.0, 1.05 * t_empty, 200)
    res = model.simulate(scene, params, t)
    ref, t_surge = mixture_curve_ivp(scene, params, t)
    m0 = full_silo_mass(scene, params)
    assert np.max(np.abs(res.mass[0] - ref)) <= 1e-8 * m0
    np.testing.assert_allclose(res.t_surge[0], t_surge, rtol=1e-9)


@pytest.mark.parametrize("scene", model.paper_grid("mixture")[:-1], ids=lambda s: s.label())
def test_mixture_prior_box_batch_against_solve_ivp(scene, rng):
    params = draw_box(rng, 3)
    t = np.linspace(0.0, 400.0, 200)
    res = model.simulate(scene, params, t)
    for i in np.flatnonzero(res.valid):
        one = {k: v[i] for k, v in params.items()}
        ref, _ = mixture_curve_ivp(scene, one, t)
        assert np.max(np.abs(res.mass[i] - ref)) <= 1e-8 * full_silo_mass(scene, one)


def test_water_against_closed_form(rng):
    scene = model.Scene("water", 3.1e-3)
    Cd = rng.uniform(0.6, 1.0, 4)
    t = np.linspace(0, 400, 200)
    res = model.simulate(scene, {"Cd": Cd}, t)
    s1, s2 = np.pi * 0.044**2 / 4, Cd[:, None] * np.pi * 3.1e-3**2 / 4
    root = np.sqrt(0.52) - 0.5 * s2 * np.sqrt(2 * 9.81 / (s1**2 - s2**2)) * t
    expected = 1000 * s1 * np.where(root > 0, root, 0.0) ** 2  # eq. 2 until empty
    assert np.max(np.abs(res.mass - expected)) <= 1e-12 * 1000 * s1 * 0.52
    assert np.all(np.isnan(res.t_surge))


def test_dry_against_closed_form(rng):
    scene = model.Scene("dry", 5.4e-3, 480e-6)
    p = {"phi": rng.uniform(0.55, 0.7, 4), "C": rng.uniform(0.5, 0.65, 4), "k": rng.uniform(1.3, 2.9, 4)}
    t = np.linspace(0, 1500, 200)
    res = model.simulate(scene, p, t)
    s1 = np.pi * 0.044**2 / 4
    q = p["C"] * p["phi"] * 2660 * np.sqrt(9.81) * (5.4e-3 - p["k"] * 480e-6) ** 2.5
    m0 = p["phi"] * 2660 * s1 * 0.26
    expected = np.maximum(m0[:, None] - q[:, None] * t, 0)
    assert np.max(np.abs(res.mass - expected)) <= 1e-12 * m0.max()
    running = expected > 0
    np.testing.assert_allclose(res.flow_rate[running], np.broadcast_to(q[:, None], expected.shape)[running], rtol=1e-13)


@pytest.mark.parametrize("scene, params", [
    (model.Scene("mixture", 4.3e-3, 250e-6), NOMINAL),
    (model.Scene("mixture", 6.3e-3, 690e-6), NOMINAL),
    (model.Scene("water", 5.4e-3), NOMINAL),
    (model.Scene("dry", 4.3e-3, 250e-6), NOMINAL),
], ids=["mixture", "mixture coarse", "water", "dry"])
def test_flow_rate_is_minus_dm_dt(scene, params):
    q = model.qoi(scene, params)
    ends = [q["t_empty"][0]] + ([q["t_surge"][0]] if scene.kind == "mixture" else [])
    t = np.linspace(0.0, q["t_empty"][0], 41)[1:-1]
    t = t[np.min(np.abs(t[:, None] - np.array(ends)[None, :]), axis=1) > 1.0]
    dt = 1e-3
    res = model.simulate(scene, params, np.concatenate([t - dt, t, t + dt]))
    m = res.mass[0].reshape(3, -1)
    derivative = (m[0] - m[2]) / (2 * dt)
    np.testing.assert_allclose(res.flow_rate[0].reshape(3, -1)[1], derivative, rtol=1e-6)


def test_special_times(mixture_scene):
    q = model.qoi(mixture_scene, NOMINAL)
    ts, te = q["t_surge"][0], q["t_empty"][0]
    t = np.array([0.0, ts, te, te + 50.0, 1e9])
    res = model.simulate(mixture_scene, NOMINAL, t)
    m0 = full_silo_mass(mixture_scene, NOMINAL)
    np.testing.assert_allclose(res.mass[0, 0], m0, rtol=1e-14)
    a = 0.26 - 5.9 * 250 / 4300 * 0.26
    np.testing.assert_allclose(res.mass[0, 1], 1000 * np.pi * 0.044**2 / 4 * a, rtol=1e-14)
    assert np.all(res.mass[0, 2:] == 0) and np.all(res.flow_rate[0, 2:] == 0)
    np.testing.assert_allclose(res.flow_rate[0, 0], q["q_initial"][0], rtol=1e-14)
    # M is continuous at the surge and Q jumps by exactly flow_ratio.
    just_before = model.simulate(mixture_scene, NOMINAL, [ts * (1 - 1e-14)])
    np.testing.assert_allclose(just_before.mass[0, 0], res.mass[0, 1], rtol=1e-11)
    np.testing.assert_allclose(res.flow_rate[0, 1] / just_before.flow_rate[0, 0], q["flow_ratio"][0], rtol=1e-10)
    np.testing.assert_allclose(res.t_surge[0], ts, rtol=1e-14)
    np.testing.assert_allclose(res.t_empty[0], te, rtol=1e-14)


@pytest.mark.parametrize("kind", ["mixture", "water", "dry"])
def test_unsorted_and_repeated_times(kind):
    scene = model.Scene(kind, 4.3e-3, None if kind == "water" else 250e-6)
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 150, 50))
    shuffled = np.concatenate([t, t[:10]])[rng.permutation(60)]
    a, b = model.simulate(scene, NOMINAL, t), model.simulate(scene, NOMINAL, shuffled)
    order = np.searchsorted(t, shuffled)
    np.testing.assert_allclose(b.mass[0], a.mass[0, order], rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(b.flow_rate[0], a.flow_rate[0, order], rtol=1e-14, atol=1e-300)


def test_batch_equals_one_by_one_and_invalid_entries_are_nan(mixture_scene):
    params = {"phi": np.array([0.6, 1.3, 0.65, 0.7]), "Cd": np.array([0.8, 0.9, np.nan, 0.95]),
              "kozeny": np.array([150.0, 180.0, 180.0, 220.0]), "beta": np.array([5.5, 5.9, 5.9, 6.4])}
    t = np.linspace(0, 250, 60)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = model.simulate(mixture_scene, params, t)
    assert res.valid.tolist() == [True, False, False, True]
    assert "phi" in res.reason[1] and "Cd" in res.reason[2]
    assert np.all(np.isnan(res.mass[1:3])) and np.all(np.isnan(res.t_surge[1:3]))
    for i in (0, 3):
        one = model.simulate(mixture_scene, {k: v[i] for k, v in params.items()}, t)
        np.testing.assert_allclose(res.mass[i], one.mass[0], rtol=1e-14, atol=1e-14 * one.mass[0, 0])
        np.testing.assert_allclose(res.flow_rate[i], one.flow_rate[0], rtol=1e-13, atol=1e-14 * one.flow_rate[0, 0])


def test_shapes_and_levels(mixture_scene):
    n, t = 3, np.linspace(0, 120, 17)
    res = model.simulate(mixture_scene, {k: np.full(n, v) for k, v in NOMINAL.items()}, t)
    for arr in (res.mass, res.flow_rate, res.level_grains, res.level_liquid):
        assert arr.shape == (n, t.size)
    assert res.t_surge.shape == res.t_empty.shape == res.valid.shape == res.reason.shape == (n,)
    assert res.level_grains[0, 0] == pytest.approx(0.26) and res.level_liquid[0, 0] == pytest.approx(0.52)
    assert np.all(np.diff(res.mass[0]) <= 0)


@pytest.mark.parametrize("t", [[np.nan], [np.inf, 1.0], [[1.0, 2.0], [3.0, 4.0]], [[[1.0]]]])
def test_bad_times_raise(mixture_scene, t):
    with pytest.raises(ValueError, match="t must"):
        model.simulate(mixture_scene, NOMINAL, t)


@pytest.mark.parametrize("scene", [model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("dry", 4.3e-3, 250e-6),
                                   model.Scene("water", 4.3e-3)], ids=lambda s: s.kind)
def test_before_the_opening_the_silo_is_full_and_still(scene):
    res = model.simulate(scene, NOMINAL, [-5.0, -1e-9, 0.0, 1.0])
    m0 = full_silo_mass(scene, NOMINAL)
    np.testing.assert_allclose(res.mass[0, :3], m0, rtol=1e-14)
    assert np.all(res.flow_rate[0, :2] == 0) and res.flow_rate[0, 2] > 0 and res.mass[0, 3] < m0
    assert list(res.t) == [-5.0, -1e-9, 0.0, 1.0]


def test_nearly_clogged_dry_orifice_curve_is_finite():
    scene = model.Scene("dry", 4.3e-3, 2e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = model.simulate(scene, {**NOMINAL, "k": 4.3e-3 * (1 - 1e-13) / 2e-3}, [0.0, 1e3, 1e6])
    assert res.valid[0] and np.all(np.isfinite(res.mass)) and np.all(res.flow_rate > 0)
    assert res.mass[0, 0] - res.mass[0, 2] < 1e-9


@pytest.mark.parametrize("label, scene, params", MIXTURE_CASES, ids=[c[0] for c in MIXTURE_CASES])
def test_inverted_levels_against_mpmath(label, scene, params):
    """t(h_s(t)) = t: the inverted grain level, integrated back by mpmath."""
    import mpmath as mp

    from silo_uq.model.reference import mp_mixture

    t_surge = model.qoi(scene, params)["t_surge"][0]
    t = np.linspace(0, t_surge, 7)[1:-1]
    levels = model.simulate(scene, params, t).level_grains[0]
    _, s, _, b, _, v_liquid, _ = mp_mixture(scene, params, 30)
    for ti, h in zip(t, levels):
        back = mp.quad(lambda x: (1 + b) / v_liquid(x), [mp.mpf(float(h)), s["fill_grains"]])
        assert abs(float(back) - ti) <= 1e-12 * t_surge


def test_simulate_many_equals_one_scene_at_a_time(rng):
    scenes = [model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("dry", 3.1e-3, 480e-6), model.Scene("water", 6.3e-3),
              model.Scene("mixture", 6.3e-3, 100e-6), model.Scene("mixture", 3.1e-3, 690e-6)]
    times = [np.sort(rng.uniform(0, 300, n)) for n in (30, 12, 25, 41, 5)]
    params = {**{k: np.full(4, v) for k, v in NOMINAL.items()}, "phi": np.array([0.6, 0.635, 0.65, 1.2])}
    many = model.simulate_many(scenes, params, times)
    for scene, t, res in zip(scenes, times, many):
        one = model.simulate(scene, params, t)
        assert res.mass.shape == (4, t.size)
        np.testing.assert_allclose(res.mass, one.mass, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(res.flow_rate, one.flow_rate, rtol=1e-13, atol=1e-15)
        np.testing.assert_array_equal(res.valid, one.valid)
    assert not many[-1].valid.any() and "liquid level reaches the grain bed first" in many[-1].reason[0]
    assert not many[0].valid[3] and "phi" in many[0].reason[3]


def test_width_groups_keep_a_long_curve_apart_from_short_ones():
    from silo_uq.model.discharge import CALL_OVERHEAD_POINTS, width_groups

    groups = width_groups([10, 11, 12, 13, 14, 15], [500, 20, 22, 21, 25, 19])
    assert sorted(i for g in groups for i in g) == [10, 11, 12, 13, 14, 15]  # a partition
    assert [10] in groups and len(groups) == 2
    # equal widths, or a split that saves less than a call costs: one stack
    assert width_groups([0, 1, 2], [80, 80, 80]) == [[0, 1, 2]]
    assert width_groups([0, 1], [80, 80 + CALL_OVERHEAD_POINTS - 1]) == [[0, 1]]


def test_qoi_many_equals_one_scene_at_a_time():
    scenes = [model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("dry", 3.1e-3, 480e-6), model.Scene("water", 6.3e-3),
              model.Scene("mixture", 6.3e-3, 100e-6), model.Scene("mixture", 3.1e-3, 690e-6)]
    params = {**{k: np.full(4, v) for k, v in NOMINAL.items()}, "phi": np.array([0.6, 0.635, 0.65, 1.2])}
    own = [{}, {}, {}, {"phi": np.array([0.61, 0.62, 0.63, 0.64])}, {}]
    for scene, mine, res in zip(scenes, own, model.qoi_many(scenes, params, own=own)):
        one = model.qoi(scene, params | mine)
        for name in model.QOI_NAMES:
            np.testing.assert_allclose(res[name], one[name], rtol=1e-14)
        np.testing.assert_array_equal(res.valid, one.valid)
        np.testing.assert_array_equal(res.reason, one.reason)


def test_flow_at_level_matches_the_curve(mixture_scene):
    t = np.linspace(0, 90, 7)
    res = model.simulate(mixture_scene, NOMINAL, t)
    q = model.flow_at_level(mixture_scene, NOMINAL, res.level_grains[0])
    np.testing.assert_allclose(q[0], res.flow_rate[0], rtol=1e-12)
    with pytest.raises(ValueError, match="mixture"):
        model.flow_at_level(model.Scene("water", 4.3e-3), NOMINAL, [0.1])
