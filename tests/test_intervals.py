"""Bootstrap intervals of a paired relative change (``busuq.intervals``)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from busuq.intervals import (
    hierarchical_change_interval,
    hierarchical_gap_interval,
    paired_change_interval,
    paired_gap_interval,
    relative_change,
)


def _synthetic(rng: np.random.Generator, n: int, truth: float) -> tuple[np.ndarray, ...]:
    """Paired episodes with ``E[x] / E[ref] - 1 = truth``: a skewed reference (lognormal
    RMS values) and a controller ``x = (1 + truth) ref u`` with independent ``E[u] = 1``."""
    ref = rng.lognormal(0.0, 0.5, n)
    u = rng.lognormal(-0.5 * 0.3**2, 0.3, n)  # E[u] = 1
    return (1.0 + truth) * ref * u, ref


@pytest.mark.parametrize("method", ["bca", "percentile"])
def test_paired_interval_covers_the_truth_at_its_nominal_rate(method) -> None:
    """On 300 synthetic paired samples of 80 episodes with a known change of -25 %, the
    95 % interval covers the truth in 90-99 % of them (binomial sd at 95 %: 1.3 %)."""
    truth = -0.25
    rng = np.random.default_rng(11)
    hits = 0
    reps = 300
    for k in range(reps):
        x, ref = _synthetic(rng, 80, truth)
        iv = paired_change_interval(x, ref, rng=k, n_resamples=1000, method=method)
        assert iv.low <= iv.value <= iv.high
        hits += iv.low <= truth <= iv.high
    assert 0.90 <= hits / reps <= 0.99


def test_two_stage_interval_covers_the_truth_with_a_seed_effect() -> None:
    """Five training runs whose quality differs (a run effect shared by all its episodes,
    5 % of the mean) plus episode noise: the two-stage interval covers the expected
    change over seeds and episodes at about its nominal rate."""
    truth = -0.3
    rng = np.random.default_rng(1)
    hits = 0
    reps = 300
    for k in range(reps):
        ref = rng.lognormal(0.0, 0.5, 100)
        run_effect = rng.normal(0.0, 0.05, (5, 1))
        u = rng.lognormal(-0.5 * 0.3**2, 0.3, (5, 100))
        x = (1.0 + truth) * ref * (1.0 + run_effect) * u
        iv = hierarchical_change_interval(x, ref, rng=k, n_resamples=1000)
        assert iv.low <= iv.value <= iv.high
        assert iv.value == pytest.approx(x.mean() / ref.mean() - 1.0, rel=1e-12)
        hits += iv.low <= truth <= iv.high
    assert 0.90 <= hits / reps <= 0.99


def test_bca_agrees_with_scipy_bootstrap() -> None:
    """The BCa interval is scipy.stats.bootstrap's (paired, BCa) up to Monte Carlo error."""
    x, ref = _synthetic(np.random.default_rng(3), 60, -0.2)
    ours = paired_change_interval(x, ref, rng=1, n_resamples=40_000)
    res = stats.bootstrap((x, ref), lambda a, b, axis: a.mean(axis) / b.mean(axis) - 1.0,
                          paired=True, vectorized=True, method="BCa", n_resamples=40_000,
                          rng=np.random.default_rng(2))
    width = ours.high - ours.low
    assert ours.value == pytest.approx(relative_change(x, ref))
    assert ours.low == pytest.approx(res.confidence_interval.low, abs=0.05 * width)
    assert ours.high == pytest.approx(res.confidence_interval.high, abs=0.05 * width)


def _efron_bca(x, ref, seed, n_resamples, confidence=0.95):
    """Efron's BCa written out (Efron & Tibshirani 1993, ch. 14) on the same resamples as
    ``paired_change_interval`` draws (chunks of 2,000 rows of n indices from the seed)."""
    from math import erf, sqrt

    from scipy.special import ndtri

    n = ref.size
    gen = np.random.default_rng(seed)
    boot = []
    for start in range(0, n_resamples, 2000):
        b = min(2000, n_resamples - start)
        idx = gen.integers(0, n, (b, n))
        boot.append(x[idx].mean(axis=1) / ref[idx].mean(axis=1) - 1.0)
    boot = np.concatenate(boot)
    theta = x.mean() / ref.mean() - 1.0
    z0 = ndtri(np.mean(boot < theta))  # the median bias
    loo = np.array([np.delete(x, i).mean() / np.delete(ref, i).mean() - 1.0 for i in range(n)])
    d = loo.mean() - loo
    a = (d**3).sum() / (6.0 * (d**2).sum() ** 1.5)  # the acceleration
    alpha = (1.0 - confidence) / 2.0
    out = []
    for za in (ndtri(alpha), ndtri(1.0 - alpha)):
        q = z0 + (z0 + za) / (1.0 - a * (z0 + za))
        out.append(np.quantile(boot, 0.5 * (1.0 + erf(q / sqrt(2.0)))))
    return theta, out[0], out[1], z0, a


