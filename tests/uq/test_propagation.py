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
    loo_errors,
    monte_carlo,
    n_terms,
    pce,
    propagate,
    quasi_monte_carlo,
    stratified_sobol,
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
    r = pce(lambda x: np.exp(a * x[:, 0]), Normal(mu, sigma), n=9, rng=0)
    mean = math.exp(a * mu + 0.5 * (a * sigma) ** 2)
    var = (math.exp((a * sigma) ** 2) - 1) * math.exp(2 * a * mu + (a * sigma) ** 2)
    assert (r.degree, r.n_evaluations, r.fit, r.germ) == (8, 9, "quadrature", "normal")
    assert float(r.mean) == pytest.approx(mean, rel=1e-13)
    assert float(r.variance) == pytest.approx(var, rel=1e-9)
    assert r.validation_error < 1e-6 and r.validation_method == "independent"
    assert r.n_validation == 20 and r.n_evaluations == 9 and r.loo_error is None
    assert r.sobol_first[0] == pytest.approx(1.0) and r.sobol_total[0] == pytest.approx(1.0)
    xs = np.array([[14000.0], [16000.0]])
    np.testing.assert_allclose(r.predict(xs), np.exp(a * xs[:, 0]), rtol=1e-5)


def test_pce_skewnormal_input_through_inverse_cdf():
    s = SkewNormal(17424.4, 2444.2, -1.706)
    r = pce(lambda x: x[:, 0], s, n=15, rng=0)
    assert float(r.mean) == pytest.approx(s.mean(), rel=1e-8)
    assert float(r.variance) == pytest.approx(s.var(), rel=2e-6)
    assert r.validation_error < 1e-5


def test_vector_output_time_series():
    t = np.linspace(0.0, 5.0, 51)
    dists = [Normal(2.0, 0.5), Normal(-1.0, 0.3)]

    def model(x):  # (n, 2) -> (n, 51): a x1 sin t + x2^2
        return x[:, :1] * np.sin(t)[None, :] + x[:, 1:2] ** 2

    mean = 2.0 * np.sin(t) + (1.0 + 0.09)
    var = 0.25 * np.sin(t) ** 2 + (2 * 0.3**4 + 4 * 1.0 * 0.3**2)  # Var(x2^2)
    r = pce(model, dists, n=16, rng=0)
    assert r.coefficients.shape == (n_terms(3, 2), 51) and r.mean.shape == (51,)
    np.testing.assert_allclose(r.mean, mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r.variance, var, rtol=1e-10, atol=1e-12)
    assert r.validation_error_output.shape == (51,) and r.validation_error < 1e-10
    assert r.validation_outputs.shape == (20, 51) and r.validation_inputs.shape == (20, 2)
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
    assert r.loo_error < 1e-4 and r.validation_error == r.corrected_loo_error < 1e-4
    q = pce(ishigami, UNIFORM_PI, degree=12, germ="uniform", rng=0)
    assert q.n_evaluations == 13**3
    np.testing.assert_allclose(q.sobol_first, s1, atol=1e-4)
    np.testing.assert_allclose(q.sobol_total, st, atol=1e-4)


def test_degree_from_budget_and_too_high_degree():
    d = Normal(0.0, 1.0)
    f = lambda x: x[:, 0] ** 2  # noqa: E731
    assert pce(f, d, n=20).degree == 19
    assert pce(f, [d, d], n=20).degree == 3  # 4 x 4 grid
    # degree-adaptive regression: x^2 is exact from degree 2 on, so 2 is chosen among 0..9
    r = pce(f, d, n=20, fit="regression", rng=0)
    assert r.degree == 2 and r.degree_selection == "corrected_loo"
    assert sorted(r.degree_errors) == list(range(10))  # 2 x 10 terms <= 20
    assert pce(f, d, n=20, degree=4, fit="regression", rng=0).degree_selection == "given"
    assert pce(f, d, n=20).degree_selection == "budget"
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


