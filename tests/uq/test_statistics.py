"""Response statistics against numpy references and closed forms (resonance peaks)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from busuq.uq import (
    kde_pdf,
    mmr,
    mvr,
    mvr_mmr,
    mvr_mmr_from_moments,
    pdfs_at,
    peak_statistics,
    response_statistics,
)

RNG = np.random.default_rng(0)


def test_envelopes_match_numpy():
    y = RNG.normal(size=(500, 30, 2))
    s = response_statistics(y, quantiles=(0.1, 0.9))
    np.testing.assert_array_equal(s["mean"], y.mean(axis=0))
    np.testing.assert_array_equal(s["variance"], y.var(axis=0, ddof=1))
    np.testing.assert_array_equal(s["quantiles"], np.quantile(y, [0.1, 0.9], axis=0))
    assert s["quantiles"].shape == (2, 30, 2)
    with pytest.raises(ValueError, match="quantiles"):
        response_statistics(y, quantiles=(1.5,))


def test_mvr_mmr_closed_form():
    # y_i(t) = a_i sin(t) with a ~ samples: mean(t) = mean(a) sin t, var(t) = var(a) sin^2 t
    t = np.linspace(0.0, 2 * np.pi, 1001)
    a = np.array([1.0, 2.0, 4.0, 5.0])
    y = a[:, None] * np.sin(t)[None, :]
    assert mvr(y) == pytest.approx(3.0, rel=1e-6)
    assert mmr(y) == pytest.approx(a.var(ddof=1), rel=1e-6)
    d = mvr_mmr(y, times=t)
    assert d["max_abs_mean"] == mvr(y) and d["max_var"] == mmr(y)
    assert d["time_max_abs_mean_s"] in (pytest.approx(np.pi / 2, abs=0.01),
                                        pytest.approx(3 * np.pi / 2, abs=0.01))
    assert mvr_mmr_from_moments([0.0, -2.0, 1.0], [1.0, 0.5, 3.0]) == {
        "max_abs_mean": 2.0, "max_var": 3.0, "index_max_abs_mean": 1, "index_max_var": 2}


def test_kde_pdf_and_pdfs_at():
    # its own generator: the module's shared one gave other draws in another test order
    # (pytest-xdist), and 0.01 failed for 12 of 20 seeds
    v = np.random.default_rng(0).normal(3.0, 2.0, size=4000)
    g, p = kde_pdf(v, n_grid=400)
    assert integrate.trapezoid(p, g) == pytest.approx(1.0, abs=1e-3)
    # Scott's h = 1.06 sigma n^-1/5 = 0.40: bias at the peak h^2 |f''| / 2 = 0.004, noise
    # sqrt(f R(K) / (n h)) = 0.006 per point, so ~0.015 at most over the grid (measured
    # 0.005-0.015 over seeds 0-19); a bandwidth 3x too wide gives 0.04
    assert np.max(np.abs(p - stats.norm(3.0, 2.0).pdf(g))) < 0.025
    t = np.linspace(0.0, 1.0, 11)
    c = RNG.normal(size=300)
    y = c[:, None] * t[None, :]  # linear in t: interpolation is exact
    out = pdfs_at(t, y, [0.25, 1.0])
    np.testing.assert_allclose(out["values"], np.stack([0.25 * c, c]), rtol=1e-12)
    assert out["grid"].shape == out["pdf"].shape == (2, 200)
    with pytest.raises(ValueError, match="at="):
        pdfs_at(t, y, [2.0])


def test_peak_statistics_of_damped_resonances():
    zeta = 0.05
    fn = np.array([1.0, 1.2, 1.45, 1.6])
    f = np.linspace(0.1, 3.0, 600)
    r = f[None, :] / fn[:, None]
    h = 1.0 / np.sqrt((1 - r**2) ** 2 + (2 * zeta * r) ** 2)
    p = peak_statistics(f, h, (0.5, 2.5))
    np.testing.assert_allclose(p["peak_frequency_hz"], fn * math.sqrt(1 - 2 * zeta**2),
                               rtol=2e-4)
    np.testing.assert_allclose(p["peak_value"], 1 / (2 * zeta * math.sqrt(1 - zeta**2)),
                               rtol=2e-3)
    assert integrate.trapezoid(p["frequency_pdf"], p["frequency_grid_hz"]) == pytest.approx(
        1.0, abs=0.02)
    coarse = peak_statistics(f, h, (0.5, 2.5), refine=False)
    assert np.all(np.isin(coarse["peak_frequency_hz"], f))
    with pytest.raises(ValueError, match="band"):
        peak_statistics(f, h, (5.0, 6.0))
