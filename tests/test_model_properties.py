"""Property-based tests (hypothesis) of the forward model across and beyond
the prior box."""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from silo_uq import model

from conftest import full_silo_mass

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def scenes():
    aperture = st.floats(2e-3, 12e-3)
    grain = st.floats(1e-6, 1.2e-3)
    return st.one_of(st.builds(lambda D, d: model.Scene("mixture", D, d), aperture, grain),
                     st.builds(lambda D, d: model.Scene("dry", D, d), aperture, grain),
                     st.builds(lambda D: model.Scene("water", D), aperture))


def parameters(wide=False):
    f = st.floats
    box = {"phi": f(0.3, 0.8), "Cd": f(0.3, 1.0), "C": f(0.3, 0.9), "k": f(0.5, 3.5),
           "kozeny": f(50.0, 500.0), "beta": f(1.0, 10.0)}
    if wide:  # beyond any physical range, invalid values included
        box = {k: st.one_of(v, f(-2.0, 2.0), st.sampled_from([0.0, np.nan, np.inf, 1.0, 1e9]))
               for k, v in box.items()}
    return st.fixed_dictionaries(box)



@SETTINGS
@given(scenes(), parameters())
def test_valid_curves_are_physical(scene, p):
    q = model.qoi(scene, p)
    if not q.valid[0]:
        assert all(np.isnan(q[name][0]) for name in model.QOI_NAMES) and q.reason[0]
        return
    t_empty = q["t_empty"][0]
    assert np.isfinite(t_empty) and t_empty > 0
    special = [0.0, t_empty] + ([q["t_surge"][0]] if scene.kind == "mixture" else [])
    t = np.sort(np.concatenate([np.linspace(0, 1.2 * t_empty, 60), special]))
    res = model.simulate(scene, p, t)
    m = res.mass[0]
    m0 = full_silo_mass(scene, p)
    assert np.all(np.isfinite(m)) and np.all(m >= 0) and np.all(np.isfinite(res.flow_rate))
    assert np.all(np.diff(m) <= 1e-12 * m0)
    np.testing.assert_allclose(m[0], m0, rtol=1e-12)
    assert model.simulate(scene, p, [t_empty]).mass[0, 0] <= 1e-10 * m0
    if scene.kind == "mixture":
        ts = q["t_surge"][0]
        assert 0 < ts < t_empty
        around = model.simulate(scene, p, [np.nextafter(np.nextafter(ts, 0), 0), ts])  # 2 ulp before, at
        np.testing.assert_allclose(around.mass[0, 0], around.mass[0, 1], rtol=1e-9)
        np.testing.assert_allclose(around.flow_rate[0, 1] / around.flow_rate[0, 0], q["flow_ratio"][0], rtol=1e-7)


@SETTINGS
@given(scenes(), parameters(wide=True))
def test_invalid_sets_never_give_a_finite_number(scene, p):
    q = model.qoi(scene, p)
    res = model.simulate(scene, p, [0.0, 10.0, 100.0])
    assert q.valid[0] == res.valid[0]
    if not q.valid[0]:
        assert q.reason[0] and res.reason[0] == q.reason[0]
        assert all(np.isnan(q[name][0]) for name in model.QOI_NAMES)
        assert np.all(np.isnan(res.mass)) and np.all(np.isnan(res.flow_rate))
    else:
        used = [p[name] for name in scene.parameters]
        assert all(np.isfinite(v) and v > 0 for v in used)
        assert np.all(np.isfinite(res.mass)) and np.all(res.mass >= 0)


@SETTINGS
@given(scenes(), st.lists(parameters(wide=True), min_size=2, max_size=5))
def test_batch_equals_one_by_one(scene, sets):
    batch = {k: np.array([s[k] for s in sets]) for k in sets[0]}
    t = np.array([0.0, 5.0, 50.0, 500.0])
    together, q_together = model.simulate(scene, batch, t), model.qoi(scene, batch)
    for i, s in enumerate(sets):
        alone, q_alone = model.simulate(scene, s, t), model.qoi(scene, s)
        assert together.valid[i] == alone.valid[0]
        np.testing.assert_allclose(together.mass[i], alone.mass[0], rtol=1e-12, atol=1e-300)
        for name in model.QOI_NAMES:
            np.testing.assert_allclose(q_together[name][i], q_alone[name][0], rtol=1e-13)
