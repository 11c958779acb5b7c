"""One path from a study to its files: the command line and the Python API
run the same stages (silo_uq.workflow) and write the same bytes; the API
checks its inputs as the CLI does; a move schedule is handed in and is part
of the chain's fingerprint; an unusable --out is refused before any work."""
import os
import subprocess
import sys
import time
from pathlib import Path

import emcee
import numpy as np
import pytest

import silo_uq as su
from silo_uq import model
from silo_uq.cli import main
from silo_uq.uq import sampler
from silo_uq.uq.study import Study

WATER = "water-D4.3"


@pytest.fixture(scope="module")
def water_file(tmp_path_factory):
    """The bundled SYNTHETIC water curve alone, as a curve file."""
    lines = su.bundled_data_path().read_text(encoding="utf-8").splitlines()
    keep = [x for x in lines if x.startswith(("#", "curve")) or x.startswith(f"{WATER},")]
    path = tmp_path_factory.mktemp("data") / "water.csv"
    path.write_text("\n".join(keep) + "\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def both_ways(water_file, tmp_path_factory):
    """calibrate and propagate run by the command line into A and by the API into B."""
    root = tmp_path_factory.mktemp("parity")
    a, b = root / "A", root / "B"
    common = ["--data", str(water_file), "--seed", "7", "--max-steps", "1000", "--min-ess", "200", "--workers", "1"]
    assert main(["calibrate", *common, "--out", str(a)]) == 0
    assert main(["propagate", "--posterior", str(a / "posterior.nc"), "--draws", "200", "--band-draws", "50",
                 "--workers", "1", "--out", str(a)]) == 0
    fit = su.calibrate(water_file, seed=7, max_steps=1000, min_ess=200, progress=False)
    fit.write(b)
    su.propagate(fit, draws=200, band_draws=50).write(b)
    return a, b, fit


@pytest.mark.parametrize("name", ["summary.csv", "qoi.csv", "claims.csv", "coverage.csv"])
def test_the_command_and_the_api_write_byte_identical_tables(both_ways, name):
    a, b, _ = both_ways
    assert (a / name).read_bytes() == (b / name).read_bytes()


def test_the_api_writes_the_files_and_attributes_the_command_writes(both_ways):
    a, b, fit = both_ways
    import arviz as az

    from_cli, from_api = az.from_netcdf(str(a / "posterior.nc")), az.from_netcdf(str(b / "posterior.nc"))
    assert set(from_api.attrs) == set(from_cli.attrs) and from_api.attrs["seed"] == 7
    assert {p.name for p in b.iterdir()} <= {p.name for p in a.iterdir()}
    assert (b / "calibration.html").stat().st_size > 1000 and isinstance(fit, su.Calibration)


def test_sobol_of_the_command_and_the_api_are_the_same_bytes(tmp_path):
    args = ["--scenes", "water:5,dry:4.3:250", "--qoi", "t_empty", "--n", "256", "--n-max", "256", "--seed", "3",
            "--no-time-resolved", "--workers", "1"]
    assert main(["sobol", *args, "--out", str(tmp_path / "A")]) == 0
    result = su.sobol("water:5,dry:4.3:250", qoi="t_empty", n=256, n_max=256, seed=3, time_resolved=False,
                      progress=False)
    result.write(tmp_path / "B")
    for name in ("sobol.csv", "sobol_runs.csv"):
        assert (tmp_path / "A" / name).read_bytes() == (tmp_path / "B" / name).read_bytes()
    assert set(result.indices.parameter) == {"Cd", "C", "k"}


def test_a_move_schedule_is_handed_in_as_emcee_takes_it(water_file):
    fit = su.calibrate(water_file, seed=2, max_steps=3000, min_ess=200, moves=[(emcee.moves.StretchMove(), 1.0)],
                       progress=False)
    assert fit.converged
    cd = fit.summary.set_index("parameter").loc["Cd"]
    assert 0.85 < cd["mean"] < 0.95 and cd.r_hat < 1.02  # the generator's C_d is 0.9
    default = su.calibrate(water_file, seed=2, max_steps=3000, min_ess=200, progress=False)
    assert abs(default.summary.set_index("parameter").loc["Cd", "mean"] - cd["mean"]) < 4 * cd["sd"]


def test_the_fingerprint_of_a_chain_includes_its_move_schedule(water_file, tmp_path):
    stretch = [(emcee.moves.StretchMove(), 1.0)]
    walk = [(emcee.moves.StretchMove(), 0.5), (emcee.moves.DEMove(), 0.5)]
    assert sampler.describe_moves(stretch) != sampler.describe_moves(walk)
    assert sampler.describe_moves(None) != sampler.describe_moves(stretch)
    store = tmp_path / "chain.h5"
    curves = su.read_curves(water_file)
    su.calibrate(curves, seed=1, max_steps=100, min_ess=1e6, moves=stretch, store=store, progress=False)
    with pytest.warns(su.workflow.Note, match="starting a new chain"):  # never resumed under another kernel
        fit = su.calibrate(curves, seed=1, max_steps=100, min_ess=1e6, moves=walk, store=store, progress=False)
    assert fit.result.resumed_from == 0
    again = su.calibrate(curves, seed=1, max_steps=150, min_ess=1e6, moves=walk, store=store, progress=False)
    assert again.result.resumed_from == 100


MIXTURE = su.Scene("mixture", 4.3e-3, 250e-6)
PARAMS = {"phi": 0.63, "Cd": 0.9, "kozeny": 180.0, "beta": 5.9}


@pytest.mark.parametrize("call, words", [
    (lambda: su.simulate(MIXTURE, {**{k: v for k, v in PARAMS.items() if k != "phi"}, "ph": 0.6}, [0.0]),
     "unknown parameter 'ph' for a mixture scene (did you mean 'phi'?)"),
    (lambda: su.simulate(MIXTURE, {k: v for k, v in PARAMS.items() if k != "beta"}, [0.0]), "needs beta"),
    (lambda: su.simulate("mixture", PARAMS, [0.0]), "simulate takes one scene; 'mixture' names 16"),
    (lambda: su.simulate("mixture:4.3", PARAMS, [0.0]), "a mixture scene is written mixture:D_mm:d_um"),
    (lambda: su.simulate(su.Scene("water", 5e-3), {"Cd": 0.9, "C": 0.58}, [0.0]), "unknown parameter 'C'"),
    (lambda: su.Scene("mixture", 4.3, 250e-6), "4.3 looks like mm, i.e. 0.0043 m"),
    (lambda: su.Scene("mixture", 4.3e-3, 250), "250 looks like µm"),
    (lambda: su.sobol("mixture:4.3", qoi="t_surge"), "a mixture scene is written"),
    (lambda: su.sobol(MIXTURE, qoi="t_sruge"), "unknown t_sruge"),
    (lambda: su.calibrate(su.curves_frame(su.read_curves(su.bundled_data_path())).drop(columns="time_s")),
     "time_s"),
    (lambda: su.measure_surge(su.curves_frame(su.read_curves(su.bundled_data_path())).assign(aperture_mm="x")),
     "aperture_mm"),
    (lambda: su.compare(su.bundled_data_path(), variants=["paper", "viscous_jeet"]), "unknown variant 'viscous_jeet'"),
])
def test_the_api_refuses_bad_input_with_one_message_naming_it(call, words):
    with pytest.raises(ValueError) as caught:
        call()
    assert words in str(caught.value)


@pytest.mark.parametrize("call, words", [
    (lambda: su.calibrate(42), "curves must be a curve file's path, a DataFrame"),
    (lambda: su.calibrate(su.bundled_data_path(), priors=3.0), "priors must be a priors file's path or a PriorSet"),
    (lambda: su.propagate("posterior.nc"), "propagate takes the Calibration"),
    (lambda: su.sobol([4.3e-3]), "a scene must be a Scene or a text"),
    (lambda: su.simulate(MIXTURE, [0.6, 0.9], [0.0]), "params must be a dict"),
    (lambda: su.study(curves=3), "curves must be a curve file's path"),
    (lambda: su.measure_surge(su.bundled_data_path(), priors=["paper.toml"]), "priors must be a priors file's path"),
])
def test_the_api_refuses_a_wrong_type_naming_what_it_takes(call, words):
    with pytest.raises(TypeError, match=words):
        call()


def test_a_scene_as_text_is_accepted_on_purpose():
    frame = su.simulate("mixture:4.3:250", PARAMS, np.linspace(0, 50, 6))
    np.testing.assert_array_equal(frame.mass_g, su.simulate(MIXTURE, PARAMS, np.linspace(0, 50, 6)).mass_g)


COMMANDS = {
    "simulate": ["simulate", "--scene", "water", "--aperture-mm", "5"],
    "sobol": ["sobol", "--scenes", "water:5", "--n", "256", "--n-max", "256"],
    "calibrate": ["calibrate"],
    "propagate": ["propagate", "--posterior", "posterior.nc"],
    "study": ["study"],
    "surge": ["surge"],
    "compare": ["compare"],
    "bench": ["bench"],
}


def _unusable_outs(tmp_path):
    """An --out that is a file, and one below a folder nobody can write to."""
    a_file = tmp_path / "results.txt"
    a_file.write_text("keep me\n")
    outs = [(a_file, "is a file, not a folder")]
    if os.geteuid() != 0:  # root writes through a read-only mode; a read-only file system refuses everyone
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o555)
        outs.append((locked / "out", "cannot be written to"))
    outs.append((Path("/proc/self/silo-uq-out"), "cannot be written to"))  # no one creates a folder there
    return outs


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_an_unusable_out_is_refused_before_any_work(command, tmp_path):
    for out, words in _unusable_outs(tmp_path):
        before = sorted(p.name for p in tmp_path.rglob("*"))
        started = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "silo_uq", *COMMANDS[command], "--out", str(out)],
                              cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr
        assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert time.perf_counter() - started < 30  # nothing was computed first
        assert sorted(p.name for p in tmp_path.rglob("*")) == before
    assert (tmp_path / "results.txt").read_text() == "keep me\n"


