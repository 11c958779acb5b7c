"""Model-free surge measurements (uq/surge.py, ``silo-uq surge``; SPEC §8.4)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from silo_uq import model
from silo_uq import priors as bundled_priors
from silo_uq.cli import main
from silo_uq.uq import surge
from silo_uq.uq.curves import Curve
from silo_uq.uq.priors import load_priors, parse_priors

GAUGE = load_priors(bundled_priors.path("gauge.toml"))
SCENE = model.Scene("mixture", 6.3e-3, 100e-6)


def _two_regime(seed=0, sigma=1.0, tcorr=1.0, t_open=2.0, t_surge=60.0, q_before=12.0, ratio=3.0, points=90):
    """A mixture-like curve [g]: flat, a constant flow rate, a jump up by ``ratio``, a linearly
    falling flow rate until empty, flat; OU noise; irregular times.  Returns (curve, truth)."""
    rng = np.random.default_rng(seed)
    m0, q_after = 1000.0, ratio * q_before
    m_surge = m0 - q_before * t_surge
    tau = 2 * m_surge / q_after  # the flow falls linearly from q_after to 0 in tau
    t_empty = t_surge + tau
    t = np.sort(rng.uniform(0, t_open + t_empty + 8, points))
    s = np.clip(t - t_open, 0, None)
    late = np.clip(s - t_surge, 0, tau)
    mass = np.where(s <= t_surge, m0 - q_before * s, m_surge - q_after * late + 0.5 * q_after * late**2 / tau)
    e = np.empty(points)
    e[0] = rng.normal(0, sigma)
    for i in range(1, points):
        rho = np.exp(-(t[i] - t[i - 1]) / tcorr)
        e[i] = rho * e[i - 1] + sigma * np.sqrt(1 - rho**2) * rng.standard_normal()
    window_after = min(surge.WINDOW, tau / 2)
    late_w = window_after
    drop_after = q_after * late_w - 0.5 * q_after * late_w**2 / tau
    truth = {"t_open": t_open, "t_surge": t_surge, "q_before": q_before, "q_after": drop_after / window_after,
             "flow_ratio_window": drop_after / window_after / q_before, "flow_ratio": q_after / q_before,
             "t_empty": t_empty}
    return Curve(id=f"two-regime-{seed}", scene=SCENE, time=t, mass=1e-3 * (mass + e + 2.0)), truth


def test_the_marginal_likelihood_matches_a_dense_gls_reference():
    """log p(θ | data) differences between changepoints equal those of a dense
    computation: the OU covariance exp(−|Δt|/tcorr), generalized least squares,
    Harville's restricted likelihood −½ log det Σ − ½ log det(XᵀΣ⁻¹X) +
    ½ log det(XᵀX) − ((n − p)/2) log(rᵀΣ⁻¹r) (β flat, p(σ) ∝ 1/σ), times the
    probability of a discharge that jumps up under the coefficients' Student t
    over its probability under their flat prior."""
    curve, truth = _two_regime(seed=3)
    target = surge.SegmentedCurve(curve, GAUGE)
    assert target.names == ("t_open", "t_break", "t_end", "drain_exponent", "log_tcorr")
    rows = np.array([[2.1, 62.0, 78.0, 1.0, np.log(0.8)], [1.5, 58.0, 80.0, 0.6, np.log(2.5)],
                     [3.0, 66.0, 76.0, 2.2, 0.0]])

    def dense(row):
        cp = target.changepoints(row)
        t_open, tcorr = row[0], np.exp(row[4])
        X = target.design(cp)[0]
        cov = np.exp(-np.abs(curve.time[:, None] - curve.time[None, :]) / tcorr)
        y = 1e3 * curve.mass
        beta = np.linalg.solve(X.T @ np.linalg.solve(cov, X), X.T @ np.linalg.solve(cov, y))
        r = y - X @ beta
        dof = y.size - X.shape[1]
        assert target.dof == dof
        fit = (-0.5 * np.linalg.slogdet(cov)[1] - 0.5 * np.linalg.slogdet(X.T @ np.linalg.solve(cov, X))[1]
               + 0.5 * np.linalg.slogdet(X.T @ X)[1] - 0.5 * dof * np.log(r @ np.linalg.solve(cov, r)))
        prior = GAUGE.per_curve["t0"].logpdf(t_open) + GAUGE.free["tcorr_mixture"].logpdf(tcorr) + np.log(tcorr)
        # a discharge that jumps up: P(slope after < slope before < 0) under the coefficients' Student t, by
        # quadrature over its scale of scipy's bivariate normal, over the same probability under the flat prior
        from scipy import integrate, stats

        inverse = np.linalg.inv(X.T @ np.linalg.solve(cov, X))
        s2 = (r @ np.linalg.solve(cov, r)) / dof
        before, after = (w[0] for w in target.slopes(cp))
        W = np.array([after - before, before])
        S = s2 * W @ inverse @ W.T
        sd = np.sqrt(np.diag(S))
        h, rho = -(W @ beta) / sd, S[0, 1] / (sd[0] * sd[1])
        normal = stats.multivariate_normal(np.zeros(2), [[1, rho], [rho, 1]])
        student = integrate.quad(lambda u: normal.cdf(h * u) * stats.chi.pdf(u * np.sqrt(dof), dof) * np.sqrt(dof),
                                 0, np.inf, epsabs=1e-13, limit=200)[0]
        flat = W @ np.linalg.inv(X.T @ X) @ W.T
        prior_orthant = 0.25 + np.arcsin(flat[0, 1] / np.sqrt(flat[0, 0] * flat[1, 1])) / (2 * np.pi)
        return fit + prior + np.log(student) - np.log(prior_orthant)

    got = target(rows)
    want = np.array([dense(r) for r in rows])
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got - got[0], want - want[0], atol=1e-7)


def test_out_of_order_or_empty_pieces_have_zero_posterior():
    curve, _ = _two_regime(seed=1)
    target = surge.SegmentedCurve(curve, GAUGE)
    rows = np.array([[5.0, 3.0, 100.0, 1.0, 0.0],     # break before the opening
                     [2.0, 60.0, 59.0, 1.0, 0.0],     # end before the break
                     [2.0, 2.5, 100.0, 1.0, 0.0],     # no point between opening and break
                     [2.0, 60.0, 100.0, 5.0, 0.0],    # drain exponent outside its prior
                     [2.0, 60.0, 100.0, 1.0, 800.0]])  # tcorr overflows
    assert np.all(target(rows) == -np.inf)


def test_the_break_jump_keeps_a_two_mode_posterior_of_the_break_and_crosses_it():
    """Alone, the jump of the break (uniform between each walker's opening
    and end) samples a two-mode density of the break exactly: from walkers
    all in one mode, the chain holds each mode in its share (0.3 / 0.7)."""
    import emcee

    names = ("t_open", "t_break", "t_end")

    def log_density(theta):
        t_open, t_break, t_end = theta.T
        modes = 0.3 * np.exp(-0.5 * ((t_break - 30) / 2) ** 2) + 0.7 * np.exp(-0.5 * ((t_break - 70) / 2) ** 2)
        inside = (t_open < t_break) & (t_break < t_end)
        with np.errstate(divide="ignore"):
            return np.where(inside, np.log(modes), -np.inf)

    walkers = 32
    start = np.column_stack([np.zeros(walkers), 30 + np.random.default_rng(0).normal(0, 1, walkers),
                             np.full(walkers, 100.0)])
    sampler = emcee.EnsembleSampler(walkers, 3, log_density, vectorize=True, moves=[surge.BreakJump(names)])
    sampler.random_state = np.random.RandomState(3).get_state()
    sampler.run_mcmc(start, 3000, progress=False, skip_initial_state_check=True)  # only the break differs
    chain = sampler.get_chain(discard=200)
    assert np.all(chain[..., 0] == 0.0) and np.all(chain[..., 2] == 100.0)  # only the break moves
    upper = np.mean(chain[..., 1] > 50)
    assert abs(upper - 0.7) < 0.03, upper


@pytest.mark.parametrize("seed", [0, 1])
def test_a_curve_of_another_process_is_measured_within_its_intervals(seed):
    """Recovery on a curve the measurement's model does not contain exactly
    (a flow rate that falls linearly after the jump, OU noise, a tare).
    Each truth inside its central 99.8% interval: an honest measurement
    misses one of these 10 about 2% of the time (its 95% intervals two
    times in five: benchmarks/surge_coverage.py measures those), a biased
    one by more than ~3 sd fails."""
    curve, truth = _two_regime(seed=seed, ratio=2.5 + seed)
    result = surge.measure(curve, GAUGE, seed=seed)
    for name in surge.QOIS:
        lo, hi = np.quantile(result.draws[name], [0.001, 0.999])
        assert lo <= truth[name] <= hi, (name, lo, truth[name], hi)
    lo, hi = np.quantile(result.draws["t_surge"], [0.025, 0.975])
    assert hi - lo < 5.0
    lo, hi = np.quantile(result.draws["flow_ratio_window"], [0.025, 0.975])
    assert hi - lo < 0.5 * truth["flow_ratio_window"]  # sharp: within ±25% (benchmarks/surge_coverage.py: widths)
    assert np.all(result.draws["flow_ratio"] > 1) and np.all(result.draws["q_before"] > 0)  # a discharge, jumping up


def test_the_orthant_probabilities_match_scipy_and_the_student_t_limit():
    """The bivariate normal orthant (Owen's T) against scipy's; the Student t's against scipy's one-dimensional t
    where the other event is certain, down to probabilities of 1e-10, and against scipy's bivariate t."""
    from scipy import special, stats

    for h, k, rho in [(0.3, -0.5, 0.4), (1.5, 2.0, -0.7), (-1.0, -2.0, 0.9), (0.0, 0.0, 0.3), (0.0, 1.0, 0.5),
                      (2.0, -1.0, -0.95)]:
        want = stats.multivariate_normal([0, 0], [[1, rho], [rho, 1]]).cdf([h, k])
        assert surge.normal_orthant(h, k, rho) == pytest.approx(want, abs=1e-13)
    for dof in (5, 40, 300, 3000):
        h = np.array([1.0, -1.0, -4.0, -6.0])
        want = special.stdtr(dof, h)
        np.testing.assert_allclose(surge.student_orthant(h, 40.0, 0.2, dof), want, rtol=2e-4 if dof == 5 else 1e-6)
    want = stats.multivariate_t([0, 0], [[1, 0.4], [0.4, 1]], df=7).cdf([0.3, -0.5], maxpts=10**7, random_state=1)
    assert surge.student_orthant(0.3, -0.5, 0.4, 7) == pytest.approx(want, abs=2e-5)  # scipy's is quasi-Monte Carlo


def test_without_a_t0_prior_the_opening_is_the_data_origin():
    curve, _ = _two_regime(seed=2, t_open=0.0)
    priors = load_priors(None)  # the paper's: iid noise, data time = time since the opening
    target = surge.SegmentedCurve(curve, priors)
    assert target.names == ("t_break", "t_end", "drain_exponent")
    result = surge.measure(curve, priors, seed=0)
    assert np.all(result.draws["t_open"] == 0.0)


def _write(path, curves, header="# SYNTHETIC: test curves\n"):
    rows = [{"curve": c.id, "scene": c.scene.kind, "aperture_mm": f"{c.scene.aperture * 1e3:g}",
             "grain_um": "" if c.scene.grain is None else f"{c.scene.grain * 1e6:g}", "time_s": round(t, 3),
             "mass_g": round(1e3 * m, 2)} for c in curves for t, m in zip(c.time, c.mass)]
    path.write_text(header + pd.DataFrame(rows).to_csv(index=False))
    return path


def test_the_command_writes_measured_csv_and_marks_a_curve_it_cannot_measure(tmp_path):
    good, _ = _two_regime(seed=0)
    short = Curve(id="short", scene=SCENE, time=good.time[:5], mass=good.mass[:5])
    data = _write(tmp_path / "data.csv", [good, short])
    out = tmp_path / "out"
    assert main(["surge", "--data", str(data), "--priors", str(bundled_priors.path("gauge.toml")), "--workers", "1",
                 "--out", str(out)]) == 0
    table = pd.read_csv(out / "measured.csv")
    assert list(table.columns[:10]) == ["curve", "kind", "aperture_mm", "grain_um", "qoi", "mean", "sd", "q2.5",
                                        "q50", "q97.5"]
    assert set(table[table.curve == good.id].qoi) == set(surge.QOIS)
    assert table[table.curve == good.id]["q50"].notna().all()
    bad = table[table.curve == "short"]
    assert bad["q50"].isna().all() and bad.note.str.contains("5 points").all()
    assert (out / "surge.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_command_refuses_an_ou_model_without_a_correlation_time(tmp_path, capsys):
    good, _ = _two_regime(seed=0)
    data = _write(tmp_path / "data.csv", [good])
    priors = tmp_path / "priors.toml"
    priors.write_text('[noise]\nmodel = "ou"\n')
    out = tmp_path / "out"
    assert main(["surge", "--data", str(data), "--priors", str(priors), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "tcorr_mixture" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_the_api_measures_like_the_command():
    import silo_uq as su

    mixture, _ = _two_regime(seed=4, ratio=2.0)
    dry = Curve(id="dry", scene=model.Scene("dry", 6.3e-3, 250e-6), time=mixture.time, mass=mixture.mass)
    curves = su.read_curves(su.curves_frame([dry]))
    table = su.measure_surge(curves, bundled_priors.path("gauge.toml"), seed=3).measured
    direct = surge.summary_rows(surge.measure(curves.curves[0], GAUGE, seed=3))
    assert list(table.qoi) == ["t_open"] and list(table.q50) == [row["q50"] for row in direct]


def test_the_own_noise_process_is_the_two_regime_curve_without_drift_and_white_noise():
    """benchmarks/surge_coverage's check of the inference: the same draws (times,
    truth) as the two-regime curve, the difference a drift linear in time plus
    white noise of 1 g (its sd within sampling error)."""
    from benchmarks.surge_coverage import two_regime_curve

    other, truth = two_regime_curve(5)
    own, own_truth = two_regime_curve(5, own_noise=True)
    assert own_truth == truth and own.id == "own-noise-5"
    np.testing.assert_array_equal(own.time, other.time)
    difference = 1e3 * (other.mass - own.mass)
    trend = np.polynomial.polynomial.polyfit(other.time, difference, 1)
    residual = difference - np.polynomial.polynomial.polyval(other.time, trend)
    assert abs(trend[0]) < 0.5 and abs(trend[1] * other.time[-1]) <= 2.0 + 0.5
    assert 0.8 < np.std(residual) < 1.2


def test_the_correlation_time_is_not_biased_short():
    """The restricted likelihood's estimate of the OU correlation time, at the
    true changepoints of 40 curves (σ 3 g, tcorr 2 s, 90 readings each), is
    unbiased in ln tcorr: mean error 0.02 (sd 0.35, so the bound is ~2.7
    standard errors).  A coefficients' prior scaled by the whitened design
    (Zellner's g-prior under the noise model) gives −0.40 here."""
    grid = np.linspace(np.log(0.2), np.log(20.0), 400)
    errors = []
    for seed in range(100, 140):
        curve, truth = _two_regime(seed=seed, sigma=3.0, tcorr=2.0)
        opening = truth["t_open"]
        at_truth = [opening, opening + truth["t_surge"], opening + truth["t_empty"], 1.0]  # γ = 1: a linear fall
        changepoints = np.tile(at_truth, (grid.size, 1))
        target = surge.SegmentedCurve(curve, GAUGE)
        log_posterior = target(np.column_stack([changepoints, grid]))
        likelihood = log_posterior - GAUGE.free["tcorr_mixture"].logpdf(np.exp(grid)) - grid  # prior and Jacobian out
        errors.append(grid[np.argmax(likelihood)] - np.log(2.0))
    assert abs(np.mean(errors)) < 0.15, np.mean(errors)
