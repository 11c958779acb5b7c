"""Other ways to give the mass (SPEC §8.1): M/M0 (``mass_frac``) and the
mass that has left the silo (``discharged_g``), loaded, checked against the
scene, and compared by the likelihood with what was measured, through each
parameter set's own full-silo mass M0; and the unit trips a new user makes
(time in ms, the discharged mass given as mass_g)."""
import numpy as np
import pytest

from silo_uq import model
from silo_uq.uq.curves import DataError, nominal_initial_mass, parse_curves, to_mass, to_reading
from silo_uq.uq.likelihood import Likelihood
from silo_uq.uq.priors import load_priors, priors_from_tables

SCENE = model.Scene("dry", 4.3e-3, 250e-6)
TRUTH = dict(model.NOMINAL) | {"phi": 0.60}  # a fill looser than the paper's nominal 0.635


def readings(column, rng, t=np.linspace(0.0, 150.0, 40), noise_g=3.0):
    """A dry curve at TRUTH as ``column`` would read it (SI), with Gaussian noise."""
    mass = model.simulate(SCENE, TRUTH, t).mass[0] + rng.normal(0, noise_g * 1e-3, t.size)
    return t, to_reading(column, mass, model.initial_mass(SCENE, TRUTH)[0])


def csv_text(column, t, values):
    factor = 1.0 if column == "mass_frac" else 1e3
    rows = [f"c,dry,4.3,250,{ti:.6g},{factor * v:.15g}" for ti, v in zip(t, values)]
    return "\n".join([f"curve,scene,aperture_mm,grain_um,time_s,{column}", *rows]) + "\n"


@pytest.mark.parametrize("column", ["mass_frac", "discharged_g"])
def test_a_curve_in_another_mass_column_loads_with_its_readings(column):
    t, y = readings(column, np.random.default_rng(1))
    (curve,) = parse_curves(csv_text(column, t, y))
    assert curve.measured == column
    np.testing.assert_allclose(curve.reading, y, rtol=1e-7, atol=1e-9)
    # for tables and plots, the mass converted with the nominal full silo
    np.testing.assert_allclose(curve.mass, to_mass(column, y, nominal_initial_mass(SCENE)), rtol=1e-7, atol=1e-9)


def test_a_file_may_mix_the_mass_columns_by_curve_but_not_within_one():
    text = ("curve,scene,aperture_mm,grain_um,time_s,mass_g,mass_frac\n"
            "a,water,4.3,,0,790,\na,water,4.3,,30,400,\nb,water,4.3,,0,,1.0\nb,water,4.3,,30,,0.5\n")
    a, b = parse_curves(text)
    assert (a.measured, b.measured) == ("mass_g", "mass_frac")
    with pytest.raises(DataError, match="line 3, column mass_frac: curve 'a' gives its mass in mass_g on line 2"):
        parse_curves(text.replace("a,water,4.3,,30,400,", "a,water,4.3,,30,,0.5"))
    with pytest.raises(DataError, match="line 2: gives the mass twice"):
        parse_curves(text.replace("a,water,4.3,,0,790,", "a,water,4.3,,0,790,1.0"))
    with pytest.raises(DataError, match="missing column.*mass_g"):
        parse_curves("curve,scene,aperture_mm,grain_um,time_s\na,water,4.3,,0\n")


@pytest.mark.parametrize("column, scale, message", [
    ("mass_frac", 100.0, "is it in percent?"),
    ("discharged_g", 1e-3, "is the column in kg?"),
])
def test_another_mass_column_in_the_wrong_unit_is_refused_with_a_hint(column, scale, message):
    t, y = readings(column, np.random.default_rng(2))
    with pytest.raises(DataError, match=message):
        parse_curves(csv_text(column, t, scale * y))


@pytest.mark.parametrize("column, swapped, message", [
    ("mass_g", "discharged_g", "is this the discharged mass.*give it as discharged_g"),
    ("discharged_g", "mass_g", "is this the mass in the silo\\? give it as mass_g"),
])
def test_a_mass_given_in_the_other_direction_is_refused_with_the_right_column(column, swapped, message):
    """The discharged mass given as mass_g rises; the mass in the silo given
    as discharged_g falls: each is refused, naming the column to use."""
    t, y = readings(swapped, np.random.default_rng(3))
    with pytest.raises(DataError, match=message):
        parse_curves(csv_text(column, t, y))


