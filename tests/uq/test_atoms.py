"""Point masses (atoms) are first-class: probability, moments, CDF/quantiles, truncation,
sampling, the file round trip and the PIT, on mixtures with atoms at each bound and inside.

The references are closed forms: a mixture of atoms and truncated normals, whose moments
come from :func:`scipy.stats.truncnorm`, and its CDF written out by hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, special, stats

from busuq.uq import (
    BoundedKDE,
    Mixture,
    Normal,
    PointMass,
    Truncated,
    load_distribution,
    marginal_pit,
    mixture_moments,
    restrict,
    save_distribution,
)

LO, HI = 12_200.0, 20_000.0


class _Reference:
    """``p_c TN(mu, sigma; a, b) + sum p_i delta(v_i)`` in closed form (scipy)."""

    def __init__(self, mu, sigma, a, b, atoms, p_cont):
        self.tn = stats.truncnorm((a - mu) / sigma, (b - mu) / sigma, loc=mu, scale=sigma)
        self.atoms = [(float(v), float(p)) for v, p in atoms]
        self.p_cont = float(p_cont)

    def cdf(self, x, left=False):
        jumps = sum(p for v, p in self.atoms if (v < x if left else v <= x))
        return self.p_cont * float(self.tn.cdf(x)) + jumps

    def raw(self, k):
        tn_raw = self.tn.moment(k)
        return self.p_cont * tn_raw + sum(p * v**k for v, p in self.atoms)

    def moments(self):
        m = self.raw(1)
        var = self.raw(2) - m * m
        m3 = self.raw(3) - 3 * m * self.raw(2) + 2 * m**3
        s = math.sqrt(var)
        return m, s, m3 / s**3


def _mixture(atoms, mu=16_000.0, sigma=2_000.0, a=LO, b=HI):
    p_at = sum(p for _, p in atoms)
    cont = Truncated(Normal(mu, sigma), a, b)
    comps = [PointMass(v) for v, _ in atoms] + [cont]
    return Mixture(comps, [p for _, p in atoms] + [1.0 - p_at]), _Reference(
        mu, sigma, a, b, atoms, 1.0 - p_at)


CASES = {
    "lower bound": [(LO, 0.2)],
    "upper bound": [(HI, 0.1)],
    "inside": [(15_000.0, 0.15)],
    "all three": [(LO, 0.1), (15_000.0, 0.05), (HI, 0.05)],
}


@pytest.mark.parametrize("case", list(CASES))
def test_probability_moments_cdf_and_quantiles_at_the_atoms(case):
    d, ref = _mixture(CASES[case])
    cont, w = d.continuous_part()
    assert math.isclose(w + sum(p for _, p in d.atoms), 1.0, rel_tol=1e-14)
    assert cont.atoms == () and math.isclose(float(cont.cdf(HI)), 1.0)
    np.testing.assert_allclose((d.mean(), d.std(), d.skewness()), ref.moments(), rtol=1e-10)
    assert float(d.cdf(LO - 1.0)) == 0.0 and float(d.cdf(HI)) == 1.0
    for v, p in d.atoms:
        left = float(d.cdf(np.nextafter(v, -np.inf)))
        right = float(d.cdf(v))
        assert math.isclose(right - left, p, rel_tol=1e-9), v
        assert math.isclose(right, ref.cdf(v), rel_tol=1e-12)
        # every probability inside the jump maps to the atom, just outside it does not
        for u in (left + 1e-9, 0.5 * (left + right), right):
            assert float(d.ppf(u)) == v
        if right < 1.0 - 1e-6:
            assert float(d.ppf(right + 1e-6)) > v
    for x in (13_000.0, 16_500.0, 19_000.0):
        assert math.isclose(float(d.cdf(x)), ref.cdf(x), rel_tol=1e-12)


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("bounds", [(LO, HI), (LO, 18_000.0), (13_000.0, HI),
                                    (14_000.0, 17_000.0)])
def test_restrict_keeps_the_atoms_inside_and_conserves_probability(case, bounds):
    d, ref = _mixture(CASES[case])
    a, b = bounds
    t, cut = restrict(d, a, b)
    inside = ref.cdf(b) - ref.cdf(a, left=True)
    assert math.isclose(cut, 1.0 - inside, rel_tol=1e-10, abs_tol=1e-12)
    want = [(v, p / inside) for v, p in ref.atoms if a <= v <= b]
    assert len(t.atoms) == len(want)
    for (v, p), (v2, p2) in zip(t.atoms, want, strict=True):
        assert v == v2 and math.isclose(p, p2, rel_tol=1e-10)
    _, w = t.continuous_part()
    assert math.isclose(w + sum(p for _, p in t.atoms), 1.0, abs_tol=1e-12)
    assert float(t.cdf(np.nextafter(a, -np.inf))) == 0.0
    assert math.isclose(float(t.cdf(b)), 1.0, abs_tol=1e-12)
    for x in np.linspace(a, b, 7):
        expect = (ref.cdf(x) - ref.cdf(a, left=True)) / inside
        assert math.isclose(float(t.cdf(x)), expect, rel_tol=1e-9, abs_tol=1e-12)
    # moments of the restricted mixture against their closed form
    tn = stats.truncnorm((max(a, LO) - 16_000.0) / 2_000.0, (min(b, HI) - 16_000.0) / 2_000.0,
                         loc=16_000.0, scale=2_000.0)
    p_c = ref.p_cont * (float(ref.tn.cdf(b)) - float(ref.tn.cdf(a))) / inside
    sub = _Reference(16_000.0, 2_000.0, max(a, LO), min(b, HI), want, p_c)
    sub.tn = tn
    np.testing.assert_allclose((t.mean(), t.std()), sub.moments()[:2], rtol=1e-9)


def test_restrict_of_the_issue_case_keeps_30_percent_at_the_empty_bus():
    m = Mixture([PointMass(LO), Normal(16_000.0, 2_500.0)], [0.3, 0.7])
    t, cut = restrict(m, LO, HI)
    below = 0.7 * special.ndtr((LO - 16_000.0) / 2_500.0)
    above = 0.7 * special.ndtr(-(HI - 16_000.0) / 2_500.0)
    assert math.isclose(cut, below + above, rel_tol=1e-10)
    (v, p), = t.atoms
    assert v == LO and math.isclose(p, 0.3 / (1.0 - cut), rel_tol=1e-12)
    assert math.isclose(float(t.cdf(LO)), p, rel_tol=1e-12)
    x = t.sample(20_000, np.random.default_rng(3))
    share = float(np.mean(x == LO))
    assert abs(share - p) < 5.0 * math.sqrt(p * (1 - p) / x.size)
    assert x.min() == LO and x.max() <= HI


@pytest.mark.parametrize("case", list(CASES))
def test_sampling_hits_each_atom_with_its_probability(case):
    d, _ = _mixture(CASES[case])
    x = d.sample(40_000, np.random.default_rng(11))
    for v, p in d.atoms:
        share = float(np.mean(x == v))
        assert abs(share - p) < 5.0 * math.sqrt(p * (1 - p) / x.size), v
    # the same seed gives the same numbers
    np.testing.assert_array_equal(x, d.sample(40_000, np.random.default_rng(11)))


def test_file_round_trip_keeps_atoms_of_a_truncated_mixture(tmp_path):
    cont = BoundedKDE(np.linspace(12_500.0, 19_500.0, 40), 400.0, LO, HI)
    d = Mixture([PointMass(LO), cont], [0.12, 0.88], name="fleet")
    t, _ = restrict(d, LO, 18_500.0)
    for dist in (d, t):
        path = tmp_path / "d.json"
        save_distribution(dist, path)
        back = load_distribution(path)
        np.testing.assert_allclose(np.array(back.atoms), np.array(dist.atoms), rtol=1e-14)
        assert back.mean() == pytest.approx(dist.mean(), rel=1e-12)
        assert back.std() == pytest.approx(dist.std(), rel=1e-12)
        u = np.linspace(0.0, 1.0, 11)
        np.testing.assert_allclose(back.ppf(u), dist.ppf(u), rtol=1e-12)


def test_truncated_moments_include_the_atoms_of_a_kde_mixture():
    cont = BoundedKDE(np.linspace(12_500.0, 19_500.0, 30), 500.0, LO, HI)
    d = Mixture([PointMass(LO), PointMass(17_000.0), cont], [0.1, 0.05, 0.85])
    t, _ = restrict(d, LO, 18_000.0)
    # independent of the truncation's code: the untruncated parts (the KDE's own density,
    # the atoms with their given probabilities) summed directly over [LO, 18,000] and
    # normalised by what they hold there
    def mom(k):
        c = integrate.quad(lambda m: m**k * float(cont.pdf(m)), LO, 18_000.0, epsrel=1e-12,
                           limit=400)[0]
        return 0.85 * c + 0.1 * LO**k + 0.05 * 17_000.0**k
    z = mom(0)
    mean = mom(1) / z
    assert math.isclose(t.mean(), mean, rel_tol=1e-10)
    assert math.isclose(t.std(), math.sqrt(mom(2) / z - mean**2), rel_tol=1e-7)
    # and the truncated atoms hold their renormalised probabilities
    np.testing.assert_allclose(sorted(t.atoms), [(LO, 0.1 / z), (17_000.0, 0.05 / z)],
                               rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(p_low=st.floats(0.0, 0.4), p_mid=st.floats(0.0, 0.3), mid=st.floats(13_000.0, 19_000.0),
       a=st.floats(LO - 500.0, 15_000.0), width=st.floats(1_000.0, 8_000.0))
def test_property_restrict_conserves_probability_and_atoms(p_low, p_mid, mid, a, width):
    atoms = [(LO, p_low), (mid, p_mid)]
    atoms = [(v, p) for v, p in atoms if p > 0.0]
    d, ref = _mixture(atoms)
    b = min(a + width, HI + 500.0)
    inside = ref.cdf(b) - ref.cdf(a, left=True)
    if inside < 1e-6:
        with pytest.raises(ValueError):
            restrict(d, a, b)
        return
    t, cut = restrict(d, a, b)
    assert math.isclose(cut + inside, 1.0, abs_tol=1e-10)
    _, w = t.continuous_part()
    assert math.isclose(w + sum(p for _, p in t.atoms), 1.0, abs_tol=1e-10)
    assert {v for v, _ in t.atoms} == {v for v, _ in atoms if a <= v <= b}
    assert math.isclose(float(t.cdf(t.support[1])), 1.0, abs_tol=1e-10)


def test_marginal_pit_ends_at_one_and_equals_the_convolution():
    cont = Truncated(Normal(16_000.0, 2_000.0), LO, HI)
    for atom_at in (LO, 15_000.0, HI):
        d = Mixture([PointMass(atom_at), cont], [0.2, 0.8])
        se = np.array([300.0, 300.0, 300.0])
        x = np.array([1e9, 14_000.0, 16_500.0])
        u = marginal_pit(d, x, se)
        assert u[0] == pytest.approx(1.0, abs=1e-12)
        for xj, uj in zip(x[1:], u[1:], strict=True):
            conv = integrate.quad(
                lambda t, xj=xj: float(cont.pdf(t)) * special.ndtr((xj - t) / 300.0),
                LO, HI, epsrel=1e-10, limit=400)[0]
            expect = 0.2 * special.ndtr((xj - atom_at) / 300.0) + 0.8 * conv
            assert uj == pytest.approx(expect, abs=2e-4)


def test_mixture_moments_is_the_law_of_total_variance():
    rng = np.random.default_rng(0)
    y_c = rng.normal(1.0, 2.0, size=(150_000, 3))
    y_a = np.array([[5.0, -1.0, 0.0]])
    m, v = mixture_moments(0.75, y_c.mean(axis=0), y_c.var(axis=0), [0.25], y_a)
    pooled = np.concatenate([y_c, np.repeat(y_a, 50_000, axis=0)])
    np.testing.assert_allclose(m, pooled.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(v, pooled.var(axis=0), rtol=1e-10)
    with pytest.raises(ValueError, match="summing to 1"):
        mixture_moments(0.5, 0.0, 1.0, [0.4], [1.0])
