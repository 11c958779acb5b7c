import pytest

from silo_uq import model


def test_parameters_are_only_what_each_kind_needs():
    assert model.Scene("dry", 4.3e-3, 250e-6).parameters == ("phi", "C", "k")
    assert model.Scene("water", 4.3e-3).parameters == ("Cd",)
    assert model.Scene("mixture", 4.3e-3, 250e-6).parameters == ("phi", "Cd", "kozeny", "beta")


def test_defaults_are_the_papers_setup_and_overridable():
    s = model.Scene("mixture", 4.3e-3, 250e-6)
    assert (s.silo_diameter, s.fill_liquid, s.fill_grains) == (0.044, 0.52, 0.26)
    assert (s.rho_grain, s.rho_liquid, s.viscosity, s.g) == (2660.0, 1000.0, 1.0e-3, 9.81)
    t = model.Scene("mixture", 4.3e-3, 250e-6, fill_liquid=0.4, viscosity=2e-3, g=1.62)
    assert (t.fill_liquid, t.viscosity, t.g) == (0.4, 2e-3, 1.62)


@pytest.mark.parametrize(
    "args, kwargs, words",
    [
        (("sand", 4.3e-3, 250e-6), {}, "unknown scene kind"),
        (("mixture", -4.3e-3, 250e-6), {}, "aperture"),
        (("mixture", 4.3e-3), {}, "needs a grain size"),
        (("dry", 4.3e-3), {}, "needs a grain size"),
        (("water", 4.3e-3, 250e-6), {}, "no grain size"),
        (("dry", float("nan"), 250e-6), {}, "aperture"),
        (("mixture", 4.3e-3, 250e-6), {"viscosity": 0.0}, "viscosity"),
        (("water", 0.05), {}, "smaller than the silo"),
        (("mixture", 4.3e-3, 250e-6), {"fill_liquid": 0.2}, "fill_liquid"),
        (("dry", "wide", 250e-6), {}, "aperture"),
    ],
)
def test_invalid_definitions_raise_value_error(args, kwargs, words):
    with pytest.raises(ValueError, match=words):
        model.Scene(*args, **kwargs)


def test_paper_grid_sizes():
    assert len(model.paper_grid("dry")) == 16
    assert len(model.paper_grid("mixture")) == 16
    assert len(model.paper_grid("water")) == 4