# ------------------------------------------------------------------------------------------
# the error figure: validation_error against the true generalisation error
# ------------------------------------------------------------------------------------------
MASS = Normal(15_100.0, 1_510.0)
MASS_RANGE = FromScipy(stats.uniform(12_200.0, 7_800.0))


def _kink(x):  # |m - 15,500 kg| / 1,000 kg: no polynomial represents the kink
    return np.abs(x[:, 0] - 15_500.0) / 1_000.0


def _step(x):  # 1 above 16,000 kg: the worst case for a polynomial
    return (x[:, 0] > 16_000.0).astype(float)


def _smooth_step(x):  # arctan over +-1 std: smooth, but far from low degree
    return np.arctan(4.0 * (x[:, 0] - 15_100.0) / 1_510.0)


def _true_relative_error(r, f, dist, n=100_000, seed=12345):
    x = dist.ppf(np.random.default_rng(seed).random(n))[:, None]
    y = f(x)
    return float(np.mean((y - r.predict(x)) ** 2) / np.var(y))


@pytest.mark.parametrize(("f", "dist", "options"), [
    (_smooth_step, MASS, {"n": 10}),  # quadrature, Gauss-Hermite, 20 independent points
    (_kink, MASS, {"n": 8}),
    (_step, MASS, {"n": 12}),
    (_kink, MASS_RANGE, {"n": 8, "germ": "uniform"}),  # Gauss-Legendre
    (_kink, MASS_RANGE, {"n": 60, "degree": 5, "fit": "regression", "germ": "uniform"}),
    (_step, MASS_RANGE, {"n": 40, "degree": 3, "fit": "regression", "germ": "uniform"}),
    (_smooth_step, MASS_RANGE, {"n": 30, "degree": 4, "fit": "regression", "germ": "uniform"}),
], ids=["quad-hermite-arctan", "quad-hermite-kink", "quad-hermite-step", "quad-legendre-kink",
        "regr-legendre-kink", "regr-legendre-step", "regr-legendre-arctan"])
def test_validation_error_is_within_5x_of_the_true_generalisation_error(f, dist, options):
    """On functions a low degree cannot represent, for five seeds each (no chosen seed)."""
    for seed in range(5):
        r = pce(f, dist, rng=seed, **options)
        true = _true_relative_error(r, f, dist)
        assert true > 1e-4  # the expansion really is poor here
        assert true / 5 < r.validation_error < 5 * true, (seed, r.validation_error, true)
        if r.fit == "regression":
            assert r.validation_method == "corrected_loo" and r.n_validation == 0
            assert r.validation_error == r.corrected_loo_error > r.loo_error
        else:
            assert r.validation_method == "independent" and r.n_validation == 20


def test_loo_formula_equals_refitting_without_each_sample():
    """The hat-matrix LOO and the correction factor against a brute-force computation."""
    from busuq.uq.propagation import _basis_matrix

    r = pce(_smooth_step, MASS_RANGE, n=25, degree=4, fit="regression", germ="uniform", rng=3)
    phi = _basis_matrix(r.germ_nodes, r.multi_indices, "uniform")
    y = np.column_stack([r.outputs, r.outputs**2])  # two outputs
    n, p = phi.shape
    res = np.empty_like(y)
    for i in range(n):
        keep = np.arange(n) != i
        c, *_ = np.linalg.lstsq(phi[keep], y[keep], rcond=None)
        res[i] = y[i] - phi[i] @ c
    mse, var, per, per_c, t = loo_errors(phi, y)
    np.testing.assert_allclose(mse, np.mean(res**2, axis=0), rtol=1e-10)
    np.testing.assert_allclose(per, np.mean(res**2, axis=0) / np.var(y, axis=0, ddof=1),
                               rtol=1e-10)
    c_emp = phi.T @ phi / n
    assert t == pytest.approx(n / (n - p) * (1 + np.trace(np.linalg.inv(c_emp)) / n), rel=1e-10)
    np.testing.assert_allclose(per_c, per * t, rtol=1e-14)
    assert r.loo_error == pytest.approx(per[0], rel=1e-10)
    assert r.corrected_loo_error == pytest.approx(per_c[0], rel=1e-10)
    # a large sample: the correction factor tends to 1
    big = pce(_smooth_step, MASS_RANGE, n=4000, degree=4, fit="regression", germ="uniform",
              rng=3)
    assert big.corrected_loo_error / big.loo_error == pytest.approx(1.0, abs=5e-3)
    with pytest.raises(ValueError, match="more samples than basis terms"):
        loo_errors(phi[:5], y[:5])


