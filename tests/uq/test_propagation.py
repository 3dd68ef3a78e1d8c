"""Propagation: MC/QMC/PCE against closed-form moments, Ishigami Sobol indices, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from busuq.uq import (
    FromScipy,
    Normal,
    SkewNormal,
    from_chaospy,
    monte_carlo,
    n_terms,
    pce,
    propagate,
    quasi_monte_carlo,
    to_chaospy,
)

A, B = 7.0, 0.1


def ishigami(x):
    return np.sin(x[:, 0]) + A * np.sin(x[:, 1]) ** 2 + B * x[:, 2] ** 4 * np.sin(x[:, 0])


def ishigami_reference():
    v = A**2 / 8 + B * math.pi**4 / 5 + B**2 * math.pi**8 / 18 + 0.5
    v1 = 0.5 * (1 + B * math.pi**4 / 5) ** 2
    v2 = A**2 / 8
    vt3 = 8 * B**2 * math.pi**8 / 225
    return v, np.array([v1, v2, 0.0]) / v, np.array([v1 + vt3, v2, vt3]) / v


UNIFORM_PI = [FromScipy(stats.uniform(-math.pi, 2 * math.pi)) for _ in range(3)]


def test_layout_helper_round_trip():
    x = np.arange(12.0).reshape(4, 3)
    assert to_chaospy(x).shape == (3, 4)
    np.testing.assert_array_equal(from_chaospy(to_chaospy(x)), x)
    assert from_chaospy(np.arange(5.0)).shape == (5, 1)


def test_pce_lognormal_exact_in_nine_gauss_nodes():
    mu, sigma, a = 15100.0, 1510.0, 1.0 / 3000.0
    r = pce(lambda x: np.exp(a * x[:, 0]), Normal(mu, sigma), n=9)
    mean = math.exp(a * mu + 0.5 * (a * sigma) ** 2)
    var = (math.exp((a * sigma) ** 2) - 1) * math.exp(2 * a * mu + (a * sigma) ** 2)
    assert (r.degree, r.n_evaluations, r.fit, r.germ) == (8, 9, "quadrature", "normal")
    assert float(r.mean) == pytest.approx(mean, rel=1e-13)
    assert float(r.variance) == pytest.approx(var, rel=1e-9)
    assert r.loo_error < 1e-6 and r.loo_basis_size == 8
    assert r.sobol_first[0] == pytest.approx(1.0) and r.sobol_total[0] == pytest.approx(1.0)
    xs = np.array([[14000.0], [16000.0]])
    np.testing.assert_allclose(r.predict(xs), np.exp(a * xs[:, 0]), rtol=1e-5)


def test_pce_skewnormal_input_through_inverse_cdf():
    s = SkewNormal(17424.4, 2444.2, -1.706)
    r = pce(lambda x: x[:, 0], s, n=15)
    assert float(r.mean) == pytest.approx(s.mean(), rel=1e-8)
    assert float(r.variance) == pytest.approx(s.var(), rel=2e-6)
    assert r.loo_error < 1e-5


def test_vector_output_time_series():
    t = np.linspace(0.0, 5.0, 51)
    dists = [Normal(2.0, 0.5), Normal(-1.0, 0.3)]

    def model(x):  # (n, 2) -> (n, 51): a x1 sin t + x2^2
        return x[:, :1] * np.sin(t)[None, :] + x[:, 1:2] ** 2

    mean = 2.0 * np.sin(t) + (1.0 + 0.09)
    var = 0.25 * np.sin(t) ** 2 + (2 * 0.3**4 + 4 * 1.0 * 0.3**2)  # Var(x2^2)
    r = pce(model, dists, n=16)
    assert r.coefficients.shape == (n_terms(3, 2), 51) and r.mean.shape == (51,)
    np.testing.assert_allclose(r.mean, mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r.variance, var, rtol=1e-10, atol=1e-12)
    assert r.loo_error_output.shape == (51,) and r.loo_error < 1e-10
    rr = pce(model, dists, n=60, fit="regression", rng=1)
    np.testing.assert_allclose(rr.mean, mean, rtol=1e-10, atol=1e-10)
    mc = monte_carlo(model, dists, 20000, rng=2)
    assert mc.outputs.shape == (20000, 51) and mc.inputs.shape == (20000, 2)
    assert np.all(np.abs(mc.mean - mean) < 5 * np.sqrt(var / 20000))
    qm = quasi_monte_carlo(model, dists, 4096, rng=3)
    assert np.max(np.abs(qm.mean - mean)) < 2e-3
    assert r.response_samples(1000, rng=4).shape == (1000, 51)


def test_ishigami_sobol_indices_regression_and_quadrature():
    v, s1, st = ishigami_reference()
    r = pce(ishigami, UNIFORM_PI, n=1500, degree=10, fit="regression", germ="uniform", rng=0)
    assert float(r.mean) == pytest.approx(A / 2, abs=5e-3)
    assert float(r.variance) == pytest.approx(v, rel=5e-3)
    np.testing.assert_allclose(r.sobol_first, s1, atol=5e-3)
    np.testing.assert_allclose(r.sobol_total, st, atol=5e-3)
    assert r.loo_error < 1e-4
    q = pce(ishigami, UNIFORM_PI, degree=12, germ="uniform")
    assert q.n_evaluations == 13**3
    np.testing.assert_allclose(q.sobol_first, s1, atol=1e-4)
    np.testing.assert_allclose(q.sobol_total, st, atol=1e-4)


def test_degree_from_budget_and_too_high_degree():
    d = Normal(0.0, 1.0)
    f = lambda x: x[:, 0] ** 2  # noqa: E731
    assert pce(f, d, n=20).degree == 19
    assert pce(f, [d, d], n=20).degree == 3  # 4 x 4 grid
    assert pce(f, d, n=20, fit="regression", rng=0).degree == 9  # 2 x 10 terms <= 20
    with pytest.raises(ValueError, match="degree=9"):
        pce(f, d, n=5, degree=9)
    with pytest.raises(ValueError, match="regression needs n > P"):
        pce(f, [d, d], n=10, degree=3, fit="regression", rng=0)
    with pytest.raises(ValueError, match="needs n"):
        pce(f, d, fit="regression", degree=2)
    with pytest.raises(ValueError, match="method='sobol'"):
        propagate(f, d, "sobol", n=10)


def test_same_seed_same_numbers():
    f = lambda x: np.sin(x[:, 0])  # noqa: E731
    d = Normal(0.0, 1.0)
    for method in ("mc", "qmc"):
        a, b = propagate(f, d, method, n=64, rng=5), propagate(f, d, method, n=64, rng=5)
        np.testing.assert_array_equal(a.outputs, b.outputs)
    a = propagate(f, d, "pce", n=30, rng=5, fit="regression")
    b = propagate(f, d, "pce", n=30, rng=np.random.default_rng(5), fit="regression")
    np.testing.assert_array_equal(a.coefficients, b.coefficients)


def test_model_output_checked():
    with pytest.raises(ValueError, match="non-finite"):
        monte_carlo(lambda x: np.full(len(x), np.nan), Normal(0.0, 1.0), 4, rng=0)
    with pytest.raises(ValueError, match="shape"):
        monte_carlo(lambda x: np.zeros(3), Normal(0.0, 1.0), 4, rng=0)


def test_germ_map_keeps_both_tails_and_high_degree_works():
    xi = np.array([-12.0, -3.0, 0.0, 3.0, 12.0])
    s = SkewNormal(17424.4, 2444.2, -1.706)
    x = s.from_normal_germ(xi)
    assert np.all(np.isfinite(x)) and np.all(np.diff(x) > 0)
    ref = np.where(xi <= 0, stats.skewnorm.ppf(stats.norm.cdf(xi), -1.706, 17424.4, 2444.2),
                   stats.skewnorm.isf(stats.norm.sf(xi), -1.706, 17424.4, 2444.2))
    np.testing.assert_allclose(x, ref, rtol=1e-12)
    np.testing.assert_allclose(s.to_normal_germ(x[1:4]), xi[1:4], atol=1e-9)
    r = pce(lambda x: x[:, 0], s, n=60)  # Gauss-Hermite nodes reach |xi| ~ 10.2
    assert float(r.mean) == pytest.approx(s.mean(), rel=1e-12)
    assert float(r.variance) == pytest.approx(s.var(), rel=1e-10)
