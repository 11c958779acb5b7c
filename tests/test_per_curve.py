"""Per-curve parameters (SPEC §8.2): each curve's opening time t0 and a
packing fraction per fill around (phi_mu, phi_sd), their priors, their
likelihood against independent references, the block-structured Laplace
approximation against the dense one, and their names in posterior.nc."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from silo_uq import model
from silo_uq import priors
from silo_uq.data import make_lablike
from silo_uq.uq.sampler import Posterior
from silo_uq.uq.curves import Curve, parse_curves
from silo_uq.uq.sampler.laplace import laplace_covariance
from silo_uq.uq.likelihood import Likelihood, simulate_curves
from silo_uq.uq.priors import PriorsError, load_priors, parse_priors, priors_from_tables

TRUTH = {"phi": 0.62, "Cd": 0.86, "C": 0.60, "k": 1.9, "kozeny": 205.0, "beta": 6.05}
PAPER = Path(str(priors.path())).read_text()
T0 = '''
[t0]
per = "curve"
dist = "uniform"
lower = -2.0
upper = 10.0
source = "SPEC 8.2"
'''
PHI_PER_FILL = '''
[phi_mu]
dist = "truncnorm"
mean = 0.635
sd = 0.018
lower = 0.55
upper = 0.70
source = "paper Fig. 6"
[phi_sd]
dist = "halfnormal"
scale = 0.03
source = "weakly informative"
'''
PHI_TABLE = '''
[phi]
per = "curve"
dist = "truncnorm"
mean = "phi_mu"
sd = "phi_sd"
lower = 0.55
upper = 0.70
source = "paper Fig. 6"
'''


def gauge_priors():
    return load_priors(priors.path("gauge.toml"))


def fixed_population_priors():
    """gauge.toml with the population of fills fixed at the paper's: two fills cannot inform its spread."""
    tables = gauge_priors().to_tables()
    tables |= {name: {"dist": "fixed", "value": value, "source": "paper Fig. 6"}
               for name, value in (("phi_mu", 0.635), ("phi_sd", 0.018))}
    return priors_from_tables(tables, "gauge.toml, population of fills fixed")


def three_curves(rng, t0=(1.5, 3.0, 0.5), phi=(0.61, 0.64, 0.0)):
    """A dry, a mixture and a water curve that open at t0 (data time), the
    grains of each fill at its own φ, by the model at other parameters."""
    scenes = [model.Scene("dry", 5.4e-3, 250e-6), model.Scene("mixture", 5.4e-3, 480e-6), model.Scene("water", 5.4e-3)]
    curves = []
    for i, (scene, opening, fill) in enumerate(zip(scenes, t0, phi)):
        p = TRUTH | ({"phi": fill} if fill else {})
        t_end = model.qoi(scene, p)["t_empty"][0]
        t = np.sort(rng.uniform(0, opening + 0.9 * t_end, 40))
        mass = model.simulate(scene, p, t - opening).mass[0] + rng.normal(0, 3e-3, t.size)
        curves.append(Curve(id=f"{scene.kind}{i}", scene=scene, time=t, mass=mass))
    return curves


def test_priors_t0_and_phi_per_fill_parse_and_refuse_clearly():
    p = gauge_priors()
    assert set(p.per_curve) == {"t0", "tare", "phi"} and p.per_curve["phi"].hyper == {"mean": "phi_mu", "sd": "phi_sd"}
    assert "phi" not in p.free and {"phi_mu", "phi_sd"} <= set(p.free)
    tables = p.to_tables()
    assert tables["phi"]["mean"] == "phi_mu" and tables["t0"]["per"] == "curve"
    base = "[Cd]" + PAPER.split("[Cd]", 1)[1]
    with pytest.raises(PriorsError, match=r"\[t0\] per: t0 has one value per curve"):
        parse_priors(base + T0.replace('per = "curve"\n', ""))
    with pytest.raises(PriorsError, match=r"\[phi\] mean: names 'phi_mu', which has no table \[phi_mu\]"):
        parse_priors(base + PHI_TABLE)
    with pytest.raises(PriorsError, match=r"\[phi\] sd: 'phi_spread' is not a hyperparameter"):
        parse_priors(base + PHI_PER_FILL + PHI_TABLE.replace('"phi_sd"', '"phi_spread"'))
    with pytest.raises(PriorsError, match=r"\[phi\] per: must be \"curve\""):
        parse_priors(base + PHI_PER_FILL + PHI_TABLE.replace('per = "curve"', 'per = "fill"'))
    with pytest.raises(PriorsError, match=r"\[t0\] dist: t0 takes dist = 'uniform' or 'normal' or 'truncnorm'"):
        parse_priors(base + T0.replace('"uniform"', '"lognormal"'))
    fixed = parse_priors(base + PHI_TABLE + '[phi_mu]\ndist = "fixed"\nvalue = 0.63\nsource = "x"\n'
                         '[phi_sd]\ndist = "fixed"\nvalue = 0.02\nsource = "x"\n')
    assert fixed.per_curve["phi"].hyper == {} and fixed.per_curve["phi"].args["mean"] == 0.63


def test_hierarchical_density_and_draws_match_scipy_row_by_row():
    p = gauge_priors().sampled_per_curve(["a", "b"]).subset(["phi_mu", "phi_sd", "phi[a]", "phi[b]"])
    X = p.sample(np.random.default_rng(4), 3000)
    j = {n: i for i, n in enumerate(p.names)}
    for row in X[:20]:
        a, b = (0.55 - row[j["phi_mu"]]) / row[j["phi_sd"]], (0.70 - row[j["phi_mu"]]) / row[j["phi_sd"]]
        dist = stats.truncnorm(a, b, loc=row[j["phi_mu"]], scale=row[j["phi_sd"]])
        expected = (stats.truncnorm(*(np.array([0.55, 0.70]) - 0.635) / 0.018, loc=0.635, scale=0.018)
                    .logpdf(row[j["phi_mu"]]) + stats.halfnorm(scale=0.03).logpdf(row[j["phi_sd"]])
                    + dist.logpdf(row[j["phi[a]"]]) + dist.logpdf(row[j["phi[b]"]]))
        assert p.logpdf(row[None])[0] == pytest.approx(expected, rel=1e-10)
    # draws of phi[a] given the hyperparameters are the truncated normal: PIT uniform
    u = [stats.truncnorm((0.55 - m) / s, (0.70 - m) / s, loc=m, scale=s).cdf(x)
         for m, s, x in X[:, [j["phi_mu"], j["phi_sd"], j["phi[a]"]]]]
    assert stats.kstest(u, "uniform").pvalue > 1e-3


