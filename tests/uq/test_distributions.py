"""Distributions: closed-form moments, cdf/ppf inverses, JSON round trips, validation."""

from __future__ import annotations

import doctest
import json
import math

import numpy as np
import pytest
from scipy import integrate, stats

import busuq.uq
from busuq.uq import (
    KDE,
    Empirical,
    FromScipy,
    Histogram,
    Normal,
    SkewNormal,
    Truncated,
    fit_distribution,
    goodness_of_fit,
    load_distribution,
    save_distribution,
)

RNG_DATA = np.random.default_rng(123).normal(10.0, 2.0, size=400)


def _all():
    return [
        Normal(15100.0, 1510.0),
        SkewNormal(17000.0, 2400.0, -1.7),
        Truncated(Normal(0.0, 1.0), -0.5, 2.0),
        Truncated(SkewNormal(0.0, 1.0, 3.0), 0.2, np.inf),
        KDE(RNG_DATA),
        Histogram([0.0, 1.0, 3.0, 4.0], [1.0, 2.0, 0.5]),
        FromScipy(stats.gamma(2.5, scale=3.0)),
    ]


@pytest.mark.parametrize("dist", _all(), ids=lambda d: type(d).__name__)
def test_density_integrates_and_moments_match_quadrature(dist):
    lo, hi = (float(v) for v in dist.ppf([0.0, 1.0]))
    lo = lo if np.isfinite(lo) else float(dist.ppf(1e-13))
    hi = hi if np.isfinite(hi) else float(dist.ppf(1 - 1e-13))
    mass = integrate.quad(lambda t: float(dist.pdf(t)), lo, hi, limit=400)[0]
    assert mass == pytest.approx(1.0, abs=1e-6)
    m = integrate.quad(lambda t: t * float(dist.pdf(t)), lo, hi, limit=400)[0]
    v = integrate.quad(lambda t: (t - m) ** 2 * float(dist.pdf(t)), lo, hi, limit=400)[0]
    m3 = integrate.quad(lambda t: (t - m) ** 3 * float(dist.pdf(t)), lo, hi, limit=400,
                        epsabs=1e-9 * v**1.5)[0]
    scale = max(1.0, abs(m))
    assert dist.mean() == pytest.approx(m, abs=1e-6 * scale)
    assert dist.std() == pytest.approx(math.sqrt(v), rel=1e-6)
    assert dist.skewness() == pytest.approx(m3 / v**1.5, abs=1e-5)


