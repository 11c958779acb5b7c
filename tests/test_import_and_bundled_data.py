import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from silo_uq import model
from silo_uq.data import make_synthetic
from silo_uq.cli import main
from silo_uq.uq.curves import bundled_data_path, load_curves, parse_curves
from silo_uq.uq.priors import load_priors
from silo_uq.uq.wpd import WPDError, read_export

FIXTURES = Path(__file__).parent / "fixtures"


def test_wpd_csv_export_datasets():
    datasets = read_export(FIXTURES / "wpd_export.csv")
    assert [d[0] for d in datasets] == ["D=4.3 mm d=250 um", "D=6.3 mm d=100 um"]
    assert len(datasets[0][1]) == 5 and len(datasets[1][1]) == 4  # the shorter dataset's blank cells
    assert datasets[0][2][1] == pytest.approx(1123.456)


def test_wpd_json_project_values():
    ((name, xs, ys),) = read_export(FIXTURES / "wpd_project.json")
    assert name == "G&W 4.3 mm 250 um" and xs[1] == pytest.approx(9.98) and ys[0] == pytest.approx(1.2051)


def test_import_wpd_creates_then_appends(tmp_path):
    target = tmp_path / "curves.csv"
    assert main(["import-wpd", str(FIXTURES / "wpd_export.csv"), "--scene", "mixture", "--aperture-mm", "4.3",
                 "--grain-um", "250", "--curve", "fig3-4.3-250", "--dataset", "D=4.3 mm d=250 um",
                 "--to", str(target)]) == 0
    assert main(["import-wpd", str(FIXTURES / "wpd_project.json"), "--scene", "mixture", "--aperture-mm", "4.3",
                 "--grain-um", "250", "--curve", "fig7-4.3-250", "--y-unit", "kg", "--to", str(target)]) == 0
    curves = load_curves(target)
    assert [c.id for c in curves] == ["fig3-4.3-250", "fig7-4.3-250"]
    np.testing.assert_allclose(curves.curves[1].mass, [1.2051, 1.0062, 0.8153, 0.6364])
    np.testing.assert_allclose(curves.curves[0].time[:2], [0.1234567, 10.0521], rtol=1e-6)
    assert curves.curves[0].scene == model.Scene("mixture", 4.3e-3, 250e-6)
    assert "imported by silo-uq import-wpd" in target.read_text()


