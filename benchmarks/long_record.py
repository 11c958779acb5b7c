"""A long sensor record: how long calibrating a 12,000-reading record takes,
and how long writing its files takes after the chain (the pointwise
log-likelihood, posterior.nc, the figures and the page).  The record is
SYNTHETIC: a water silo read at 12 Hz for 1,000 s under Ornstein–Uhlenbeck
gauge noise (Torricelli in closed form, ``silo_uq.model.reference``), the
form of an eTape strip read by an Arduino.  Writes
``benchmarks/results/long_record.json``::

    python -m benchmarks.long_record
"""
from __future__ import annotations

import json
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import silo_uq as su
from silo_uq import model
from silo_uq.model import reference
from silo_uq.uq import posterior as post_io

RESULTS = Path(__file__).resolve().parent / "results"
POINTS = 12_000
RATE_HZ = 12.0


def record(folder: Path) -> Path:
    """The record's curve file: 12,000 readings, OU noise of 3 g with a 1-s correlation time."""
    scene = model.Scene("water", 2.5e-3, silo_diameter=0.08, fill_liquid=0.3)
    t = np.arange(POINTS) / RATE_HZ
    mass = 1e3 * reference.torricelli_mass(scene, {"Cd": 0.62}, t)
    rng = np.random.default_rng(4)
    rho = np.exp(-1.0 / RATE_HZ)
    noise = np.empty(POINTS)
    noise[0] = rng.normal(0, 3.0)
    for i in range(1, POINTS):  # the OU process at its sampling times (the generator, not the model's whitening)
        noise[i] = rho * noise[i - 1] + 3.0 * np.sqrt(1 - rho**2) * rng.standard_normal()
    path = folder / "etape.csv"
    path.write_text("# SYNTHETIC: a level sensor's long record (closed-form Torricelli, OU noise 3 g, 1 s)\n"
                    "curve,scene,aperture_mm,grain_um,time_s,mass_g,silo_diameter_mm,fill_liquid_cm\n"
                    + "\n".join(f"etape,water,2.5,,{ti:.4f},{mi:.2f},80,30" for ti, mi in zip(t, mass + noise)) + "\n")
    return path


def main() -> None:
    with tempfile.TemporaryDirectory() as folder, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        folder = Path(folder)
        priors = folder / "ou.toml"
        paper = (Path(su.__file__).parent.parent / "priors" / "paper.toml").read_text()
        priors.write_text(paper + '\n[noise]\nmodel = "ou"\nsource = "a sensor read through a filter"\n\n'
                          '[tcorr_water]\ndist = "lognormal"\nmedian = 1.0\nsigma = 1.5\nunit = "s"\n'
                          'source = "a filtered sensor: 0.05-20 s"\n')
        started = time.perf_counter()
        fit = su.calibrate(record(folder), priors, max_steps=4000, min_ess=400, workers=1, progress=False)
        total = time.perf_counter() - started
        started = time.perf_counter()
        fit.write(folder / "out")
        written = time.perf_counter() - started
        started = time.perf_counter()
        post_io.save(fit.idata, folder / "again.nc")
        netcdf = time.perf_counter() - started
        result = {"points": POINTS, "converged": fit.converged, "steps": fit.result.steps,
                  "mcmc_s": round(fit.seconds, 1), "pointwise_log_likelihood_s": round(total - fit.seconds, 1),
                  "files_s": round(written, 1),
                  "posterior_nc_s": round(netcdf, 1),
                  "posterior_nc_mb": round((folder / "out" / "posterior.nc").stat().st_size / 2**20, 1),
                  "cd_mean": float(fit.summary.set_index("parameter").loc["Cd", "mean"])}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "long_record.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
