"""Cross-validation by curve and scene (uq.crossval, workflow.crossval):
the held-out density against quadrature, the refit estimate against
brute-force leave-one-out where PSIS-LOO warns, and the folds."""
import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.special import logsumexp

from silo_uq import model, priors
from silo_uq.uq import crossval
from silo_uq.uq.curves import Curve, CurveSet
from silo_uq.uq.executor import ProcessExecutor
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.priors import parse_priors
from silo_uq.uq.propagation import draws_from
from silo_uq.uq.study import Study
from silo_uq.workflow.calibration import SamplerOptions, run_calibration
from silo_uq.workflow.crossval import run_cross_validation

T0 = '''
[t0]
per = "curve"
dist = "uniform"
lower = -2.0
upper = 10.0
source = "recording starts up to 10 s before the opening"
'''
OPTIONS = SamplerOptions(max_steps=4000, min_ess=400)


def short_water_curves(seed=5):
    """Four water curves of ten readings each, opening at unknown times: each
    curve's t0 is pinned by its few points, so leaving a point (or a curve)
    out moves the posterior more than importance weights can follow."""
    rng = np.random.default_rng(seed)
    curves = []
    for i, aperture in enumerate((3.1e-3, 4.3e-3, 5.4e-3, 6.3e-3)):
        scene = model.Scene("water", aperture)
        t_empty = model.qoi(scene, {"Cd": 0.88})["t_empty"][0]
        t0 = rng.uniform(0, 4)
        t = np.sort(rng.uniform(0, t0 + 0.9 * t_empty, 10))
        mass = model.simulate(scene, {"Cd": 0.88}, t - t0).mass[0] + rng.normal(0, 3e-3, t.size)
        curves.append(Curve(id=f"water{i}", scene=scene, time=t, mass=mass))
    return curves


def quadrature_heldout(curve, study, draws):
    """log p(y | training draws) of a water curve with its t0 integrated on a
    fine grid over its uniform prior, draw by draw: independent of the
    importance sampling of uq.crossval."""
    like = Likelihood([curve], study.priors.sampled_per_curve([curve.id]))
    grid = np.linspace(-2.0, 10.0, 4001)
    per_draw = []
    for cd, sigma in zip(draws["Cd"], draws["sigma_water"]):
        params = {"Cd": np.full(grid.size, cd), "sigma_water": np.full(grid.size, sigma), f"t0[{curve.id}]": grid}
        per_draw.append(logsumexp(like.per_curve(params)[:, 0]) + np.log(grid[1] - grid[0]) - np.log(12.0))
    return logsumexp(per_draw) - np.log(len(per_draw))


@pytest.fixture(scope="module")
def calibrated():
    curves = short_water_curves()
    study = Study(CurveSet("SYNTHETIC short water curves", tuple(curves), ()),
                  parse_priors(Path(str(priors.path())).read_text() + T0, "paper.toml + t0"), workers=1, seed=3)
    return study, run_calibration(study, OPTIONS, progress=False)


def without(study, curve):
    return study.replace(curves=dataclasses.replace(study.curves, curves=tuple(c for c in study.curves
                                                                                if c is not curve)))


def test_the_heldout_density_equals_quadrature_over_the_curves_opening_time(calibrated):
    study, full = calibrated
    all_draws = draws_from(full.idata, "posterior", 4000, 1)
    curve = study.curves.curves[1]
    train = draws_from(run_calibration(without(study, curve), OPTIONS, progress=False).idata, "posterior", 400, 2)
    elpd, k = crossval.heldout_log_density(full.posterior, crossval.full_posterior(full.posterior, all_draws), train, 1,
                                           seed=7)
    assert elpd == pytest.approx(quadrature_heldout(curve, study, train), abs=0.05)
    assert k < crossval.GOOD_K


