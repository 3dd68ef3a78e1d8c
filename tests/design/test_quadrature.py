"""Quadrature over the truncated mass distribution: exactness and convergence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from busuq.design.quadrature import MASS_RULES, mass_rule
from busuq.uq import Empirical, Histogram, Truncated, load_distribution

LO, HI = 12_200.0, 20_000.0


def _truncated(name: str) -> Truncated:
    return Truncated(load_distribution(name), LO, HI)


def _g(m):
    """A smooth response of the mass with the bus's scale (a comfort-like curve)."""
    x = (np.asarray(m) - 16_000.0) / 4_000.0
    return 0.24 + 0.02 * x + 0.015 * np.exp(3.0 * x) / (1.0 + x**2)


def _exact(dist, fn) -> float:
    return integrate.quad(lambda m: fn(m) * dist.pdf(m), LO, HI, epsabs=0.0, epsrel=1e-12,
                          limit=400)[0]


@pytest.mark.parametrize("name", ["real", "ass1", "ass2"])
def test_gauss_rule_is_exact_for_polynomials_of_degree_below_2n(name: str) -> None:
    d = _truncated(name)
    n = 6
    r = mass_rule(d, n)
    assert np.isclose(r.weight.sum(), 1.0, rtol=1e-14)
    for k in range(2 * n):
        def mono(m, k=k):
            return ((np.asarray(m) - 16_000.0) / 4_000.0) ** k
        np.testing.assert_allclose(r.mean(mono(r.mass_kg)), _exact(d, mono), rtol=1e-9,
                                   atol=1e-12, err_msg=f"degree {k}")


@pytest.mark.parametrize("name", ["real", "ass1", "ass2"])
def test_mean_and_std_converge_to_1e_4_and_beyond(name: str) -> None:
    """Errors of the mean and the standard deviation fall with the node count; the
    default 12 nodes are well inside 1e-4 relative."""
    d = _truncated(name)
    mean = _exact(d, _g)
    std = np.sqrt(_exact(d, lambda m: (_g(m) - mean) ** 2))
    errs = []
    for n in (3, 6, 12):
        r = mass_rule(d, n)
        y = _g(r.mass_kg)
        errs.append(max(abs(r.mean(y) / mean - 1), abs(r.std(y) / std - 1)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-6


@pytest.mark.parametrize("rule", MASS_RULES)
def test_the_germ_rules_converge_to_the_same_expectations(rule: str) -> None:
    """Gauss-Legendre on the uniform germ and Gauss-Hermite on the normal germ, mapped by
    the inverse CDF (the PCE's germs), and the brute-force Simpson grid converge to the
    same expectations."""
    d = _truncated("real")
    mean = _exact(d, _g)
    std = np.sqrt(_exact(d, lambda m: (_g(m) - mean) ** 2))
    n = {"gauss": 12, "legendre": 48, "hermite": 48, "grid": 401}[rule]
    r = mass_rule(d, n, rule)
    y = _g(r.mass_kg)
    assert abs(r.mean(y) / mean - 1) < 1e-6
    assert abs(r.std(y) / std - 1) < 1e-4
    assert np.all((r.mass_kg >= LO) & (r.mass_kg <= HI))


def test_rules_of_densities_without_smoothness_and_of_samples() -> None:
    """A histogram (piecewise-constant density) and an empirical distribution (no density:
    the inverse CDF discretises the measure) give rules with the right mean."""
    h = Histogram([12_000.0, 14_000.0, 16_000.0, 18_000.0, 20_000.0], [1.0, 3.0, 4.0, 2.0])
    r = mass_rule(h, 8)
    assert abs(r.mean(r.mass_kg) / h.mean() - 1) < 1e-5
    e = Empirical(np.random.default_rng(1).normal(15_500.0, 1_500.0, 400).clip(LO, HI))
    r = mass_rule(e, 8)
    assert abs(r.mean(r.mass_kg) / e.mean() - 1) < 1e-3


def test_bad_arguments_are_named() -> None:
    d = _truncated("real")
    with pytest.raises(ValueError, match="rule="):
        mass_rule(d, 8, "simpson")
    with pytest.raises(ValueError, match="n=0"):
        mass_rule(d, 0)
    with pytest.raises(ValueError, match="finite"):
        mass_rule(load_distribution("real"), 8)
