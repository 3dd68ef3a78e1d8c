"""Tests of the road excitations against closed forms and the ISO 8608 definition."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal

from busuq.envs import roads as R

# ----------------------------------------------------------------------------- sine


def test_sine_in_phase_all_corners_identical():
    road = R.sine_road(0.05, 1.0)
    t = np.linspace(0.0, 3.0, 301)
    h = road.heights(t)
    assert h.shape == (301, 4)
    np.testing.assert_allclose(h[:, 0], 0.05 * np.sin(2 * np.pi * t), atol=1e-15)
    for c in range(1, 4):
        np.testing.assert_array_equal(h[:, c], h[:, 0])
    assert road.duration_s is None


def test_sine_rear_delay_true_rest_start():
    tau = R.rear_delay_s(8.85, 16.67)
    assert tau == pytest.approx(8.85 / 16.67)
    road = R.sine_road(0.05, 2.0, rear_delay_s=tau)
    t = np.linspace(0.0, 2.0, 2001)
    h = road.heights(t)
    np.testing.assert_allclose(h[:, 0], h[:, 1])
    np.testing.assert_allclose(h[:, 2], h[:, 3])
    before = t < tau
    assert np.all(h[before, 2:] == 0.0)
    np.testing.assert_allclose(h[~before, 2], 0.05 * np.sin(2 * np.pi * 2.0 * (t[~before] - tau)))
    # Rest before the start: negative times give 0, scalar input gives shape (4,).
    assert np.all(road.heights(np.array([-1.0, -0.1])) == 0.0)
    assert road.heights(0.3).shape == (4,)


def test_sine_one_step_matches_grid():
    road = R.sine_road(0.02, 3.0, rear_delay_s=0.4)
    t = np.arange(0, 200) * 0.01
    grid = road.heights(t)
    steps = np.stack([road.heights(np.array([tk]))[0] for tk in t])
    np.testing.assert_array_equal(grid, steps)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"amplitude_m": -0.01, "frequency_hz": 1.0}, r"amplitude_m=-0.01 m .*\[0, 1\] m"),
        ({"amplitude_m": 0.05, "frequency_hz": 0.0}, r"frequency_hz=0.0 Hz .*\(0, 1000\] Hz"),
        ({"amplitude_m": float("nan"), "frequency_hz": 1.0}, r"amplitude_m=nan m"),
        ({"amplitude_m": "x", "frequency_hz": 1.0}, r"amplitude_m='x' m is not a number"),
        ({"amplitude_m": 0.05, "frequency_hz": 1.0, "rear_delay_s": -1.0}, r"rear_delay_s=-1.0 s"),
    ],
)
def test_sine_bad_parameters(kwargs, field):
    with pytest.raises(ValueError, match=field):
        R.sine_road(**kwargs)


def test_rear_delay_bad_and_heights_bad_times():
    with pytest.raises(ValueError, match=r"speed_mps=0.0 m/s .*\(0, 100\] m/s"):
        R.rear_delay_s(8.85, 0.0)
    with pytest.raises(ValueError, match=r"wheelbase_m=-1.0 m"):
        R.rear_delay_s(-1.0, 10.0)
    with pytest.raises(ValueError, match="non-finite"):
        R.sine_road(0.01, 1.0).heights(np.array([0.0, np.inf]))


# ----------------------------------------------------------------------------- Eq. 9 noise


def _spatial_psd_of_paper_road(road: R.PaperNoiseRoad, duration_s: float):
    q = road.samples(duration_s)[0]
    fs = 1.0 / road.dt_s
    f, p = signal.welch(q, fs=fs, nperseg=min(q.size, int(round(60.0 * fs))))
    v = road.speed_mps
    return f / v, p * v  # n (cycles/m), G_d(n) (m^3)


def test_paper_noise_coefficients_closed_form():
    v, n0, gq = 16.67, 0.1, 16e-6
    b_cons = R.paper_noise_coefficient("consistent", n0_cpm=n0, gq_n0_m3=gq, speed_mps=v)
    b_lit = R.paper_noise_coefficient("paper", n0_cpm=n0, gq_n0_m3=gq, speed_mps=v)
    assert b_cons == pytest.approx(2 * np.pi * n0 * math.sqrt(gq * v))
    assert b_lit == pytest.approx(2 * np.pi * n0 * math.sqrt(gq) * v)
    # Stationary RMS of the consistent road is the integral of G_q n0^2/(n^2+f0^2): 5.01 mm.
    rms = R.paper_noise_stationary_rms_m()
    assert rms == pytest.approx(math.sqrt(np.pi * n0**2 * gq / (2 * 0.01)), rel=1e-12)
    assert rms == pytest.approx(5.013e-3, rel=1e-3)
    assert R.paper_noise_stationary_rms_m(coefficient="paper") == pytest.approx(rms * math.sqrt(v))
    with pytest.raises(ValueError, match=r"coefficient='x' is not one of"):
        R.paper_noise_road(coefficient="x")


def test_paper_noise_literal_is_sqrt_v_times_consistent_same_seed():
    a = R.paper_noise_road(seed=5, coefficient="consistent")
    b = R.paper_noise_road(seed=5, coefficient="paper")
    t = np.linspace(0, 30, 3001)
    np.testing.assert_allclose(b.heights(t), math.sqrt(16.67) * a.heights(t), rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("dt_s", [5e-4, 2e-3, 1e-2, 5e-2])
def test_paper_noise_statistics_do_not_depend_on_dt(dt_s):
    """Variance and white-band PSD are the continuous-time ones for every dt.

    A generator that forgets the sqrt(dt) factor has a variance proportional to dt (here a
    factor 100 between the extreme dt), so this test separates them by far.
    """
    duration = 3000.0 if dt_s >= 2e-3 else 800.0
    var = []
    for seed in range(3):
        road = R.paper_noise_road(seed=seed, dt_s=dt_s, start="stationary")
        var.append(np.var(road.samples(duration)[0]))
    sigma2 = R.paper_noise_stationary_rms_m() ** 2
    # Relative standard error of the mean of 3 variances ~ sqrt(2/(a T))/sqrt(3).
    a = 2 * np.pi * 0.01 * 16.67
    tol = 4.0 * math.sqrt(2.0 / (a * duration)) / math.sqrt(3.0)
    assert np.mean(var) == pytest.approx(sigma2, rel=tol)

    road = R.paper_noise_road(seed=11, dt_s=dt_s)
    n, g = _spatial_psd_of_paper_road(road, duration)
    g_true = 16e-6 * 0.1**2 / (n**2 + 0.01**2)
    # White band of Eq. 9, well below the sampling Nyquist (fs/10 in temporal frequency).
    band = (n >= 0.05) & (n <= 0.1 / (dt_s * 16.67))
    edges = np.geomspace(0.05, n[band].max(), 6)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (n >= lo) & (n < hi)
        assert np.mean(g[sel]) / np.mean(g_true[sel]) == pytest.approx(1.0, abs=0.10)


def test_paper_noise_rest_start_variance_growth():
    # From q(0) = 0: E[q(t)^2] = sigma^2 (1 - exp(-2 a t)).
    sigma2 = R.paper_noise_stationary_rms_m() ** 2
    a = 2 * np.pi * 0.01 * 16.67
    t = np.array([0.0, 0.25, 0.5, 1.0, 3.0])
    q = np.stack([R.paper_noise_road(seed=s, dt_s=0.01).heights(t)[:, 0] for s in range(2000)])
    assert np.all(q[:, 0] == 0.0)
    expected = sigma2 * (1.0 - np.exp(-2 * a * t[1:]))
    # Sample variance of 2000 Gaussian draws: relative standard error sqrt(2/2000) ~ 3.2 %.
    np.testing.assert_allclose(np.mean(q[:, 1:] ** 2, axis=0), expected, rtol=0.12)


def test_paper_noise_deterministic_and_query_order_free():
    t = np.arange(0.0, 40.0, 0.0013)
    r1 = R.paper_noise_road(seed=3, rear_delay_s=0.53)
    late_first = r1.heights(np.array([35.0]))
    full = r1.heights(t)
    r2 = R.paper_noise_road(seed=3, rear_delay_s=0.53)
    full2 = r2.heights(t)
    np.testing.assert_array_equal(full, full2)
    np.testing.assert_array_equal(late_first, r2.heights(np.array([35.0])))
    steps = np.stack([r2.heights(np.array([tk]))[0] for tk in t[:500]])
    np.testing.assert_array_equal(steps, full[:500])
    # Identical tracks, rear delayed copy, 0 before the delay.
    np.testing.assert_array_equal(full[:, 0], full[:, 1])
    later = t >= 0.53 + 1e-9
    np.testing.assert_allclose(full[later, 2], r1.heights(t[later] - 0.53)[:, 0], atol=1e-15)
    assert np.all(full[t < 0.53, 2:] == 0.0)
    # Different seed differs; independent tracks differ.
    assert not np.allclose(R.paper_noise_road(seed=4).heights(t)[:, 0], full[:, 0])
    ind = R.paper_noise_road(seed=3, tracks="independent").heights(t)
    assert not np.allclose(ind[:, 0], ind[:, 1])
    # rng: one Generator state -> same road.
    g1 = R.paper_noise_road(rng=np.random.default_rng(9)).heights(t)
    g2 = R.paper_noise_road(rng=np.random.default_rng(9)).heights(t)
    np.testing.assert_array_equal(g1, g2)


# ----------------------------------------------------------------------------- ISO 8608


def test_iso_table_and_rms_closed_form():
    assert list(R.ISO8608_GD_N0_M3) == list("ABCDEFGH")
    for i, c in enumerate("ABCDEFGH"):
        assert R.ISO8608_GD_N0_M3[c] == pytest.approx(16e-6 * 4**i)
    rms_a = R.iso8608_rms_m("A")
    assert rms_a == pytest.approx(math.sqrt(16e-6 * 0.01 * (1 / 0.011 - 1 / 2.83)))
    assert R.iso8608_rms_m("C") == pytest.approx(4 * rms_a)


@pytest.mark.parametrize("iso_class", ["A", "D"])
def test_iso_welch_psd_within_10_percent_over_standard_band(iso_class):
    road = R.iso8608_road(iso_class, length_m=12000.0, seed=21, ramp_length_m=0.0)
    x = np.arange(road.n_grid) * road.dx_m
    z = road.profile(x)
    gd0 = R.ISO8608_GD_N0_M3[iso_class]
    for trk in range(2):
        n, g = signal.welch(z[:, trk], fs=1.0 / road.dx_m, nperseg=2**18)
        edges = 0.011 * 2.0 ** np.arange(0, 9)  # octave bands 0.011 ... 2.816
        edges = np.append(edges[edges < 2.83], 2.83)
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (n >= lo) & (n < hi)
            g_true = gd0 * (n[sel] / 0.1) ** -2.0
            assert np.mean(g[sel]) / np.mean(g_true) == pytest.approx(1.0, abs=0.10), (lo, hi)


def test_iso_rms_exact_over_a_period_and_tracks():
    road = R.iso8608_road("B", seed=2)
    x = road.length_m + np.arange(road.n_grid) * road.dx_m  # one period after the ramp
    z = road.profile(x)
    np.testing.assert_allclose(np.sqrt(np.mean(z**2, axis=0)), road.rms_m, rtol=1e-9)
    assert road.rms_m == pytest.approx(R.iso8608_rms_m("B"))
    coh, chance = _band_coherence(road, z)
    # Independent tracks: coherence at the chance level of random phases in every octave
    # band (|sum w e^{i d}|^2 / (sum w)^2 has mean sum w^2 / (sum w)^2, about exponential).
    assert np.all(coh < 8.0 * chance)
    # Off-grid evaluation (linear interpolation) loses almost nothing.
    xo = road.length_m + (np.arange(200000) + 0.37) * road.length_m / 200000
    assert np.sqrt(np.mean(road.profile(xo) ** 2)) == pytest.approx(road.rms_m, rel=0.01)
    # Periodic with period L.
    np.testing.assert_allclose(road.profile(x[:1000]), road.profile(x[:1000] + road.length_m))


def test_iso_linear_interpolation_loss_at_the_top_frequency():
    """The docstring's figure: with dx = 1/(32 n_max) the interpolation keeps sinc^2 of the
    amplitude at n_max (loss 0.32 %) and (2 + cos theta)/3 of its mean square (0.63 %)."""
    n_max = R.ISO8608_BAND_CPM[1]
    road = R.iso8608_road("A", band_cpm=(0.999 * n_max, n_max), length_m=20000.0, seed=3,
                          ramp_length_m=0.0)
    k = np.arange(road.n_grid)
    u = 0.5 + np.array([-0.5, 0.5]) / math.sqrt(3.0)  # Gauss points: exact for the quadratic
    ms = np.mean(road.profile(((k[:, None] + u) * road.dx_m).ravel()) ** 2)
    theta = 2 * math.pi * n_max * road.dx_m
    assert ms / road.rms_m**2 == pytest.approx((2 + math.cos(theta)) / 3, abs=2e-5)
    assert 1 - ms / road.rms_m**2 == pytest.approx(0.0063, abs=1e-4)
    assert 1 - np.sinc(n_max * road.dx_m) ** 2 == pytest.approx(0.0032, abs=1e-4)
    full = R.iso8608_road("A", seed=3, ramp_length_m=0.0)  # most power is at low frequency
    k = np.arange(full.n_grid)
    ms = np.mean(full.profile(((k[:, None] + u) * full.dx_m).ravel()) ** 2)
    assert 1 - ms / full.rms_m**2 == pytest.approx(2.5e-5, abs=5e-6)


def test_iso_generated_band_rms_for_custom_band():
    road = R.iso8608_road("C", band_cpm=(0.05, 1.0), length_m=1000.0, seed=1)
    x = road.length_m + np.arange(road.n_grid) * road.dx_m
    z = road.profile(x)
    expected = math.sqrt(256e-6 * 0.01 * (1 / 0.05 - 1 / 1.0))
    np.testing.assert_allclose(np.sqrt(np.mean(z**2, axis=0)), expected, rtol=1e-9)


def test_iso_class_scaling_same_seed_and_determinism():
    a = R.iso8608_road("A", seed=7)
    b = R.iso8608_road("B", seed=7)
    t = np.linspace(0, 60, 6001)
    np.testing.assert_allclose(b.heights(t), 2.0 * a.heights(t), rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(a.heights(t), R.iso8608_road("A", seed=7).heights(t))
    assert not np.allclose(a.heights(t), R.iso8608_road("A", seed=8).heights(t))


def test_iso_rear_delay_ramp_and_identical_tracks():
    road = R.iso8608_road("C", seed=3, speed_mps=10.0, wheelbase_m=8.0, ramp_length_m=20.0)
    t = np.arange(0.0, 30.0, 0.001)
    h = road.heights(t)
    assert np.all(h[0] == 0.0)
    assert np.all(h[t < 0.8 - 1e-12, 2:] == 0.0)  # rear reaches x = 0 at tau = 0.8 s
    late = t >= 0.8 + 1e-9
    np.testing.assert_allclose(h[late, 2:], road.heights(t[late] - 0.8)[:, :2], atol=1e-12)
    # Ramp: |q| grows smoothly from 0; the slope at x=0 is 0 (raised cosine).
    x = np.array([0.0, 0.01, 0.02])
    z = road.profile(x)
    assert np.all(np.abs(z[1:]) < 1e-4)
    ident = R.iso8608_road("A", seed=3, tracks="identical").heights(t)
    np.testing.assert_array_equal(ident[:, 0], ident[:, 1])


def _band_coherence(road, z):
    """Per octave band: coherence of the two tracks over one period, and its chance level."""
    spec = np.fft.rfft(z, axis=0)
    n = np.arange(spec.shape[0]) / road.length_m
    edges = np.append(0.011 * 2.0 ** np.arange(0, 8), 2.83)
    out, chance = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        s = spec[(n >= lo) & (n < hi)]
        cross = np.sum(s[:, 0] * np.conj(s[:, 1]))
        out.append(abs(cross) ** 2 / (np.sum(abs(s[:, 0]) ** 2) * np.sum(abs(s[:, 1]) ** 2)))
        w = abs(s[:, 0]) ** 2
        chance.append(np.sum(w**2) / np.sum(w) ** 2)
    return np.array(out), np.array(chance)


def test_iso_coherence_model():
    road = R.iso8608_road("A", seed=4, tracks="coherent", coherence=0.64)
    z = road.profile(road.length_m + np.arange(road.n_grid) * road.dx_m)
    np.testing.assert_allclose(_band_coherence(road, z)[0], 0.64, atol=0.08)
    # Each track keeps the class PSD: equal mean squares (to sampling scatter of the mix).
    assert np.sqrt(np.mean(z[:, 1] ** 2)) == pytest.approx(road.rms_m, rel=0.15)
    full = R.iso8608_road("A", seed=1, tracks="coherent", coherence=lambda n: np.ones_like(n))
    z = full.profile(np.linspace(30, 500, 1000))
    np.testing.assert_allclose(z[:, 0], z[:, 1], atol=1e-15)
    with pytest.raises(ValueError, match=r"coherence=1.5 .*\[0, 1\]"):
        R.iso8608_road("A", tracks="coherent", coherence=1.5)
    with pytest.raises(ValueError, match="coherence\\(n\\)"):
        R.iso8608_road("A", tracks="coherent", coherence=lambda n: 2.0 + 0 * n)


@pytest.mark.parametrize(
    ("kwargs", "msg"),
    [
        ({"iso_class": "Z"}, r"iso_class='Z' is not one of the allowed values"),
        ({"speed_mps": -1.0}, r"speed_mps=-1.0 m/s .*allowed range"),
        ({"length_m": 100.0}, r"length_m=100.0 m .*allowed range \[909.091, 1e\+06\] m"),
        ({"band_cpm": (0.5, 0.1)}, r"band_cpm\[1\]=0.1 cycles/m"),
        ({"dx_m": 1.0}, r"dx_m=1.0 m .*allowed range"),
        ({"tracks": "both"}, r"tracks='both'"),
        ({"seed": -3}, r"seed=-3"),
        ({"seed": 1, "rng": np.random.default_rng(1)}, "either seed or rng"),
    ],
)
def test_iso_bad_parameters(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        R.iso8608_road(**kwargs)


# ----------------------------------------------------------------------------- bump


def test_bump_shape_delay_and_side():
    road = R.bump_road(0.1, 2.0, position_m=5.0, speed_mps=10.0, wheelbase_m=8.0, side="left")
    t = np.arange(0.0, 3.0, 1e-3)
    h = road.heights(t)
    x = 10.0 * t
    s = (x - 5.0) / 2.0
    expected = np.where((s >= 0) & (s <= 1), 0.05 * (1 - np.cos(2 * np.pi * s)), 0.0)
    np.testing.assert_allclose(h[:, 0], expected, atol=1e-15)
    assert np.all(h[:, 1] == 0.0) and np.all(h[:, 3] == 0.0)
    sr = (x - 8.0 - 5.0) / 2.0
    exp_r = np.where((sr >= 0) & (sr <= 1), 0.05 * (1 - np.cos(2 * np.pi * sr)), 0.0)
    np.testing.assert_allclose(h[:, 2], exp_r, atol=1e-15)
    assert h[:, 0].max() == pytest.approx(0.1, rel=1e-5)
    assert road.rear_clear_time_s == pytest.approx((5.0 + 2.0 + 8.0) / 10.0)
    by_time = R.bump_road(0.1, 2.0, time_s=0.5, speed_mps=10.0, wheelbase_m=8.0, side="left")
    np.testing.assert_allclose(by_time.heights(t), h)
    both = R.bump_road(-0.03, 1.0).heights(t)
    np.testing.assert_array_equal(both[:, 0], both[:, 1])
    assert both.min() == pytest.approx(-0.03, rel=1e-3)


def test_bump_bad_parameters():
    with pytest.raises(ValueError, match=r"length_m=0.0 m .*\(0, 100\] m"):
        R.bump_road(0.1, 0.0)
    with pytest.raises(ValueError, match=r"height_m=2.0 m"):
        R.bump_road(2.0, 1.0)
    with pytest.raises(ValueError, match="either position_m or time_s"):
        R.bump_road(0.1, 1.0, position_m=1.0, time_s=1.0)
    with pytest.raises(ValueError, match=r"side='top'"):
        R.bump_road(0.1, 1.0, side="top")


# ----------------------------------------------------------------------------- CSV


def _write(tmp_path, text, name="p.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_time_profile_interpolated_and_delayed(tmp_path):
    p = _write(tmp_path, "time_s,height_m\n0,0\n1,0.02\n2,0.0\n3,-0.01\n")
    road = R.csv_road(p, rear_delay_s=0.5)
    assert road.duration_s == 3.0
    h = road.heights(np.array([0.5, 1.5, 2.0, 10.0]))
    np.testing.assert_allclose(h[:, 0], [0.01, 0.01, 0.0, -0.01])
    np.testing.assert_allclose(h[:, 2], [0.0, 0.02, 0.01, -0.01])
    np.testing.assert_array_equal(h[:, 0], h[:, 1])


def test_csv_distance_two_tracks(tmp_path):
    p = _write(
        tmp_path,
        "distance_m,height_left_m,height_right_m\n0,0,0\n10,0.01,-0.01\n20,0.02,0.0\n",
    )
    road = R.csv_road(p, speed_mps=5.0, wheelbase_m=5.0)
    assert road.duration_s == pytest.approx(4.0)
    h = road.heights(np.array([1.0, 2.0, 3.0]))  # x = 5, 10, 15; rear x = 0, 5, 10
    np.testing.assert_allclose(h[:, 0], [0.005, 0.01, 0.015])
    np.testing.assert_allclose(h[:, 1], [-0.005, -0.01, -0.005])
    np.testing.assert_allclose(h[:, 2], [0.0, 0.005, 0.01])
    np.testing.assert_allclose(h[:, 3], [0.0, -0.005, -0.01])


@pytest.mark.parametrize(
    ("text", "msg"),
    [
        ("t,h\n0,0\n1,1\n", r"row 1: header 't,h' is not one of the allowed headers"),
        ("time_s,height_m\n0,0\n0,0.1\n", r"row 3, column time_s: value 0.0 is not greater"),
        ("time_s,height_m\n1,0\n0.5,0.1\n", r"row 3, column time_s: value 0.5"),
        ("time_s,height_m\n0,0\n1,nan\n", r"row 3, column height_m: value 'nan' is not finite"),
        ("time_s,height_m\n0,0\n1,abc\n", r"row 3, column height_m: value 'abc' is not a number"),
        ("time_s,height_m\n0,0\n1\n", r"row 3: 1 columns, expected 2"),
        ("time_s,height_m\n0,0\n", r"1 data rows; at least 2"),
        ("distance_m,height_m\n-1,0\n1,0\n", r"row 2, column distance_m: value -1.0 m .*\[0, inf"),
        ("time_s,height_m\n0,0\n1,50\n", r"row 3, column height_m: value 50.0 m .*\[-10, 10\] m"),
        ("", r"empty file"),
    ],
)
def test_csv_errors_name_file_row_column_value(tmp_path, text, msg):
    p = _write(tmp_path, text)
    with pytest.raises(ValueError, match=msg) as exc:
        R.csv_road(p)
    assert str(p) in str(exc.value)


def test_csv_not_utf8_names_file_row_and_byte(tmp_path):
    p = tmp_path / "latin1.csv"
    p.write_bytes(b"time_s,height_m\n0,0\n1,0.01\n2,0.02 \xb5m\n")  # latin-1 micro sign
    with pytest.raises(ValueError) as exc:
        R.csv_road(p)
    assert str(exc.value) == (f"{p}: row 4, byte 8: not UTF-8 text (byte 0xb5: invalid start "
                              "byte); save the file as UTF-8")


def test_csv_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        R.csv_road(tmp_path / "absent.csv")


# ----------------------------------------------------------------------------- factory


def test_make_road_kinds_and_round_trip(tmp_path):
    csvp = _write(tmp_path, "time_s,height_m\n0,0\n1,0.02\n")
    roads = [
        R.make_road("sine", amplitude_m=0.05, frequency_hz=1.0, rear_delay_s=0.5),
        R.make_road("paper-noise", seed=1, rear_delay_s=0.53),
        R.make_road("paper-noise", rng=np.random.default_rng(2)),
        R.make_road("iso8608", iso_class="B", seed=4),
        R.make_road("iso8608", iso_class="A"),  # fresh entropy, recorded in describe()
        R.make_road("bump", height_m=0.05, length_m=1.0, side="right"),
        R.make_road("csv", path=str(csvp)),
    ]
    t = np.linspace(0.0, 20.0, 2001)
    for road in roads:
        d = road.describe()
        json.dumps(d)
        kind = d.pop("kind")
        again = R.make_road(kind, **d)
        np.testing.assert_array_equal(again.heights(t), road.heights(t))
        assert isinstance(road, R.Road)


def test_make_road_errors():
    with pytest.raises(ValueError, match=r"known kinds: \['sine', 'paper-noise', 'iso8608'"):
        R.make_road("gravel")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['amp'\]; allowed"):
        R.make_road("sine", amp=1.0, frequency_hz=1.0)
    with pytest.raises(ValueError, match=r"missing required parameter\(s\) \['frequency_hz'\]"):
        R.make_road("sine", amplitude_m=0.01)


@pytest.mark.parametrize("tracks", ["independent", "identical", "coherent"])
def test_batched_iso8608_roads_equal_one_at_a_time(tracks: str) -> None:
    kw = dict(wheelbase_m=8.85, length_m=1000.0, dx_m=0.04, ramp_length_m=10.0, tracks=tracks,
              coherence=0.4)
    classes, speeds, seeds = ["B", "A", "C", "B", "D"], [12.0, 8.0, 19.5, 12.0, 10.0], \
        [5, 7, 11, 5, 2**62]
    t = np.linspace(0.0, 9.0, 301)
    for workers in (1, 2, 3):
        batch = R.iso8608_roads(classes, speeds_mps=speeds, seeds=seeds, workers=workers, **kw)
        assert len(batch) == 5
        for road, c, v, sd in zip(batch, classes, speeds, seeds, strict=True):
            one = R.iso8608_road(c, speed_mps=v, seed=sd, **kw)
            assert (road.iso_class, road.speed_mps, road.seed) == (c, v, sd)
            np.testing.assert_array_equal(road.heights(t), one.heights(t))
    assert R.iso8608_roads([], speeds_mps=[], seeds=[]) == []


def test_batched_iso8608_roads_errors() -> None:
    with pytest.raises(ValueError, match="equally long"):
        R.iso8608_roads(["A", "B"], speeds_mps=[10.0], seeds=[1, 2])
    with pytest.raises(ValueError, match="workers"):
        R.iso8608_roads(["A"], speeds_mps=[10.0], seeds=[1], workers=0)
    with pytest.raises(ValueError, match="iso_class"):
        R.iso8608_roads(["A", "Z"], speeds_mps=[10.0, 10.0], seeds=[1, 2])
    with pytest.raises(ValueError, match="speed_mps"):
        R.iso8608_roads(["A"], speeds_mps=[-1.0], seeds=[1])


def test_builders_are_the_classes_and_make_road_hides_private_arguments():
    assert (R.sine_road, R.paper_noise_road, R.iso8608_road, R.bump_road, R.csv_road) == (
        R.SineRoad, R.PaperNoiseRoad, R.Iso8608Road, R.BumpRoad, R.CsvRoad)
    assert tuple(R.ROAD_KINDS.values()) == (R.SineRoad, R.PaperNoiseRoad, R.Iso8608Road,
                                            R.BumpRoad, R.CsvRoad)
    assert R.BumpRoad(0.05, 2.0).speed_mps == R.PAPER_SPEED_MPS  # defaults on the class
    with pytest.raises(ValueError, match="unknown parameter"):
        R.make_road("iso8608", seed=1, _synthesize=False)
    assert R.CORNERS == ("FL", "FR", "RL", "RR")