def test_model_runs_at_one_time_row_per_parameter_set():
    scene = model.Scene("mixture", 4.3e-3, 250e-6)
    p = {k: np.array([v, 1.02 * v]) for k, v in TRUTH.items()}
    t = np.array([[-1.0, 0.0, 3.0, 9.0], [0.5, 2.0, 4.0, 30.0]])
    both = model.simulate(scene, p, t)
    for i in range(2):  # to rounding: a vectorized transcendental may round a row by its place in the batch
        one = model.simulate(scene, {k: v[i] for k, v in p.items()}, t[i])
        np.testing.assert_allclose(both.mass[i], one.mass[0], rtol=1e-14, atol=0)
    assert both.flow_rate[0, 0] == 0.0 and both.mass[0, 0] == model.initial_mass(scene, TRUTH)[0]
    with pytest.raises(ValueError, match=r"one row per parameter set \(2, m\)"):
        model.simulate(scene, p, np.zeros((3, 4)))


def test_t0_and_phi_per_curve_equal_the_shifted_curves_without_them():
    """The likelihood with t0[c] and phi[c] is the likelihood, without them,
    of each curve shifted by its t0 at its own φ (each curve alone)."""
    rng = np.random.default_rng(7)
    curves = three_curves(rng)
    pri = gauge_priors()
    like = Likelihood(curves, pri)
    assert like.parameters[-5:] == ("t0[dry0]", "t0[mixture1]", "t0[water2]", "phi[dry0]", "phi[mixture1]")
    assert "phi" not in like.parameters
    n = 3
    base = {k: np.full(n, v) for k, v in TRUTH.items() if k != "phi"}
    base |= {f"sigma_{k}": np.array([2.0, 3.0, 4.0]) for k in model.KINDS}
    base |= {f"tcorr_{k}": np.array([0.5, 1.0, 3.0]) for k in model.KINDS}
    t0 = {c.id: rng.uniform(0, 3, n) for c in curves}
    phi = {"dry0": rng.uniform(0.6, 0.65, n), "mixture1": rng.uniform(0.6, 0.65, n)}
    params = base | {f"t0[{k}]": v for k, v in t0.items()} | {f"phi[{k}]": v for k, v in phi.items()}
    per_curve = like.per_curve(params)
    np.testing.assert_allclose(per_curve.sum(axis=1), like(params), rtol=1e-12)
    tables = pri.to_tables()
    for name in ("t0", "phi_mu", "phi_sd"):
        del tables[name]
    tables["phi"] = load_priors().to_tables()["phi"]
    plain = priors_from_tables(tables, "gauge without t0, one phi")
    assert "t0" not in plain.per_curve and "phi" in plain.free
    for j, c in enumerate(curves):
        for i in range(n):
            shifted = dataclasses.replace(c, time=c.time - t0[c.id][i])
            one = {k: v[i:i + 1] for k, v in base.items()} | {"phi": phi.get(c.id, np.array([0.63]))[i:i + 1]}
            assert Likelihood([shifted], plain)(one)[0] == pytest.approx(per_curve[i, j], rel=1e-11)
    # the same shift and φ reach the propagation's simulation of each curve
    sims = simulate_curves(curves, params)
    direct = model.simulate(curves[0].scene, {**base, "phi": phi["dry0"]}, curves[0].time - t0["dry0"][:, None])
    np.testing.assert_array_equal(sims[0].mass, direct.mass)


class _WalledGaussian:
    """A Gaussian log-density of mode (0.9, 0) whose domain ends at z₀ = 1 (−inf beyond), shaped as a
    :class:`~silo_uq.uq.sampler.Posterior` with shared coordinates only."""

    names = ("a", "b")
    shared_columns, curve_columns, column_curve = np.array([0, 1]), np.array([], dtype=int), np.array([], dtype=int)
    has_curve_coordinates = False

    def terms(self, rows):
        rows = np.atleast_2d(rows)
        value = -0.5 * ((rows[:, 0] - 0.9) ** 2 + rows[:, 1] ** 2)
        return np.where(rows[:, 0] < 1.0, value, -np.inf), np.zeros((rows.shape[0], 0))

    def __call__(self, rows):
        return self.terms(rows)[0]


def test_the_map_search_steps_back_from_the_edge_of_the_domain():
    """A mode near the domain's edge is found although the search's first trial lies beyond it (where the
    log-posterior is −inf: an infinite objective there would end L-BFGS-B's search at its start)."""
    from silo_uq.uq.sampler.laplace import find_map

    z = find_map(_WalledGaussian(), np.array([0.5, 0.3]))
    np.testing.assert_allclose(z, [0.9, 0.0], atol=1e-4)


