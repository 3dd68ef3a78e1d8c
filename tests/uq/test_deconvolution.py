"""Bounded distributions (BoundedKDE, PointMass, Mixture) and the deconvolution fits.

The fits are checked on simulated truths with noise of known size: the deconvolved fit
recovers the true spread and quantiles where a fit to the noisy values does not; every
fitted distribution keeps all its probability inside its support (a property test).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import integrate, special, stats

from busuq.uq import (
    BoundedKDE,
    Empirical,
    Histogram,
    Mixture,
    Normal,
    PointMass,
    SkewNormal,
    Truncated,
    fit_deconvolved,
    fit_distribution,
    from_dict,
    load_distribution,
    marginal_pit,
    restrict,
    save_distribution,
)
from busuq.uq.deconvolution import _fit_simplex

LO, HI = 12_200.0, 20_000.0


def _quad_moments(pdf, lo, hi, atoms=()):
    def q(f):
        return integrate.quad(lambda t: float(f(t)), lo, hi, limit=400, epsrel=1e-11)[0]

    p_cont = q(pdf)
    m1 = q(lambda t: t * pdf(t)) + sum(p * v for v, p in atoms)
    m2 = q(lambda t: (t - m1) ** 2 * pdf(t)) + sum(p * (v - m1) ** 2 for v, p in atoms)
    m3 = q(lambda t: (t - m1) ** 3 * pdf(t)) + sum(p * (v - m1) ** 3 for v, p in atoms)
    return p_cont + sum(p for _, p in atoms), m1, math.sqrt(m2), m3 / m2**1.5


def _weighted_quantile(v, w, p):
    o = np.argsort(v)
    c = np.cumsum(w[o]) / w.sum()
    return v[o][np.searchsorted(c, p)]


# --------------------------------------------------------------------- the distributions
def test_bounded_kde_is_normalised_with_exact_moments_and_reflection():
    d = BoundedKDE([12_200.0, 12_350.0, 15_000.0, 19_900.0], 400.0, LO, HI,
                   weights=[1.0, 2.0, 3.0, 1.0])
    mass, m, s, g = _quad_moments(d.pdf, LO, HI)
    assert mass == pytest.approx(1.0, abs=1e-9)
    assert (d.mean(), d.std(), d.skewness()) == pytest.approx((m, s, g), rel=1e-8)
    # reflection: zero slope at the bounds, nothing outside
    eps = 1e-3
    assert float(d.pdf(LO + eps) - d.pdf(LO)) / eps == pytest.approx(0.0, abs=1e-9)
    assert float(d.pdf(LO - 1.0)) == 0.0 and float(d.pdf(HI + 1.0)) == 0.0
    u = np.linspace(0.0, 1.0, 41)
    q = d.ppf(u)
    assert q[0] == LO and q[-1] == pytest.approx(HI)
    np.testing.assert_allclose(d.cdf(q), u, atol=1e-10)
    # cdf = the kernels' cdfs times the weights
    x = np.linspace(LO, HI, 7)
    np.testing.assert_allclose(d.kernel_cdfs(x) @ d.weights, d.cdf(x), atol=1e-13)


def test_bounded_kde_cdf_is_exactly_0_and_1_outside_and_at_the_top_of_its_support():
    # many weighted kernels: the closed form sums to 1 only up to rounding, which depends on
    # the summation order (BLAS threads); the bounds are exact
    rng = np.random.default_rng(1)  # its kernels' CDFs at HI sum to 1 - 2e-16
    d = BoundedKDE(rng.uniform(LO, HI, 100), 624.0, LO, HI, weights=rng.uniform(0, 1, 100))
    x = np.array([LO - 1e3, np.nextafter(LO, 0.0), HI, np.nextafter(HI, np.inf), HI + 1e3])
    np.testing.assert_array_equal(d.cdf(x), [0.0, 0.0, 1.0, 1.0, 1.0])
    assert float(d.cdf(HI)) == 1.0 and float(d.cdf(LO - 1.0)) == 0.0
    inside = d.cdf(np.linspace(LO, HI, 101))
    assert np.all(np.diff(inside) >= 0) and inside[0] == pytest.approx(0.0, abs=1e-12)


def test_point_mass_and_mixture_with_an_atom():
    pm = PointMass(LO)
    with pytest.raises(ValueError, match="no density"):
        pm.pdf(LO)
    assert float(pm.cdf(LO - 1e-9)) == 0.0 and float(pm.cdf(LO)) == 1.0
    cont = Truncated(SkewNormal(17_000.0, 2_500.0, -2.0), LO, HI)
    mix = Mixture([pm, cont], [0.07, 0.93])
    assert mix.atoms == ((LO, pytest.approx(0.07)),)
    mass, m, s, g = _quad_moments(mix.pdf, LO, HI, atoms=mix.atoms)
    assert mass == pytest.approx(1.0, abs=1e-8)
    assert (mix.mean(), mix.std(), mix.skewness()) == pytest.approx((m, s, g), rel=1e-6)
    # the quantile function returns the atom itself over its whole probability
    assert np.all(mix.ppf([0.0, 0.01, 0.05, 0.07]) == LO)
    assert mix.ppf(0.0700001) > LO
    u = np.linspace(0.08, 1.0, 30)
    np.testing.assert_allclose(mix.cdf(mix.ppf(u)), u, atol=1e-9)
    from busuq.uq import rejection_sample

    with pytest.raises(ValueError, match="point masses"):
        rejection_sample(mix, 10, 0)  # its density alone would drop the atom
    x = mix.sample(20_000, 3)
    assert np.mean(x == LO) == pytest.approx(0.07, abs=0.006)
    assert x.min() >= LO and x.max() <= HI
    np.testing.assert_array_equal(x, mix.sample(20_000, 3))


def test_json_round_trip_of_the_new_kinds(tmp_path):
    kde = BoundedKDE([13_000.0, 15_000.0, 16_000.0], 300.0, LO, HI, weights=[0.2, 0.5, 0.3])
    hist = Histogram(np.linspace(LO, HI, 5), [1.0, 0.0, 3.0, 2.0])
    dists = [kde, PointMass(LO), Mixture([PointMass(LO), kde], [0.1, 0.9]),
             Mixture([PointMass(LO), hist, kde], [0.05, 0.5, 0.45])]
    x = np.linspace(LO - 100.0, HI + 100.0, 53)
    for d in dists:
        path = save_distribution(d, tmp_path / f"{d.kind}.json")
        back = load_distribution(path)
        assert type(back) is type(d)
        np.testing.assert_array_equal(back.cdf(x), d.cdf(x))
        assert back.mean() == d.mean() and back.support == d.support
        assert back.atoms == d.atoms
        json.loads(path.read_text())  # plain JSON, no NaN/inf


def test_restrict_truncates_and_reports_the_cut():
    d = Normal(15_100.0, 1_510.0)
    t, cut = restrict(d, LO, HI)
    expected = special.ndtr((LO - 15_100.0) / 1_510.0) + special.ndtr(-(HI - 15_100.0) / 1_510.0)
    assert cut == pytest.approx(expected, rel=1e-12)
    assert t.support == (LO, HI) and float(t.cdf(LO)) == 0.0
    inside = BoundedKDE([15_000.0], 300.0, LO, HI)
    assert restrict(inside, 12_000.0, 21_000.0) == (inside, 0.0)
    with pytest.raises(ValueError, match=r"no probability in the range \[30000, 40000\] kg"):
        restrict(d, 30_000.0, 40_000.0)
    with pytest.raises(ValueError, match="lower < upper"):
        restrict(d, HI, LO)


@pytest.mark.parametrize("make, match", [
    (lambda: BoundedKDE([11_000.0], 100.0, LO, HI), "outside the allowed range"),
    (lambda: BoundedKDE([13_000.0], 0.0, LO, HI), "bandwidth"),
    (lambda: BoundedKDE([13_000.0], 100.0, HI, LO), "lower < upper"),
    (lambda: BoundedKDE([13_000.0, 14_000.0], 100.0, LO, HI, weights=[1.0]), "weights has"),
    (lambda: BoundedKDE([13_000.0], 100.0, LO, HI, weights=[-1.0]), "negative"),
    (lambda: Mixture([Normal(0.0, 1.0), Empirical([1.0, 2.0])], [1, 1]), "Empirical"),
    (lambda: Mixture([Normal(0.0, 1.0)], [1, 1]), "weights has 2"),
    (lambda: Mixture([Normal(0.0, 1.0)], [0.0]), "zero mass"),
    (lambda: Mixture([], []), "non-empty"),
    (lambda: PointMass(math.nan), "not finite"),
])
def test_bad_bounded_distributions_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_bad_files_of_the_new_kinds_name_the_key():
    base = {"format": "busuq.distribution", "version": 1, "kind": "mixture", "params": {}}
    with pytest.raises(ValueError, match="f.json: params: key 'components'"):
        from_dict(base, "f.json")
    obj = {**base, "params": {"components": [{"format": "busuq.distribution", "version": 1,
                                              "kind": "point", "params": {}}],
                              "weights": [1.0]}}
    with pytest.raises(ValueError, match=r"components\[0\]: params: missing key 'value'"):
        from_dict(obj, "f.json")


# --------------------------------------------------------------------- the optimiser
def test_simplex_fit_reaches_the_em_fixed_point():
    """The mixture-weight maximum (scipy TNC) equals the EM fixed point, computed apart."""
    rng = np.random.default_rng(4)
    cols = rng.gamma(2.0, 1.0, (400, 12)) * rng.random(12)
    w = rng.random(400)
    w /= w.sum()
    p = _fit_simplex(cols, w)
    q = np.full(12, 1 / 12)
    for _ in range(20_000):
        q = q * (cols.T @ (w / (cols @ q)))
    assert p.sum() == pytest.approx(1.0) and np.all(p >= 0)
    assert w @ np.log(cols @ p) >= w @ np.log(cols @ q) - 1e-9
    np.testing.assert_allclose(p, q, atol=2e-3)


# --------------------------------------------------------------------- deconvolution
def _noisy(truth_sample, rng, se_lo, se_hi):
    se = rng.uniform(se_lo, se_hi, truth_sample.size)
    return truth_sample + rng.normal(0.0, se), se


SCENARIOS = {
    # the true masses, drawn exactly
    "unimodal": lambda rng, n: Truncated(SkewNormal(17_000.0, 2_300.0, -2.0), LO, HI).sample(
        n, rng),
    "bimodal rush hour": lambda rng, n: np.where(
        rng.random(n) < 0.4,
        Truncated(Normal(17_900.0, 700.0), LO, HI).sample(n, rng),
        Truncated(Normal(13_800.0, 650.0), LO, HI).sample(n, rng)),
    "empty terminal stands": lambda rng, n: np.where(
        rng.random(n) < 0.12, LO,
        Truncated(Normal(14_600.0, 1_300.0), LO, HI).sample(n, rng)),
}


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_deconvolution_recovers_the_spread_the_noisy_values_overstate(scenario):
    rng = np.random.default_rng(11)
    t = SCENARIOS[scenario](rng, 2500)
    x, se = _noisy(t, rng, 300.0, 900.0)  # estimation noise of known size
    res = fit_deconvolved(x, se, lower=LO, upper=HI, atom=LO, rng=0,
                          kinds=("histogram", "bounded_kde+atom", "histogram+atom"))
    d = res.best.distribution
    true_std = t.std()
    # a fit to the noisy values is too wide by the noise; the deconvolved one is not
    naive = fit_distribution(x, "kde")
    assert naive.std() / true_std - 1 > 0.06
    assert abs(d.std() / true_std - 1) < 0.03
    assert abs(d.mean() / t.mean() - 1) < 0.003
    for p in (0.05, 0.5, 0.95):
        assert abs(float(d.ppf(p)) / np.quantile(t, p) - 1) < 0.015
    # nothing below the empty mass, nothing above the laden one
    assert float(d.cdf(np.nextafter(LO, 0.0))) == 0.0 and float(d.cdf(HI)) == 1.0
    assert d.support[0] >= LO and d.support[1] <= HI
    if scenario == "empty terminal stands":
        assert res.best_kind.endswith("+atom")
        assert sum(p for _, p in d.atoms) == pytest.approx(0.12, abs=0.03)
        assert float(d.ppf(0.05)) == LO  # the 5 % quantile is the empty bus
        assert float(naive.ppf(0.05)) < LO - 300.0  # the naive fit puts buses below it
    # under the fitted model the PIT values are uniform
    u = marginal_pit(d, x, se)
    assert stats.kstest(u, "uniform").pvalue > 1e-3


def test_shrunk_estimates_are_too_narrow_and_the_truncated_skewnorm_fits_its_family():
    rng = np.random.default_rng(5)
    true = Truncated(SkewNormal(17_000.0, 2_300.0, -2.0), LO, HI)
    t = true.sample(3000, rng)
    x, se = _noisy(t, rng, 200.0, 500.0)
    # a ridge pull towards the mean (a shrunk segment fit) shrinks every value
    lam = se**2 / (se**2 + 800.0**2)
    shrunk = (1 - lam) * x + lam * x.mean()
    assert fit_distribution(shrunk, "skewnorm").std() / t.std() < 0.97
    res = fit_deconvolved(x, se, lower=LO, upper=HI, kinds=("truncated_skewnorm",), rng=1)
    d = res.best.distribution
    assert isinstance(d, Truncated) and isinstance(d.base, SkewNormal)
    assert d.std() == pytest.approx(true.std(), rel=0.03)
    assert d.mean() == pytest.approx(true.mean(), rel=0.003)
    assert res.best.hyper["atom_probability"] == 0.0 and res.best.n_params == 3


def test_weights_make_it_the_weighted_distribution():
    """Heavy measurements count more: the fit follows the weighted (e.g. time) distribution."""
    rng = np.random.default_rng(8)
    t = rng.uniform(13_000.0, 19_000.0, 3000)
    w = np.where(t > 16_000.0, 4.0, 1.0)  # the heavy bus drives longer
    x, se = _noisy(t, rng, 100.0, 300.0)
    d = fit_deconvolved(x, se, lower=LO, upper=HI, weights=w, kinds=("histogram",)).best
    wm = float(w @ t / w.sum())
    assert d.distribution.mean() == pytest.approx(wm, rel=0.003)
    assert float(d.distribution.ppf(0.5)) == pytest.approx(_weighted_quantile(t, w, 0.5),
                                                           rel=0.01)
    unweighted = fit_deconvolved(x, se, lower=LO, upper=HI, kinds=("histogram",)).best
    assert unweighted.distribution.mean() < wm - 500.0


def test_selection_by_cross_validation_and_the_criteria_table():
    rng = np.random.default_rng(2)
    t = SCENARIOS["bimodal rush hour"](rng, 2000)
    x, se = _noisy(t, rng, 150.0, 400.0)
    res = fit_deconvolved(x, se, lower=LO, upper=HI, groups=np.arange(x.size) // 20, rng=3)
    assert set(res.fits) == {"histogram", "bounded_kde", "truncated_skewnorm"}
    # two humps: a skew normal cannot hold them, a flexible family wins
    assert res.best_kind in ("histogram", "bounded_kde")
    tab = res.table()
    top = max(v["cv_log_likelihood"] for v in tab.values())
    assert tab[res.best_kind]["cv_log_likelihood"] == top
    assert tab["truncated_skewnorm"]["ks_pvalue"] < tab[res.best_kind]["ks_pvalue"]
    for v in tab.values():
        assert v["cv_log_likelihood"] <= v["log_likelihood"] + 1e-3  # held out is not better
        assert {"aic", "bic", "n_params", "ks_statistic"} <= set(v)
    assert "bins" in tab["histogram"] and len(tab["histogram"]["cv_by_hyper"]) > 3
    # 100 groups of 20 equally weighted measurements that share errors: 100 draws
    assert res.n == x.size and res.n_eff == pytest.approx(x.size / 20)


def test_groups_set_the_folds_and_the_effective_sample_size():
    rng = np.random.default_rng(4)
    t = SCENARIOS["bimodal rush hour"](rng, 300)
    x, se = _noisy(t, rng, 150.0, 400.0)
    w = rng.uniform(0.5, 2.0, x.size)
    grp = np.arange(x.size) % 37
    res = fit_deconvolved(x, se, lower=LO, upper=HI, weights=w, groups=grp,
                          kinds=("histogram",), rng=1)
    totals = np.bincount(grp, weights=w)
    assert res.n_eff == pytest.approx(w.sum() ** 2 / np.sum(totals**2), rel=1e-12)
    alone = fit_deconvolved(x, se, lower=LO, upper=HI, weights=w, kinds=("histogram",), rng=1)
    assert alone.n_eff == pytest.approx(w.sum() ** 2 / np.sum(w**2), rel=1e-12)
    # the KS p-value is taken at the grouped size: fewer effective draws, a larger p-value
    d = res.fits["histogram"].ks_statistic
    assert res.fits["histogram"].ks_pvalue == pytest.approx(
        stats.kstwo.sf(d, round(res.n_eff)), rel=1e-9)


@pytest.mark.parametrize("kw, match", [
    ({"se": 0.0}, r"se=0.0 is outside the allowed range \(0, inf\)"),
    ({"se": -5.0}, "se=-5.0"),
    ({"x": np.ones(5)}, "at least 10"),
    ({"lower": HI, "upper": LO}, "need finite lower < upper"),
    ({"kinds": ("gamma",)}, "kind='gamma' is not one of"),
    ({"kinds": ("histogram+atom",)}, "needs atom="),
    ({"atom": 5_000.0}, r"atom=5000.0 kg is outside the allowed range \[12200, 20000\] kg"),
    ({"weights": np.ones(3)}, "weights has 3 values for 50"),
    ({"weights": -np.ones(50)}, "weights must be finite, >= 0"),
    ({"folds": 1}, "folds=1"),
])
def test_deconvolution_input_errors(kw, match):
    args = {"x": np.linspace(13_000.0, 18_000.0, 50), "se": 200.0, "lower": LO, "upper": HI}
    args.update(kw)
    x, se = args.pop("x"), args.pop("se")
    with pytest.raises(ValueError, match=match):
        fit_deconvolved(x, se, **args)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000),
       lo=st.floats(5_000.0, 15_000.0),
       width=st.floats(2_000.0, 20_000.0),
       noise=st.floats(0.005, 0.3),
       kind=st.sampled_from(["histogram", "bounded_kde+atom", "truncated_skewnorm+atom"]))
def test_property_a_fitted_bounded_distribution_stays_in_its_support(seed, lo, width, noise,
                                                                      kind):
    hi = lo + width
    rng = np.random.default_rng(seed)
    n = 60
    # anything: values partly outside the range, noise up to a third of the width
    x = rng.uniform(lo - 0.3 * width, hi + 0.3 * width, n)
    se = rng.uniform(0.2, 1.0, n) * noise * width
    d = fit_deconvolved(x, se, lower=lo, upper=hi, atom=lo, kinds=(kind,), folds=2,
                        grid_bins=60).best.distribution
    assert d.support[0] >= lo and d.support[1] <= hi
    assert float(d.cdf(np.nextafter(lo, -np.inf))) == 0.0
    assert float(d.cdf(hi)) == pytest.approx(1.0, abs=1e-12)
    q = d.ppf(np.linspace(0.0, 1.0, 51))
    assert np.all(q >= lo) and np.all(q <= hi) and np.all(np.diff(q) >= 0)
    s = d.sample(200, seed)
    assert np.all(s >= lo) and np.all(s <= hi)
    assert lo <= d.mean() <= hi
