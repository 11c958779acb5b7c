import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from silo_uq import model
from silo_uq.cli import main


def test_simulate_writes_curve_and_plot(tmp_path):
    out = tmp_path / "sim"
    assert main(["simulate", "--scene", "mixture", "--aperture-mm", "4.3", "--grain-um", "250",
                 "--out", str(out), "--plot", "--points", "50"]) == 0
    assert (out / "curve.png").stat().st_size > 1000
    lines = (out / "curve.csv").read_text().splitlines()
    assert "MODEL OUTPUT" in lines[0]
    header = [line for line in lines if not line.startswith("#")][0]
    assert header == "time_s,mass_g,flow_rate_g_s,level_grains_cm,level_liquid_cm"
    data = pd.read_csv(out / "curve.csv", comment="#").to_numpy()
    scene = model.Scene("mixture", 4.3e-3, 250e-6)
    ref = model.simulate(scene, {"phi": 0.635, "Cd": 0.9, "kozeny": 180, "beta": 5.9}, data[:, 0])
    np.testing.assert_allclose(data[:, 1], 1e3 * ref.mass[0], rtol=1e-9, atol=1e-6)
    assert not list(out.glob("*.tmp"))


@pytest.mark.parametrize(
    "args, words",
    [
        (["--scene", "mixture", "--aperture-mm", "3.1", "--grain-um", "690"], "liquid level reaches the grain bed"),
        (["--scene", "mixture", "--aperture-mm", "4.3"], "--grain-um is required"),
        (["--scene", "water", "--aperture-mm", "4.3", "--grain-um", "250"], "does not apply"),
        (["--scene", "sand", "--aperture-mm", "4.3"], "invalid choice"),
        (["--scene", "dry", "--aperture-mm", "-4", "--grain-um", "250"], "must be a finite positive"),
        (["--scene", "dry", "--aperture-mm", "60", "--grain-um", "250"], "smaller than the silo"),
        (["--scene", "mixture", "--aperture-mm", "4.3", "--grain-um", "250", "--phi", "1.5"], "phi"),
    ],
)
def test_bad_arguments_exit_2_one_line_nothing_written(tmp_path, args, words):
    out = tmp_path / "sim"
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "simulate", *args, "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert words in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not out.exists()