def test_block_laplace_equals_the_dense_hessian():
    """The Hessian from steps along whole families (all t0 at once) equals
    the one from a step per coordinate pair, on a posterior with t0 and φ
    per curve (the cross-curve entries are exactly zero)."""
    rng = np.random.default_rng(3)
    curves = three_curves(rng)
    post = Posterior(Likelihood(curves, gauge_priors()), gauge_priors())
    k = len(post.names)
    z = post.priors.to_unconstrained(post.priors.ppf(np.full((1, k), 0.5)))[0]
    from silo_uq.uq.sampler.laplace import find_map

    z = find_map(post, z, maxiter=300)
    h = np.full(k, 1e-3)
    block = laplace_covariance(post, z, h)
    E = np.eye(k) * h
    rows = [z + E[i] * a + E[j] * b for i in range(k) for j in range(k) for a, b in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
    f = post(np.array(rows)).reshape(k, k, 4)
    H = (f[..., 0] - f[..., 1] - f[..., 2] + f[..., 3]) / (4 * h[:, None] * h[None, :])
    dense = np.linalg.inv(-H)
    np.testing.assert_allclose(np.linalg.inv(block), np.linalg.inv(dense), rtol=2e-3, atol=1e-2 * np.abs(H).max())


def test_lablike_fills_spread_phi_as_the_paper_reports():
    from importlib.resources import files

    text = (files("silo_uq.data") / "lablike_paper.csv").read_text()
    truths = make_lablike.truths(text)
    curves = parse_curves(text, "lablike")
    phis = [truths[c.id]["phi"] for c in curves if c.scene.kind != "water"]
    assert 0.01 < np.std(phis) < 0.03  # the fill-to-fill spread the hierarchical prior is for


@pytest.mark.slow  # one curve per kind leaves the OU σ-tcorr ridge of each: τ ~ 55 steps, minutes to converge
def test_calibration_recovers_t0_phi_and_noise_of_lablike_curves():
    """Three lab-like curves (flat start, tare, OU gauge noise on a 5 Hz grid,
    rounding, subsampling: not the model's observation process), calibrated
    with the full observation model: every curve's t0 and φ and the physics
    they inform lie in their 95% intervals, the chain converges, and the
    summary and posterior.nc name the per-curve rows t0[<curve id>]."""
    from importlib.resources import files

    from silo_uq.uq import posterior as post_io
    from silo_uq.uq.sampler import calibrate

    text = (files("silo_uq.data") / "lablike_paper.csv").read_text()
    truths = make_lablike.truths(text)
    chosen = ("water-D6.3", "dry-D6.3-d250", "mixture-D5.4-d690")
    curves = [c for c in parse_curves(text, "lablike") if c.id in chosen]
    pri = fixed_population_priors()
    post = Posterior(Likelihood(curves, pri), pri)
    assert len(post.names) == 11 + 3 + 2  # shared (3 kinds: physics, σ, tcorr), t0 ×3, φ ×2
    result = calibrate(post, seed=3, max_steps=8000, min_ess=400, workers=2)
    assert result.converged, result.notes
    flat = result.samples.reshape(-1, len(result.names))
    for j, name in enumerate(result.names):
        base, _, rest = name.partition("[")
        truth = truths[rest[:-1]].get(base) if rest else make_lablike.TRUTH.get(name)
        if truth is not None and base != "tare":
            lo, hi = np.quantile(flat[:, j], [0.025, 0.975])
            assert lo <= truth <= hi, (name, truth, lo, hi)
    sigma = {n: np.median(flat[:, j]) for j, n in enumerate(result.names) if n.startswith("sigma_")}
    assert all(0.7 <= s / make_lablike.OU_SIGMA_G <= 1.3 for s in sigma.values()), sigma
    idata = post_io.inference_data(result, post)
    rows = set(post_io.summary(idata).parameter)
    assert {f"t0[{c}]" for c in chosen} <= rows and {f"tare[{c}]" for c in chosen} <= rows
    assert {"phi[dry-D6.3-d250]", "phi[mixture-D5.4-d690]"} <= rows and "phi[water-D6.3]" not in rows


def test_moves_are_exact_on_a_gaussian_target():
    """On a Gaussian target the block independence proposal (conditional on
    the held shared coordinates, dragging the per-curve ones along their
    regression) is the target's own conditional in (s, o − B·s): with no
    inflation and (nearly) Gaussian tails every proposal is accepted; and a
    Gibbs sweep returns log-probabilities equal to the posterior's."""
    import emcee

    from silo_uq.uq.sampler.moves import Drag, IndependenceMove

    rng = np.random.default_rng(0)
    A = rng.standard_normal((5, 5))
    cov, mean = A @ A.T + 0.5 * np.eye(5), rng.standard_normal(5)
    inv = np.linalg.inv(cov)

    def log_prob(X):
        d = X - mean
        return -0.5 * np.einsum("ij,jk,ik->i", d, inv, d)

    shared, own = np.array([0, 1, 2]), np.array([3, 4])
    block = np.array([0, 1])
    move = IndependenceMove(mean, cov, df=1e8, block=block, given=[2],
                            drag=Drag(shared, own, cov).restricted(block))
    sampler = emcee.EnsembleSampler(20, 5, log_prob, vectorize=True, moves=[move])
    sampler.random_state = np.random.RandomState(1).get_state()
    sampler.run_mcmc(rng.multivariate_normal(mean, cov, 20), 50, progress=False)
    assert sampler.acceptance_fraction.mean() > 0.999
    # without the drag the same proposal is no longer the conditional: rejections
    plain = IndependenceMove(mean, cov, df=1e8, block=block, given=[2])
    sampler = emcee.EnsembleSampler(20, 5, log_prob, vectorize=True, moves=[plain])
    sampler.random_state = np.random.RandomState(1).get_state()
    sampler.run_mcmc(rng.multivariate_normal(mean, cov, 20), 50, progress=False)
    assert sampler.acceptance_fraction.mean() < 0.9


def test_a_draw_from_the_prior_is_exact():
    """PriorDraw alone (an independence proposal from the priors of n_c,
    lognormal, and Δφ, uniform on [0, 0.09]) samples prior × likelihood:
    with a Gaussian likelihood of log n_c (log 40, sd 0.5) and of Δφ (0.03,
    0.01), log n_c's posterior is the Gaussian product (mean 3.55, sd 0.447)
    and Δφ's N(0.03, 0.01) (truncated 3 sd away); a proposal whose factor
    left out the Jacobian would sample n_c's prior shifted by σ²."""
    import emcee

    from silo_uq.uq.sampler.moves import PriorDraw

    tables = load_priors().to_tables()
    prior = priors_from_tables({n: tables[n] for n in ("jet_grains", "dilation")}, "test")

    def log_prob(Z):
        X, log_jacobian = prior.from_unconstrained(Z)
        like = -0.5 * ((np.log(X[:, 0]) - np.log(40.0)) / 0.5) ** 2 - 0.5 * ((X[:, 1] - 0.03) / 0.01) ** 2
        return prior.logpdf(X) + log_jacobian + like

    rng = np.random.default_rng(2)
    sampler = emcee.EnsembleSampler(32, 2, log_prob, vectorize=True, moves=[PriorDraw(prior, [0, 1])])
    sampler.random_state = np.random.RandomState(3).get_state()
    sampler.run_mcmc(prior.to_unconstrained(prior.sample(rng, 32)), 3000, progress=False)
    X = prior.from_unconstrained(sampler.get_chain(discard=200).reshape(-1, 2))[0]
    log_n = np.log(X[:, 0])
    precision = 1 / 1.0**2 + 1 / 0.5**2
    np.testing.assert_allclose([log_n.mean(), log_n.std()],
                               [(np.log(20.0) + 4 * np.log(40.0)) / precision, precision**-0.5], atol=0.02)
    np.testing.assert_allclose([X[:, 1].mean(), X[:, 1].std()], [0.03, 0.01], atol=4e-4)


def test_a_variants_parameter_that_can_stop_acting_is_drawn_from_its_prior():
    """The jet's n_c (viscous_jet's PRIOR_DRAWN) gets a PriorDraw block in
    the Gibbs sweep, over the mixture curves it acts on; the paper's
    physics has none."""
    from silo_uq.uq.sampler import default_moves as _moves
    from silo_uq.uq.sampler.laplace import map_and_laplace
    from silo_uq.uq.sampler.moves import GibbsSweep, PriorDraw

    rng = np.random.default_rng(5)
    curves = three_curves(rng)
    paper = Posterior(Likelihood(curves, gauge_priors()), gauge_priors())
    assert paper.prior_drawn == []
    jet = [dataclasses.replace(c, scene=c.scene.with_variant("viscous_jet")) if c.scene.kind == "mixture" else c
           for c in curves]
    post = Posterior(Likelihood(jet, gauge_priors()), gauge_priors())
    assert [(post.names[j], [jet[i].id for i in touched]) for j, touched in post.prior_drawn] == \
        [("jet_grains", [c.id for c in jet if c.scene.kind == "mixture"])]
    z, cov = map_and_laplace(post)
    sweep = next(m for m, _ in _moves({"laplace_mean": z, "laplace_cov": cov}, post) if isinstance(m, GibbsSweep))
    drawn = [(move, curves) for move, curves, _ in sweep.blocks if isinstance(move, PriorDraw)]
    assert [[post.names[j] for j in move.columns] for move, _ in drawn] == [["jet_grains"]]


def test_a_gibbs_sweep_keeps_each_walkers_log_probability_exact(monkeypatch):
    """Each walker's log-probability after a sweep equals the posterior's,
    also through the hyperparameter block, whose moves evaluate the priors
    only (the likelihood terms carried over)."""
    from silo_uq.uq.sampler import default_moves as _moves, initial_walkers
    from silo_uq.uq.sampler.laplace import map_and_laplace
    from silo_uq.uq.sampler.moves import GibbsSweep

    rng = np.random.default_rng(5)
    curves = three_curves(rng)
    post = Posterior(Likelihood(curves, gauge_priors()), gauge_priors())
    z, cov = map_and_laplace(post)
    sweep = next(m for m, _ in _moves({"laplace_mean": z, "laplace_cov": cov}, post) if isinstance(m, GibbsSweep))
    from emcee.state import State

    hyper = [(move, curves) for move, curves, prior_only in sweep.blocks if prior_only]
    assert [[post.names[j] for j in move.block] for move, _ in hyper] == [["phi_mu", "phi_sd"]]
    # with three curves each physics block moves again jointly with its curves' own coordinates
    own = set(post.names[j] for j in post.curve_columns)
    joint = [sorted(post.names[j] for j in move.block) for move, _, _ in sweep.blocks
             if own & {post.names[j] for j in move.block}]
    assert joint and all(any(n in own for n in b) and any(n not in own for n in b) for b in joint), joint
    assert {"kozeny", "t0[mixture1]", "phi[mixture1]"} <= set(sum(joint, []))
    from silo_uq.uq.sampler import schedule

    monkeypatch.setattr(schedule, "JOINT_MAX_COORDINATES", 3)  # more than that many: no joint move
    fewer = next(m for m, _ in _moves({"laplace_mean": z, "laplace_cov": cov}, post) if isinstance(m, GibbsSweep))
    assert len(fewer.blocks) == len(sweep.blocks) - len(joint)
    coords = initial_walkers(post, 12, rng, "map", z, cov)
    state = State(coords, log_prob=post(coords))
    model_stub = type("Model", (), {"random": np.random.RandomState(0)})
    for _ in range(3):
        state, moved = sweep.propose(model_stub, state)
        np.testing.assert_allclose(state.log_prob, post(state.coords), rtol=1e-12, atol=1e-8)
    assert moved.any()


def test_a_new_fill_draws_phi_from_the_population_and_widens_the_qoi():
    """Propagation to a new fill: φ ~ truncnorm(phi_mu, phi_sd) per draw, so
    the QoI intervals of a scene include the fill-to-fill spread; the fill's
    own φ gives the narrower per-curve interval (qoi_fills.csv)."""
    from silo_uq.uq.propagation import fill_table, with_new_fill

    rng = np.random.default_rng(2)
    n = 4000
    draws = {k: np.full(n, v) for k, v in TRUTH.items() if k != "phi"}
    draws |= {"phi_mu": np.full(n, 0.63), "phi_sd": np.full(n, 0.02), "phi[m]": rng.normal(0.62, 0.001, n)}
    new = with_new_fill(draws, gauge_priors(), seed=1)
    a, b = (0.55 - 0.63) / 0.02, (0.70 - 0.63) / 0.02
    assert stats.kstest(new["phi"], stats.truncnorm(a, b, loc=0.63, scale=0.02).cdf).pvalue > 1e-3
    assert with_new_fill(draws, load_priors(), seed=1) is draws  # one φ for all curves: nothing to add
    curve = Curve(id="m", scene=model.Scene("mixture", 5.4e-3, 250e-6), time=np.array([0.0, 1.0]),
                  mass=np.array([1.0, 0.9]))
    table = fill_table([curve], new)
    surge = table[table.qoi == "t_surge"].iloc[0]
    assert surge["own_q2.5"] < surge["own_q97.5"]
    assert surge.widening > 5  # a 0.02 population spread against a 0.001 per-fill one
    assert surge["new_q2.5"] < surge["own_q2.5"] and surge["new_q97.5"] > surge["own_q97.5"]


def test_per_curve_mixture_of_walk_and_independence_keeps_the_target():
    """Each curve's coordinates move by the independence proposal or, at
    random, by a random walk: on independent Gaussian curves (the proposal's
    centre deliberately off by half an sd) the draws keep every curve's mean
    and variance."""
    from types import SimpleNamespace

    from silo_uq.uq.sampler.moves import PerCurveMove

    mu, sd = np.array([1.0, -2.0, 0.5]), np.array([0.5, 2.0, 0.1])

    def terms(Z):
        return np.zeros(Z.shape[0]), -0.5 * ((Z - mu) / sd) ** 2

    posterior = SimpleNamespace(terms=terms, likelihood=SimpleNamespace(curves=[0, 1, 2]))
    move = PerCurveMove(posterior, [0, 1, 2], [0, 1, 2], np.diag(1.2 * sd), center=lambda Z: mu + 0.5 * sd,
                        walk=np.diag(2.38 * sd), walk_share=0.5)
    rng = np.random.RandomState(4)
    Z = mu + sd * rng.standard_normal((40, 3))
    current = terms(Z)[1]
    draws = []
    for _ in range(1500):
        Z, current, _ = move.sweep(Z, current, rng)
        draws.append(Z.copy())
    draws = np.concatenate(draws[300:])
    assert np.all(np.abs(draws.mean(axis=0) - mu) < 0.05 * sd), (draws.mean(axis=0) - mu) / sd
    np.testing.assert_allclose(draws.std(axis=0) / sd, 1.0, atol=0.05)


def test_an_indefinite_hessian_gives_a_repaired_proposal_scale():
    """At a kink the negative Hessian may have a negative eigenvalue: without
    repair there is no Laplace approximation; with it, the inverse of the
    curvature magnitudes, positive definite, equal to the plain inverse
    where that exists."""
    from silo_uq.uq.sampler.laplace import positive_inverse

    rng = np.random.default_rng(3)
    Q = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    A = (Q * np.array([-2.0, 1.0, 3.0, 5.0])) @ Q.T
    assert positive_inverse(A) is None
    repaired = positive_inverse(A, repair=True)
    np.testing.assert_allclose(repaired, (Q / np.array([2.0, 1.0, 3.0, 5.0])) @ Q.T, atol=1e-12)
    B = (Q * np.array([2.0, 1.0, 3.0, 5.0])) @ Q.T
    np.testing.assert_allclose(positive_inverse(B), np.linalg.inv(B), atol=1e-12)


def test_a_far_off_gaussian_approximation_is_refitted_from_the_chain(monkeypatch):
    """Where the Laplace approximation is far off (an optimizer stopped at a
    kink: lab-like seed 1), the refits at ADAPT_AT_PER_CURVE take the
    proposals from the chain: started from an approximation shifted by 2 sd
    and 4× too narrow, the kept chain begins after a refit and its
    posterior matches a run from the right approximation (two water curves
    opening at their own t0: C_d, σ, tcorr and the t0s)."""
    from silo_uq.uq.sampler import run as calibration

    rng = np.random.default_rng(5)
    curves = []
    for i, (aperture, opening) in enumerate(((5.4e-3, 1.5), (4.3e-3, 0.5))):
        scene = model.Scene("water", aperture)
        t = np.sort(rng.uniform(0, opening + 0.9 * model.qoi(scene, TRUTH)["t_empty"][0], 60))
        mass = model.simulate(scene, TRUTH, t - opening).mass[0] + rng.normal(0, 3e-3, t.size)
        curves.append(Curve(id=f"w{i}", scene=scene, time=t, mass=mass))
    post = Posterior(Likelihood(curves, gauge_priors()), gauge_priors())
    right = calibration.calibrate(post, seed=1, max_steps=3000, min_ess=400)
    z, cov = calibration.map_and_laplace(post)
    sd = np.sqrt(np.diag(cov))
    monkeypatch.setattr(calibration, "map_and_laplace", lambda p: (z + 2 * sd, cov / 16))
    off = calibration.calibrate(post, seed=1, max_steps=3000, min_ess=400)
    assert right.converged and off.converged, (right.notes, off.notes)
    assert off.burn >= calibration.ADAPT_AT_PER_CURVE[0]  # the kept chain begins after a refit (the second
    # is skipped where the chain expects to converge before it would gain from it)
    a, b = (r.samples.reshape(-1, len(post.names)) for r in (right, off))
    scale = a.std(axis=0)
    shift = np.abs(np.median(a, axis=0) - np.median(b, axis=0)) / scale
    assert np.all(shift < 0.3), dict(zip(post.names, shift.round(2)))
    np.testing.assert_allclose(b.std(axis=0) / scale, 1.0, atol=0.2)


def test_block_differential_evolution_with_a_drag_and_the_dragged_walk_keep_a_gaussian_target():
    """BlockDEMove (DE of two coordinates, the other two carried along their
    regression) and DraggedWalk (a walk of the other two, the first two
    carried) are symmetric shifts of unit Jacobian: together they keep a
    correlated Gaussian's mean and covariance, with any gain of the drag
    (here the regression's and twice it); a walk that drifts does not."""
    import emcee

    from silo_uq.uq.sampler.moves import BlockDEMove, Drag, DraggedWalk

    rng = np.random.default_rng(3)
    A = rng.standard_normal((4, 4))
    cov, mean = A @ A.T + 0.3 * np.eye(4), rng.standard_normal(4)
    inv, sd = np.linalg.inv(cov), np.sqrt(np.diag(cov))

    def log_prob(X):
        d = X - mean
        return -0.5 * np.einsum("ij,jk,ik->i", d, inv, d)

    def sample(moves, steps=4000):
        sampler = emcee.EnsembleSampler(32, 4, log_prob, vectorize=True, moves=moves)
        sampler.random_state = np.random.RandomState(2).get_state()
        sampler.run_mcmc(rng.multivariate_normal(mean, cov, 32), steps, progress=False)
        return sampler.get_chain(discard=steps // 4, flat=True)

    drag = Drag([0, 1], [2, 3], cov)
    doubled = Drag([0, 1], [2, 3], cov)
    doubled.gain = 2 * doubled.gain
    for block_drag in (drag, doubled):
        draws = sample([(BlockDEMove([0, 1], drag=block_drag), 0.5), (DraggedWalk([2, 3], cov), 0.5)])
        assert np.all(np.abs(draws.mean(axis=0) - mean) < 0.1 * sd), (draws.mean(axis=0) - mean) / sd
        np.testing.assert_allclose(np.cov(draws, rowvar=False) / np.outer(sd, sd), cov / np.outer(sd, sd),
                                   atol=0.1)

    class Drifting(DraggedWalk):  # every proposal shifted by +0.3 sd: not symmetric, not corrected
        def _propose(self, coords, random):
            proposal, factors = super()._propose(coords, random)
            return proposal + 0.3 * sd, factors

    draws = sample([(BlockDEMove([0, 1], drag=drag), 0.5), (Drifting([2, 3], cov), 0.5)])
    assert np.max(np.abs(draws.mean(axis=0) - mean) / sd) > 0.2


def test_the_timing_drag_is_reversible_with_its_jacobian():
    """The drag of the opening times along the physics is a valid Metropolis
    proposal: from θ to θ' and back returns every t0; the reverse factor is
    minus the forward one; the factor is log|∂z'/∂z| of the unconstrained
    t0 (central differences); and the curve's surge (or end) stays where it
    was in data time."""
    from silo_uq import model
    from silo_uq.uq.likelihood import curve_params
    from silo_uq.uq.sampler.moves import TimingDrag

    rng = np.random.default_rng(8)
    curves = three_curves(rng)
    post = Posterior(Likelihood(curves, gauge_priors()), gauge_priors())
    timing = TimingDrag(post, range(len(curves)))
    assert len(timing.columns) == 3
    Z = post.priors.to_unconstrained(post.priors.ppf(np.full((4, len(post.names)), 0.5)))
    Z[:, timing.columns] += rng.normal(0, 0.3, (4, 3))
    trial = Z.copy()
    physics = [post.names.index(n) for n in ("C", "kozeny", "Cd")]
    trial[:, physics] += rng.normal(0, 0.05, (4, 3))
    forward, factor = timing(Z, trial)
    returning = forward.copy()  # the reverse move: the physics back, the opening times as they are
    returning[:, physics] = Z[:, physics]
    back, reverse = timing(forward, returning)
    np.testing.assert_allclose(back[:, timing.columns], Z[:, timing.columns], atol=1e-10)
    np.testing.assert_allclose(reverse, -factor, atol=1e-10)
    h = 1e-6
    for k, column in enumerate(timing.columns):
        up, down = Z.copy(), Z.copy()
        up[:, column] += h
        down[:, column] -= h
        trial_up, trial_down = trial.copy(), trial.copy()
        trial_up[:, column], trial_down[:, column] = up[:, column], down[:, column]
        slope = (timing(up, trial_up)[0][:, column] - timing(down, trial_down)[0][:, column]) / (2 * h)
        one = TimingDrag(post, [k])
        np.testing.assert_allclose(one(Z, trial)[1], np.log(slope), atol=1e-6)

    def pinned(Zs):  # each curve's surge (mixture) or end, in data time
        params = post.priors.as_params(post.priors.from_unconstrained(Zs)[0])
        return [params[f"t0[{c.id}]"] + model.qoi(c.scene, curve_params(c, params))[
            "t_surge" if c.scene.kind == "mixture" else "t_empty"] for c in curves]

    np.testing.assert_allclose(pinned(forward), pinned(Z), rtol=1e-12)


def test_opening_time_weights_are_the_slope_of_t0_on_the_pinned_time_among_draws():
    """A curve whose t0 follows −f(θ) in the draws (the data pin its surge)
    gets weight 1, one whose t0 ignores f weight 0, one that follows half
    of it 0.5."""
    from silo_uq.uq.sampler.moves import TimingDrag, timing_weights

    rng = np.random.default_rng(3)
    curves = three_curves(rng)
    post = Posterior(Likelihood(curves, gauge_priors()), gauge_priors())
    timing = TimingDrag(post, range(len(curves)))
    center = post.priors.to_unconstrained(post.priors.ppf(np.full((1, len(post.names)), 0.5)))
    Z = np.repeat(center, 600, axis=0)
    physics = [post.names.index(n) for n in ("C", "kozeny", "Cd")]
    Z[:, physics] += rng.normal(0, 0.05, (600, 3))
    f = timing.pinned_times(Z)
    X = post.priors.from_unconstrained(Z)[0]
    for k, follows in enumerate((1.0, 0.0, 0.5)):
        X[:, timing.columns[k]] = 4.0 - follows * (f[:, k] - f[:, k].mean()) + rng.normal(0, 0.01, 600)
    weights = timing_weights(post, post.priors.to_unconstrained(X))
    np.testing.assert_allclose([weights[c] for c in timing.columns], [1.0, 0.0, 0.5], atol=0.02)


def test_refits_go_on_and_take_the_opening_time_weights_from_the_chain(tmp_path):
    """With per-curve coordinates a chain that expects to need far more steps than it has run since its last
    refit is refitted again after step 250 (at 500); the store after a refit holds the weights among evenly
    spaced draws of the chain's second half since the refit before, which the next schedule uses, and no count
    of independence steps (the sweeps have none at the top of the schedule); and a store of another refit
    schedule is not resumed."""
    from silo_uq.uq.sampler import run as calibration
    from silo_uq.uq.sampler.chainstore import ChainMismatch, ResumableBackend
    from silo_uq.uq.sampler.schedule import TIMING_DRAWS, opening_time_weights
    from silo_uq.uq.sampler.moves import timing_weights

    rng = np.random.default_rng(8)
    post = Posterior(Likelihood(three_curves(rng), gauge_priors()), gauge_priors())
    before, third = calibration.ADAPT_AT_PER_CURVE[1:3]
    result = calibration.calibrate(post, seed=2, max_steps=third, min_ess=10 ** 6, store=tmp_path / "c.h5")
    stored = ResumableBackend.load(tmp_path / "c.h5", calibration.chain_stamp(post, result.samples.shape[1], 2, "map"))
    assert int(stored.extras["adapted_at"]) == third
    assert not {"independence_tally", "independence_acceptance"} & set(stored.extras)  # a count of shared-only chains
    chain = stored.get_chain()[(before + third) // 2:third]  # unconstrained, as the sampler moves it
    flat = chain.reshape(-1, chain.shape[-1])
    pick = np.linspace(0, flat.shape[0] - 1, min(TIMING_DRAWS, flat.shape[0])).round().astype(int)
    expected = timing_weights(post, flat[pick])
    assert opening_time_weights(stored.extras, post) == expected
    assert len(expected) == 3 and all(np.isfinite(list(expected.values())))
    with pytest.raises(ChainMismatch):
        calibration.calibrate(post, seed=2, max_steps=third + 100, min_ess=10 ** 6, store=tmp_path / "c.h5",
                              adapt_at=(100, 250))


def test_a_skipped_refit_does_not_end_the_refits(monkeypatch, tmp_path):
    """Each refit step decides afresh: a chain that expected to converge soon at one refit step (so no refit
    there) and then drifts far from it is refitted at the next one."""
    from silo_uq.uq.sampler import run as calibration

    def outlook(step, segment_start, *args):  # near until step 150, then far from converging
        return step + 1 if step < 150 else step + 10 ** 6

    monkeypatch.setattr(calibration, "_expected_steps", outlook)
    rng = np.random.default_rng(8)
    post = Posterior(Likelihood(three_curves(rng), gauge_priors()), gauge_priors())
    adapted = {}
    original = calibration.ResumableBackend.save

    def record(backend, path, stamp):  # the step of the last refit, at each save
        adapted[backend.iteration] = int(backend.extras.get("adapted_at", 0))
        return original(backend, path, stamp)

    monkeypatch.setattr(calibration.ResumableBackend, "save", record)
    result = calibration.calibrate(post, seed=2, max_steps=250, min_ess=10 ** 6, adapt_at=(100, 150, 250),
                                   store=tmp_path / "c.h5")
    assert not result.converged
    assert adapted[150] == 100  # near at 150: no refit there
    assert adapted[250] == 250  # far at 250: refitted although 150 was skipped


class _Fixed:
    """A random source that gives set values: the move's width and step draws."""

    def __init__(self, width, step):
        self.width, self.step = np.asarray(width), np.asarray(step)

    def uniform(self, low, high, size):
        return np.log(self.width)

    def standard_normal(self, size):
        return self.step


def test_the_population_scale_move_is_reversible_with_its_jacobian_and_keeps_the_prior():
    """s → s·e^ε with every φ → μ + e^ε(φ − μ), and C dragged along the
    φ's: the step −ε returns every coordinate; the log factor is
    log|det ∂z'/∂z| of the moved unconstrained coordinates (central
    differences); a member pushed out of [0.55, 0.70] is refused; and a
    chain of this move and a random walk keeps the prior (the spread's
    quantiles as halfnormal(0.03)'s)."""
    import emcee

    from silo_uq.uq.sampler.moves import Drag, PopulationScaleMove

    tables = gauge_priors().to_tables()
    ids = list("abcd")
    prior = priors_from_tables({n: tables[n] for n in ("phi", "phi_mu", "phi_sd", "C")}, "test").sampled_per_curve(ids)
    names = prior.names
    spread, mean, physics = names.index("phi_sd"), names.index("phi_mu"), names.index("C")
    members = [names.index(f"phi[{c}]") for c in ids]
    A = np.random.default_rng(1).standard_normal((len(names), len(names)))
    drag = Drag(members, [physics], A @ A.T + np.eye(len(names)))
    move = PopulationScaleMove(prior, spread, mean, members, drag=drag)
    rng = np.random.default_rng(3)
    Z = prior.to_unconstrained(prior.sample(rng, 5))
    width, step = np.full(5, 0.3), np.array([0.1, -0.2, -0.05, 0.15, -0.1])
    forward, factor = move.get_proposal(Z, _Fixed(width, step))
    assert np.all(np.isfinite(factor))
    back, reverse = move.get_proposal(forward, _Fixed(width, -step))
    np.testing.assert_allclose(back, Z, atol=1e-9)
    np.testing.assert_allclose(reverse, -factor, atol=1e-9)
    assert np.all(forward[:, physics] != Z[:, physics])  # C follows the members
    moved, h = [spread] + members + [physics], 1e-6
    for row in range(5):
        jac = np.empty((len(moved), len(moved)))
        for a, column in enumerate(moved):
            up, down = Z[[row]].copy(), Z[[row]].copy()
            up[0, column] += h
            down[0, column] -= h
            one = _Fixed(width[[row]], step[[row]])
            jac[:, a] = (move.get_proposal(up, one)[0][0, moved] - move.get_proposal(down, one)[0][0, moved]) / (2 * h)
        np.testing.assert_allclose(factor[row], np.log(abs(np.linalg.det(jac))), atol=1e-6)
    far, refused = move.get_proposal(Z, _Fixed(width, np.full(5, 4.0)))  # e^(1.2) the spread: some φ leave
    out = ~np.isfinite(refused)
    assert out.any() and np.array_equal(far[out], Z[out])

    def log_prob(Zs):
        X, log_jacobian = prior.from_unconstrained(Zs)
        with np.errstate(invalid="ignore"):
            out = prior.logpdf(X) + log_jacobian
        return np.where(np.isfinite(out), out, -np.inf)

    sampler = emcee.EnsembleSampler(32, len(names), log_prob, vectorize=True,
                                    moves=[(move, 0.5), (emcee.moves.GaussianMove(0.05), 0.5)])
    sampler.random_state = np.random.RandomState(4).get_state()  # emcee's own stream, not numpy's global one
    sampler.run_mcmc(prior.to_unconstrained(prior.sample(rng, 32)), 4000, progress=False)
    sd = prior.from_unconstrained(sampler.get_chain(discard=1000, thin=10).reshape(-1, len(names)))[0][:, spread]
    np.testing.assert_allclose(np.quantile(sd, [0.25, 0.5, 0.75]), stats.halfnorm(scale=0.03).ppf([0.25, 0.5, 0.75]),
                               rtol=0.08)


def test_population_moves_join_the_sweeps_where_the_fills_are_loosely_pinned_and_keep_it_exact():
    """population_share: every sweep where a fill's φ is pinned more loosely
    than half the spread, none where it is pinned well; and a sweep
    with the population moves returns the posterior's log-probabilities."""
    from emcee.state import State

    from silo_uq.uq.sampler.schedule import POPULATION_SHARE_PINNED, default_moves as _moves, population_share
    from silo_uq.uq.sampler import initial_walkers
    from silo_uq.uq.sampler.laplace import map_and_laplace
    from silo_uq.uq.sampler.moves import GibbsSweep, PopulationScaleMove

    rng = np.random.default_rng(5)
    post = Posterior(Likelihood(three_curves(rng), gauge_priors()), gauge_priors())
    (spread, _, members), = post.populations
    assert [post.names[j] for j in members] == ["phi[dry0]", "phi[mixture1]"]
    X = post.priors.ppf(np.full((1, len(post.names)), 0.5))
    X[0, spread] = 0.02
    mean = post.priors.to_unconstrained(X)[0]
    slope = np.exp(post.priors.from_unconstrained_columns(mean[None])[1][0, members])  # dφ/dz
    for sd, share in ((0.002, POPULATION_SHARE_PINNED), (0.03, 1.0)):
        variances = np.ones(len(post.names))
        variances[members] = (sd / slope) ** 2
        assert population_share(post, mean, np.diag(variances)) == share

    z, cov = map_and_laplace(post)
    sweep = next(m for m, _ in _moves({"laplace_mean": z, "laplace_cov": cov}, post) if isinstance(m, GibbsSweep))
    assert any(isinstance(move, PopulationScaleMove) for move, _, _ in sweep.occasional)
    sweep.occasional_share = 1.0
    coords = initial_walkers(post, 12, rng, "map", z, cov)
    state = State(coords, log_prob=post(coords))
    model_stub = type("Model", (), {"random": np.random.RandomState(1)})
    for _ in range(3):
        state, moved = sweep.propose(model_stub, state)
        np.testing.assert_allclose(state.log_prob, post(state.coords), rtol=1e-12, atol=1e-8)
    assert moved.any()


def test_a_spread_proposed_far_out_has_a_finite_density_and_an_infinite_term_refuses_the_row(monkeypatch):
    """The fills' φ given a spread of 3e18 (a proposal far out in log spread) have the uniform density on their
    bounds, not the +inf of a normalizer lost to rounding, which a Gibbs sweep would accept and never leave;
    and any own term of +inf makes the row's density zero."""
    from importlib.resources import files

    gauge = load_priors(priors.path("gauge.toml"))
    curves = parse_curves((files("silo_uq.data") / "lablike_paper.csv").read_text(), "lablike")
    chosen = [c for c in curves if c.scene.kind == "mixture"][:3]
    posterior = Posterior(Likelihood(chosen, gauge), gauge)
    Z = posterior.priors.to_unconstrained(posterior.priors.sample(np.random.default_rng(5), 4))
    spread = posterior.names.index("phi_sd")
    X = posterior.physical(Z)
    X[:, spread] = 3e18
    far = posterior.priors.to_unconstrained(X)
    shared, own = posterior.prior_terms(far)
    assert np.all(np.isfinite(own)) and np.all(own < 10)
    assert np.all(shared < -1e30)  # the spread's half-normal prior
    logpdf = posterior.priors.logpdf_columns
    monkeypatch.setattr(posterior.priors, "logpdf_columns",
                        lambda X: np.where(np.arange(X.shape[1]) == posterior.curve_columns[0], np.inf, logpdf(X)))
    _, own = posterior.prior_terms(Z)
    assert np.all(own[:, posterior.column_curve[0]] == -np.inf) and np.all(np.isfinite(own[:, 1:]))
