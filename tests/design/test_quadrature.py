"""Quadrature over the truncated mass distribution: exactness and convergence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from busuq.design.quadrature import MASS_RULES, discretised_measure, mass_rule
from busuq.uq import (
    Empirical,
    Histogram,
    Mixture,
    PointMass,
    Truncated,
    load_distribution,
    restrict,
)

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


ATOM_CASES = {"at the empty bus": [(LO, 0.2)], "at full load": [(HI, 0.05)],
              "inside": [(15_500.0, 0.1)], "all three": [(LO, 0.06), (15_500.0, 0.04),
                                                          (HI, 0.02)]}


@pytest.mark.parametrize("case", list(ATOM_CASES))
@pytest.mark.parametrize("rule", MASS_RULES)
def test_every_rule_carries_the_atoms_against_a_direct_sum(rule: str, case: str) -> None:
    """A fleet distribution with point masses: every rule's mean and standard deviation of
    a smooth response against the direct sum (adaptive quadrature of the continuous part
    plus each atom times its probability)."""
    atoms = ATOM_CASES[case]
    cont = _truncated("real")
    p_at = sum(p for _, p in atoms)
    d = Mixture([PointMass(v) for v, _ in atoms] + [cont], [p for _, p in atoms] + [1 - p_at])

    def direct(fn) -> float:
        return (1 - p_at) * _exact(cont, fn) + sum(p * float(fn(v)) for v, p in atoms)

    mean = direct(_g)
    std = np.sqrt(direct(lambda m: (_g(m) - mean) ** 2))
    n = {"gauss": 12, "legendre": 48, "hermite": 48, "grid": 401}[rule]
    r = mass_rule(d, n, rule)
    y = _g(r.mass_kg)
    assert r.weight.sum() == pytest.approx(1.0, rel=1e-14)
    assert abs(r.mean(y) / mean - 1) < 1e-6
    assert abs(r.std(y) / std - 1) < 1e-4
    for v, p in atoms:  # each atom is a node holding at least its probability
        i = np.flatnonzero(r.mass_kg == v)
        assert i.size == 1 and r.weight[i[0]] >= p - 1e-15
    # the same rule on the distribution truncated to a narrower range keeps the atoms in it
    t, _ = restrict(d, LO, 18_000.0)
    inside = [(v, p) for v, p in t.atoms]
    assert [v for v, _ in inside] == [v for v, _ in atoms if v <= 18_000.0]
    rt = mass_rule(t, n if rule != "grid" else 201, rule)
    # against a direct sum over the untruncated mixture's own parts on [LO, 18,000] (not
    # the truncated distribution's mean, which the rule was built from)
    def part(fn) -> float:
        c = integrate.quad(lambda m: fn(m) * cont.pdf(m), LO, 18_000.0, epsabs=0.0,
                           epsrel=1e-12, limit=400)[0]
        return (1 - p_at) * c + sum(p * fn(v) for v, p in atoms if v <= 18_000.0)

    direct_mean = part(lambda m: m) / part(lambda m: 1.0)
    assert rt.mean(rt.mass_kg) == pytest.approx(direct_mean, rel=1e-6)


def test_the_discretised_measure_holds_the_atoms_and_the_continuous_part() -> None:
    cont = _truncated("real")
    d = Mixture([PointMass(LO), cont], [0.2, 0.8])
    m, w = discretised_measure(d)
    assert w.sum() == pytest.approx(1.0, rel=1e-14)
    assert m[-1] == LO and w[-1] == pytest.approx(0.2, rel=1e-14)
    assert np.sum(w * m) == pytest.approx(d.mean(), rel=1e-9)


def test_bad_arguments_are_named() -> None:
    d = _truncated("real")
    with pytest.raises(ValueError, match="rule="):
        mass_rule(d, 8, "simpson")
    with pytest.raises(ValueError, match="n=0"):
        mass_rule(d, 0)
    with pytest.raises(ValueError, match="finite"):
        mass_rule(load_distribution("real"), 8)