def test_the_refit_estimate_agrees_with_brute_force_leave_one_out_where_psis_warns(calibrated):
    study, full = calibrated
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import arviz as az
        assert float(az.loo(full.idata, pointwise=True).pareto_k.max()) > 0.7  # pointwise PSIS-LOO warns
    psis = crossval.psis_by_curve(full.idata)
    assert float(psis["pareto_k"].max()) > 0.7  # and so does PSIS-LOO of whole curves
    cv = run_cross_validation(study, {"paper": full}, OPTIONS, folds=10, progress=False)
    assert cv.estimate == "leave-one-scene-out" and len(cv.refits) == 4 and cv.refits.converged.all()
    brute = {}
    for curve in study.curves:  # each curve left out by hand: a new calibration, its own seed, quadrature
        refit = run_calibration(without(study, curve).replace(seed=11), OPTIONS, progress=False)
        brute[curve.id] = quadrature_heldout(curve, study, draws_from(refit.idata, "posterior", 400, 4))
    got = cv.by_curve.set_index("curve").elpd
    for curve_id, value in brute.items():
        assert got[curve_id] == pytest.approx(value, abs=0.25), curve_id
    total = sum(brute.values())
    assert cv.elpd["paper"]["elpd_loo"] == pytest.approx(total, abs=0.5)
    assert float(psis["elpd_loo"]) > total + 4  # PSIS by curve is far too optimistic here
    assert not cv.elpd["paper"]["warning"]


def test_the_folds_run_alike_on_an_executor_of_processes(calibrated):
    study, full = calibrated
    serial = run_cross_validation(study, {"paper": full}, OPTIONS, folds=2, progress=False)
    with ProcessExecutor(2) as executor:
        pooled = run_cross_validation(study, {"paper": full}, OPTIONS, folds=2, executor=executor, progress=False)
    assert serial.estimate == "2-fold by scene" and serial.by_curve.sort_values("curve").fold.tolist() == [1, 2, 1, 2]
    assert np.array_equal(serial.by_curve.elpd.values, pooled.by_curve.elpd.values)


def test_without_folds_psis_by_curve_stays_and_warns(calibrated):
    study, full = calibrated
    cv = run_cross_validation(study, {"paper": full}, OPTIONS, folds=0, progress=False)
    assert cv.estimate == crossval.PSIS_BY_CURVE and cv.refits.empty and set(cv.by_curve.fold) == {0}
    assert cv.elpd["paper"]["warning"] and cv.summary("paper") == {"estimate": crossval.PSIS_BY_CURVE, "refits": 0,
                                                                   "refits_converged": 0}


def test_folds_hold_out_whole_scenes_spread_over_d_over_d():
    scenes = [model.Scene("mixture", D, d) for D, d in ((4.3e-3, 100e-6), (4.3e-3, 250e-6), (6.3e-3, 480e-6),
                                                          (6.3e-3, 100e-6))] + [model.Scene("water", 4.3e-3)]
    curves = [Curve(id=f"c{i}", scene=s, time=np.arange(3.0), mass=np.ones(3)) for i, s in enumerate(scenes)]
    curves.append(Curve(id="repeat", scene=scenes[0], time=np.arange(3.0), mass=np.ones(3)))
    folds = crossval.scene_folds(curves, 2)
    assert sorted(np.concatenate(folds).tolist()) == list(range(len(curves)))
    fold_of = {i: f for f, members in enumerate(folds) for i in members}
    assert fold_of[0] == fold_of[5]  # the repeat of a scene is held out with it
    ratios = [[curves[i].scene.aperture / curves[i].scene.grain for i in f if curves[i].scene.kind == "mixture"]
              for f in folds]
    assert all(max(r) / min(r) > 2 for r in ratios)  # each fold spans D/d
    assert len(crossval.scene_folds(curves, 50)) == 5  # at most one fold per scene
    with pytest.raises(ValueError, match="at least two scenes"):
        crossval.scene_folds(curves[:1] + curves[-1:], 3)