def test_validation_points_come_from_the_fits_rng_and_are_checked():
    a, b = pce(_kink, MASS, n=8, rng=7), pce(_kink, MASS, n=8, rng=7)
    assert a.validation_error == b.validation_error
    np.testing.assert_array_equal(a.validation_inputs, b.validation_inputs)
    c = pce(_kink, MASS, n=8, rng=8, n_validation=50)
    assert c.n_validation == 50 and not np.array_equal(a.validation_inputs[:, 0],
                                                       c.validation_inputs[:20, 0])
    np.testing.assert_array_equal(a.coefficients, c.coefficients)  # the fit is deterministic
    # the validation inputs follow the input distribution
    big = pce(_kink, MASS, n=3, rng=1, n_validation=4000)
    assert stats.kstest(big.validation_inputs[:, 0], MASS.cdf).pvalue > 1e-3
    r = pce(_kink, MASS_RANGE, n=40, degree=3, fit="regression", germ="uniform", rng=0,
            n_validation=30)
    assert r.validation_method == "independent" and r.corrected_loo_error is not None
    for bad, fit in ((1, "quadrature"), (0, "quadrature"), (1, "regression"), (-2, "regression"),
                     (2.5, "quadrature"), (True, "quadrature")):
        with pytest.raises(ValueError, match=f"n_validation={bad!r} evaluations"):
            pce(_kink, MASS, n=20, fit=fit, rng=0, n_validation=bad)


def _resonance(x):  # a damped resonance over the mass: smooth, but no low-degree polynomial
    return 1.0 / np.sqrt((1.0 - (x[:, 0] / 16_000.0) ** 2) ** 2 + 0.3**2)


@pytest.mark.parametrize("f", [_resonance, _smooth_step], ids=["resonance", "arctan"])
def test_degree_adaptive_regression_reports_an_error_that_can_be_trusted(f):
    """20 regression points on a normal input (the ``busuq uq run --fit regression`` default):
    each candidate degree's error is the corrected LOO of that degree's own fit, the least
    one is chosen, and its figure is within 5x of the true generalisation error (five seeds);
    the largest degree the budget allows (9) diverges in the tails and
    its corrected LOO is no longer an estimate of anything (off by more than 100x)."""
    for seed in range(5):
        r = pce(f, MASS, n=20, fit="regression", rng=seed)
        for p, err in r.degree_errors.items():
            fixed = pce(f, MASS, n=20, degree=p, fit="regression", rng=seed)
            assert err == pytest.approx(fixed.corrected_loo_error, rel=1e-9)
        assert r.degree == min(r.degree_errors, key=r.degree_errors.get)
        assert r.validation_error == r.degree_errors[r.degree] == r.corrected_loo_error
        true = _true_relative_error(r, f, MASS)
        assert true / 5 < r.validation_error < 5 * true, (seed, r.validation_error, true)
        top = pce(f, MASS, n=20, degree=9, fit="regression", rng=seed)
        true_top = _true_relative_error(top, f, MASS)
        assert true_top > true
        assert not true_top / 100 < top.corrected_loo_error < 100 * true_top


def test_degree_criterion_reduces_the_per_output_errors():
    """Two outputs of very different scale: pooled, the large one decides the degree; a
    criterion that looks at the small one alone chooses by it (its own corrected LOO)."""
    def f(x):
        return np.column_stack([1e3 * (x[:, 0] / 15_000.0) ** 2, _smooth_step(x)])

    pooled = pce(f, MASS, n=20, fit="regression", rng=1)
    small = pce(f, MASS, n=20, fit="regression", rng=1,
                degree_criterion=lambda err, var: float(err[1]))
    alone = pce(_smooth_step, MASS, n=20, fit="regression", rng=1)
    assert pooled.degree == 2  # the quadratic is exact from degree 2 and outweighs the rest
    assert small.degree == alone.degree != 2
    assert small.degree_errors == pytest.approx(alone.degree_errors, rel=1e-9)


