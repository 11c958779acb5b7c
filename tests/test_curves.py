import subprocess
import sys

import numpy as np
import pytest

from silo_uq import model
from silo_uq.uq.curves import DataError, bundled_data_path, load_curves, parse_curves

HEADER = "curve,scene,aperture_mm,grain_um,time_s,mass_g"
GOOD = [
    "c1,dry,4.3,250,0,1000",
    "c1,dry,4.3,250,20,800",
    "c1,dry,4.3,250,10,900",
    "w1,water,4.3,,0,790",
    "w1,water,4.3,,30,400",
]


def write(tmp_path, lines, name="curves.csv", header=HEADER):
    path = tmp_path / name
    path.write_text("\n".join(([header] if header else []) + lines) + "\n", encoding="utf-8")
    return path


def test_round_trip_converts_units_once_and_sorts(tmp_path):
    path = write(tmp_path, ["# provenance: test", *GOOD], header=None)
    path.write_text("# provenance: test\n" + HEADER + "\n" + "\n".join(GOOD) + "\n")
    curves = load_curves(path)
    assert [c.id for c in curves] == ["c1", "w1"]
    dry = curves.curves[0]
    assert dry.scene == model.Scene("dry", 4.3e-3, 250e-6)
    np.testing.assert_allclose(dry.time, [0, 10, 20])
    np.testing.assert_allclose(dry.mass, [1.0, 0.9, 0.8])
    assert curves.curves[1].scene == model.Scene("water", 4.3e-3)
    assert curves.comments == ("# provenance: test",) and not curves.synthetic


def test_optional_columns_and_byte_order_mark(tmp_path):
    header = HEADER + ",mass_sd_g,time_sd_s,level_liquid_cm,level_grains_cm"
    lines = ["m1,mixture,4.3,250,5,1100,2,0.1,50,25.5", "m1,mixture,4.3,250,0,1200,2,0.1,,"]
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + ("\n".join([header, *lines]) + "\n").encode())
    (c,) = load_curves(path).curves
    np.testing.assert_allclose(c.mass_sd, [0.002, 0.002])
    np.testing.assert_allclose(c.time_sd, [0.1, 0.1])
    np.testing.assert_allclose(c.level_liquid, [np.nan, 0.5])
    np.testing.assert_allclose(c.level_grains, [np.nan, 0.255])


BAD = [
    ("missing column", ["c1,dry,4.3,250,0"], "curve,scene,aperture_mm,grain_um,time_s", "missing column(s) mass_g"),
    ("misspelled column", ["c1,dry,4.3,250,0,1000"], "curve,scene,aperture_mm,grain_um,time_s,mass_gr",
     "did you mean 'mass_g'?"),
    ("units in header", ["c1,dry,4.3,250,0,1000"], "curve,scene,aperture_mm,grain_um,time_s,mass (g)",
     "column 'mass (g)': unknown column"),
    ("non-numeric", ["c1,dry,4.3,250,0,1000", "c1,dry,4.3,250,ten,900"], HEADER,
     "line 3, column time_s: 'ten' is not a number"),
    ("nan", ["c1,dry,4.3,250,0,1000", "c1,dry,4.3,250,10,nan"], HEADER, "line 3, column mass_g: 'nan' is not a finite"),
    ("inf", ["c1,dry,4.3,250,0,inf", "c1,dry,4.3,250,10,900"], HEADER, "line 2, column mass_g: 'inf' is not a finite"),
    ("negative time", ["c1,dry,4.3,250,-1,1000", "c1,dry,4.3,250,10,900"], HEADER, "line 2, column time_s: -1 is negative"),
    ("negative mass", ["c1,dry,4.3,250,0,1000", "c1,dry,4.3,250,10,-300"], HEADER,
     "line 3, column mass_g: curve 'c1': -300 g is far below zero"),
    ("negative curve", ["c1,dry,4.3,250,0,-1000", "c1,dry,4.3,250,10,-900"], HEADER, "sign convention"),
    ("metadata disagree", ["c1,dry,4.3,250,0,1000", "c1,dry,5.4,250,10,900"], HEADER,
     "line 3, column aperture_mm: curve 'c1' has two values of aperture_mm"),
    ("id across scenes", ["c1,dry,4.3,250,0,1000", "c1,water,4.3,,10,700"], HEADER,
     "curve 'c1' appears with two scenes"),
    ("dry without grain", ["c1,dry,4.3,,0,1000", "c1,dry,4.3,,10,900"], HEADER, "a dry curve needs a grain size"),
    ("mixture without grain", ["m,mixture,4.3,,0,1000", "m,mixture,4.3,,10,900"], HEADER, "a mixture curve needs a grain"),
    ("water with grain", ["w,water,4.3,250,0,700", "w,water,4.3,250,10,600"], HEADER, "a water curve has no grain size"),
    ("unknown scene", ["c1,sand,4.3,250,0,1000", "c1,sand,4.3,250,10,900"], HEADER, "unknown scene 'sand'"),
    ("empty curve id", [",dry,4.3,250,0,1000"], HEADER, "line 2, column curve: empty"),
    ("no data rows", [], HEADER, "no data rows"),
    ("empty file", [], None, "no header line"),
    ("one point", ["c1,dry,4.3,250,0,1000"], HEADER, "has 1 point; a curve needs at least 2"),
    ("all-equal times", ["c1,dry,4.3,250,5,1000", "c1,dry,4.3,250,5,990", "c1,dry,4.3,250,5,980"], HEADER,
     "all 3 points have the same time 5 s"),
    ("mass in kg", ["c1,dry,4.3,250,0,1.0", "c1,dry,4.3,250,10,0.9"], HEADER, "is the column in kg?"),
    ("mass in mg", ["c1,dry,4.3,250,0,1000000", "c1,dry,4.3,250,10,900000"], HEADER, "is the column in mg"),
    ("semicolons", ["c1;dry;4.3;250;0;1000"], HEADER.replace(",", ";"), "separated by ';'"),
    ("field count", ["c1,dry,4.3,250,0,1000,7"], HEADER, "line 2: 7 fields where the header has 6"),
    ("zero sd", ["c1,dry,4.3,250,0,1000,0", "c1,dry,4.3,250,10,900,1"], HEADER + ",mass_sd_g",
     "line 2, column mass_sd_g: 0 must be positive"),
    ("partial sd", ["c1,dry,4.3,250,0,1000,1", "c1,dry,4.3,250,10,900,"], HEADER + ",mass_sd_g",
     "line 3, column mass_sd_g: empty, but other points"),
    ("aperture too wide", ["c1,dry,45,250,0,1000", "c1,dry,45,250,10,900"], HEADER, "smaller than the silo diameter"),
    ("duplicate column", ["c1,dry,4.3,250,0,1000,5"], HEADER + ",time_s", "column time_s: appears twice"),
]


