"""Progress in logs (issue 14, item 7): a line every few seconds when stderr
is not a terminal, with the step, tau, R-hat, the ESS so far and an ETA
from the convergence estimate (not from the step budget)."""
import io
import os
import re
import subprocess
import sys
import time

import pytest

from silo_uq.progress import Progress


def test_a_log_gets_a_line_per_interval_with_the_eta_of_the_current_total(monkeypatch):
    monkeypatch.setenv("SILO_UQ_PROGRESS_SECONDS", "0.2")
    stream = io.StringIO()  # not a terminal
    bar = Progress("MCMC", 20000, "step", stream=stream, start="at most 20,000 steps")
    bar.update(50, 1000, tau="3.0")
    time.sleep(0.25)
    bar.update(100, 1000, tau="3.1")  # 50 steps in 0.25 s: 900 more take ~4.5 s
    bar.update(150, 1000, tau="3.2")  # within the interval: no line
    bar.close()  # ... but the last update is printed at the end
    lines = stream.getvalue().splitlines()
    assert lines[0] == "MCMC: at most 20,000 steps" and len(lines) == 4
    assert lines[1].startswith("MCMC: step 50/1,000, tau 3.0") and lines[1].endswith("ETA ?")
    eta = int(re.search(r"ETA (\d+)s$", lines[2]).group(1))
    assert lines[2].startswith("MCMC: step 100/1,000, tau 3.1") and 3 <= eta <= 5
    assert lines[3].startswith("MCMC: step 150/1,000, tau 3.2")


@pytest.fixture(scope="module")
def small_data(tmp_path_factory):
    from test_any_silo import curve_rows, write_data

    return write_data(tmp_path_factory.mktemp("progress") / "d.csv", curve_rows(kinds=("water", "dry"), points=15))


def _stderr_of(args, tmp_path):
    env = os.environ | {"SILO_UQ_PROGRESS_SECONDS": "0"}
    proc = subprocess.run([sys.executable, "-m", "silo_uq", *args], capture_output=True, text=True, env=env,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    return proc.stderr.splitlines()


def test_calibrate_writes_progress_lines_to_a_log(tmp_path, small_data):
    # a high --min-ess, so that the chain runs through several checks (at 1000 a small dataset converges by step 150)
    lines = _stderr_of(["calibrate", "--data", str(small_data), "--max-steps", "20000", "--min-ess", "3000",
                        "--out", str(tmp_path / "cal")], tmp_path)
    form = re.compile(r"MCMC: step ([\d,]+)/([\d,]+), tau [\d.]+, R-hat [\d.]+, ESS \d+, \S+ elapsed, ETA \S+$")
    steps = [tuple(int(g.replace(",", "")) for g in m.groups()) for m in map(form.match, lines) if m]
    assert lines[0].startswith("MCMC: at most 20,000 steps") and len(steps) >= 3
    final = steps[-1][0]
    assert steps[-1] == (final, final)  # converged: the expected total is the step reached
    assert all(total <= 4 * final for _, total in steps[len(steps) // 3:])  # not the 20,000-step budget


def test_sobol_writes_progress_lines_to_a_log(tmp_path, small_data):
    lines = _stderr_of(["sobol", "--data", str(small_data), "--n", "256", "--n-max", "256", "--out", str(tmp_path / "s")], tmp_path)
    runs = [line for line in lines if re.match(r"Sobol QoIs: run \d+/\d+, \S+ elapsed, ETA \S+$", line)]
    assert lines[0].startswith("Sobol QoIs: ") and runs and runs[-1].startswith("Sobol QoIs: run ")
    done, total = map(int, re.match(r"Sobol QoIs: run (\d+)/(\d+)", runs[-1]).groups())
    assert done == total
