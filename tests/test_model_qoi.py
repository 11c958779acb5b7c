"""qoi against mpmath quadrature of the raw equations (model.reference)."""
import warnings
from fractions import Fraction

import numpy as np
import pytest

from silo_uq import model
from silo_uq.model.reference import qoi_mp

from conftest import NOMINAL, beta_for_a, draw_box

TOL = 1e-10


def assert_matches_mp(scene, params, names=("t_surge", "flow_ratio", "t_empty", "q_initial")):
    """Compare one batched qoi call against mpmath, set by set."""
    fast = model.qoi(scene, params)
    assert fast.valid.all(), fast.reason
    n = fast["t_empty"].size
    worst = 0.0
    for i in range(n):
        one = {k: np.broadcast_to(v, (n,))[i] for k, v in params.items()}
        ref = qoi_mp(scene, one)
        for name in names:
            if np.isnan(ref[name]):
                assert np.isnan(fast[name][i]), name
                continue
            err = abs(fast[name][i] / ref[name] - 1)
            worst = max(worst, err)
            assert err <= TOL, (scene.label(), name, one, fast[name][i], ref[name])
    return worst


@pytest.mark.parametrize("scene", model.paper_grid("mixture"), ids=lambda s: s.label())
def test_mixture_prior_box_against_mpmath(scene, rng):
    params = draw_box(rng, 4)
    q = model.qoi(scene, params)
    valid = q.valid
    for name in model.QOI_NAMES:
        assert np.all(np.isnan(q[name][~valid]))
    assert all("liquid level reaches the grain bed first" in r for r in q.reason[~valid])
    if valid.any():
        assert_matches_mp(scene, {k: v[valid] for k, v in params.items()})


@pytest.mark.parametrize("a", [1e-3, 1e-6, 1e-8])
@pytest.mark.parametrize("D, d", [(3.1e-3, 480e-6), (6.3e-3, 690e-6), (4.3e-3, 100e-6)])
def test_mixture_thin_liquid_column(a, D, d):
    scene = model.Scene("mixture", D, d)
    params = {"phi": np.array([0.55, 0.635, 0.7]), "Cd": np.array([0.6, 0.9, 1.0]),
              "kozeny": np.array([120.0, 180.0, 250.0]), "beta": beta_for_a(scene, a)}
    # t_empty is t_surge plus the column's drain time ∝ √a; a itself carries the
    # rounding of (h_l0 − h_s0) − b·h_s0, ~1e-17 m, which limits its relative accuracy.
    assert_matches_mp(scene, params)


@pytest.mark.parametrize("d", [30e-6, 10e-6, 3e-6, 1e-6])
@pytest.mark.parametrize("D", [3.1e-3, 6.3e-3])
def test_mixture_fine_grains(D, d, rng):
    scene = model.Scene("mixture", D, d)
    assert_matches_mp(scene, draw_box(rng, 3))


@pytest.mark.parametrize("gap", [1e-4, 1e-8, 1e-12])
def test_orifice_nearly_as_wide_as_the_silo(gap):
    """S2 → S1: the factor 1/(S1² − S2²) blows up; C_d·D² = Ds²(1 − gap)."""
    D = 0.0439
    Cd = (0.044 / D) ** 2 * (1 - gap)
    water = model.Scene("water", D)
    assert_matches_mp(water, {"Cd": Cd})
    mixture = model.Scene("mixture", D, 250e-6)
    assert_matches_mp(mixture, {**NOMINAL, "Cd": Cd})


@pytest.mark.parametrize("gap", [1e-3, 1e-8, 1e-13])
def test_dry_orifice_nearly_clogged(gap):
    """D − k·d → 0⁺: Q → 0 and t_empty → ∞ smoothly, without warnings."""
    scene = model.Scene("dry", 4.3e-3, 2e-3)
    k = 4.3e-3 * (1 - gap) / 2e-3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        q = model.qoi(scene, {**NOMINAL, "k": k})
    assert q["q_initial"][0] > 0 and np.isfinite(q["t_empty"][0])
    assert_matches_mp(scene, {**NOMINAL, "k": k})


def test_flow_rate_falls_smoothly_to_zero_as_orifice_clogs():
    scene = model.Scene("dry", 4.3e-3, 2e-3)
    gaps = np.logspace(-2, -14, 13)
    k = 4.3e-3 * (1 - gaps) / 2e-3
    q = model.qoi(scene, {**NOMINAL, "k": k})
    assert np.all(np.diff(q["q_initial"]) < 0) and np.all(np.diff(q["t_empty"]) > 0)
    # Q ∝ (D − k·d)^{5/2} with the width of the float inputs taken exactly.
    width = np.array([float(Fraction(4.3e-3) - Fraction(float(ki)) * Fraction(2e-3)) for ki in k])
    np.testing.assert_allclose(q["q_initial"] / width**2.5, q["q_initial"][0] / width[0] ** 2.5, rtol=1e-12)