def test_import_wpd_carries_the_setup_and_widens_an_older_file(tmp_path):
    target = tmp_path / "curves.csv"
    common = ["--scene", "mixture", "--aperture-mm", "4.3", "--grain-um", "250", "--to", str(target)]
    assert main(["import-wpd", str(FIXTURES / "wpd_export.csv"), *common, "--curve", "paper",
                 "--dataset", "D=4.3 mm d=250 um"]) == 0
    assert "silo_diameter_mm" not in target.read_text()  # the paper's set-up needs no columns
    assert main(["import-wpd", str(FIXTURES / "wpd_export.csv"), *common, "--curve", "ours", "--dataset",
                 "D=4.3 mm d=250 um", "--silo-diameter-mm", "50", "--fill-liquid-cm", "40"]) == 0
    paper, ours = load_curves(target).curves
    assert (paper.scene.silo_diameter, paper.scene.fill_liquid) == (0.044, 0.52)
    assert (ours.scene.silo_diameter, ours.scene.fill_liquid) == (0.05, 0.4)
    assert paper.scene != ours.scene  # same kind, D and d; another silo
    out = tmp_path / "never"
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "import-wpd", str(FIXTURES / "wpd_export.csv"),
                           "--scene", "dry", "--aperture-mm", "4.3", "--grain-um", "250", "--curve", "d",
                           "--dataset", "D=4.3 mm d=250 um", "--fill-liquid-cm", "40", "--to", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "--fill-liquid-cm does not apply to a dry scene" in proc.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "extra, words",
    [
        ([], "has 2 datasets"),
        (["--dataset", "nope"], "no dataset 'nope'"),
        (["--dataset", "D=4.3 mm d=250 um", "--y-unit", "kg"], "give --y-unit mg"),
        (["--dataset", "D=4.3 mm d=250 um", "--curve", "existing"], "already has a curve 'existing'"),
    ],
)
def test_import_wpd_bad_input_leaves_the_target_untouched(tmp_path, extra, words):
    target = tmp_path / "curves.csv"
    target.write_text("curve,scene,aperture_mm,grain_um,time_s,mass_g\nexisting,dry,4.3,250,0,1000\n"
                      "existing,dry,4.3,250,10,900\n")
    before = target.read_bytes()
    args = ["import-wpd", str(FIXTURES / "wpd_export.csv"), "--scene", "mixture", "--aperture-mm", "4.3",
            "--grain-um", "250", "--curve", "new", "--to", str(target), *extra]
    if "--curve" in extra:
        args.remove("new")
        args.remove("--curve")
    proc = subprocess.run([sys.executable, "-m", "silo_uq", *args], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curves.csv"]


@pytest.mark.parametrize("text, words", [
    ("{\"version\": [4, 2]}", "not a WebPlotDigitizer project"),
    ("{\"datasetColl\": [{\"name\": \"a\", \"data\": [{\"x\": 1, \"y\": 2}]}]}", "no calibrated value"),
    ("a,,\nX,Y\n1,zz\n", "line 3, column 2: 'zz' is not a number"),
    ("a,\nT,M\n1,2\n", "expected axis labels X,Y"),
    ("{oops", "not valid JSON"),
])
def test_bad_wpd_exports(tmp_path, text, words):
    path = tmp_path / "export.txt"
    path.write_text(text)
    with pytest.raises(WPDError, match=words):
        read_export(path)


def test_generator_is_reproducible_labelled_and_matches_the_bundled_file():
    text = make_synthetic.generate(make_synthetic.SEED)
    assert text == make_synthetic.generate(make_synthetic.SEED)
    assert text != make_synthetic.generate(make_synthetic.SEED + 1)
    assert text.startswith("# SYNTHETIC DATA")
    assert f"seed {make_synthetic.SEED}" in text and "truth: phi=0.635, C=0.58, k=1.5, Cd=0.9, kozeny=180, beta=5.9" in text
    assert bundled_data_path().read_text() == text
    curves = parse_curves(text)
    kinds = [c.scene.kind for c in curves]
    assert (kinds.count("dry"), kinds.count("water"), kinds.count("mixture")) == (16, 4, 15)
    assert curves.synthetic
    assert all(20 <= len(c) <= 46 for c in curves)


def test_bundled_data_noise_is_what_the_header_says():
    residuals = []
    for c in load_curves(bundled_data_path()):
        residuals.append(c.mass - model.simulate(c.scene, model.NOMINAL, c.time).mass[0])
    r = np.concatenate(residuals) * 1e3
    assert abs(r.mean()) < 0.5 and 2.7 < r.std() < 3.3


def test_package_data_found_from_any_directory(tmp_path):
    code = "from silo_uq.uq.curves import bundled_data_path; from silo_uq.uq.priors import load_priors; " \
           "print(bundled_data_path().is_file(), len(load_priors().names))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert proc.stdout.split() == ["True", "19"], proc.stderr  # the paper's 9, the variants' 4, the flow and level σ 6


def test_wheel_ships_priors_and_data(tmp_path):
    root = Path(__file__).parents[1]
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(root), "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path)], check=True, capture_output=True)
    (wheel,) = tmp_path.glob("silo_uq-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "silo_uq/priors/paper.toml" in names and "silo_uq/data/synthetic_paper.csv" in names
    assert {"silo_uq/commands/calibrate.py", "silo_uq/model/mixture.py", "silo_uq/uq/likelihood.py",
            "silo_uq/reports/page.py", "silo_uq/api.py"} <= set(names)
    assert not [n for n in names if n.split("/")[0] in ("model", "uq", "priors", "reports", "data", "benchmarks")]
    assert load_priors().names


def test_import_wpd_refuses_a_curve_the_file_has_unless_replace(tmp_path, capsys):
    """The same --curve twice would append its points again: refused (exit
    2, the file untouched); with --replace its old points (and import note)
    give way to the new ones."""
    target = tmp_path / "curves.csv"
    args = ["import-wpd", str(FIXTURES / "wpd_project.json"), "--scene", "mixture", "--aperture-mm", "4.3",
            "--grain-um", "250", "--curve", "fig7", "--y-unit", "kg", "--to", str(target)]
    assert main(args) == 0
    before = target.read_bytes()
    assert main(args) == 2
    assert "already has a curve 'fig7' (4 points" in capsys.readouterr().err and target.read_bytes() == before
    assert main([*args[:-4], "--y-unit", "g", "--replace", "--to", str(target)]) == 2  # 1.2 g: not this silo
    assert target.read_bytes() == before
    single = tmp_path / "fig7_in_kg.csv"
    single.write_text("0.0, 1.30\n10.0, 1.10\n20.0, 0.90\n30.0, 0.70\n40.0, 0.50\n")
    assert main(["import-wpd", str(single), *args[2:-2], "--replace", "--to", str(target)]) == 0
    (curve,) = load_curves(target)
    np.testing.assert_allclose(curve.mass, [1.3, 1.1, 0.9, 0.7, 0.5])
    assert target.read_text().count("# fig7: imported by silo-uq import-wpd") == 1


def test_wpd_single_dataset_csv_and_a_normalized_curve(tmp_path):
    """WebPlotDigitizer's "View Data → Download .CSV" (no header, x, y lines)
    is one dataset named after the file; --y-unit frac keeps M/M0 as mass_frac."""
    export = tmp_path / "fig2a.csv"
    export.write_text("0, 1.0\n20, 0.85\n40, 0.69\n\n60, 0.52\n")
    ((name, xs, ys),) = read_export(export)
    assert name == "fig2a" and xs == [0, 20, 40, 60] and ys == [1.0, 0.85, 0.69, 0.52]
    target = tmp_path / "curves.csv"
    assert main(["import-wpd", str(export), "--scene", "dry", "--aperture-mm", "4.3", "--grain-um", "250",
                 "--curve", "fig2a", "--y-unit", "frac", "--to", str(target)]) == 0
    (curve,) = load_curves(target)
    assert curve.measured == "mass_frac" and list(curve.reading) == [1.0, 0.85, 0.69, 0.52]
    (tmp_path / "ragged.csv").write_text("0, 1.0\n20, 0.85, 3\n")
    with pytest.raises(WPDError, match="ragged.csv, line 2: 3 fields"):
        read_export(tmp_path / "ragged.csv")