def test_stratified_sobol_indices_of_a_model_with_a_discrete_input():
    """y = x1 + k x2 + k / 2, x1, x2 ~ U(-1, 1), k uniform on {0, 1, 2}: V = 19/18 and the
    closed-form indices S = (6, 6, 3) / 19, T = (6, 10, 7) / 19 (x1, x2, k), from one exact
    degree-2 regression per level; and the ishigami function split on a 3-level x3."""
    u = [FromScipy(stats.uniform(-1.0, 2.0)) for _ in range(2)]
    fits = [pce(lambda x, k=k: x[:, 0] + k * x[:, 1] + 0.5 * k, u, 12, fit="regression",
                germ="uniform", rng=k, degree=2) for k in (0, 1, 2)]
    r = stratified_sobol(fits, np.full(3, 1 / 3))
    assert float(r.mean) == pytest.approx(0.5, abs=1e-12)
    assert float(r.variance) == pytest.approx(19 / 18, abs=1e-12)
    np.testing.assert_allclose(r.sobol_first, np.array([6, 6, 3]) / 19, atol=1e-12)
    np.testing.assert_allclose(r.sobol_total, np.array([6, 10, 7]) / 19, atol=1e-12)
    np.testing.assert_allclose(r.level_means, [0.0, 0.5, 1.0], atol=1e-12)
    # a vector output, one level only: the expansion's own indices
    two = [pce(lambda x: np.stack([x[:, 0], x[:, 0] + x[:, 1]], axis=1), u, 12,
               fit="regression", germ="uniform", rng=0, degree=2)]
    one = stratified_sobol(two, [1.0])
    np.testing.assert_allclose(one.sobol_first[:2], two[0].sobol_first, atol=1e-12)
    assert np.all(one.sobol_first[2] == 0.0) and np.allclose(one.sobol_total[2], 0.0)


def test_stratified_sobol_matches_a_monte_carlo_estimate():
    """Ishigami with x3 on 3 levels {-pi, 0, pi}: the stratified indices against pick-freeze
    (Saltelli / Jansen) estimates from 2 million direct evaluations."""
    levels = np.array([-math.pi, 0.0, math.pi])
    fits = [pce(lambda x, z=z: ishigami(np.column_stack([x, np.full(len(x), z)])),
                UNIFORM_PI[:2], 200, fit="regression", germ="uniform", rng=1, degree=10)
            for z in levels]
    r = stratified_sobol(fits, np.full(3, 1 / 3))
    rng = np.random.default_rng(0)
    n = 400_000

    def draw():
        return np.column_stack([rng.uniform(-math.pi, math.pi, (n, 2)),
                                levels[rng.integers(0, 3, n)]])

    a, b = draw(), draw()
    fa, fb = ishigami(a), ishigami(b)
    var = np.var(np.concatenate([fa, fb]))
    for j in range(3):
        ab = a.copy()
        ab[:, j] = b[:, j]
        fab = ishigami(ab)
        first = np.mean(fb * (fab - fa)) / var  # Saltelli 2010
        total = 0.5 * np.mean((fa - fab) ** 2) / var  # Jansen
        assert r.sobol_first[j] == pytest.approx(first, abs=0.01), j
        assert r.sobol_total[j] == pytest.approx(total, abs=0.01), j


@pytest.mark.parametrize("weights, match", [([0.5], "one per expansion"),
                                            ([0.7, 0.7], "sum to 1")])
def test_stratified_sobol_refuses_bad_weights(weights, match):
    u = [FromScipy(stats.uniform(0.0, 1.0))]
    fits = [pce(lambda x: x[:, 0], u, 4, fit="regression", germ="uniform", rng=0,
                degree=1)] * 2
    with pytest.raises(ValueError, match=match):
        stratified_sobol(fits, weights)
