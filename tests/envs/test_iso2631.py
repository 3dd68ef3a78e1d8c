"""Tests of the ISO 2631-1 W_k weighting against the standard's table and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from busuq.envs.iso2631 import (
    WkFilter,
    wk_analogue_state_space,
    wk_filter,
    wk_response,
    wk_sos,
    wk_state_space,
    wk_weighted_rms,
    wk_zoh,
)

# ISO 2631-1:1997 Table 3, W_k column (factor / 1000), at the nominal 1/3-octave frequencies.
ISO_TABLE_WK = {
    0.1: 31.2, 0.125: 48.6, 0.16: 79.0, 0.2: 121.0, 0.25: 182.0, 0.315: 263.0, 0.4: 352.0,
    0.5: 418.0, 0.63: 459.0, 0.8: 477.0, 1.0: 482.0, 1.25: 484.0, 1.6: 494.0, 2.0: 531.0,
    2.5: 631.0, 3.15: 804.0, 4.0: 967.0, 5.0: 1039.0, 6.3: 1054.0, 8.0: 1036.0, 10.0: 988.0,
    12.5: 902.0, 16.0: 768.0, 20.0: 636.0, 25.0: 513.0, 31.5: 405.0, 40.0: 314.0, 50.0: 246.0,
    63.0: 186.0, 80.0: 132.0, 100.0: 88.7, 125.0: 54.0, 160.0: 28.5, 200.0: 15.2, 250.0: 7.9,
    315.0: 3.98, 400.0: 1.95,
}  # fmt: skip


def test_analogue_matches_iso_table_within_2_percent():
    f = np.array(list(ISO_TABLE_WK))
    table = np.array(list(ISO_TABLE_WK.values())) / 1000.0
    rel = np.abs(wk_response(f)) / table - 1.0
    assert np.max(np.abs(rel)) < 0.02
    # The table is the formula rounded to 3 significant digits: far tighter in fact.
    assert np.max(np.abs(rel)) < 0.003


def test_analogue_limits_and_shape():
    # Closed-form asymptotes: DC -> 0 (high-pass, s^2), step level (f5/f6)^2 on the plateau
    # between f1 and f5 (about 0.5), very high frequency -> 0.
    assert abs(wk_response(0.0)) == 0.0
    assert abs(wk_response(1e5)) < 1e-6
    plateau = abs(wk_response(1.2))
    assert plateau == pytest.approx((2.37 / 3.35) ** 2, rel=0.04)
    assert wk_response(np.ones((2, 3))).shape == (2, 3)


@pytest.mark.parametrize("fs_hz", [20.0, 50.0, 100.0, 200.0, 500.0, 1000.0])
def test_discrete_matches_analogue_below_fs_over_10(fs_hz):
    f = np.geomspace(0.05, fs_hz / 10.0, 300)
    _, h = signal.sosfreqz(wk_sos(fs_hz), worN=f, fs=fs_hz)
    ha = wk_response(f)
    rel = np.abs(np.abs(h) / np.abs(ha) - 1.0)
    assert rel.max() < 0.04
    # Closer to DC the bilinear warp vanishes.
    low = f <= fs_hz / 40.0
    assert rel[low].max() < 0.01


def test_prewarp_exact_at_corner_of_step_section():
    # A single prewarped section is exact at its corner; the full filter at f5 is then
    # within the small warp of the other sections.
    fs = 100.0
    _, h = signal.sosfreqz(wk_sos(fs), worN=[2.37], fs=fs)
    assert abs(h[0]) == pytest.approx(abs(wk_response(2.37)), rel=2e-3)


@pytest.mark.parametrize("f_hz", [1.0, 4.0, 8.0, 16.0])
def test_weighted_rms_of_sine(f_hz):
    fs, amp, dur = 1000.0, 0.7, 40.0
    t = np.arange(int(dur * fs)) / fs
    a = amp * np.sin(2 * np.pi * f_hz * t)
    aw = wk_weighted_rms(a, fs, discard_s=10.0)
    assert aw == pytest.approx(abs(wk_response(f_hz)) * amp / np.sqrt(2.0), rel=5e-3)


def test_offline_batched_and_streaming_agree():
    rng = np.random.default_rng(3)
    fs = 100.0
    x = rng.normal(size=(3, 500))
    y = wk_filter(x, fs)
    assert y.shape == (3, 500)
    # Row-by-row equals batch.
    np.testing.assert_allclose(y[1], wk_filter(x[1], fs), rtol=1e-12, atol=1e-14)
    flt = WkFilter(fs, shape=(3,))
    ys = np.stack([flt.step(x[:, k]) for k in range(x.shape[1])], axis=-1)
    np.testing.assert_allclose(ys, y, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(flt.rms(), np.sqrt(np.mean(y**2, axis=-1)), rtol=1e-10)
    rms_all = wk_weighted_rms(x, fs)
    np.testing.assert_allclose(rms_all, np.sqrt(np.mean(y**2, axis=-1)), rtol=1e-12)


def test_streaming_reset_and_mask():
    fs = 100.0
    flt = WkFilter(fs, shape=(2,))
    first = [flt.step(np.array([1.0, 1.0])).copy() for _ in range(20)]
    flt.reset(mask=np.array([True, False]))
    again = flt.step(np.array([1.0, 1.0]))
    assert again[0] == pytest.approx(first[0][0])  # member 0 back at rest
    assert again[1] != pytest.approx(first[0][1])  # member 1 kept its state
    assert flt.rms()[0] == pytest.approx(abs(first[0][0]))
    flt.reset()
    assert np.all(flt.rms() == 0.0)
    np.testing.assert_allclose(flt.step(np.array([1.0, 1.0])), first[0])
    scalar = WkFilter(fs)
    assert np.shape(scalar.step(0.5)) == ()


@pytest.mark.parametrize("fs_hz", [0.0, -5.0, 5.0, float("nan"), 1e8])
def test_bad_sample_rate(fs_hz):
    with pytest.raises(ValueError, match=r"fs_hz=.*Hz.*allowed range"):
        wk_sos(fs_hz)
    with pytest.raises(ValueError, match="fs_hz"):
        WkFilter(fs_hz)


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"f_hz=-1.0 Hz.*allowed range"):
        wk_response([1.0, -1.0])
    with pytest.raises(ValueError, match="non-finite"):
        wk_filter(np.array([0.0, np.nan]), 100.0)
    with pytest.raises(ValueError, match=r"discard_s=5.0 s.*allowed range"):
        wk_weighted_rms(np.zeros(100), 100.0, discard_s=5.0)
    with pytest.raises(ValueError, match="shape"):
        WkFilter(100.0, shape=(0,))
    with pytest.raises(ValueError, match="mask shape"):
        WkFilter(100.0, shape=(2,)).reset(mask=np.array([True]))


def test_wk_state_space_equals_streaming_filter():
    at, b, c, d = wk_state_space(100.0)
    x = np.random.default_rng(1).standard_normal(500)
    f = WkFilter(100.0)
    z = np.zeros(at.shape[0])
    ys, yr = [], []
    for xi in x:
        ys.append(z @ c + d * xi)
        z = z @ at + xi * b
        yr.append(float(f.step(xi)))
    np.testing.assert_allclose(ys, yr, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("timestep_s", [0.001, 0.002])
def test_physics_step_weighting_matches_the_iso_table_to_80_hz(timestep_s):
    """The env's W_k (the analogue W_k held over each physics step) against ISO 2631-1
    Table 3 at every one-third-octave centre from 0.5 to 80 Hz: within 0.5 dB, half the
    +-1 dB ISO 8041 allows a vibration meter's weighting. The 100 Hz control-rate filter
    the env used before cannot: 0.67x at 31.5 Hz, nothing above its Nyquist 50 Hz."""
    f = np.array([fc for fc in ISO_TABLE_WK if 0.5 <= fc <= 80.0])
    table = np.array([ISO_TABLE_WK[fc] for fc in f]) / 1000.0
    phi, gamma, c = wk_zoh(timestep_s)
    z = np.exp(2j * np.pi * f * timestep_s)
    response = np.array([c @ np.linalg.solve(zi * np.eye(8) - phi, gamma) for zi in z])
    db = 20 * np.log10(np.abs(response) / table)
    assert np.abs(db).max() < 0.5
    # the held input: the error is the hold's sinc(f h) (plus the table's rounding)
    hold = 20 * np.log10(np.sinc(f * timestep_s))
    np.testing.assert_allclose(db, hold, atol=0.03)
    # the control-rate filter fails the same check (so this one can fail)
    _, old = signal.sosfreqz(wk_sos(100.0), worN=f[f < 50.0], fs=100.0)
    old_db = 20 * np.log10(np.abs(old) / table[f < 50.0])
    assert old_db.min() < -3.0


def test_analogue_state_space_is_the_product_of_the_sections():
    A, B, C, D = wk_analogue_state_space()
    f = np.geomspace(0.05, 500.0, 60)
    h = np.array([C @ np.linalg.solve(2j * np.pi * fi * np.eye(8) - A, B) + D for fi in f])
    np.testing.assert_allclose(h, wk_response(f), rtol=1e-9, atol=1e-12)
    assert D == 0.0
    with pytest.raises(ValueError, match="timestep_s=0.0 s"):
        wk_zoh(0.0)