def test_bca_is_efrons_on_the_same_resamples() -> None:
    """Against the formula written out here, to rounding: a BCa without its acceleration or
    with its bias correction's sign flipped would be off by a good part of the width."""
    rng = np.random.default_rng(4)
    ref = rng.lognormal(0.0, 0.6, 40)
    x = ref * rng.lognormal(-0.3, 0.5, 40)  # skewed: both corrections matter
    ours = paired_change_interval(x, ref, rng=9, n_resamples=6000)
    theta, low, high, z0, a = _efron_bca(x, ref, 9, 6000)
    assert ours.value == pytest.approx(theta, rel=1e-12)
    assert ours.low == pytest.approx(low, rel=1e-10, abs=1e-12)
    assert ours.high == pytest.approx(high, rel=1e-10, abs=1e-12)
    # the corrections are large enough here that leaving one out moves the interval
    assert abs(a) > 0.01 and abs(z0) > 0.02
    width = high - low
    for z0_m, a_m in ((z0, 0.0), (-z0, a)):
        from scipy.special import ndtr, ndtri

        qs = [ndtr(z0_m + (z0_m + za) / (1.0 - a_m * (z0_m + za)))
              for za in (ndtri(0.025), ndtri(0.975))]
        gen = np.random.default_rng(9)
        boot = np.concatenate([
            (lambda idx: x[idx].mean(axis=1) / ref[idx].mean(axis=1) - 1.0)(
                gen.integers(0, 40, (2000, 40))) for _ in range(3)])
        mutant = np.quantile(boot, qs)
        assert max(abs(mutant[0] - ours.low), abs(mutant[1] - ours.high)) > 0.02 * width


def test_same_seed_same_interval_and_another_seed_another() -> None:
    x, ref = _synthetic(np.random.default_rng(0), 50, -0.1)
    a = paired_change_interval(x, ref, rng=7, n_resamples=500)
    b = paired_change_interval(x, ref, rng=np.random.default_rng(7), n_resamples=500)
    c = paired_change_interval(x, ref, rng=8, n_resamples=500)
    assert a == b
    assert (a.low, a.high) != (c.low, c.high)
    xs = np.stack([x, 0.9 * x])
    assert (hierarchical_change_interval(xs, ref, rng=3, n_resamples=500)
            == hierarchical_change_interval(xs, ref, rng=3, n_resamples=500))


def test_proportional_samples_give_a_point_interval() -> None:
    """x = 0.7 ref on every episode: every resample has the change -30 % exactly."""
    ref = np.random.default_rng(1).lognormal(0.0, 0.5, 30)
    iv = paired_change_interval(0.7 * ref, ref, rng=0, n_resamples=200)
    assert iv.value == pytest.approx(-0.3, abs=1e-12)
    assert iv.low == iv.high == iv.value


def test_the_interval_narrows_with_more_episodes() -> None:
    rng = np.random.default_rng(9)
    small = paired_change_interval(*_synthetic(rng, 40, -0.2), rng=0, n_resamples=2000)
    large = paired_change_interval(*_synthetic(rng, 640, -0.2), rng=0, n_resamples=2000)
    assert (large.high - large.low) < 0.5 * (small.high - small.low)  # ~ 1/sqrt(16)


