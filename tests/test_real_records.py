"""Records as real laboratories make them: an orifice that stays plugged for
the first 20 s, and a level sensor's long record of thousands of readings.
The data come from an independent reference (``solve_ivp``), not from the
model under test."""
import numpy as np
import pandas as pd
import pytest

from silo_uq import model
from silo_uq.cli import main
from silo_uq.model import reference

HEADER = "curve,scene,aperture_mm,grain_um,time_s,mass_g"
TRUTH = {"phi": 0.63, "Cd": 0.9, "kozeny": 180.0, "beta": 5.9}


def test_a_record_flat_for_its_first_20_s_fits_with_a_wide_t0_prior(tmp_path):
    scene = model.Scene("mixture", 4.3e-3, 250e-6)
    t = np.arange(0.0, 160.0, 1.0)
    mass, _ = reference.mixture_curve_ivp(scene, TRUTH, np.maximum(t - 20.0, 0.0), rtol=1e-10)
    noisy = 1e3 * mass + np.random.default_rng(5).normal(0.0, 2.0, t.size)
    data = tmp_path / "plugged.csv"
    data.write_text("# SYNTHETIC: an orifice plugged for 20 s (solve_ivp reference, 2 g noise)\n" + HEADER + "\n"
                    + "\n".join(f"plug,mixture,4.3,250,{ti:g},{mi:.2f}" for ti, mi in zip(t, noisy)) + "\n")
    priors = tmp_path / "t0.toml"
    priors.write_text('[t0]\nper = "curve"\ndist = "uniform"\nlower = -2.0\nupper = 40.0\n'
                      'source = "the orifice may stay plugged for up to 40 s"\n')
    out = tmp_path / "cal"
    assert main(["calibrate", "--data", str(data), "--priors", str(priors), "--max-steps", "4000", "--min-ess", "200",
                 "--workers", "1", "--out", str(out)]) == 0
    summary = pd.read_csv(out / "summary.csv").set_index("parameter")
    assert summary.r_hat.max() <= 1.01
    assert abs(summary.loc["t0[plug]", "mean"] - 20.0) < 0.3  # the opening, found inside a 42-s-wide prior
    for name in ("phi", "Cd", "kozeny", "beta"):  # each truth inside its 94% HDI, or within 3 sd
        row = summary.loc[name]
        inside = row["hdi_3%"] <= TRUTH[name] <= row["hdi_97%"]
        assert inside or abs(row["mean"] - TRUTH[name]) < 3 * row["sd"], (name, row.to_dict())


def test_a_long_record_reports_its_log_likelihood_and_files_as_they_go(tmp_path, monkeypatch, capsys):
    """A 6,000-reading water record: the pointwise log-likelihood and the files
    are reported on stderr, and the log-likelihood has one entry per reading."""
    monkeypatch.setenv("SILO_UQ_PROGRESS_SECONDS", "0")
    scene = model.Scene("water", 3e-3, silo_diameter=0.08, fill_liquid=0.3)
    t = np.arange(6000) / 20.0  # a sensor read at 20 Hz for 300 s
    h0, s1, s2 = scene.fill_liquid, np.pi * 0.08**2 / 4, 0.62 * np.pi * 3e-3**2 / 4
    k = 0.5 * s2 * np.sqrt(2 * scene.g / (s1**2 - s2**2))  # Torricelli in closed form, independent of the model code
    mass = 1e3 * scene.rho_liquid * s1 * np.maximum(np.sqrt(h0) - k * t, 0.0) ** 2
    noisy = mass + np.random.default_rng(2).normal(0.0, 3.0, t.size)
    data = tmp_path / "sensor.csv"
    data.write_text("# SYNTHETIC: a level sensor's long record (closed-form Torricelli, 3 g noise)\n"
                    + "curve,scene,aperture_mm,grain_um,time_s,mass_g,silo_diameter_mm,fill_liquid_cm\n"
                    + "\n".join(f"etape,water,3,,{ti:.3f},{mi:.2f},80,30" for ti, mi in zip(t, noisy)) + "\n")
    out = tmp_path / "cal"
    assert main(["calibrate", "--data", str(data), "--max-steps", "600", "--min-ess", "100", "--workers", "1",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "pointwise log-likelihood of 6,000 points: block 8/8" in err
    assert "writing posterior.nc and 5 figures: file 6/6" in err  # no per-curve figure: no t0 or own phi
    from silo_uq.uq import posterior as post_io

    idata = post_io.load(out / "posterior.nc")
    assert idata.log_likelihood["obs"].sizes["point"] == 6000
    cd = pd.read_csv(out / "summary.csv").set_index("parameter").loc["Cd"]
    assert cd["hdi_3%"] - 0.01 <= 0.62 <= cd["hdi_97%"] + 0.01
    assert post_io.STORAGE["shuffle"] and idata.log_likelihood["obs"].encoding.get("shuffle")