def test_time_in_ms_is_refused_with_a_hint_judged_against_the_set_up():
    t, y = readings("mass_g", np.random.default_rng(4))
    with pytest.raises(DataError, match=r"column time_s: the curve spans 150000 s.*is the column in ms\?"):
        parse_curves(csv_text("mass_g", 1e3 * t, y))
    # a long recording of a small silo in seconds is not in ms: a bigger silo at the same 150 s span loads
    assert parse_curves(csv_text("mass_g", t, y))


def iid_priors(tare_mean=None):
    tables = load_priors().to_tables()
    if tare_mean is not None:
        tables["tare"] = {"per": "curve", "dist": "normal", "mean": tare_mean, "sd": 5.0, "source": "test"}
    return priors_from_tables(tables, "test")


@pytest.mark.parametrize("column", ["mass_frac", "discharged_g"])
def test_the_likelihood_compares_each_parameter_sets_own_full_silo_with_what_was_measured(column):
    """At any φ, the log-likelihood of the readings equals that of the mass
    curve they mean at that φ's own M0 (plus N·log M0 for M/M0, the
    Jacobian of the readings), tare included: so the likelihood, not a
    conversion at the nominal M0, decides φ."""
    t, y = readings(column, np.random.default_rng(5))
    (curve,) = parse_curves(csv_text(column, t, y))
    for tare_mean in (None, 4.0):
        priors = iid_priors(tare_mean)
        measured = Likelihood([curve], priors)
        for phi in (0.58, 0.60, 0.65):
            p = {k: np.array([v]) for k, v in (TRUTH | {"phi": phi, "sigma_dry": 3.0}).items()}
            m0 = model.initial_mass(SCENE, p)[0]
            as_mass = parse_curves(csv_text("mass_g", t, to_mass(column, y, m0)))
            # a tare T on the discharged reading is −T on the mass it means
            flipped = iid_priors(None if tare_mean is None else (-tare_mean if column == "discharged_g" else tare_mean))
            expected = Likelihood(list(as_mass), flipped)(p)[0]
            if column == "mass_frac":
                expected += t.size * np.log(m0)
            assert measured(p)[0] == pytest.approx(expected, rel=1e-9, abs=1e-6)


def test_a_normalized_curve_informs_phi_through_the_model_own_m0():
    """A curve of M/M0 of a fill at φ = 0.60: over a grid of φ the
    likelihood peaks near 0.60, not at the nominal 0.635 a conversion
    would have assumed."""
    t, y = readings("mass_frac", np.random.default_rng(6), noise_g=1.0)
    (curve,) = parse_curves(csv_text("mass_frac", t, y))
    phi = np.linspace(0.56, 0.66, 101)
    p = {k: np.full(phi.size, v) for k, v in (TRUTH | {"sigma_dry": 1.0}).items()} | {"phi": phi}
    best = phi[np.argmax(Likelihood([curve], iid_priors())(p))]
    assert abs(best - 0.60) < 0.01, best


@pytest.mark.parametrize("column", ["mass_frac", "discharged_g"])
def test_predictive_coverage_checks_what_was_read(column):
    """At the true parameters, the posterior-predictive bands of the readings
    (through each draw's M0; for M/M0 the noise divided by it) hold about
    95% of them."""
    from silo_uq.uq.propagation import predictive_coverage

    t, y = readings(column, np.random.default_rng(7), t=np.linspace(0.0, 200.0, 200))
    (curve,) = parse_curves(csv_text(column, t, y))
    n = 4000
    params = {k: np.full(n, v) for k, v in TRUTH.items()}
    table = predictive_coverage([curve], params, {"sigma_dry": np.full(n, 3.0)}, seed=1)
    assert 0.9 <= table["inside_95%"].iloc[0] <= 0.99
