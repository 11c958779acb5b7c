"""The Python API for notebooks (issue 14, item 8): the README's first
Python block runs as written from a folder that holds a model.py; frames in
and out with units in their names; plots on a given ax; no backend switch."""
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

import silo_uq as su
from silo_uq import model

ROOT = Path(__file__).parents[1]
SHADOWS = ("model", "uq", "priors", "reports", "data", "benchmarks", "api")


def _shadowed_folder(path):
    """A working directory whose own modules bear silo-uq's folder names."""
    for name in SHADOWS:
        (path / f"{name}.py").write_text(f"raise RuntimeError('the working directory {name}.py was imported')\n")
    return path


def test_the_readme_example_runs_as_written_beside_a_model_py(tmp_path):
    block = re.search(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S).group(1)
    assert "import silo_uq" in block
    (_shadowed_folder(tmp_path) / "example.py").write_text(block)
    proc = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "sigma_mixture" in proc.stdout and "t_surge" in proc.stdout and "kg/s" in proc.stdout
    assert (tmp_path / "fit.png").stat().st_size > 10_000


def test_importing_silo_uq_leaves_the_matplotlib_backend_alone(tmp_path):
    code = ("import matplotlib; matplotlib.use('svg'); import silo_uq, silo_uq.reports.calibration, "
            "silo_uq.reports.propagation, silo_uq.reports.sensitivity, silo_uq.reports.curves; "
            "print(matplotlib.get_backend())")
    proc = subprocess.run([sys.executable, "-c", code], cwd=_shadowed_folder(tmp_path), capture_output=True, text=True)
    assert proc.stdout.strip() == "svg", proc.stderr


def test_curves_go_out_and_back_as_a_frame_in_their_own_units():
    base = su.curves_frame(su.read_curves(su.bundled_data_path()))
    water, dry = base[base.curve == "water-D4.3"].copy(), base[base.curve == "dry-D6.3-d690"].copy()
    full = water.mass_g.iloc[0]
    water["discharged_g"] = full - water.pop("mass_g")  # the same curve, as the mass that has left the silo
    mixed = pd.concat([water, dry], ignore_index=True)
    curves = su.read_curves(mixed)
    assert [c.measured for c in curves] == ["discharged_g", "mass_g"]
    back = su.curves_frame(curves)
    assert list(back.columns[:7]) == ["curve", "scene", "aperture_mm", "grain_um", "time_s", "mass_g", "discharged_g"]
    np.testing.assert_allclose(back.discharged_g[:len(water)], water.discharged_g, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.mass_g[len(water):], dry.mass_g, rtol=0, atol=1e-9)
    assert back.mass_g[:len(water)].isna().all() and back.silo_diameter_mm.notna().all()
    with pytest.raises(ValueError, match="aperture_mm"):
        su.read_curves(mixed.assign(aperture_mm="wide"))


def test_simulate_gives_grams_and_centimetres_and_the_plots_draw_on_the_ax_given():
    scene = su.Scene("mixture", 4.3e-3, 250e-6)
    params = {"phi": 0.63, "Cd": 0.9, "kozeny": 180.0, "beta": 5.9}
    t = np.linspace(0, 100, 11)
    frame = su.simulate(scene, params, t)
    res = model.simulate(scene, params, t)
    np.testing.assert_allclose(frame.mass_g, 1e3 * res.mass[0], rtol=1e-15)
    np.testing.assert_allclose(frame.level_liquid_cm, 1e2 * res.level_liquid[0], rtol=1e-15)
    assert frame.attrs["t_surge_s"] == res.t_surge[0]
    fig, (left, right) = plt.subplots(1, 2)
    assert su.plot_curve(frame, "flow_rate_g_s", ax=right) is fig and right.get_ylabel() == "flow rate Q [g/s]"
    assert len(right.lines) == 2 and not left.lines  # the curve and the surge; nothing on the other axes
    plt.close(fig)
    with pytest.raises(ValueError, match="outside the model's domain"):
        su.simulate(scene, params | {"beta": 50.0}, t)


def test_sobol_of_the_api_is_the_table_of_the_command(tmp_path):
    scene = su.Scene("water", 5e-3)
    table = su.sobol([scene], qoi="t_empty", n=256, n_max=256, time_resolved=False).indices
    assert list(table.parameter) == ["Cd"] and table.ST.iloc[0] == pytest.approx(1.0)
    command = main_sobol(tmp_path, ["--scenes", "water:5", "--qoi", "t_empty", "--n", "256", "--n-max", "256",
                                    "--no-time-resolved"])
    assert list(command.parameter) == list(table.parameter)
    np.testing.assert_allclose(command[["S1", "S1_conf", "ST", "ST_conf"]], table[["S1", "S1_conf", "ST", "ST_conf"]],
                               rtol=1e-6)


def main_sobol(tmp_path, args):
    from silo_uq.cli import main

    assert main(["sobol", *args, "--workers", "1", "--out", str(tmp_path / "s")]) == 0
    return pd.read_csv(tmp_path / "s" / "sobol.csv")


def test_a_frame_of_synthetic_curves_keeps_its_label():
    """curves_frame carries the file's comment lines, so a subset of the bundled SYNTHETIC curves read back
    through read_curves is still labelled synthetic on every page."""
    frame = su.curves_frame(su.read_curves(su.bundled_data_path()))
    subset = su.read_curves(frame[frame.curve == "water-D4.3"])
    assert subset.synthetic and len(subset) == 1
    bare = frame[frame.curve == "water-D4.3"].copy()
    bare.attrs = {}
    assert not su.read_curves(bare).synthetic  # a frame without comments says nothing of itself
