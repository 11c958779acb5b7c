"""The documentation a user reads: a short README whose command table is the
command line's, examples that run as written, a wheel without the
benchmarks, and no development history where a user reads."""
import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from silo_uq.cli import build_parser

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _commands():
    parser = build_parser()
    return parser._subparsers._group_actions[0].choices  # noqa: SLF001  (argparse keeps them there)


def _table_rows():
    """(command, its flags) of each row of the README's command table."""
    rows = {}
    for line in README.splitlines():
        found = re.match(r"\| `silo-uq ([a-z-]+)([^`]*)` \|", line)
        if found:
            rows[found.group(1)] = set(re.findall(r"--[a-z][a-z-]*", found.group(2)))
    return rows


def test_the_readme_is_short():
    assert len(README.splitlines()) <= 200


def test_every_command_is_in_the_readme_table_and_every_flag_there_exists():
    rows, commands = _table_rows(), _commands()
    assert set(rows) == set(commands)
    for name, flags in rows.items():
        known = {s for action in commands[name]._actions for s in action.option_strings}  # noqa: SLF001
        assert flags <= known, (name, flags - known)
        required = {a.option_strings[0] for a in commands[name]._actions if a.required and a.option_strings}  # noqa: SLF001
        assert required <= flags, (name, required - flags)  # the flags a user cannot do without


def test_the_wheel_holds_silo_uq_alone(tmp_path):
    import shutil

    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    source = tmp_path / "src"  # the tracked files alone: no build folder of an earlier install
    for name in tracked:
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / name, source / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(tmp_path), str(source)], check=True, capture_output=True, timeout=300)
    wheel, = tmp_path.glob("silo_uq-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"silo_uq"}
    assert not [n for n in names if "/benchmarks/" in n or n.startswith("benchmarks/")]
    assert "silo_uq/priors/paper.toml" in names and "silo_uq/data/synthetic_paper.csv" in names


def _docs_examples():
    for page in sorted((ROOT / "docs").rglob("*.md")):
        if "_build" in page.parts or "_include" in page.parts:
            continue
        for i, block in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), re.S)):
            yield pytest.param(block, id=f"{page.relative_to(ROOT / 'docs')}-{i}")


@pytest.mark.parametrize("block", list(_docs_examples()))
def test_the_docs_examples_run_as_written(block, tmp_path):
    (tmp_path / "example.py").write_text(block, encoding="utf-8")
    proc = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={"MPLBACKEND": "Agg", **__import__("os").environ})
    assert proc.returncode == 0, proc.stderr


def test_no_development_history_where_a_user_reads():
    sources = [ROOT / "README.md", *(ROOT / "docs").rglob("*.md"), *(ROOT / "docs").rglob("*.rst")]
    sources += [p for folder in ("model", "uq", "reports", "silo_uq", "priors") for p in (ROOT / folder).rglob("*")
                if p.suffix in (".py", ".toml")]
    for path in sources:
        if "_build" in path.parts or "_include" in path.parts or "_generated" in path.parts:
            continue
        text = path.read_text(encoding="utf-8")
        assert not re.search(r"\bsessions?\b", text, re.I), path
        assert "SPEC" not in text, path  # the contract lives outside the repository; the docs are the reference


def test_the_api_examples_run():
    import doctest

    import matplotlib

    import silo_uq
    import silo_uq.api

    import silo_uq.model.scene
    import silo_uq.uq.curves
    import silo_uq.uq.measured
    import silo_uq.uq.priors
    import silo_uq.workflow

    matplotlib.use("Agg")
    failed = attempted = 0
    for module in (silo_uq.api, silo_uq.model.scene, silo_uq.uq.priors, silo_uq.uq.curves, silo_uq.uq.measured, *(getattr(silo_uq.workflow, name) for name in
                   ("calibration", "propagation", "sensitivity", "surge", "comparison", "study"))):
        result = doctest.testmod(module, extraglobs={"su": silo_uq}, optionflags=doctest.NORMALIZE_WHITESPACE)
        failed, attempted = failed + result.failed, attempted + result.attempted
    assert failed == 0 and attempted >= 20


def test_the_validation_page_shows_a_list_of_runs_as_one_list_per_figure():
    """A benchmark summary's runs (one per seed, say) appear as one row per number they all give; a number
    some run lacks, and a list inside a run, are left out; the lab-like sampler's summary is shown whole."""
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import make_validation
    finally:
        sys.path.remove(str(ROOT / "docs"))
    runs = [{"seed": 1, "seconds": 2.5, "only_here": 1, "each": [1, 2]}, {"seed": 2, "seconds": 30.25, "each": [3]}]
    assert make_validation._scalars({"set": {"median": 3.0, "runs": runs}}) == [
        ("set.median", "3"), ("set.runs.seed", "1, 2"), ("set.runs.seconds", "2.5, 30.25")]
    summary = ROOT / "benchmarks" / "results" / "lablike_sampler.json"
    rows = make_validation._summary(summary, make_validation.SUMMARY_ROWS[summary.name]).splitlines()[2:]
    assert len(rows) == len(make_validation._scalars(json.loads(summary.read_text())))
