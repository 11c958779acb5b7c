"""The physics registry: each (kind, variant) owns its parameters, QoI
parameters, domain checks, initial mass and limits; a new variant is one
module plus one register call (the toy variant lives in tests/toy_variant.py)."""
import numpy as np
import pandas as pd
import pytest

from silo_uq import model
from silo_uq import priors as bundled_priors
import toy_variant
from silo_uq.cli import main
from silo_uq.uq.priors import known_parameters, load_priors, parse_priors


@pytest.fixture
def toy():
    model.registry.register("water", "toy", toy_variant)
    yield
    model.registry.unregister("water", "toy")


def test_the_paper_physics_is_registered_with_its_protocol():
    assert model.registry.kinds() == ("dry", "water", "mixture")
    assert model.registry.parameter_limits() == {"phi": (0.0, 1.0), "C": (0.0, np.inf), "k": (0.0, np.inf),
                                                 "Cd": (0.0, np.inf), "kozeny": (0.0, np.inf),
                                                 "beta": (0.0, np.inf), "jet_viscosity": (0.0, np.inf),
                                                 "jet_grains": (0.0, np.inf), "dilation": (0.0, 1.0),
                                                 "dilated_height": (0.0, np.inf)}
    assert model.registry.variants("mixture") == ("paper", "viscous_jet", "dilated_bed")
    assert model.registry.variants("water") == ("paper",)
    scene = model.Scene("mixture", 3.1e-3, 690e-6)
    lo, hi = scene.physics.scene_limits(scene)["beta"]
    assert hi == pytest.approx(model.mixture.beta_limit(scene)) and lo == 0
    # The a > 0 rule lives with the physics, and uq reads it from there.
    priors = load_priors()
    assert "beta must lie in" in priors.outside_reason(scene)
    assert priors.outside_reason(model.Scene("mixture", 4.3e-3, 250e-6)) == ""


def test_a_toy_variant_is_one_module_and_one_line(toy, tmp_path):
    scene = model.Scene("water", 4.3e-3, variant="toy")
    assert scene.parameters == ("Cd", "toy_loss") and scene.label().endswith("[toy]")
    assert scene != model.Scene("water", 4.3e-3)  # a scene is keyed by its whole description
    q = model.qoi(scene, {"Cd": 0.9, "toy_loss": 0.5})
    plain = model.qoi(model.Scene("water", 4.3e-3), {"Cd": 0.45})
    for name in ("t_empty", "q_initial"):
        assert q[name][0] == plain[name][0]
    bad = model.qoi(scene, {"Cd": 0.9, "toy_loss": np.array([0.5, 0.0, 2.0])})
    assert list(bad.valid) == [True, False, False] and "toy_loss" in bad.reason[2]
    assert "toy_loss" in known_parameters()
    # Through the command line: a priors file may name its parameter, calibrate fits it.
    text = open(str(bundled_priors.path())).read()
    text += '\n[toy_loss]\ndist = "uniform"\nlower = 0.3\nupper = 1.0\nsource = "toy"\n'
    (tmp_path / "p.toml").write_text(text)
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 250, 25))
    mass = model.simulate(scene, {"Cd": 0.9, "toy_loss": 0.7}, t).mass[0] + rng.normal(0, 3e-3, t.size)
    pd.DataFrame({"curve": "w", "scene": "water", "aperture_mm": 4.3, "grain_um": None, "time_s": t,
                  "mass_g": 1e3 * mass}).to_csv(tmp_path / "d.csv", index=False)
    out = tmp_path / "out"
    assert main(["calibrate", "--data", str(tmp_path / "d.csv"), "--priors", str(tmp_path / "p.toml"), "--variant",
                 "toy", "--max-steps", "2000", "--min-ess", "200", "--workers", "1", "--out", str(out)]) == 0
    summary = pd.read_csv(out / "summary.csv").set_index("parameter")
    assert set(summary.index) == {"Cd", "toy_loss", "sigma_water"}
    # Only the product is identified: it is recovered.
    from silo_uq.uq import posterior as post_io

    idata = post_io.load(out / "posterior.nc")
    product = (idata.posterior["Cd"] * idata.posterior["toy_loss"]).values.ravel()
    assert np.quantile(product, 0.01) < 0.63 < np.quantile(product, 0.99)
    assert post_io.study_of(idata).variant == "toy"


def test_the_registry_refuses_incomplete_entries_and_conflicting_limits():
    class Half:
        PARAMETERS = ("Cd",)

    with pytest.raises(ValueError, match="lacks"):
        model.registry.register("water", "half", Half)

    class Conflict:
        PARAMETERS = ("phi",)
        LIMITS = {"phi": (0.0, 2.0)}

    for name in ("NOMINAL", "QOI_PARAMETERS", "SETUP", "LIMIT_REASONS"):
        setattr(Conflict, name, {})
    Conflict.PINNED_QOI, Conflict.POINT_COST = "t_empty", 1.0
    for name in ("check", "scene_limits", "initial_mass", "qoi", "curve"):
        setattr(Conflict, name, staticmethod(lambda *a: None))
    with pytest.raises(ValueError, match="already registered with limits"):
        model.registry.register("dry", "conflict", Conflict)
    with pytest.raises(ValueError, match="no variant 'nothing'"):
        model.Scene("water", 4.3e-3, variant="nothing")
    with pytest.raises(ValueError, match="cannot be unregistered"):
        model.registry.unregister("water", "paper")


def test_priors_may_name_only_registered_parameters():
    with pytest.raises(Exception, match="unknown parameter"):
        parse_priors('[toy_loss]\ndist = "uniform"\nlower = 0.3\nupper = 1.0\nsource = "toy"\n')