def test_the_study_of_the_api_is_one_object_through_every_stage():
    study = Study(None, su.load_priors(None), scenes=(su.Scene("water", 5e-3),), seed=1, workers=1)
    result = su.workflow.run_sobol(study, su.workflow.SobolOptions(qois=("t_empty",), n=256, n_max=256,
                                                                   time_resolved=False), progress=False)
    assert result.study is study and list(result.indices.parameter) == ["Cd"]
    assert result.indices.ST.iloc[0] == pytest.approx(1.0)
    with pytest.raises(AttributeError):
        result.indices = None  # frozen: later stages cannot change what an earlier one computed
    assert model.registry.physics("mixture").PINNED_QOI == "t_surge"


def test_the_pages_show_the_95_percent_interval_to_its_own_precision(both_ways):
    """Every interval on the pages is 95% (the summary's too, not ArviZ's 94% HDI), and
    each is written to its own width, so its bounds never print as one number."""
    from silo_uq.reports.page import interval_cells, to_precision
    from silo_uq.reports.pages.calibration import summary_table

    _, b, fit = both_ways
    table = summary_table(fit).set_index("parameter")
    cd = fit.idata.posterior["Cd"].values.ravel()
    assert table.loc["Cd", "q2.5"] == pytest.approx(np.quantile(cd, 0.025))
    assert table.loc["Cd", "q97.5"] == pytest.approx(np.quantile(cd, 0.975))
    assert "hdi_3%" not in table and "hdi_3%" in fit.summary
    cells = interval_cells(table.reset_index()).set_index("parameter")
    assert cells.loc["Cd", "q2.5"] != cells.loc["Cd", "q97.5"] != cells.loc["Cd", "mean"]
    html = (b / "calibration.html").read_text()
    assert "the 95% interval q2.5 to q97.5" in html and "94% HDI)" not in html.split("summary.csv gives")[0]
    assert to_precision(460.114, 0.808) == "460.11" and to_precision(269.4, 30.0) == "269"
    assert to_precision(0.0014487, 3.3e-6) == "0.0014487" and to_precision(4031.2, 900.0) == "4,031"


