import math

import numpy as np
import pytest
from scipy import stats

from silo_uq import priors as bundled
from silo_uq import model
from silo_uq.uq.priors import PriorsError, load_priors, parse_priors

BASE = """
[phi]
dist = "truncnorm"
mean = 0.635
sd = 0.018
lower = 0.55
upper = 0.70
source = "paper Fig. 6"
"""


def test_bundled_priors_cover_every_parameter_with_a_source():
    p = load_priors()
    assert set(model.registry.parameter_limits()) <= set(p.names)
    assert {"sigma_dry", "sigma_water", "sigma_mixture"} <= set(p.names)
    assert all(len(s) > 10 for s in p.sources.values())
    assert bundled.path().is_file()


def test_fixed_parameters_are_held_constant():
    p = parse_priors(BASE + '\n[Cd]\ndist = "fixed"\nvalue = 0.9\nsource = "paper Fig. 2c"\n')
    assert p.names == ("phi",) and p.fixed == {"Cd": 0.9}
    params = p.as_params(np.array([[0.6], [0.65]]))
    assert params["Cd"].tolist() == [0.9, 0.9] and params["phi"].tolist() == [0.6, 0.65]


def _table(dist, **args):
    body = "\n".join(f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v}" for k, v in args.items())
    return parse_priors(f'[beta]\ndist = "{dist}"\n{body}\nsource = "test"\n').free["beta"]


CASES = [
    ("uniform", dict(lower=5.3, upper=6.5), lambda x: np.where((x >= 5.3) & (x <= 6.5), 1 / 1.2, 0.0)),
    ("normal", dict(mean=5.9, sd=0.2), lambda x: np.exp(-0.5 * ((x - 5.9) / 0.2) ** 2) / (0.2 * math.sqrt(2 * math.pi))),
    ("truncnorm", dict(mean=5.9, sd=0.2, lower=5.5, upper=6.5),
     lambda x: stats.norm.pdf(x, 5.9, 0.2) / (stats.norm.cdf(6.5, 5.9, 0.2) - stats.norm.cdf(5.5, 5.9, 0.2))
     * ((x >= 5.5) & (x <= 6.5))),
    ("lognormal", dict(median=5.9, sigma=0.1),
     lambda x: np.exp(-0.5 * (np.log(x / 5.9) / 0.1) ** 2) / (x * 0.1 * math.sqrt(2 * math.pi))),
    ("halfnormal", dict(scale=3.0), lambda x: np.sqrt(2 / math.pi) / 3.0 * np.exp(-0.5 * (x / 3.0) ** 2)),
]


@pytest.mark.parametrize("dist, args, pdf", CASES, ids=[c[0] for c in CASES])
def test_density_matches_closed_form_and_ppf_inverts_cdf(dist, args, pdf):
    prior = _table(dist, **args)
    x = prior.ppf(np.linspace(0.01, 0.99, 41))
    np.testing.assert_allclose(np.exp(prior.logpdf(x)), pdf(x), rtol=1e-10)
    q = np.linspace(0.001, 0.999, 37)
    np.testing.assert_allclose(prior.frozen.cdf(prior.ppf(q)), q, atol=1e-12)
    # The quantiles also match an independently built scipy.stats object.
    ref = {"uniform": stats.uniform(5.3, 1.2), "normal": stats.norm(5.9, 0.2),
           "truncnorm": stats.truncnorm(-2.0, 3.0, loc=5.9, scale=0.2),
           "lognormal": stats.lognorm(0.1, scale=5.9), "halfnormal": stats.halfnorm(scale=3.0)}[dist]
    np.testing.assert_allclose(prior.ppf(q), ref.ppf(q), rtol=1e-12)
    draws = prior.sample(np.random.default_rng(1), 4000)
    assert stats.kstest(draws, ref.cdf).pvalue > 1e-3


@pytest.mark.parametrize("dist, args, pdf", CASES, ids=[c[0] for c in CASES])
def test_bijection_round_trip_and_jacobian_against_finite_differences(dist, args, pdf):
    prior = _table(dist, **args)
    z = np.linspace(-4, 4, 17)
    x, log_jac = prior.from_unconstrained(z)
    lo, hi = prior.support
    assert np.all((x > lo) & (x < hi))
    np.testing.assert_allclose(prior.to_unconstrained(x), z, atol=1e-9)
    h = 1e-6
    numeric = (prior.from_unconstrained(z + h)[0] - prior.from_unconstrained(z - h)[0]) / (2 * h)
    np.testing.assert_allclose(np.exp(log_jac), numeric, rtol=1e-6)