@pytest.mark.parametrize("scene", model.paper_grid("dry") + model.paper_grid("water"), ids=lambda s: s.label())
def test_dry_and_water_against_mpmath(scene, rng):
    params = {"phi": rng.uniform(0.55, 0.7, 3), "C": rng.uniform(0.5, 0.65, 3),
              "k": rng.uniform(1.3, 2.9, 3), "Cd": rng.uniform(0.6, 1.0, 3)}
    assert_matches_mp(scene, params)


def test_out_of_domain_grid_scene_is_invalid_with_reason():
    scene = model.Scene("mixture", 3.1e-3, 690e-6)
    q = model.qoi(scene, {**NOMINAL, "beta": 5.9})
    assert not q.valid[0]
    assert "liquid level reaches the grain bed first" in q.reason[0]
    assert all(np.isnan(q[name][0]) for name in model.QOI_NAMES)


@pytest.mark.parametrize(
    "bad, words",
    [
        ({"phi": 1.2}, "phi"),
        ({"phi": 0.0}, "phi"),
        ({"Cd": -0.1}, "Cd"),
        ({"kozeny": np.nan}, "kozeny"),
        ({"beta": np.inf}, "beta"),
        ({"Cd": 120.0}, "orifice area"),
    ],
)
def test_invalid_entries_do_not_disturb_valid_ones(mixture_scene, bad, words):
    n = 5
    params = {k: np.full(n, NOMINAL[k]) for k in mixture_scene.parameters}
    for k, v in bad.items():
        params[k][2] = v
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        q = model.qoi(mixture_scene, params)
    assert q.valid.tolist() == [True, True, False, True, True]
    assert words in q.reason[2] and q.reason[0] == ""
    alone = model.qoi(mixture_scene, NOMINAL)
    for name in model.QOI_NAMES:
        assert np.isnan(q[name][2])
        np.testing.assert_allclose(q[name][[0, 1, 3, 4]], alone[name][0], rtol=1e-15)


def test_superset_of_parameters_is_accepted_subset_is_not(mixture_scene):
    q = model.qoi(mixture_scene, {**NOMINAL, "unrelated": 3.0})
    assert q.valid[0]
    with pytest.raises(ValueError, match="kozeny"):
        model.qoi(mixture_scene, {"phi": 0.6, "Cd": 0.9, "beta": 5.9})


def test_water_never_needs_beverloo_parameters():
    q = model.qoi(model.Scene("water", 4.3e-3), {"Cd": 0.9})
    assert q.valid[0] and np.isnan(q["t_surge"][0]) and np.isnan(q["flow_ratio"][0])


def test_flow_ratio_is_the_jump_in_q(mixture_scene):
    """Q_l(t_surge⁺)/Q_m(t_surge⁻) from the curve equals the qoi."""
    q = model.qoi(mixture_scene, NOMINAL)
    ts = q["t_surge"][0]
    res = model.simulate(mixture_scene, NOMINAL, [ts * (1 - 1e-13), ts])
    np.testing.assert_allclose(res.flow_rate[0, 1] / res.flow_rate[0, 0], q["flow_ratio"][0], rtol=1e-9)


def test_quadrature_converges_with_nodes(mixture_scene):
    ref = qoi_mp(mixture_scene, NOMINAL)["t_surge"]
    errors = [abs(model.qoi(mixture_scene, NOMINAL, nodes=n)["t_surge"][0] / ref - 1) for n in (2, 4, 8)]
    assert errors[0] > errors[1] > errors[2]


@pytest.mark.parametrize("scene", [model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("dry", 4.3e-3, 250e-6),
                                   model.Scene("water", 4.3e-3)], ids=lambda s: s.kind)
def test_declared_qoi_parameters_are_exactly_those_that_change_it(scene):
    base = model.qoi(scene, NOMINAL)
    for name in model.QOI_NAMES:
        active = model.qoi_parameters(scene, name)
        if not active:
            assert np.isnan(base[name][0])
            continue
        for p in scene.parameters:
            moved = model.qoi(scene, {**NOMINAL, p: NOMINAL[p] * 1.01})[name][0]
            assert (moved != base[name][0]) == (p in active), (name, p)


def test_beta_limit_is_where_a_vanishes():
    scene = model.Scene("mixture", 3.1e-3, 480e-6)
    limit = model.mixture.beta_limit(scene)
    assert model.qoi(scene, {**NOMINAL, "beta": limit * (1 - 1e-9)}).valid[0]
    assert not model.qoi(scene, {**NOMINAL, "beta": limit * (1 + 1e-9)}).valid[0]
