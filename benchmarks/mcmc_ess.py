"""Effective samples per second of the bundled calibration against the way
such fits are usually written (issue 5), measured in one run.

* silo-uq: ``uq.sampler.calibrate`` on the bundled (SYNTHETIC) data, with
  its defaults; ESS/s = the smallest bulk ESS over the parameters divided by
  the wall time of the whole calibration (MAP search included).
* baseline: emcee's default stretch move with a per-walker log-probability
  that integrates every curve with ``scipy.integrate.solve_ivp`` (RK45, rtol
  1e-6), from the same start.  Its ESS/s is 1 / (τ · t_eval): τ, the
  integrated autocorrelation time of the stretch move on this posterior,
  measured on a long chain run with the fast likelihood (τ depends on the
  move and the posterior, not on how the likelihood is coded: the two
  log-probabilities are checked to agree), and t_eval, the measured time of
  one baseline log-probability per walker and step.

    python -m benchmarks.mcmc_ess [--out benchmarks/results] [--tau-steps 4000]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import emcee
import numpy as np
from scipy.integrate import solve_ivp

from silo_uq.timing import machine, time_calls
from silo_uq.model import reference
from silo_uq.uq.sampler import Posterior, calibrate, initial_walkers
from silo_uq.uq.sampler.convergence import diagnostics
from silo_uq.uq.sampler.laplace import map_and_laplace
from silo_uq.uq.curves import bundled_data_path, load_curves
from silo_uq.uq.likelihood import NOISE_UNIT_KG, Likelihood
from silo_uq.uq.priors import load_priors


def baseline_log_prob(posterior: Posterior, rtol: float = 1e-6):
    """log p(z) for ONE walker, every curve integrated by solve_ivp."""
    priors, curves = posterior.priors, posterior.likelihood.curves

    def dry_mass(c, p):
        s1 = np.pi * c.scene.silo_diameter**2 / 4
        q = p["C"] * p["phi"] * c.scene.rho_grain * np.sqrt(c.scene.g) * (c.scene.aperture - p["k"] * c.scene.grain) ** 2.5
        m0 = p["phi"] * c.scene.rho_grain * s1 * c.scene.fill_grains
        sol = solve_ivp(lambda _, m: [-q if m[0] > 0 else 0.0], (0, c.time.max()), [m0], t_eval=c.time, rtol=rtol)
        return np.maximum(sol.y[0], 0.0)

    def water_mass(c, p):
        s1 = np.pi * c.scene.silo_diameter**2 / 4
        s2 = p["Cd"] * np.pi * c.scene.aperture**2 / 4
        k = s2 * np.sqrt(2 * c.scene.g / (s1**2 - s2**2))
        sol = solve_ivp(lambda _, h: [-k * np.sqrt(max(h[0], 0.0))], (0, c.time.max()), [c.scene.fill_liquid],
                        t_eval=c.time, rtol=rtol)
        return c.scene.rho_liquid * s1 * np.maximum(sol.y[0], 0.0)

    def mixture_mass(c, p):
        return reference.mixture_curve_ivp(c.scene, p, c.time, rtol=rtol, method="RK45")[0]

    simulate = {"dry": dry_mass, "water": water_mass, "mixture": mixture_mass}

    def log_prob(z):
        x, log_jac = priors.from_unconstrained(z[None, :])
        lp = float(priors.logpdf(x)[0] + log_jac[0])
        if not np.isfinite(lp):
            return -np.inf
        p = {**dict(zip(posterior.names, x[0])), **priors.fixed}
        total = 0.0
        for c in curves:
            try:
                m = simulate[c.scene.kind](c, p)
            except Exception:  # noqa: BLE001  (an integration failure is an impossible point)
                return -np.inf
            s = p[f"sigma_{c.scene.kind}"] * NOISE_UNIT_KG
            total += float(np.sum(-0.5 * ((c.mass - m) / s) ** 2 - np.log(s * np.sqrt(2 * np.pi))))
        return lp + total

    return log_prob


def run(out: Path, tau_steps: int = 4000, seed: int = 2018, progress=print):
    from silo_uq.files import write_text

    curves = load_curves(bundled_data_path())
    priors = load_priors()
    posterior = Posterior(Likelihood(curves.curves, priors), priors)
    progress("silo-uq calibration (defaults) ...")
    start = time.perf_counter()
    result = calibrate(posterior, seed=seed)
    ours_seconds = time.perf_counter() - start
    rhat, ess = diagnostics(result.samples)
    ours = {"seconds": ours_seconds, "steps": result.steps, "walkers": result.samples.shape[1],
            "min_ess_bulk": ess, "max_rhat": rhat, "ess_per_second": ess / ours_seconds}

    progress("baseline: timing the solve_ivp log-probability ...")
    z_map, cov = map_and_laplace(posterior)
    rng = np.random.default_rng(seed)
    walkers = 36
    start_z = initial_walkers(posterior, walkers, rng, "map", z_map, cov)
    slow = baseline_log_prob(posterior)
    fast = posterior(start_z[:8])
    slow_values = np.array([slow(z) for z in start_z[:8]])
    t_eval = time_calls(lambda: [slow(z) for z in start_z[:8]], repeats=3, min_seconds=0.0).best / 8  # fastest of 3
    agreement = float(np.max(np.abs(slow_values - fast)))

    progress(f"baseline: stretch-move autocorrelation time over {tau_steps} steps (fast likelihood) ...")
    sampler = emcee.EnsembleSampler(walkers, start_z.shape[1], posterior, vectorize=True)
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(start_z, tau_steps, progress=False)
    tau = sampler.get_autocorr_time(discard=tau_steps // 4, tol=0)
    baseline = {"seconds_per_log_prob": t_eval, "stretch_move_tau_max": float(np.max(tau)),
                "ess_per_second": 1.0 / (float(np.max(tau)) * t_eval),
                "max_abs_log_prob_difference_vs_silo_uq": agreement,
                "tau_reliable": bool(tau_steps > 50 * np.max(tau))}
    report = {"silo_uq": ours, "baseline": baseline, "ratio": ours["ess_per_second"] / baseline["ess_per_second"],
              "machine": machine()}
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "mcmc_ess.json", json.dumps(report, indent=2) + "\n")
    return report


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    parser.add_argument("--tau-steps", type=int, default=4000)
    parser.add_argument("--seed", type=int, default=2018)
    args = parser.parse_args()
    print(json.dumps(run(args.out, args.tau_steps, args.seed), indent=2))
