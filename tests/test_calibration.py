"""MCMC calibration: recovery of known parameters, resume, bad input."""
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from silo_uq import model
from silo_uq.uq.sampler import Posterior, calibrate
from silo_uq.uq.sampler.chainstore import ChainMismatch, ResumableBackend
from silo_uq.uq.curves import Curve
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.priors import load_priors
from silo_uq.uq import posterior as post_io

TRUTH = {"phi": 0.62, "Cd": 0.86, "C": 0.60, "k": 1.9, "kozeny": 205.0, "beta": 6.05}
SIGMA_G = 3.0
SCENES = [model.Scene("dry", 3.1e-3, 250e-6), model.Scene("dry", 5.4e-3, 690e-6), model.Scene("dry", 6.3e-3, 100e-6),
          model.Scene("water", 4.3e-3), model.Scene("mixture", 4.3e-3, 250e-6), model.Scene("mixture", 6.3e-3, 480e-6),
          model.Scene("mixture", 3.1e-3, 100e-6)]


def synthetic_curves(truth, seed, points=25):
    rng = np.random.default_rng(seed)
    curves = []
    for i, scene in enumerate(SCENES):
        t_end = 0.9 * model.qoi(scene, truth)["t_empty"][0]
        t = np.sort(rng.uniform(0, t_end, points))
        mass = model.simulate(scene, truth, t).mass[0] + rng.normal(0, SIGMA_G * 1e-3, points)
        curves.append(Curve(id=f"c{i}", scene=scene, time=t, mass=mass))
    return curves


@pytest.fixture(scope="module")
def recovery():
    priors = load_priors()
    posterior = Posterior(Likelihood(synthetic_curves(TRUTH, seed=20181), priors), priors)
    checks = []
    result = calibrate(posterior, seed=3, max_steps=4000, min_ess=400, progress=checks.append)
    result.checks = checks
    return posterior, result


def test_the_progress_expects_the_step_of_convergence_not_the_budget(recovery):
    _, result = recovery
    checks = result.checks
    assert [c.step for c in checks] == sorted({c.step for c in checks}) and checks[-1].step == result.steps
    assert checks[-1].converged and checks[-1].expected_steps == result.steps < 4000 / 2
    assert all(c.max_steps == 4000 and not c.converged for c in checks[:-1])
    late = [c for c in checks if c.step >= result.steps / 3 and np.isfinite(c.tau)]
    assert late and all(np.isfinite(c.rhat) and np.isfinite(c.ess) for c in late)
    for c in late:  # from a third of the way on, the expected length is right within 2x (the budget: 4000)
        assert result.steps / 2 <= c.expected_steps <= 2 * result.steps, c


def test_parameters_are_recovered(recovery):
    posterior, result = recovery
    idata = post_io.inference_data(result, posterior)
    table = post_io.summary(idata).set_index("parameter")
    assert result.converged
    assert (table.r_hat <= 1.01).all() and (table.ess_bulk >= 400).all()
    for name, value in TRUTH.items():
        assert table.loc[name, "hdi_3%"] <= value <= table.loc[name, "hdi_97%"], (name, table.loc[name].to_dict())
    # The noise is learned too (truth 3 g for every kind).
    for name in ("sigma_dry", "sigma_water", "sigma_mixture"):
        assert 1.5 < table.loc[name, "mean"] < 5.0


def test_inference_data_has_the_spec_groups(recovery, tmp_path):
    posterior, result = recovery
    idata = post_io.inference_data(result, posterior)
    for group in ("posterior", "sample_stats", "observed_data", "prior"):
        assert group in idata.groups()
    idata.to_netcdf(str(tmp_path / "posterior.nc"))
    back = post_io.load(tmp_path / "posterior.nc")
    assert set(back.posterior.data_vars) == set(result.names)
    assert list(post_io.summary(back).columns) == post_io.SUMMARY_COLUMNS