@pytest.mark.parametrize("label, lines, header, words", BAD, ids=[b[0] for b in BAD])
def test_bad_curve_files_are_refused_naming_file_line_column(tmp_path, label, lines, header, words):
    path = write(tmp_path, lines, header=header)
    with pytest.raises(DataError) as info:
        load_curves(path)
    assert str(info.value).startswith(str(path))
    assert words in str(info.value)


@pytest.mark.parametrize("label, lines, header, words", BAD[:6], ids=[b[0] for b in BAD[:6]])
def test_check_data_exits_2_with_one_line(tmp_path, label, lines, header, words):
    path = write(tmp_path, lines, header=header)
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "check-data", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_non_utf8_bytes(tmp_path):
    path = tmp_path / "latin1.csv"
    path.write_bytes((HEADER + "\nc1,dry,4.3,250,0,1000\nc1,dry,4.3,250,10,900 # \xb5m\n").encode("latin-1"))
    with pytest.raises(DataError, match=r"line 3: not UTF-8"):
        load_curves(path)


def test_check_data_summarises_the_bundled_synthetic_data():
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "check-data", str(bundled_data_path())],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "35 curves" in proc.stdout and "SYNTHETIC" in proc.stdout
    assert "mixture-D4.3-d250" in proc.stdout


def test_parse_curves_from_text():
    curves = parse_curves("\n".join([HEADER, *GOOD]))
    assert len(curves) == 2


def test_a_tared_gauge_with_correlated_noise_loads_on_every_seed():
    """Lab-like recordings (a tare of a few grams and 3 g of noise correlated
    over 2 s) read down to -15 g once empty: data, not a sign error, for
    every seed of the generator."""
    from silo_uq.data import make_lablike
    from silo_uq.uq.curves import parse_curves

    lowest = min(min(c.mass.min() for c in parse_curves(make_lablike.generate(seed), f"seed {seed}"))
                 for seed in range(1, 6))
    assert lowest < -0.012


def test_noise_below_zero_and_digitizing_jitter_are_data(tmp_path):
    """A tared gauge reads a few grams below zero once the silo is empty, and a
    digitized first point may sit at t = -0.03 s: both are accepted as they are."""
    from silo_uq import model

    scene = model.Scene("water", 4.3e-3)
    rng = np.random.default_rng(2)
    t = np.concatenate([[-0.03], np.linspace(0.5, 400, 80)])
    mass = model.simulate(scene, model.NOMINAL, t).mass[0] + rng.normal(0, 3e-3, t.size)
    assert mass.min() < -4e-3  # the empty silo reads below zero
    lines = [f"w,water,4.3,,{ti:.3f},{1e3 * mi:.2f}" for ti, mi in zip(t, mass)]
    curve = load_curves(write(tmp_path, lines)).curves[0]
    assert curve.time[0] == pytest.approx(-0.03) and curve.mass.min() < -4e-3
    # and the model reads t < 0 as "not yet open": full and still
    res = model.simulate(scene, model.NOMINAL, curve.time[:1])
    assert res.flow_rate[0, 0] == 0 and res.mass[0, 0] == pytest.approx(model.initial_mass(scene, model.NOMINAL)[0])