def test_the_correlation_table_puts_strong_pairs_in_bold():
    import pandas as pd

    from silo_uq.reports.page import table_html
    from silo_uq.reports.pages.calibration import correlations

    rng = np.random.default_rng(0)
    a = rng.standard_normal(4000)
    samples = np.column_stack([a, a + 0.3 * rng.standard_normal(4000), rng.standard_normal(4000)])
    result = type("Result", (), {"names": ("phi", "kozeny", "Cd"), "samples": samples[:, None, :]})
    html = table_html(correlations(result))
    assert html.count("<b>") == 2  # phi-kozeny and kozeny-phi, never the diagonal or Cd
    assert "<td><b>0.957</b></td>" in html and "<td>1</td>" in html
    plain = pd.DataFrame({"x": [1.5, np.nan], "n": [3, 4]})
    assert table_html(plain).count("<b>") == 0 and "<td>—</td>" in table_html(plain)


def test_a_posterior_of_one_free_parameter_calibrates_and_reports(tmp_path):
    """A water record with its own mass_sd_g and C_d the only free parameter: the
    proposals' covariance and the pages' correlations are 1 x 1, not 0-d."""
    scene = su.Scene("water", 9e-3, silo_diameter=0.218, fill_liquid=0.30)
    t = np.linspace(0.0, 50.0, 21)
    mass = su.model.simulate(scene, {"Cd": 0.6}, t).mass[0] * 1e3
    noisy = mass + np.random.default_rng(1).normal(0.0, 20.0, t.size)
    rows = [f"lab,water,9,,{ti:.2f},{mi:.1f},20,218,30" for ti, mi in zip(t, noisy)]
    data = tmp_path / "lab.csv"
    data.write_text("# SYNTHETIC: one-parameter test record\ncurve,scene,aperture_mm,grain_um,time_s,mass_g,mass_sd_g,"
                    "silo_diameter_mm,fill_liquid_cm\n" + "\n".join(rows) + "\n")
    priors = tmp_path / "cd.toml"
    priors.write_text('[Cd]\ndist = "uniform"\nlower = 0.4\nupper = 1.0\nsource = "test"\n')
    out = tmp_path / "study"
    assert main(["study", "--data", str(data), "--priors", str(priors), "--max-steps", "2000", "--min-ess", "400",
                 "--sobol-n-max", "256", "--draws", "100", "--workers", "1", "--out", str(out)]) == 0
    import pandas as pd

    summary = pd.read_csv(out / "summary.csv").set_index("parameter")
    assert list(summary.index) == ["Cd"] and summary.loc["Cd", "r_hat"] < 1.01
    assert abs(summary.loc["Cd", "mean"] - 0.6) < 4 * summary.loc["Cd", "sd"]
    assert "Posterior correlations" in (out / "calibration.html").read_text()