def test_a_far_proposal_of_a_lower_bounded_prior_maps_to_infinity_quietly():
    """exp overflows for a coordinate far out (a wild proposal): the value is
    inf, its prior density 0, and numpy's overflow warning stays out of the
    log of a long run."""
    import warnings

    prior = _table("lognormal", median=5.9, sigma=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x, _ = prior.from_unconstrained(np.array([0.0, 800.0]))
        assert np.isfinite(x[0]) and x[1] == np.inf
        assert prior.logpdf(x)[1] == -np.inf


def test_set_level_vectors_and_jacobian():
    p = load_priors()
    rng = np.random.default_rng(7)
    X = p.sample(rng, 50)
    assert np.all(np.isfinite(p.logpdf(X)))
    Z = p.to_unconstrained(X)
    X2, log_jac = p.from_unconstrained(Z)
    np.testing.assert_allclose(X2, X, rtol=1e-10)
    per_param = sum(prior.from_unconstrained(Z[:, j])[1] for j, prior in enumerate(p.free.values()))
    np.testing.assert_allclose(log_jac, per_param)
    # the set maps all columns of one bijection at once, to the same numbers as each prior alone
    gauge = load_priors(bundled.path("gauge.toml")).sampled_per_curve(["a", "b"])
    G = gauge.sample(rng, 50)
    np.testing.assert_array_equal(gauge.to_unconstrained(G), np.column_stack(
        [prior.to_unconstrained(G[:, j]) for j, prior in enumerate(gauge.free.values())]))
    assert np.all(p.logpdf(np.where(np.arange(X.shape[1]) == 0, 1.5, X[:1])) == -np.inf)  # φ = 1.5 outside


@pytest.mark.parametrize(
    "text, words",
    [
        ('[phi]\ndist = "gamma"\nsource = "x"\n', "[phi] dist: unknown distribution 'gamma'"),
        ('[phi]\ndist = "uniform"\nlower = 0.5\nsource = "x"\n', "[phi] upper: missing"),
        ('[phi]\ndist = "uniform"\nlower = 0.7\nupper = 0.6\nsource = "x"\n', "[phi] lower: 0.7 is not below upper 0.6"),
        ('[phi]\ndist = "uniform"\nlower = 0.6\nupper = 0.6\nsource = "x"\n', "[phi] lower"),
        ('[beta]\ndist = "normal"\nmean = 5.9\nsd = 0\nsource = "x"\n', "[beta] sd: must be positive"),
        ('[beta]\ndist = "normal"\nmean = 5.9\nsd = -1\nsource = "x"\n', "[beta] sd: must be positive"),
        ('[betta]\ndist = "normal"\nmean = 5.9\nsd = 1\nsource = "x"\n', "[betta]: unknown parameter (did you mean [beta]?)"),
        ('[phi]\ndist = "fixed"\nvalue = 1.2\nsource = "x"\n', "[phi] value: 1.2 is outside phi's physical range"),
        ('[Cd]\ndist = "fixed"\nvalue = -0.2\nsource = "x"\n', "[Cd] value"),
        ('[phi]\ndist = "uniform"\nlower = 0.5\nupper = 1.2\nsource = "x"\n', "[phi] upper: 1.2 is outside"),
        ('[phi]\ndist = "uniform"\nlower = 0.5\nupper = 0.7\n', "[phi] source: missing"),
        ('[phi]\ndist = "uniform"\nlower = "a"\nupper = 0.7\nsource = "x"\n', "[phi] lower: must be a number"),
        ('[phi]\ndist = "uniform"\nlower = 0.5\nupper = 0.7\nmean = 0.6\nsource = "x"\n', "[phi] mean: not an argument"),
        ('[phi]\nlower = 0.5\nupper = 0.7\nsource = "x"\n', "[phi] dist: missing"),
        ("phi = 3\n", "phi: must be a table"),
        ("[phi\ndist = 1\n", "not valid TOML"),
        ("", "no parameter tables"),
    ],
)
def test_bad_priors_are_refused_naming_table_and_field(text, words):
    with pytest.raises(PriorsError) as info:
        parse_priors(text, "bad.toml")
    assert str(info.value).startswith("bad.toml")
    assert words in str(info.value)


def test_a_partial_file_takes_what_it_leaves_out_from_paper_toml(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[phi]\ndist = "uniform"\nlower = 0.58\nupper = 0.66\nsource = "my lab"\n'
                    '[kozeny]\ndist = "fixed"\nvalue = 200.0\nsource = "Carman, rounded"\n')
    p, paper = load_priors(path), load_priors()
    assert set(p.names) == set(paper.names) - {"kozeny"} and p.fixed == {"kozeny": 200.0}
    assert p.free["phi"].dist == "uniform" and p.free["Cd"].args == paper.free["Cd"].args
    assert p.origin("phi") == p.origin("kozeny") == str(path)
    assert p.origin("Cd") == p.origin("sigma_water") == str(bundled.path()) and "phi" not in p.origins
    assert p.subset(["Cd", "kozeny"]).origin("Cd") == str(bundled.path())


def test_a_file_of_its_own_phi_per_curve_replaces_the_shared_one_whole(tmp_path):
    path = tmp_path / "fills.toml"
    path.write_text('[phi]\nper = "curve"\ndist = "truncnorm"\nmean = 0.63\nsd = 0.02\nlower = 0.55\nupper = 0.70\n'
                    'source = "fills"\n')
    p = load_priors(path)
    assert "phi" not in p.free and p.per_curve["phi"].args["mean"] == 0.63 and "Cd" in p.free
    hierarchical = tmp_path / "hier.toml"
    hierarchical.write_text(path.read_text().replace("mean = 0.63", 'mean = "phi_mu"'))
    with pytest.raises(PriorsError, match=r"\[phi\] mean: names 'phi_mu', which has no table"):
        load_priors(hierarchical)  # paper.toml has no hyperparameters to fill in


@pytest.mark.parametrize("dist, args", [("uniform", {"lower": -2.0, "upper": 10.0}), ("normal", {"mean": 1.0, "sd": 5.0}),
                                        ("truncnorm", {"mean": 0.6, "sd": 0.05, "lower": 0.55, "upper": 0.7}),
                                        ("lognormal", {"median": 1.0, "sigma": 1.5}), ("halfnormal", {"scale": 0.03})])
def test_closed_form_log_densities_equal_scipys(dist, args):
    from silo_uq.uq.priors import Prior

    prior = Prior("x", dist, args, "test")
    x = np.array([-3.0, -1e-9, 0.0, 1e-6, 0.02, 0.56, 0.63, 1.0, 5.0, 9.99, 12.0, 1e3])
    np.testing.assert_allclose(prior.logpdf(x), prior.frozen.logpdf(x), rtol=1e-12, atol=1e-12)


def test_a_truncated_normal_is_exact_from_a_narrow_sd_to_one_far_wider_than_its_interval():
    """log-density and quantiles of N(mean, sd²) truncated to [0.55, 0.70] against mpmath's at 60 digits, for sd
    from 1e-4 to 1e100 and means inside, at the edge of and far outside the interval: where the sd dwarfs the
    interval (a population's spread proposed far out) the density is the uniform one, finite, not the +inf of a
    mass lost to rounding (in a posterior of fills, the spread's own prior then refuses it), and the quantiles
    are the uniform ones, not the mean."""
    import mpmath as mp

    from silo_uq.uq.priors import _truncnorm_logpdf, _truncnorm_ppf

    mp.mp.dps = 60

    def exact(x, mean, sd, lower, upper):
        x, mean, sd, root2 = mp.mpf(x), mp.mpf(mean), mp.mpf(sd), mp.sqrt(2)
        a, b = (lower - mean) / sd, (upper - mean) / sd
        if max(abs(a), abs(b)) < 1:  # near the centre (sd ≫ the interval: 1e-100 apart), erf keeps every digit
            mass = (mp.erf(b / root2) - mp.erf(a / root2)) / 2
        else:
            mass = (mp.erfc(a / root2) - mp.erfc(b / root2)) / 2 if a > 0 else (mp.erfc(-b / root2) - mp.erfc(-a / root2)) / 2
        return float(-(x - mean) ** 2 / (2 * sd * sd) - mp.log(sd * mp.sqrt(2 * mp.pi)) - mp.log(mass))

    for sd in (1e-4, 0.03, 1.0, 30.0, 300.0, 1e4, 1e8, 1e12, 3e18, 1e100):
        for mean in (0.62, 0.551, 0.4, 0.9, -50.0, 80.0):
            if abs(mean - 0.6) > 100 * sd:  # far in a tail: the log-density's terms cancel to ~1e-11 of their size
                continue
            for x in (0.55, 0.6, 0.7):
                want = exact(x, mean, sd, 0.55, 0.70)
                assert float(_truncnorm_logpdf(x, mean, sd, 0.55, 0.70)) == pytest.approx(want, rel=1e-11, abs=1e-11)
    assert float(_truncnorm_logpdf(0.6, 0.62, 3e18, 0.55, 0.70)) == pytest.approx(-math.log(0.15), rel=1e-12)
    # the quantiles invert the exact CDF, the uniform one where sd dwarfs the interval
    q = np.array([1e-6, 0.1, 0.5, 0.9, 1 - 1e-6])
    for sd in (0.03, 1.0, 1e4, 1e8, 3e18):
        for mean in (0.62, 0.551, 0.4, 0.9):
            x = _truncnorm_ppf(q, mean, sd, 0.55, 0.70)
            a, b = (mp.mpf(0.55) - mean) / sd, (mp.mpf(0.70) - mean) / sd
            cdf = [float((mp.erf((mp.mpf(v) - mean) / sd / mp.sqrt(2)) - mp.erf(a / mp.sqrt(2)))
                         / (mp.erf(b / mp.sqrt(2)) - mp.erf(a / mp.sqrt(2)))) for v in x]
            np.testing.assert_allclose(cdf, q, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(_truncnorm_ppf(q, 0.62, 3e18, 0.55, 0.70), 0.55 + 0.15 * q, rtol=1e-12)
