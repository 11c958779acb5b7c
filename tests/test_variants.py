"""The mixture variants (SPEC §8.5): each against the mpmath reference and
solve_ivp written from its own docstring (model.reference), on the prior box
and on its hard cases, plus what its physics must do."""
import numpy as np
import pytest

from silo_uq import model
from silo_uq.model.reference import mixture_curve_ivp, qoi_mp
from silo_uq.uq.priors import load_priors

from conftest import NOMINAL, beta_for_a, draw_box
from test_model_qoi import assert_matches_mp

VARIANTS = ("viscous_jet", "dilated_bed")
EXTRA = {"viscous_jet": {"jet_viscosity": 1.5, "jet_grains": 30.0},
         "dilated_bed": {"dilation": 0.06, "dilated_height": 0.03}}


def box(rng, variant, n):
    """The paper's box and the variant's extra parameters from their priors."""
    extra = load_priors().subset(EXTRA[variant])
    return draw_box(rng, n) | extra.as_params(extra.sample(rng, n))


@pytest.mark.parametrize("variant", VARIANTS)
def test_prior_box_against_mpmath(variant, rng):
    for scene in model.paper_grid("mixture", variant)[::3]:
        params = box(rng, variant, 3)
        keep = model.qoi(scene, params).valid  # the box reaches a <= 0 at D = 3.1 mm, d = 690 µm
        if keep.any():
            assert_matches_mp(scene, {k: v[keep] for k, v in params.items()})


def hard_cases(variant):
    scene = model.Scene("mixture", 3.1e-3, 480e-6, variant=variant)
    p = {**NOMINAL, **EXTRA[variant]}
    # a = 1e-8 m is left out: computing a = (h_l0 - h_s0) - b·h_s0 in floats
    # leaves it ~3e-9 uncertain, which moves the jet's t_surge by 2e-10.
    cases = [("a -> 0+", scene, {**p, "beta": beta_for_a(scene, np.array([1e-4, 1e-6, 1e-7]))}),
             ("fine grains", model.Scene("mixture", 6.3e-3, 1e-6, variant=variant), p),
             ("S2 -> S1", model.Scene("mixture", 43.9e-3, 250e-6, variant=variant),
              {**p, "Cd": (0.044 / 43.9e-3) ** 2 * (1 - np.array([1e-4, 1e-8]))})]
    if variant == "viscous_jet":
        cases += [("jet as viscous as honey", scene, {**p, "jet_viscosity": np.array([10.0, 100.0])}),
                  ("jet of few grains across", scene, {**p, "jet_grains": np.array([1e3, 1e6])})]
    else:
        cases += [("thin loose layer", scene, {**p, "dilated_height": np.array([1e-6, 1e-9])}),
                  ("loose layer nearly the whole bed", scene, {**p, "dilated_height": 0.26 * (1 - np.array([1e-3, 1e-9]))}),
                  ("very loose layer", scene, {**p, "dilation": np.array([0.3, 0.6])})]
    return cases


@pytest.mark.parametrize("variant", VARIANTS)
def test_hard_cases_against_mpmath(variant):
    for label, scene, params in hard_cases(variant):
        assert assert_matches_mp(scene, params) <= 1e-10, label


@pytest.mark.parametrize("variant", VARIANTS)
def test_curve_against_solve_ivp(variant):
    """M(t) within 1e-8 of M0 against DOP853 at rtol 1e-12 (SPEC §6), across
    the surge and the layer boundary, and M(0) = M0."""
    for label, scene, params in [("normal", model.Scene("mixture", 4.3e-3, 250e-6, variant=variant),
                                  {**NOMINAL, **EXTRA[variant]})] + hard_cases(variant)[:2]:
        one = {k: float(np.atleast_1d(v)[0]) for k, v in params.items()}
        q = model.qoi(scene, one)
        t = np.concatenate([np.linspace(0, 1.1 * q["t_empty"][0], 120), q["t_surge"]])
        reference, t_surge = mixture_curve_ivp(scene, one, t)
        res = model.simulate(scene, one, t)
        m0 = model.initial_mass(scene, one)[0]
        assert res.mass[0, 0] == pytest.approx(m0, rel=1e-14), label
        assert np.max(np.abs(res.mass[0] - reference)) <= 1e-8 * m0, label
        assert q["t_surge"][0] == pytest.approx(t_surge, rel=1e-9), label


def test_the_jet_raises_the_flow_ratio_more_for_fine_grains():
    """The paper's trend (Fig. 4a): the ratio grows with D/d, because only a
    jet many grains across is an effective fluid; the viscous jet also slows
    the mixture phase, and leaves the water phase alone."""
    p = {**NOMINAL, "jet_viscosity": 1.0, "jet_grains": 60.0}
    fine, coarse = (model.Scene("mixture", 6.3e-3, d, variant="viscous_jet") for d in (100e-6, 690e-6))
    paper = {s: model.qoi(s.with_variant("paper"), NOMINAL) for s in (fine, coarse)}
    jet = {s: model.qoi(s, p) for s in (fine, coarse)}
    gain = {s: jet[s]["flow_ratio"][0] / paper[s]["flow_ratio"][0] for s in (fine, coarse)}
    assert gain[fine] > 2 * gain[coarse] > 2
    for s in (fine, coarse):
        assert jet[s]["t_surge"][0] > paper[s]["t_surge"][0]
        drain = jet[s]["t_empty"][0] - jet[s]["t_surge"][0]
        assert drain == pytest.approx(paper[s]["t_empty"][0] - paper[s]["t_surge"][0], rel=1e-12)
    # Without an excess viscosity the jet is the paper's orifice, up to
    # Sampson's viscous drop of water (1e-4 of the bed's resistance here),
    # whatever n_c.
    water_jet = model.qoi(fine, {**p, "jet_viscosity": 1e-12, "jet_grains": 1e4})
    assert water_jet["t_surge"][0] == pytest.approx(paper[fine]["t_surge"][0], rel=2e-4)


