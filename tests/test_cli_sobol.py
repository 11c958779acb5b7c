import subprocess
import sys

import pandas as pd
import pytest

from silo_uq.cli import main

from conftest import image_sources

SETUP = ["silo_diameter_mm", "fill_liquid_cm", "fill_grains_cm", "rho_grain_kg_m3", "rho_liquid_kg_m3", "viscosity_mpa_s"]
# SPEC section 5's columns, then the set-up of each scene (section 8.1)
COLUMNS = ["kind", "aperture_mm", "grain_um", "qoi", "parameter", "S1", "S1_conf", "ST", "ST_conf", *SETUP]



def test_sobol_writes_the_spec_csv_and_a_report(tmp_path):
    out = tmp_path / "sobol"
    assert main(["sobol", "--scenes", "mixture:4.3:250,mixture:3.1:690,water:5.4,dry:4.3:250", "--n", "256",
                 "--n-max", "512", "--time-n", "64", "--times", "5", "--workers", "1", "--out", str(out)]) == 0
    table = pd.read_csv(out / "sobol.csv")
    assert list(table.columns) == COLUMNS
    mix = table[(table.kind == "mixture") & (table.aperture_mm == 4.3)]
    assert set(mix[mix.qoi == "flow_ratio"].parameter) == {"phi", "Cd", "beta"}
    assert set(mix[mix.qoi == "t_surge"].parameter) == {"phi", "Cd", "kozeny", "beta"}
    assert set(table[table.kind == "water"].parameter) == {"Cd"}
    assert not ((table.kind == "mixture") & (table.aperture_mm == 3.1)).any()  # out of domain: no rows
    runs = pd.read_csv(out / "sobol_runs.csv", keep_default_na=False)
    gone = runs[(runs.kind == "mixture") & (runs.aperture_mm == 3.1)]
    assert (gone.note.str.contains("liquid level reaches the grain bed first")).all()
    assert set(runs.n_base[runs.evaluations > 0]) <= {256, 512}
    sources = image_sources((out / "sensitivity.html").read_text())
    assert sources and all((out / src).is_file() for src in sources)
    assert (out / "sobol_time.csv").is_file()
    assert not list(out.glob(".*.tmp"))


def test_same_seed_gives_identical_csv(tmp_path):
    args = ["sobol", "--scenes", "mixture:5.4:480", "--qoi", "t_surge", "--n", "256", "--n-max", "256",
            "--no-time-resolved", "--workers", "1", "--seed", "7"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "sobol.csv").read_bytes() == (tmp_path / "b" / "sobol.csv").read_bytes()


@pytest.mark.parametrize("args, words", [
    (["--qoi", "t_surge,bogus"], "unknown bogus"),
    (["--n", "1000"], "not a power of two"),
    (["--scenes", "sand:4.3"], "unknown kind 'sand'"),
    (["--scenes", "mixture:4.3"], "a mixture scene is written mixture:D_mm:d_um"),
    (["--scenes", "mixture:5:300:50"], "a mixture scene is written mixture:D_mm:d_um"),
    (["--scenes", "water:4.3:250"], "a water scene is written water:D_mm"),
    (["--tol", "-1"], "--tol must be >= 0"),
    (["--priors", "missing.toml"], "cannot read"),
])
def test_bad_arguments_exit_2_and_write_nothing(tmp_path, args, words):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "sobol", *args, "--out", str(out)],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2 and words in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_a_scene_outside_the_domain_for_every_draw_is_reported_with_complete_files(tmp_path):
    out = tmp_path / "out"
    assert main(["sobol", "--scenes", "mixture:3:690,mixture:3:690", "--n", "256", "--n-max", "256", "--workers", "1",
                 "--out", str(out)]) == 0
    runs = pd.read_csv(out / "sobol_runs.csv")
    assert len(runs) == len(set(runs.qoi)) == 4  # the repeated scene is analysed once
    assert runs.note.str.contains("outside the model's domain for every prior draw").all()
    assert (runs.p_domain == 0).all()
    for name in ("sobol.csv", "sobol_time.csv"):
        table = pd.read_csv(out / name)
        assert table.empty and "kind" in table.columns and "silo_diameter_mm" in table.columns, name
    assert "outside the model" in (out / "sensitivity.html").read_text()
