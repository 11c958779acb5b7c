"""What a new user trips on in import-wpd and the commands' help: each
silent mistake is refused with a hint in the flags a user types."""
import numpy as np
import pytest

from silo_uq.cli import main
from silo_uq.uq.curves import load_curves

MIXTURE = ["--scene", "mixture", "--aperture-mm", "4.3", "--grain-um", "250"]


def _export(path, ys, xs=None):
    xs = np.linspace(0, 50, len(ys)) if xs is None else xs
    path.write_text("".join(f"{x:g},{y:g}\n" for x, y in zip(xs, ys)), encoding="utf-8")
    return path


def _refused(args, capsys, words):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1, err


def test_a_normalized_export_declared_in_kg_is_refused_with_the_frac_hint(tmp_path, capsys):
    export = _export(tmp_path / "fig2a.csv", np.linspace(1.0, 0.02, 12))
    target = tmp_path / "curves.csv"
    _refused(["import-wpd", str(export), *MIXTURE, "--y-unit", "kg", "--curve", "a", "--to", str(target)], capsys,
             "as M/M0 does, but in kg that is 1000 g for a silo that holds about 1207 g: give --y-unit frac")
    assert not target.exists()
    assert main(["import-wpd", str(export), *MIXTURE, "--y-unit", "frac", "--curve", "a", "--to", str(target)]) == 0
    water = _export(tmp_path / "water.csv", np.linspace(0.79, 0.0, 12))  # a real kg curve below 1 kg is a mass
    assert main(["import-wpd", str(water), "--scene", "water", "--aperture-mm", "4.3", "--y-unit", "kg",
                 "--curve", "w", "--to", str(target)]) == 0
    assert load_curves(target).curves[1].mass[0] == pytest.approx(0.79)


def test_the_same_points_under_a_new_id_are_refused_unless_allowed(tmp_path, capsys):
    export = _export(tmp_path / "fig.csv", np.linspace(1.0, 0.05, 10))
    target = tmp_path / "curves.csv"
    base = ["import-wpd", str(export), *MIXTURE, "--y-unit", "frac", "--to", str(target)]
    assert main([*base, "--curve", "a"]) == 0
    before = target.read_bytes()
    _refused([*base, "--curve", "b"], capsys, "already has these 10 points as curve 'a'")
    assert target.read_bytes() == before
    assert main([*base, "--curve", "b", "--allow-duplicate"]) == 0
    assert [c.id for c in load_curves(target)] == ["a", "b"]


def test_the_hints_name_the_flags_a_user_types(tmp_path, capsys):
    target = tmp_path / "curves.csv"
    grams = _export(tmp_path / "kg.csv", np.linspace(1.2, 0.01, 12) * 1e-3)  # a kg curve read as grams
    _refused(["import-wpd", str(grams), *MIXTURE, "--curve", "a", "--to", str(target)], capsys, "give --y-unit kg")
    rising = _export(tmp_path / "out.csv", np.linspace(0.0, 1000.0, 12))
    _refused(["import-wpd", str(rising), *MIXTURE, "--curve", "a", "--to", str(target)], capsys,
             "give --y-unit discharged-g")
    assert main(["import-wpd", str(rising), *MIXTURE, "--y-unit", "discharged-g", "--curve", "a",
                 "--to", str(target)]) == 0
    assert load_curves(target).curves[0].measured == "discharged_g"
    _refused(["import-wpd", str(rising), "--scene", "mixture", "--aperture-mm", "4.3", "--curve", "b",
              "--to", str(target)], capsys, "give --grain-um (the grain diameter in µm) for a mixture curve")


def test_a_semicolon_export_names_the_separator_and_the_decimal_comma(tmp_path, capsys):
    export = tmp_path / "semi.csv"
    export.write_text("5,1873;0,96203\n10,2;0,9\n", encoding="utf-8")
    _refused(["import-wpd", str(export), *MIXTURE, "--curve", "a", "--to", str(tmp_path / "c.csv")], capsys,
             "separated by ';' and the numbers have decimal commas")


def test_a_to_that_is_not_a_curve_file_is_named(tmp_path, capsys):
    export = _export(tmp_path / "fig.csv", np.linspace(1.0, 0.05, 10))
    target = tmp_path / "notes.json"
    target.write_text('{"x": 1}\n', encoding="utf-8")
    assert main(["import-wpd", str(export), *MIXTURE, "--y-unit", "frac", "--curve", "a", "--to", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"silo-uq: error: {target}") and "fig.csv" not in err
    assert target.read_text() == '{"x": 1}\n'


def test_replace_says_it_replaced(tmp_path, capsys):
    export = _export(tmp_path / "fig.csv", np.linspace(1.0, 0.05, 10))
    target = tmp_path / "curves.csv"
    args = ["import-wpd", str(export), *MIXTURE, "--y-unit", "frac", "--curve", "a", "--to", str(target)]
    assert main(args) == 0 and "appended 10 points" in capsys.readouterr().out
    assert main([*args, "--replace"]) == 0
    assert capsys.readouterr().out.startswith("replaced the points of curve 'a' with 10 points")


def test_help_and_messages_read_cleanly(tmp_path, capsys):
    from silo_uq.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices  # noqa: SLF001
    assert "%%" not in commands["surge"].format_help()
    simulate = commands["simulate"].format_help()
    assert "--jet-viscosity" in simulate and "--jet_viscosity" not in simulate
    assert main(["simulate", "--scene", "water", "--aperture-mm", "5", "--out", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    assert "t_surge" not in out and "t_empty = " in out
    assert main(["simulate", "--scene", "mixture", "--aperture-mm", "6.3", "--grain-um", "100", "--variant",
                 "viscous_jet", "--jet-viscosity", "1.5", "--out", str(tmp_path / "j")]) == 0
    assert "t_surge = " in capsys.readouterr().out


def test_check_data_and_calibrate_agree_under_the_observation_model(tmp_path, capsys):
    from pathlib import Path

    from silo_uq import priors as bundled

    data = tmp_path / "rep.csv"
    data.write_text("curve,scene,aperture_mm,grain_um,time_s,mass_g\nc,water,4.3,,0,786\nc,water,4.3,,0,786\n"
                    "c,water,4.3,,10,500\nc,water,4.3,,20,250\n", encoding="utf-8")
    assert main(["check-data", str(data)]) == 0
    assert "all valid under the iid noise model" in capsys.readouterr().out
    gauge = Path(str(bundled.path("gauge.toml")))
    _refused(["check-data", str(data), "--priors", str(gauge)], capsys,
             "under the ou noise model of")
    _refused(["calibrate", "--data", str(data), "--priors", str(gauge), "--out", str(tmp_path / "c")], capsys,
             "two points at t = 0 s")  # the same refusal, from calibrate
    short = tmp_path / "two.csv"
    short.write_text("curve,scene,aperture_mm,grain_um,time_s,mass_g\nc,water,4.3,,0,786\nc,water,4.3,,10,500\n",
                     encoding="utf-8")
    assert main(["check-data", str(short)]) == 0
    assert "note: c: 2 points; `silo-uq surge` needs 4 to measure a water curve" in capsys.readouterr().out