@pytest.mark.parametrize("dist", _all(), ids=lambda d: type(d).__name__)
def test_ppf_inverts_cdf_and_sampling_is_reproducible(dist):
    u = np.linspace(0.01, 0.99, 37).reshape(37, 1)
    x = dist.ppf(u)
    assert x.shape == (37, 1)
    np.testing.assert_allclose(dist.cdf(x), u, atol=1e-9)
    a, b = dist.sample(500, 7), dist.sample(500, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    assert stats.kstest(dist.sample(4000, 1), lambda t: dist.cdf(t)).pvalue > 1e-3


@pytest.mark.parametrize("dist", _all() + [Empirical([3.0, 1.0, 2.0, 2.0])],
                         ids=lambda d: type(d).__name__)
def test_json_round_trip_is_exact(dist, tmp_path):
    p = save_distribution(dist, tmp_path / "d.json")
    back = load_distribution(p)
    assert type(back) is type(dist)
    assert back.to_dict() == dist.to_dict()
    u = np.linspace(0.05, 0.95, 11)
    np.testing.assert_array_equal(back.ppf(u), dist.ppf(u))
    json.loads(p.read_text())  # strict JSON (no Infinity/NaN)


def test_skewnorm_closed_forms_and_method_of_moments():
    s = SkewNormal(1.0, 2.0, -3.0)
    m, v, g = stats.skewnorm.stats(-3.0, loc=1.0, scale=2.0, moments="mvs")
    assert s.mean() == pytest.approx(float(m)) and s.var() == pytest.approx(float(v))
    assert s.skewness() == pytest.approx(float(g))
    back = SkewNormal.from_moments(s.mean(), s.std(), s.skewness())
    assert (back.loc, back.scale, back.shape) == pytest.approx((1.0, 2.0, -3.0), rel=1e-9)
    with pytest.raises(ValueError, match="skewness=1.2"):
        SkewNormal.from_moments(0.0, 1.0, 1.2)


def test_truncated_normal_closed_form():
    t = Truncated(Normal(0.0, 1.0), 0.0, np.inf)
    assert t.mean() == pytest.approx(math.sqrt(2 / math.pi))
    assert t.var() == pytest.approx(1 - 2 / math.pi)
    assert float(t.pdf(-0.1)) == 0.0 and float(t.pdf(0.5)) == pytest.approx(
        2 * stats.norm.pdf(0.5))


def test_empirical_is_discrete():
    e = Empirical([1.0, 2.0, 2.0, 5.0])
    assert float(e.cdf(2.0)) == 0.75 and float(e.ppf(0.5)) == 2.0 and float(e.ppf(1.0)) == 5.0
    assert e.mean() == 2.5
    with pytest.raises(ValueError, match="no density"):
        e.pdf(1.0)
    assert set(e.sample(100, 0)) <= {1.0, 2.0, 5.0}


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Normal(0.0, -1.0), "std=-1.0"),
        (lambda: Normal(np.nan, 1.0), "mean=nan"),
        (lambda: Histogram([0, 1, 2], [1.0, -1.0]), "negative"),
        (lambda: Histogram([0, 1, 2], [0.0, 0.0]), "zero mass"),
        (lambda: Histogram([0, 1, 2], [1.0, np.inf]), "not finite"),
        (lambda: Histogram([0, 2, 1], [1.0, 1.0]), "strictly increasing"),
        (lambda: Truncated(Normal(0.0, 1.0), 60.0, 70.0), "zero mass"),
        (lambda: Truncated(Normal(0.0, 1.0), 1.0, 0.0), "lower < upper"),
        (lambda: KDE([1.0, 2.0], bandwidth="wide"), "bandwidth='wide'"),
        (lambda: KDE([1.0, np.nan, 3.0]), "non-finite"),
    ],
)
def test_invalid_inputs_raise_clear_errors(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_bad_files_name_file_and_key(tmp_path):
    good = Normal(1.0, 2.0).to_dict()
    cases = {
        "format": ({**good, "format": "other"}, "'format'"),
        "version": ({**good, "version": 2}, "'version'"),
        "kind": ({**good, "kind": "cauchy"}, "'kind'"),
        "param": ({**good, "params": {"mean": 1.0}}, "missing key 'std'"),
        "value": ({**good, "params": {"mean": 1.0, "std": "x"}}, "'std'"),
    }
    for label, (obj, match) in cases.items():
        p = tmp_path / f"{label}.json"
        p.write_text(json.dumps(obj))
        with pytest.raises(ValueError, match=match) as info:
            load_distribution(p)
        assert str(p) in str(info.value)
    p = tmp_path / "latin1.json"
    p.write_bytes(json.dumps({**good, "name": "Stra\xdfe"}, ensure_ascii=False,
                             indent=1).encode("latin-1"))
    with pytest.raises(ValueError) as info:
        load_distribution(p)
    line = [i for i, t in enumerate(p.read_bytes().split(b"\n")) if b"\xdf" in t][0] + 1
    assert str(info.value).startswith(f"{p}: line {line}, byte ")
    assert "not UTF-8 text (byte 0xdf: invalid continuation byte)" in str(info.value)
    p = tmp_path / "broken.json"
    p.write_text('{"format": "busuq.distribution",\n "version": 1,,}')
    with pytest.raises(ValueError, match=rf"{p}: not valid JSON \(.*line 2 column 15"):
        load_distribution(p)
    with pytest.raises(ValueError, match="unknown"):
        load_distribution("nosuchname")
    with pytest.raises(FileNotFoundError):
        load_distribution(tmp_path / "missing.json")


def test_alternatives_and_extra(tmp_path):
    p = save_distribution(Normal(0.0, 1.0), tmp_path / "a.json",
                          alternatives={"kde": KDE(RNG_DATA)}, extra={"days": 50})
    assert isinstance(load_distribution(p, kind="kde"), KDE)
    assert isinstance(load_distribution(p, kind="normal"), Normal)
    with pytest.raises(ValueError, match="alternatives"):
        load_distribution(p, kind="histogram")
    assert json.loads(p.read_text())["extra"] == {"days": 50}


def test_fit_and_goodness_of_fit():
    x = SkewNormal(5.0, 2.0, 4.0).sample(3000, 11)
    sn = fit_distribution(x, "skewnorm")
    assert (sn.loc, sn.scale, sn.shape) == pytest.approx((5.0, 2.0, 4.0), rel=0.15)
    no = fit_distribution(x, "normal")
    assert no.mean() == pytest.approx(x.mean()) and no.std() == pytest.approx(x.std(ddof=1))
    g_sn, g_no = goodness_of_fit(sn, x), goodness_of_fit(no, x)
    assert g_sn["aic"] < g_no["aic"] and g_sn["ks_pvalue"] > 0.01 > g_no["ks_pvalue"]
    assert g_sn["log_likelihood"] == pytest.approx(float(np.sum(stats.skewnorm.logpdf(
        x, sn.shape, sn.loc, sn.scale))))
    assert g_sn["bic"] == pytest.approx(3 * math.log(3000) - 2 * g_sn["log_likelihood"])
    h = fit_distribution(x, "histogram", bins=30)
    assert isinstance(h, Histogram) and h.counts.sum() == 3000
    assert isinstance(fit_distribution(x, "kde"), KDE)
    with pytest.raises(ValueError, match="kind='beta'"):
        fit_distribution(x, "beta")


def test_kde_bandwidth_rules_match_scipy():
    k = KDE(RNG_DATA, "scott")
    ref = stats.gaussian_kde(RNG_DATA, bw_method="scott")
    xs = np.linspace(3, 17, 50)
    np.testing.assert_allclose(k.pdf(xs), ref(xs), rtol=1e-10)
    ks = KDE(RNG_DATA, "silverman")
    np.testing.assert_allclose(ks.pdf(xs), stats.gaussian_kde(RNG_DATA, "silverman")(xs),
                               rtol=1e-10)


def test_shipped_distributions():
    real = load_distribution("real")
    assert isinstance(real, SkewNormal) and real.unit == "kg"
    assert real.mean() == pytest.approx(15742.0, abs=1e-6)
    assert real.std() == pytest.approx(1773.0, abs=1e-6)
    assert real.skewness() == pytest.approx(-0.3667, abs=1e-9)
    assert real.shape < 0 and real.loc > real.mean()
    assert "14,696" in real.provenance and "method of moments" in real.provenance
    for name, std in (("ass1", 1510.0), ("ass2", 3020.0)):
        d = load_distribution(name)
        assert isinstance(d, Normal) and (d.mean(), d.std()) == (15100.0, std)
    assert load_distribution("real", kind="normal").std() == 1773.0


def test_generator_reproduces_shipped_files(tmp_path):
    from busuq import assets
    from busuq.studies.make_distributions import write_all

    for p in write_all(tmp_path):
        shipped = json.loads(assets.path("distributions", p.name).read_text())
        assert json.loads(p.read_text()) == shipped


def test_doctests_of_uq_modules():
    import importlib
    import pkgutil

    failed = 0
    for info in pkgutil.iter_modules(busuq.uq.__path__):
        mod = importlib.import_module(f"busuq.uq.{info.name}")
        failed += doctest.testmod(mod, optionflags=doctest.ELLIPSIS).failed
    assert failed == 0


def test_distribution_base_refuses_an_incomplete_subclass():
    from busuq.uq.distributions import Distribution

    class NoMoments(Distribution):
        def _pdf(self, x):
            return np.ones_like(x)

        def _cdf(self, x):
            return x

        def _ppf(self, u):
            return u

    with pytest.raises(TypeError, match="_moments"):
        NoMoments()
    with pytest.raises(TypeError, match="abstract"):
        Distribution()