@pytest.mark.parametrize("kwargs, match", [
    ({"x": [1.0, 2.0], "ref": [1.0, 2.0, 3.0]}, "same episodes"),
    ({"x": [1.0], "ref": [1.0]}, "at least 2"),
    ({"x": [1.0, np.nan], "ref": [1.0, 2.0]}, "finite"),
    ({"x": [1.0, 2.0], "ref": [0.0, 2.0]}, "positive"),
    ({"x": [1.0, 2.0], "ref": [1.0, 2.0], "confidence": 1.0}, "confidence"),
    ({"x": [1.0, 2.0], "ref": [1.0, 2.0], "n_resamples": 10}, "n_resamples"),
    ({"x": [1.0, 2.0], "ref": [1.0, 2.0], "method": "basic"}, "method"),
])
def test_bad_input_is_named(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        paired_change_interval(**kwargs)
    if "method" not in kwargs:
        kw = dict(kwargs)
        kw["x"] = np.atleast_2d(np.asarray(kw["x"], float))
        with pytest.raises(ValueError, match=match):
            hierarchical_change_interval(**kw)


def test_a_controller_compared_with_itself_has_a_gap_of_exactly_zero() -> None:
    x, ref = _synthetic(np.random.default_rng(4), 60, -0.3)
    iv = paired_gap_interval(x, ref, x.copy(), ref.copy(), rng=0, n_resamples=500)
    assert (iv.value, iv.low, iv.high) == (0.0, 0.0, 0.0)
    runs = np.stack([x, 0.9 * x, 1.1 * x])
    iv = hierarchical_gap_interval(runs, ref, runs.copy(), ref, paired_runs=True, rng=0,
                                   n_resamples=500)
    assert (iv.value, iv.low, iv.high) == (0.0, 0.0, 0.0)


def test_the_gap_is_the_difference_of_the_two_changes() -> None:
    """The estimate is change(b) - change(a); with ``x_b = x_a + 0.05 ref`` (the reference
    the same) every resample gives the gap 0.05, and so does the interval."""
    x, ref = _synthetic(np.random.default_rng(5), 80, -0.3)
    xb, refb = _synthetic(np.random.default_rng(6), 80, -0.1)
    iv = paired_gap_interval(x, ref, xb, refb, rng=1, n_resamples=2000)
    assert iv.value == pytest.approx(relative_change(xb, refb) - relative_change(x, ref),
                                     abs=1e-14)
    assert iv.low < iv.value < iv.high
    point = paired_gap_interval(x, ref, x + 0.05 * ref, ref, rng=1, n_resamples=500)
    assert point.value == pytest.approx(0.05, abs=1e-12)
    assert point.low == point.high == point.value


def test_the_paired_gap_is_narrower_than_two_independent_intervals() -> None:
    """A gap between two conditions that share the episodes' variation: the paired interval
    is far narrower than the two changes' intervals side by side (what pairing buys)."""
    rng = np.random.default_rng(7)
    ref = rng.lognormal(0.0, 0.5, 200)
    x = 0.7 * ref * rng.lognormal(-0.02, 0.2, 200)
    xb = 1.03 * x * rng.lognormal(-0.5 * 0.02**2, 0.02, 200)
    gap = paired_gap_interval(x, ref, xb, ref, rng=0, n_resamples=4000)
    a = paired_change_interval(x, ref, rng=0, n_resamples=4000)
    assert gap.high - gap.low < 0.5 * (a.high - a.low)
    assert gap.low <= 0.03 * 0.7 <= gap.high + 0.01


def test_the_two_stage_gap_covers_the_truth() -> None:
    """Two policies of three runs each (different networks: runs drawn independently),
    with a run effect: the 95 % interval covers the true gap at about its nominal rate."""
    rng = np.random.default_rng(8)
    hits, reps = 0, 200
    for k in range(reps):
        ref = rng.lognormal(0.0, 0.5, 100)
        xa = 0.7 * ref * (1 + rng.normal(0, 0.03, (3, 1))) * rng.lognormal(-0.045, 0.3,
                                                                          (3, 100))
        xb = 0.75 * ref * (1 + rng.normal(0, 0.03, (3, 1))) * rng.lognormal(-0.045, 0.3,
                                                                           (3, 100))
        iv = hierarchical_gap_interval(xa, ref, xb, ref, paired_runs=False, rng=k,
                                       n_resamples=1000)
        assert iv.value == pytest.approx(relative_change(xb, ref) - relative_change(xa, ref))
        hits += iv.low <= 0.05 <= iv.high
    assert 0.88 <= hits / reps <= 1.0


@pytest.mark.parametrize("kwargs, match", [
    ({"ref_b": np.ones(3)}, "same episodes"),
    ({"paired_runs": True, "x_b": np.ones((3, 4))}, "as many runs"),
])
def test_bad_gap_input_is_named(kwargs, match) -> None:
    kw = {"x_a": np.ones((2, 4)), "ref_a": np.ones(4), "x_b": np.ones((2, 4)),
          "ref_b": np.ones(4), "paired_runs": False, **kwargs}
    with pytest.raises(ValueError, match=match):
        hierarchical_gap_interval(**kw)