def test_inference_data_thins_to_at_most_max_draws(recovery):
    """max_draws (compare's LOO): every walker's draws at the smallest
    stride that keeps at most that many, the same draws as the whole one's,
    with their own pointwise log-likelihood."""
    posterior, result = recovery
    whole = post_io.inference_data(result, posterior, prior_draws=10)
    draws, walkers = result.samples.shape[:2]
    cap = draws * walkers // 3 - 1  # one below a third: a stride of 4
    thin = post_io.inference_data(result, posterior, prior_draws=10, max_draws=cap)
    assert thin.posterior.sizes["draw"] == len(range(0, draws, 4)) and thin.posterior.sizes["chain"] == walkers
    assert thin.posterior.sizes["draw"] * walkers <= cap and thin.attrs["thin"] == 4 * result.thin
    for name in ("Cd", "kozeny"):
        np.testing.assert_array_equal(thin.posterior[name].values, whole.posterior[name].values[:, ::4])
    np.testing.assert_array_equal(thin.log_likelihood["obs"].values, whole.log_likelihood["obs"].values[:, ::4])
    untouched = post_io.inference_data(result, posterior, prior_draws=10, max_draws=draws * walkers)
    assert untouched.posterior.sizes["draw"] == draws


@pytest.mark.parametrize("seed", [1000, 1022])
def test_a_water_curves_posterior_matches_the_exact_one_on_a_grid(seed):
    """The sampler against quadrature: one water curve of 15 points (the
    paper SBC's design), C_d and sigma_water free.  The exact posterior on a
    300 × 300 grid of the unconstrained coordinates (log-Jacobian included)
    has the chain's 5, 50 and 95% quantiles of each within a fifth of a
    posterior sd (the chain's own error there is ~0.07 sd at an ESS of 1,000)."""
    priors = load_priors().subset(["Cd", "sigma_water"])
    scene = model.Scene("water", 4.3e-3)
    rng = np.random.default_rng(seed)
    draw = dict(zip(priors.names, priors.sample(rng, 1)[0]))
    t = np.sort(rng.uniform(0, 0.9 * model.qoi(scene, draw)["t_empty"][0], 15))
    mass = model.simulate(scene, draw, t).mass[0] + rng.normal(0, draw["sigma_water"] * 1e-3, 15)
    posterior = Posterior(Likelihood([Curve(id="w", scene=scene, time=t, mass=mass)], priors), priors)
    result = calibrate(posterior, seed=seed, max_steps=3000, min_ess=1000)
    assert result.converged, result.notes
    Z = priors.to_unconstrained(result.samples.reshape(-1, 2))
    sd = Z.std(axis=0)
    axes = [np.linspace(Z[:, j].mean() - 7 * sd[j], Z[:, j].mean() + 7 * sd[j], 300) for j in range(2)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    log_density = posterior(grid)
    density = np.exp(log_density - log_density.max()).reshape(300, 300)
    for j, marginal in enumerate((density.sum(axis=1), density.sum(axis=0))):
        cdf = np.cumsum(marginal) / marginal.sum()
        exact = np.interp([0.05, 0.5, 0.95], cdf, axes[j])
        np.testing.assert_array_less(np.abs(np.quantile(Z[:, j], [0.05, 0.5, 0.95]) - exact), 0.2 * sd[j])


def test_out_of_domain_scene_is_left_out_with_a_warning():
    priors = load_priors()
    curves = synthetic_curves(TRUTH, seed=1, points=5)
    bad = Curve(id="gone", scene=model.Scene("mixture", 3.1e-3, 690e-6), time=np.array([0.0, 10.0]),
                mass=np.array([1.2, 1.1]))
    with pytest.warns(UserWarning, match="curve 'gone' left out.*liquid level reaches the grain bed first"):
        likelihood = Likelihood([*curves, bad], priors)
    assert [c.id for c in likelihood.curves] == [c.id for c in curves]
    assert likelihood.excluded[0][0] == "gone"


def test_likelihood_is_minus_inf_outside_the_domain_and_matches_a_direct_sum():
    priors = load_priors()
    curves = synthetic_curves(TRUTH, seed=2, points=6)
    likelihood = Likelihood(curves, priors)
    params = {**{k: np.array([v, v]) for k, v in TRUTH.items()},
              **{f"sigma_{k}": np.array([3.0, 3.0]) for k in ("dry", "water", "mixture")}}
    params["beta"] = np.array([6.05, 15.0])  # β = 15 puts D=6.3 mm, d=480 µm outside the domain (limit 13.1)
    ll = likelihood(params)
    assert ll[1] == -np.inf
    direct = 0.0
    for c in curves:
        m = model.simulate(c.scene, TRUTH, c.time).mass[0]
        s = 3e-3
        direct += np.sum(-0.5 * ((c.mass - m) / s) ** 2 - np.log(s * np.sqrt(2 * np.pi)))
    np.testing.assert_allclose(ll[0], direct, rtol=1e-12)


def test_errors_in_variables_inflates_the_variance():
    priors = load_priors()
    scene = model.Scene("dry", 4.3e-3, 250e-6)
    t = np.linspace(0, 100, 10)
    m = model.simulate(scene, TRUTH, t).mass[0] + 0.004
    plain = Curve(id="a", scene=scene, time=t, mass=m)
    timed = Curve(id="a", scene=scene, time=t, mass=m, time_sd=np.full(10, 2.0))
    params = {**{k: np.array([v]) for k, v in TRUTH.items()}, "sigma_dry": np.array([1.0])}
    ll_plain = Likelihood([timed], priors)(params)
    ll_eiv = Likelihood([timed], priors, errors_in_variables=True)(params)
    q = model.simulate(scene, TRUTH, t).flow_rate[0]
    var = 1e-6 + (q * 2.0) ** 2
    expected = np.sum(-0.5 * 0.004**2 / var - 0.5 * np.log(2 * np.pi * var))
    np.testing.assert_allclose(ll_eiv[0], expected, rtol=1e-12)
    assert ll_plain[0] == Likelihood([plain], priors)(params)[0]


def _three_kinds_posterior(curves_per_kind=2, seed=4, errors_in_variables=False):
    """OU noise, t0, tare and φ per fill (priors/gauge.toml, β up to 20:
    beyond the domain of the mixture at D = 6.3 mm, d = 480 µm above 13.1);
    with ``errors_in_variables``, every point's time uncertain by 0.5 s."""
    from silo_uq import priors as bundled
    from silo_uq.uq.priors import priors_from_tables

    tables = load_priors(bundled.path("gauge.toml")).to_tables()
    tables["beta"] |= {"upper": 20.0}
    gauge = priors_from_tables(tables, "gauge.toml, wide beta")
    rng = np.random.default_rng(seed)
    curves = []
    for scene in [model.Scene("dry", 4.3e-3, 250e-6), model.Scene("water", 4.3e-3),
                  model.Scene("mixture", 4.3e-3, 250e-6)]:
        for i in range(curves_per_kind):
            here = model.Scene("mixture", 6.3e-3, 480e-6) if scene.kind == "mixture" and i == 0 else scene
            t = np.sort(rng.uniform(0, 60, 20 + 10 * i))
            mass = model.simulate(here, TRUTH, t - 1.0).mass[0] + rng.normal(0, 3e-3, t.size)
            time_sd = np.full(t.size, 0.5) if errors_in_variables else None
            curves.append(Curve(id=f"{here.kind}{i}", scene=here, time=t, mass=mass, time_sd=time_sd))
    return Posterior(Likelihood(curves, gauge, errors_in_variables=errors_in_variables), gauge)


def test_each_block_evaluates_its_curves_as_the_whole_likelihood_does():
    """The likelihoods of a Gibbs block's curves alone carry the whole one's
    settings (errors in variables): the block's terms equal the whole
    posterior's terms of those curves."""
    posterior = _three_kinds_posterior(curves_per_kind=1, errors_in_variables=True)
    Z = posterior.priors.to_unconstrained(posterior.priors.sample(np.random.default_rng(5), 5))
    whole = posterior.terms(Z)[1]
    blocks = [c for c, prior_only in zip(posterior.block_curves, posterior.hyper_only) if not prior_only]
    assert any(0 < len(c) < len(posterior.likelihood.curves) for c in blocks)
    for block in blocks:
        np.testing.assert_allclose(posterior.terms(Z, block)[1], whole[:, block], rtol=1e-12)




def test_curves_split_into_groups_of_equal_cost_each_kind_shared_out():
    from silo_uq.uq.sampler import split_curves

    posterior = _three_kinds_posterior(curves_per_kind=4)
    curves = posterior.likelihood.curves
    groups = split_curves(curves, 2)
    assert sorted(np.concatenate(groups).tolist()) == list(range(len(curves)))
    for kind in ("dry", "water", "mixture"):
        assert [sum(curves[i].scene.kind == kind for i in g) for g in groups] == [2, 2]
    assert len(split_curves(curves[:1], 2)) == 1  # one curve: nothing to split


def test_terms_split_by_curves_over_processes_equal_one_process_s():
    """In ``parallel(2)`` each process evaluates its own curves for every
    row: the terms agree with one process's to rounding, a row outside the
    model's domain for one curve is −inf for all, and a block's curves
    alone give that block's terms."""
    posterior = _three_kinds_posterior()
    X = posterior.priors.sample(np.random.default_rng(5), 6)
    X[2, posterior.names.index("beta")] = 15.0  # beyond the domain of one mixture curve, in one process
    Z = posterior.priors.to_unconstrained(X)
    blocks = [c for c, prior_only in zip(posterior.block_curves, posterior.hyper_only) if not prior_only]
    serial = [posterior.terms(Z)] + [posterior.terms(Z, block) for block in blocks]
    assert np.all(serial[0][1][2] == -np.inf) and np.isfinite(serial[0][1]).sum() > 0
    with posterior.parallel(2):
        assert posterior._split is not None
        split = [posterior.terms(Z)] + [posterior.terms(Z, block) for block in blocks]
        again = posterior.terms(Z)  # served by each process's memo
    for (shared, per_curve), (shared_split, per_curve_split) in zip(serial, split):
        np.testing.assert_array_equal(shared_split, shared)
        np.testing.assert_allclose(per_curve_split, per_curve, rtol=1e-12)
    np.testing.assert_array_equal(again[1], split[0][1])


def test_a_calibrating_process_runs_blas_on_one_thread_and_restores_it():
    """Within ``parallel`` (one process or several) the caller's BLAS has one thread, as each worker's has;
    afterwards it has what it had before."""
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads():
        return sorted({lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"})

    posterior = _three_kinds_posterior()
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        assert before and max(before) == 2
        for workers in (1, 2):
            with posterior.parallel(workers):
                assert blas_threads() == [1]
            assert blas_threads() == before


def test_a_forked_worker_answers_in_order_and_raises_the_workers_errors():
    from silo_uq.uq.executor import ForkedWorker

    with ForkedWorker(lambda task: 1.0 / task) as worker:
        for task in (4, 2):
            worker.send(task)
        assert [worker.receive(), worker.receive()] == [0.25, 0.5]
        worker.send(0)
        with pytest.raises(ZeroDivisionError):
            worker.receive()
        worker.send(8)  # and goes on
        assert worker.receive() == 0.125
        process = worker._process
    assert not process.is_alive()


def test_resume_gives_the_same_chain_as_an_uninterrupted_run(tmp_path):
    """Resumed before the first refit: the refit sets its schedule from the independence proposal's
    acceptance over the steps before and after the resumption, which the store carries."""
    priors = load_priors()
    curves = synthetic_curves(TRUTH, seed=4, points=10)
    posterior = Posterior(Likelihood(curves, priors), priors)
    options = dict(seed=11, check_every=50, min_ess=400, rhat_max=1.1, tau_multiple=10, adapt_at=(150, 300))
    whole = calibrate(posterior, max_steps=400, store=tmp_path / "whole.h5", **options)
    first = calibrate(posterior, max_steps=100, store=tmp_path / "part.h5", **options)
    assert first.steps == 100 and not first.converged
    resumed = calibrate(posterior, max_steps=400, store=tmp_path / "part.h5", **options)
    assert resumed.resumed_from == 100
    assert resumed.steps == whole.steps and resumed.samples.shape == whole.samples.shape
    np.testing.assert_array_equal(resumed.samples, whole.samples)
    assert whole.converged and whole.steps > 150  # it stopped on the criteria, checked after the resumption
    extras = ResumableBackend.load(tmp_path / "part.h5", _stored_fingerprint(tmp_path / "part.h5")).extras
    assert extras["adapted_at"] >= 150 and np.isfinite(extras["independence_acceptance"])
    # the chain's sampling time counts the first part too, not only the resumed one
    assert resumed.seconds > first.seconds > 0
    with pytest.raises(ChainMismatch, match="another run"):
        calibrate(posterior, max_steps=400, store=tmp_path / "part.h5", **{**options, "seed": 12})


def test_killed_run_leaves_a_complete_store(tmp_path):
    out = tmp_path / "cal"
    proc = subprocess.Popen([sys.executable, "-m", "silo_uq", "calibrate", "--max-steps", "20000", "--min-ess", "1e9",
                             "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store = out / ".staging-calibrate" / "chain.h5"  # the run's chain, until it publishes
    deadline = time.time() + 120
    while not store.exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(1.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    backend = ResumableBackend.load(store, _stored_fingerprint(store))
    assert backend.iteration > 0 and backend.iteration % 50 == 0


def _stored_fingerprint(path):
    import json

    import h5py

    with h5py.File(path, "r") as f:
        return json.loads(f.attrs["fingerprint"])


@pytest.mark.parametrize("files, words", [
    ({"data.csv": "curve,scene,aperture_mm,grain_um,time_s,mass_g\nc,dry,4.3,250,0,nan\nc,dry,4.3,250,1,900\n"},
     "not a finite number"),
    ({"priors.toml": '[phi]\ndist = "uniform"\nlower = 0.7\nupper = 0.6\nsource = "x"\n'}, "lower: 0.7 is not below"),
    ({"priors.toml": '[noise]\nmodel = "ou"\n'}, "the priors lack tcorr_dry, tcorr_water, tcorr_mixture, which the ou noise model needs"),
])
def test_bad_data_and_priors_exit_2_and_write_nothing(tmp_path, files, words):
    args = []
    for name, text in files.items():
        (tmp_path / name).write_text(text)
        args += ["--data" if name.endswith(".csv") else "--priors", str(tmp_path / name)]
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "calibrate", *args, "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_resuming_a_finished_run_adds_nothing(tmp_path):
    priors = load_priors()
    posterior = Posterior(Likelihood(synthetic_curves(TRUTH, seed=4, points=10), priors), priors)
    options = dict(seed=11, check_every=50, min_ess=50, rhat_max=1.1, tau_multiple=10, max_steps=2000,
                   store=tmp_path / "c.h5")
    first = calibrate(posterior, **options)
    again = calibrate(posterior, **options)
    assert first.converged and again.converged and again.steps == first.steps == again.resumed_from
    assert again.seconds > 0.5 * first.seconds  # the finished chain keeps its sampling time (to its last save)
    np.testing.assert_array_equal(again.samples, first.samples)


def test_sbc_keeps_each_replication_and_resumes_from_it(tmp_path):
    """A long SBC saves each replication as its result arrives; a rerun takes
    the saved results and computes only the others."""
    from benchmarks import sbc

    calls = []

    def replication(r):
        calls.append(r)
        return ["a"], {"a": [r, 2 * r]}, 1.5, True, []

    store = sbc.ReplicationStore(tmp_path / "reps", {"sampler": 1})
    assert store.load(3) is None
    store.save(3, replication(3))
    assert store.load(3) == (["a"], {"a": [3, 6]}, 1.5, True, []) and calls == [3]
    store.save(4, replication(4)[:4] + ([[50, 4.0, 1.2, 30.0], [100, float("nan"), float("nan"), float("nan")]],))
    checks = store.load(4)[4]
    assert checks == [[50, 4.0, 1.2, 30.0], [100, None, None, None]] and sbc._refits(checks) == 1
    assert sorted(p.name for p in store.folder.iterdir()) == ["replication_0003.json", "replication_0004.json",
                                                              "stamp.json"]
    assert sbc.ReplicationStore(tmp_path / "reps", {"sampler": 1}).load(3) is not None
    with pytest.raises(ValueError, match="another sampler"):  # a folder of another sampler is never resumed
        sbc.ReplicationStore(tmp_path / "reps", {"sampler": 2})
    (tmp_path / "reps" / "stamp.json").unlink()
    with pytest.raises(ValueError, match="is missing"):  # nor one without a stamp
        sbc.ReplicationStore(tmp_path / "reps", {"sampler": 1})


def test_the_sbc_stamp_names_the_sampler_and_the_design(monkeypatch):
    from benchmarks import sbc
    from silo_uq.uq.sampler import schedule

    stamp = sbc.sampler_stamp(full=True)
    assert stamp["design"]["points"] == sbc.FULL_POINTS and stamp != sbc.sampler_stamp(full=False)
    monkeypatch.setattr(schedule, "PINNED_RATIO", schedule.PINNED_RATIO + 1)
    assert sbc.sampler_stamp(full=True)["moves"] != stamp["moves"]

def test_the_workers_of_a_killed_run_end_with_it(tmp_path):
    """A run killed outright (SIGKILL, as a cluster's scheduler does) takes
    its pool's workers with it: none is left running."""
    import os

    script = tmp_path / "run.py"
    script.write_text("import os, time\nfrom silo_uq.uq.executor import open_executor\n"
                      "def pid_after_a_nap():\n    time.sleep(0.3)\n    return os.getpid()\n"
                      "with open_executor(2) as pool:\n"
                      "    pids = sorted({f.result() for f in [pool.submit(pid_after_a_nap) for _ in range(4)]})\n"
                      "    print(' '.join(map(str, pids)), flush=True)\n"
                      "    time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    workers = [int(pid) for pid in proc.stdout.readline().split()]
    assert workers and proc.pid not in workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()

    def running(pid):
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return False
        return state not in ("Z", "X")  # a zombie has ended, it waits only to be reaped

    deadline = time.time() + 10
    while any(running(pid) for pid in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(running(pid) for pid in workers), workers


def test_an_sbc_run_computes_only_the_replications_it_has_not_stored(tmp_path, monkeypatch):
    from benchmarks import sbc

    calls = []

    def fake(r):
        calls.append(r)
        return ["a"], {"a": [int(r * 37 % sbc.RANK_DRAWS)]}, 0.1, True, [[50, 4.0, 1.005, 500.0]]

    monkeypatch.setattr(sbc, "replication", fake)
    store = sbc.ReplicationStore(tmp_path / "sbc_replications", sbc.sampler_stamp(full=False))
    store.save(2, fake(2))
    store.save(3, fake(3))
    calls.clear()
    partial = sbc.run(tmp_path, replications=5, workers=1, progress=lambda *a, **k: None, stored=True)
    assert calls == [] and partial["replications"] == 2 and partial["of"] == 5
    assert partial["stored"].startswith("replications 2-3") and partial["computed_in_this_run"] == 0
    summary = sbc.run(tmp_path, replications=5, workers=1, progress=lambda *a, **k: None)
    assert calls == [0, 1, 4] and summary["replications"] == 5 and summary["converged"] == 5
    assert summary["computed_in_this_run"] == 3
    assert "of" not in summary and summary["unconverged_replications"] == []
    assert len(list((tmp_path / "sbc_replications").glob("replication_*.json"))) == 5


def test_the_sbc_tests_a_family_one_curve_at_a_time():
    """Ranks of one replication's curves that move together (here all equal, each replication's drawn
    uniformly) fail the pooled chi-square, which takes them as independent, and pass the test one curve at a
    time; a curve whose ranks pile at the bottom fails that test too."""
    from benchmarks import sbc

    rng = np.random.default_rng(3)
    shared = rng.integers(0, sbc.RANK_DRAWS + 1, 200)
    together = [(["a"], {"a": [int(r)] * 5}) for r in shared]
    assert sbc._pooled_p_value(together, "a") < 1e-3
    assert sbc._by_member_p_value(together, "a") == pytest.approx(min(1.0, 5 * sbc.uniformity(shared)[0]))
    assert sbc._by_member_p_value(together, "a") > 0.01
    piled = [(["a"], {"a": [int(r), int(r) % 7, int(r), int(r), int(r)]}) for r in rng.integers(0, 100, 200)]
    assert sbc._by_member_p_value(piled, "a") < 1e-3


def test_sbc_reports_converged_and_unconverged_replications_apart(tmp_path, monkeypatch):
    """Ranks uniform in the converged replications and piled at the top in
    the unconverged ones: the pooled p-value mixes them, the split ones
    tell them apart."""
    import pandas as pd

    from benchmarks import sbc

    def fake(r):
        converged = r % 2 == 0
        ranks = np.arange(r, r + 50) * 37 % (sbc.RANK_DRAWS + 1) if converged else np.full(50, sbc.RANK_DRAWS)
        return ["a"], {"a": [int(v) for v in ranks]}, 0.1, converged, []

    monkeypatch.setattr(sbc, "replication", fake)
    summary = sbc.run(tmp_path, replications=6, workers=1, progress=lambda *a, **k: None)
    assert summary["converged"] == 3
    assert summary["p_values_converged"]["a"] > 0.5 > 1e-6 > summary["p_values_unconverged"]["a"]
    table = pd.read_csv(tmp_path / "sbc_uniformity.csv")
    assert table.p_value_converged.iloc[0] == pytest.approx(summary["p_values_converged"]["a"], abs=1e-3)


def test_a_proposal_far_out_in_any_coordinate_has_density_zero_without_a_warning():
    """Every coordinate pushed far out (as a Student-t or DE proposal may push it) gives a finite log-density
    or −inf, never NaN or +inf, and no RuntimeWarning (σ², a spread's z², a sum of log-Jacobians overflowing)."""
    import warnings
    from importlib.resources import files

    from silo_uq import priors as bundled
    from silo_uq.uq.curves import parse_curves
    from silo_uq.uq.priors import load_priors

    gauge = load_priors(bundled.path("gauge.toml"))
    curves = parse_curves((files("silo_uq.data") / "lablike_paper.csv").read_text(), "lablike")
    chosen = [c for c in curves if c.scene.kind == "water"][:1] + [c for c in curves if c.scene.kind == "mixture"][:2]
    posterior = Posterior(Likelihood(chosen, gauge), gauge)
    start = posterior.priors.to_unconstrained(posterior.priors.sample(np.random.default_rng(4), 1))
    rows = []
    for j in range(start.shape[1]):
        for value in (400.0, -400.0, 1e300):
            row = start[0].copy()
            row[j] = value
            rows.append(row)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        density = posterior(np.array(rows))
    assert not np.any(np.isnan(density)) and not np.any(density == np.inf)


def test_the_simulation_memo_serves_a_move_of_the_noise_alone(monkeypatch):
    """A Likelihood with a SimulationMemo gives the same numbers as one
    without; a batch that changes only the noise simulates nothing, one with
    a new opening time simulates its row again; the memo forgets the least
    recently used beyond its size."""
    from importlib.resources import files

    from silo_uq import priors as bundled
    from silo_uq.uq import likelihood as likelihood_module
    from silo_uq.uq.curves import parse_curves
    from silo_uq.uq.likelihood import SimulationMemo
    from silo_uq.uq.priors import load_priors

    gauge = load_priors(bundled.path("gauge.toml"))
    text = (files("silo_uq.data") / "lablike_paper.csv").read_text()
    curves = parse_curves(text, "lablike")
    chosen = [c for c in curves if c.scene.kind == "water"][:2] + [c for c in curves if c.scene.kind == "mixture"][:2]
    posterior = Posterior(Likelihood(chosen, gauge), gauge)
    Z = posterior.priors.to_unconstrained(posterior.priors.sample(np.random.default_rng(3), 6))
    plain = Likelihood(chosen, gauge)
    params = posterior.priors.as_params(posterior.physical(Z))
    calls = []
    original = likelihood_module.simulate_curves
    monkeypatch.setattr(likelihood_module, "simulate_curves", lambda *a, **k: calls.append(a[1]) or original(*a, **k))
    first = posterior.likelihood.per_curve(params)
    np.testing.assert_array_equal(first, plain.per_curve(params))
    noise_moved = params | {"sigma_mixture": 2 * params["sigma_mixture"], "tcorr_water": params["tcorr_water"] / 3}
    calls.clear()
    np.testing.assert_array_equal(posterior.likelihood.per_curve(noise_moved), plain.per_curve(noise_moved))
    assert len(calls) == 1  # `plain` only
    opened = noise_moved | {f"t0[{chosen[0].id}]": np.where(np.arange(6) == 2, 0.5, noise_moved[f"t0[{chosen[0].id}]"])}
    calls.clear()
    # (a row simulated alone may round differently from one in a batch)
    np.testing.assert_allclose(posterior.likelihood.per_curve(opened), plain.per_curve(opened), rtol=1e-13)
    assert calls[0][f"t0[{chosen[0].id}]"].size == 1  # only the row whose opening moved
    memo = SimulationMemo(size=2)
    for key in (b"a", b"b", b"a", b"c"):
        if memo.lookup("curve", [key])[0] < 0:
            memo.store("curve", [key], np.array([[ord(key)]], dtype=float), None, np.array([True]))
    slots = memo.lookup("curve", [b"b", b"a", b"c"])
    assert slots[0] == -1 and memo.rows("curve", slots[1:])[0].ravel().tolist() == [ord("a"), ord("c")]
    assert memo.lookup("curve", [b"a"], with_flow=True)[0] == -1  # stored without the flow rate


def test_r_hat_compares_four_groups_of_walkers():
    """walker_groups pools each group's walkers step by step (the early
    draws first, the remainder walkers left out); on chains that sample the
    target exactly (52 walkers of 400 AR(1) draws, ρ = 0.9, stationary from
    the start: τ = 19, ESS ~1,100) walker-by-walker R-hat exceeds 1.02 from
    its own noise while the groups' is below 1.01; a group of walkers off by
    0.7 standard deviation is still caught; summary.csv's r_hat is the
    groups' one."""
    import arviz as az

    from silo_uq.uq.sampler.convergence import diagnostics, walker_groups
    from silo_uq.uq.posterior import summary

    walkers, draws = np.meshgrid(np.arange(9), np.arange(3), indexing="ij")
    grouped = walker_groups(10 * walkers + draws)  # 9 walkers: 4 groups of 2, walker 8 left out
    assert grouped.shape == (4, 6) and grouped[0].tolist() == [0, 10, 1, 11, 2, 12]
    assert grouped[3].tolist() == [60, 70, 61, 71, 62, 72]
    rng, rho = np.random.default_rng(1), 0.9
    Z = np.empty((400, 52, 2))  # (draws, walkers, k)
    Z[0] = rng.standard_normal((52, 2))
    for t in range(1, 400):
        Z[t] = rho * Z[t - 1] + np.sqrt(1 - rho**2) * rng.standard_normal((52, 2))
    chains = np.moveaxis(Z, 1, 0)
    assert min(float(az.rhat(chains[:, :, j])) for j in range(2)) > 1.02
    rhat, ess = diagnostics(Z)
    assert rhat < 1.01 and ess > 600
    shifted = Z.copy()
    shifted[:, :13, 0] += 0.7
    assert diagnostics(shifted)[0] > 1.02
    idata = az.from_dict(posterior={"a": chains[:, :, 0], "b": np.moveaxis(shifted, 1, 0)[:, :, 0]})
    table = summary(idata).set_index("parameter")
    np.testing.assert_allclose(table.r_hat, [float(az.rhat(walker_groups(chains[:, :, 0]))),
                                             float(az.rhat(walker_groups(np.moveaxis(shifted, 1, 0)[:, :, 0])))])


def test_walkers_started_from_a_chains_draws_are_distinct_and_the_snooker_step_stays_finite():
    """Draws of a chain repeat a row wherever a walker stayed put.  Started from such draws (a refit of
    cross-validation), every walker starts at its own point: two at one point would make emcee's DE-snooker
    step divide by their zero distance and propose NaN."""
    from silo_uq.uq.sampler import run

    priors = load_priors()
    posterior = Posterior(Likelihood(synthetic_curves(TRUTH, seed=4, points=10), priors), priors)
    rng = np.random.default_rng(3)
    draws = posterior.priors.to_unconstrained(posterior.priors.sample(rng, 40))
    repeated = np.repeat(draws[np.isfinite(posterior(draws))], 6, axis=0)  # each row six times, as a chain's
    walkers = run._given_walkers(posterior, repeated, 24, np.random.default_rng(0))
    assert walkers.shape == (24, len(posterior.names)) and len(np.unique(walkers, axis=0)) == 24
    import emcee

    result = calibrate(posterior, seed=1, max_steps=100, min_ess=10 ** 6, initial=repeated,
                       moves=[(emcee.moves.DESnookerMove(), 1.0)])
    assert result.steps == 100 and np.all(np.isfinite(result.samples))


def test_the_shared_schedule_weighs_the_independence_proposal_by_its_acceptance():
    """Without per-curve coordinates: the independence proposal takes the lower end of its share until its
    acceptance is known, the upper end once it is accepted half the time; DE and DE-snooker share the rest
    4:1, and the weights sum to one."""
    import emcee

    from silo_uq.uq.sampler import default_moves
    from silo_uq.uq.sampler.moves import IndependenceMove
    from silo_uq.uq.sampler.schedule import DEFAULT_WEIGHTS

    priors = load_priors()
    posterior = Posterior(Likelihood(synthetic_curves(TRUTH, seed=4, points=10), priors), priors)
    k = len(posterior.names)
    low, high = DEFAULT_WEIGHTS["shared"]["independence"]
    for acceptance, share in ((None, low), (0.6, high)):
        extras = {"laplace_mean": np.zeros(k), "laplace_cov": np.eye(k)}
        if acceptance is not None:
            extras["independence_acceptance"] = acceptance
        weights = {type(move): w for move, w in default_moves(extras, posterior)}
        assert weights[IndependenceMove] == pytest.approx(share)
        assert weights[emcee.moves.DEMove] == pytest.approx(4 * weights[emcee.moves.DESnookerMove])
        assert sum(weights.values()) == pytest.approx(1.0)
