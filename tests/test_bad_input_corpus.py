"""The bad-input corpus (tests/corpus): every malformed curve file and priors
file gets exit code 2, one line naming the problem, no traceback, and leaves
the output directory untouched; plus a fuzz test of the CSV loader."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from silo_uq.cli import main
from silo_uq.uq.curves import REQUIRED, DataError, parse_curves

CORPUS = Path(__file__).parent / "corpus"
EXPECTED = json.loads((CORPUS / "expected.json").read_text(encoding="utf-8"))


def snapshot(directory):
    return sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in directory.iterdir())


@pytest.fixture
def out(tmp_path):
    directory = tmp_path / "out"
    directory.mkdir()
    (directory / "earlier_result.csv").write_text("kept\n")
    return directory


def run(args, capsys):
    code = main(args)
    captured = capsys.readouterr()
    return code, captured.err


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED if n.endswith(".csv")))
def test_bad_curve_files(name, out, capsys):
    before = snapshot(out)
    code, err = run(["check-data", str(CORPUS / name)], capsys)
    assert code == 2 and EXPECTED[name] in err and len(err.strip().splitlines()) == 1, err
    assert str(CORPUS / name) in err  # the message names the file
    code, err = run(["calibrate", "--data", str(CORPUS / name), "--out", str(out)], capsys)
    assert code == 2 and EXPECTED[name] in err
    assert snapshot(out) == before


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED if n.endswith(".toml")))
def test_bad_priors_files(name, out, capsys):
    before = snapshot(out)
    for command in (["sobol"], ["calibrate"], ["study"]):
        code, err = run([*command, "--priors", str(CORPUS / name), "--out", str(out)], capsys)
        assert code == 2 and EXPECTED[name] in err and len(err.strip().splitlines()) == 1, (command, err)
    assert snapshot(out) == before


def test_the_corpus_is_large_enough():
    assert len(EXPECTED) >= 25 and all((CORPUS / n).is_file() for n in EXPECTED)


def test_a_50_mb_file_is_refused(tmp_path, out, capsys):
    big = tmp_path / "big.csv"
    row = "c1,dry,4.3,250,0,1000\n"
    with open(big, "w") as fh:
        fh.write(",".join(REQUIRED) + "\n")
        fh.write(row * (50 * 2**20 // len(row)))
    code, err = run(["check-data", str(big)], capsys)
    assert code == 2 and "far larger than digitized curves" in err


def test_no_traceback_from_a_real_process(out):
    proc = subprocess.run([sys.executable, "-m", "silo_uq", "calibrate", "--data", str(CORPUS / "binary.csv"),
                           "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "NUL bytes" in proc.stderr


CSV_CELLS = st.one_of(st.sampled_from(["", "dry", "water", "mixture", "4.3", "250", "nan", "-1", "1e308", "0",
                                       "x", "c1", "12,5", '"'] ), st.text(max_size=6))


@settings(max_examples=400, deadline=None)
@given(st.one_of(
    st.text(max_size=300),
    st.lists(st.lists(CSV_CELLS, min_size=1, max_size=8), min_size=0, max_size=8).map(
        lambda rows: "\n".join([",".join(REQUIRED)] + [",".join(r) for r in rows])),
))
def test_fuzz_the_csv_loader(text):
    """Whatever the text, the loader returns curves or raises DataError."""
    try:
        curves = parse_curves(text, "fuzz.csv")
    except DataError as exc:
        assert str(exc).startswith("fuzz.csv")
    else:
        assert all(len(c) >= 2 for c in curves)