def test_the_loose_layer_steps_the_flow_down_and_conserves_mass():
    """Entering the looser layer the level keeps its speed (B is continuous)
    and the mass flow steps down by the ratio of bulk densities; M is
    continuous; Δφ → 0 is the paper's bed."""
    scene = model.Scene("mixture", 4.3e-3, 250e-6, variant="dilated_bed")
    p = {**NOMINAL, **EXTRA["dilated_bed"]}
    ell = p["dilated_height"]
    q_above, q_below = model.flow_at_level(scene, p, [ell * (1 + 1e-12), ell * (1 - 1e-12)])[0]
    b = p["beta"] * scene.grain / scene.aperture
    bulk = lambda phi: (scene.rho_grain - scene.rho_liquid) * phi + scene.rho_liquid * (1 + b)  # noqa: E731
    assert q_below / q_above == pytest.approx(bulk(p["phi"] - p["dilation"]) / bulk(p["phi"]), rel=1e-9)
    res = model.simulate(scene, p, np.linspace(0, 80, 4001))
    crossing = np.argmax(res.level_grains[0] < ell)
    assert abs(res.mass[0, crossing] - res.mass[0, crossing - 1]) < 2 * abs(res.mass[0, 1] - res.mass[0, 0])
    nearly_paper = model.qoi(scene, {**p, "dilation": 1e-13})
    paper = model.qoi(scene.with_variant("paper"), NOMINAL)
    for name in model.QOI_NAMES:
        assert nearly_paper[name][0] == pytest.approx(paper[name][0], rel=1e-10), name


def test_outside_the_variants_domains_is_invalid_with_a_reason():
    scene = model.Scene("mixture", 4.3e-3, 250e-6, variant="dilated_bed")
    p = {**NOMINAL, "dilation": np.array([0.05, 0.7, 0.05]), "dilated_height": np.array([0.03, 0.03, 0.3])}
    q = model.qoi(scene, p)
    assert list(q.valid) == [True, False, False]
    assert "not positive" in q.reason[1] and "thinner than the bed" in q.reason[2]
    jet = model.qoi(model.Scene("mixture", 4.3e-3, 250e-6, variant="viscous_jet"),
                    {**NOMINAL, "jet_viscosity": np.array([1.0, -1.0]), "jet_grains": 20.0})
    assert list(jet.valid) == [True, False] and "jet_viscosity" in jet.reason[1]


@pytest.mark.parametrize("variant", VARIANTS)
def test_declared_qoi_parameters_are_exactly_those_that_change_it(variant):
    scene = model.Scene("mixture", 4.3e-3, 250e-6, variant=variant)
    p = {**NOMINAL, **EXTRA[variant]}
    base = model.qoi(scene, p)
    for name in model.QOI_NAMES:
        active = model.qoi_parameters(scene, name)
        for key in scene.parameters:
            moved = model.qoi(scene, {**p, key: p[key] * 1.01})[name][0]
            assert (moved != base[name][0]) == (key in active), (name, key)


@pytest.mark.parametrize("variant", ("paper",) + VARIANTS)
def test_fine_grains_over_a_thin_column(variant):
    """Both hard cases at once (d = 2 µm and a = 1e-4 m): the integrand grows
    like e^τ over a long τ range, which a too-fine stretch turns into a
    double exponential (errors were 2e-7 before the stretch had a floor).
    Within 1e-9 here, short of the 1e-10 of the separate hard cases."""
    scene = model.Scene("mixture", 6.3e-3, 2e-6, variant=variant)
    p = {**NOMINAL, **EXTRA.get(variant, {}), "beta": beta_for_a(scene, np.array([1e-4, 1e-5]))}
    fast = model.qoi(scene, p)
    for i in range(2):
        ref = qoi_mp(scene, {k: np.broadcast_to(v, (2,))[i] for k, v in p.items()}, dps=40)
        for name in ("t_surge", "q_initial", "flow_ratio"):
            assert abs(fast[name][i] / ref[name] - 1) <= 1e-9, name


def test_sobol_indices_of_a_variant_include_its_extra_parameters():
    """Sobol per variant (issue 12): the jet's two parameters carry most of
    the flow ratio's variance for fine grains, φ and β almost none, K none
    (it is inactive).  (The ratio is heavy-tailed under the lognormal priors,
    so the indices themselves converge slowly.)"""
    import silo_uq as su

    table = su.sobol([model.Scene("mixture", 6.3e-3, 100e-6, variant="viscous_jet")], qoi="flow_ratio", n=4096,
                     n_max=4096, tol=0.2, time_resolved=False).indices.set_index("parameter")
    assert set(table.index) == {"phi", "Cd", "beta", "jet_viscosity", "jet_grains"}
    assert table.ST.idxmax() == "jet_viscosity" and table.ST["jet_viscosity"] > 0.2
    assert table.loc[["phi", "beta", "Cd"], "ST"].max() < 0.05
