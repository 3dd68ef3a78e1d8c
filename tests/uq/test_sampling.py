"""Rejection, inverse-CDF and QMC sampling against analytic moments, 1/M and KS tests."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from busuq.uq import (
    FromScipy,
    Normal,
    SkewNormal,
    inverse_cdf_sample,
    rejection_sample,
    sample_inputs,
    uniform_points,
)


def _rate_within(res, sigmas=5.0):
    p = res.theoretical_rate
    se = math.sqrt(p * (1 - p) / res.n_proposed)
    assert abs(res.acceptance_rate - p) < sigmas * se, (res.acceptance_rate, p, se)


@pytest.mark.parametrize("proposal", ["piecewise", "uniform"])
def test_unnormalised_beta_on_interval(proposal):
    a, b = 2.0, 5.0
    res = rejection_sample(lambda x: 7.3 * x ** (a - 1) * (1 - x) ** (b - 1), 20000, rng=3,
                           lower=0.0, upper=1.0, proposal=proposal)
    ref = stats.beta(a, b)
    assert res.envelope == proposal and res.violations == 0
    assert res.samples.shape == (20000,)
    assert res.mass == pytest.approx(7.3 * math.gamma(a) * math.gamma(b) / math.gamma(a + b),
                                     rel=1e-6)
    _rate_within(res)
    m, v = ref.stats()
    se = math.sqrt(v / 20000)
    assert abs(res.samples.mean() - m) < 5 * se
    assert res.samples.var() == pytest.approx(float(v), rel=0.05)
    assert stats.kstest(res.samples, ref.cdf).pvalue > 1e-3
    if proposal == "uniform":  # M = safety x the density at its mode 0.2
        assert res.M == pytest.approx(1.05 * ref.pdf(0.2), rel=1e-3)
    else:
        assert res.theoretical_rate > 0.9


def test_infinite_support_normal_proposal_skewnormal():
    d = SkewNormal(17424.4, 2444.2, -1.706)
    res = rejection_sample(d, 20000, rng=5)
    assert res.envelope == "normal" and res.violations == 0
    _rate_within(res)
    se = d.std() / math.sqrt(20000)
    assert abs(res.samples.mean() - d.mean()) < 5 * se
    assert res.samples.std() == pytest.approx(d.std(), rel=0.03)
    assert stats.skew(res.samples) == pytest.approx(d.skewness(), abs=0.1)
    assert stats.kstest(res.samples, d.cdf).pvalue > 1e-3


def test_explicit_proposal_and_reproducibility():
    f = lambda x: np.exp(-0.5 * x**2) * (1 + np.sin(3 * x) ** 2)  # noqa: E731
    a = rejection_sample(f, 5000, rng=9, proposal=Normal(0.0, 1.5))
    b = rejection_sample(f, 5000, rng=np.random.default_rng(9), proposal=Normal(0.0, 1.5))
    np.testing.assert_array_equal(a.samples, b.samples)
    assert a.envelope == "proposal" and a.violations == 0
    _rate_within(a)
    # analytic mass: int exp(-x^2/2)(1 + sin^2 3x) = sqrt(2 pi) (1.5 - exp(-18)/2)
    assert a.mass == pytest.approx(math.sqrt(2 * math.pi) * (1.5 - 0.5 * math.exp(-18)),
                                   rel=1e-6)


@pytest.mark.parametrize(
    "f, match",
    [
        (lambda x: x - 0.5, "negative"),
        (lambda x: np.zeros_like(x), "zero mass"),
        (lambda x: np.where(x > 0.5, np.inf, 1.0), "not finite"),
    ],
)
def test_bad_densities_raise(f, match):
    with pytest.raises(ValueError, match=match):
        rejection_sample(f, 10, rng=0, lower=0.0, upper=1.0)


def test_infinite_callable_needs_hint():
    with pytest.raises(ValueError, match="infinite interval"):
        rejection_sample(lambda x: np.exp(-x * x), 10, rng=0)
    with pytest.raises(ValueError, match="heavier"):
        rejection_sample(FromScipy(stats.cauchy()), 10, rng=0)


def test_inverse_cdf_and_qmc():
    d = Normal(2.0, 3.0)
    x = inverse_cdf_sample(d, 4000, 1)
    np.testing.assert_array_equal(x, d.ppf(np.random.default_rng(1).random(4000)))
    assert stats.kstest(x, d.cdf).pvalue > 1e-3
    for method in ("sobol", "halton"):
        u = uniform_points(1024, 3, method, rng=2)
        assert u.shape == (1024, 3) and u.min() > 0 and u.max() < 1
        np.testing.assert_array_equal(u, uniform_points(1024, 3, method, rng=2))
        # QMC integrates the mean of a smooth function far better than 1/sqrt(n)
        assert abs(np.mean(np.prod(u, axis=1)) - 0.125) < 2e-3
    xs = sample_inputs([d, Normal(0.0, 1.0)], 4096, "sobol", rng=4)
    assert abs(xs[:, 0].mean() - 2.0) < 0.01 and abs(xs[:, 1].std() - 1.0) < 0.01
    with pytest.raises(ValueError, match="method='lhs'"):
        uniform_points(4, 1, "lhs")
