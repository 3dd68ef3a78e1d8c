"""The bus as built: actuator lag and delay, sensor noise, the camera, the rear tracks.

Every imperfection is checked against something its code does not compute: a closed form
(the lag's step response, the delay's shift, the leak's steady state, the isotropic road's
coherence), the env's own exact quantities (the noise is the difference to the noise-free
twin of the same episode), or the previous release's episodes (``data/ideal_reference.npz``,
written by busuq d625af7 with ``data/make_ideal_reference.py``).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from scipy import signal

import busuq.envs  # noqa: F401
from busuq.envs.airspring import spring_force
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.episode import rest_command
from busuq.envs.mjcf import ActuatorLag
from busuq.envs.model import BusModel
from busuq.envs.params import BusParams, with_overrides
from busuq.envs.roads import Iso8608Road, rear_track_coherence
from busuq.envs.settings import (
    REALISM_PROFILES,
    EnvSettings,
    preview_distances_m,
    preview_positions_now_m,
)
from busuq.envs.vector_env import BusAirSuspensionVectorEnv

DATA = Path(__file__).parent / "data"
NOISE = {"accel_noise_std_mps2": 0.03, "deflection_noise_std_m": 5e-4,
         "wheel_accel_noise_std_mps2": 0.1}
BIAS = {"accel_bias_std_mps2": 0.05, "deflection_bias_std_m": 1e-3,
        "wheel_accel_bias_std_mps2": 0.2}


def _episode(env, seed: int, steps: int, actions=None, options=None):
    """Observations ``(steps + 1, dim)`` and infos of one episode (zero or given actions)."""
    obs, info = env.reset(seed=seed, options=options)
    rows, infos = [obs], [info]
    for k in range(steps):
        a = np.zeros(4, np.float32) if actions is None else actions[k]
        obs, _, term, trunc, info = env.step(a)
        rows.append(obs)
        infos.append(info)
        assert not term
    return np.array(rows, dtype=np.float64), infos


# --------------------------------------------------------------------------- the ideal bus
def test_ideal_env_reproduces_the_previous_release_bit_for_bit():
    """With the rear wheels in the front tracks, the ideal env's observations and its
    reward terms other than comfort (the W_k weighting changed on purpose) are those of
    busuq d625af7, for the same seeds and actions."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_ref", DATA / "make_ideal_reference.py")
    make_ref = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_ref)
    old = np.load(DATA / "ideal_reference.npz")
    new = make_ref.record(lambda kw: BusAirSuspensionEnv(rear_track_offset_m=0.0, **kw))
    assert sorted(new) == sorted(old.files)
    for key in old.files:
        np.testing.assert_array_equal(new[key], old[key], err_msg=key)
    # and the default (offset rear tracks) is a different road under the rear wheels only
    shifted = make_ref.record(lambda kw: BusAirSuspensionEnv(**kw))
    front = slice(0, 4)  # the body's accelerations feel both axles: compare one sensor set
    assert not np.array_equal(shifted["semi/5/obs"], old["semi/5/obs"])
    assert shifted["semi/5/obs"].shape == old["semi/5/obs"].shape
    assert np.abs(shifted["semi/5/obs"][:, front] - old["semi/5/obs"][:, front]).max() > 0


def test_as_built_profile_resolves_every_argument_and_each_can_be_overridden():
    semi = EnvSettings.from_kwargs(realism="as_built")
    active = EnvSettings.from_kwargs(realism="as_built", action_mode="active",
                                     preview="lookahead")
    assert (semi.actuator_time_constant_s, semi.actuator_delay_steps) == (0.015, 0)
    assert (active.actuator_time_constant_s, active.actuator_delay_steps) == (0.020, 1)
    assert (active.accel_noise_std_mps2, active.wheel_accel_noise_std_mps2,
            active.deflection_noise_std_m) == (0.03, 0.1, 0.0005)
    assert (active.preview_range_m, active.preview_noise_std_m, active.preview_latency_s) == (
        (4.5, 15.0), 0.003, 0.05)
    assert active.velocity_leak_time_constant_s == 1.0 and active.max_force_rate_n_per_s is None
    ideal = EnvSettings.from_kwargs()
    for name in REALISM_PROFILES["ideal"]:
        value = getattr(ideal, name)
        assert value in (0, 0.0, None, (0.0, 6.0)), name
    # every value has its own argument, and the profile fills only what is not given
    s = EnvSettings.from_kwargs(realism="as_built", actuator_time_constant_s=0.05,
                                deflection_noise_std_m=0.0, preview="lookahead",
                                preview_distance_m=12.0)
    assert (s.actuator_time_constant_s, s.deflection_noise_std_m) == (0.05, 0.0)
    assert s.preview_range_m == (4.5, 12.0) and s.accel_noise_std_mps2 == 0.03
    # the keywords rebuild the same settings (JSON round trip), whatever the profile
    for settings in (semi, active, s, ideal):
        kw = json.loads(json.dumps(settings.to_kwargs()))
        assert EnvSettings.from_kwargs(**kw).to_kwargs() == kw
    # the rear tracks: half the track-width difference of Table 1
    assert ideal.rear_track_offset_m == pytest.approx((1.744 - 1.529) / 2, abs=1e-12)


@pytest.mark.parametrize("kw, match", [
    ({"realism": "real"}, "realism='real'"),
    ({"actuator_time_constant_s": -0.01}, r"actuator_time_constant_s=-0.01 s .*\[0, 0.5\] s"),
    ({"actuator_delay_steps": 1.5}, "actuator_delay_steps=1.5 is not an integer"),
    ({"actuator_delay_steps": 21}, r"actuator_delay_steps=21 .*\[0, 20\]"),
    ({"max_force_rate_n_per_s": 1e5}, "needs action_mode='active'"),
    ({"action_mode": "active", "max_force_rate_n_per_s": 0.0}, r"\(0, 1e\+09\] N/s"),
    ({"accel_noise_std_mps2": -1.0}, r"accel_noise_std_mps2=-1.0 m/s\^2"),
    ({"wheel_accel_noise_std_mps2": 51.0}, r"\[0, 50\] m/s\^2"),
    ({"deflection_noise_std_m": 0.02}, r"deflection_noise_std_m=0.02 m .*\[0, 0.01\] m"),
    ({"deflection_bias_std_m": float("nan")}, "deflection_bias_std_m=nan m is not finite"),
    ({"accel_bias_std_mps2": 6.0}, "accel_bias_std_mps2"),
    ({"wheel_accel_bias_std_mps2": -0.1}, "wheel_accel_bias_std_mps2"),
    ({"velocity_leak_time_constant_s": -1.0}, "velocity_leak_time_constant_s=-1.0 s"),
    ({"preview": "lookahead", "preview_range_m": (5.0, 4.0)}, "preview_range_m"),
    ({"preview": "lookahead", "preview_range_m": (0.0, 60.0)}, r"preview_range_m\[1\]=60.0 m"),
    ({"preview": "lookahead", "preview_range_m": (4.5, 15.0), "preview_distance_m": 6.0},
     "disagree on the far end"),
    ({"preview_range_m": (4.5, 15.0)}, "needs preview='lookahead'"),
    ({"preview": "wheelbase", "preview_latency_s": 0.05}, "needs preview='lookahead'"),
    ({"preview": "lookahead", "preview_latency_s": 0.6}, r"preview_latency_s=0.6 s .*\[0, 0.5\]"),
    ({"preview": "lookahead", "preview_bias_std_m": 0.2}, "preview_bias_std_m=0.2 m"),
    ({"rear_track_offset_m": 1.5}, r"rear_track_offset_m=1.5 m .*\[0, 1\] m"),
])
def test_realism_arguments_reject_bad_values_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        BusAirSuspensionEnv(**kw)
    with pytest.raises(ValueError, match=match):
        BusAirSuspensionVectorEnv(2, **kw)


# --------------------------------------------------------------------------- actuators
def _params():
    return with_overrides(BusParams(), {"sim.timestep_s": 0.002})


def test_lag_step_response_is_the_closed_form_at_every_physics_step():
    tau, h, f = 0.02, 0.002, 3_000.0
    bus = BusModel(_params(), lag=ActuatorLag("active", tau, None, (-5e3, 5e3), (0.0,) * 4))
    d = bus.make_data()
    d.ctrl[bus.index.active] = f
    applied, force = [], []
    for _ in range(50):
        mujoco.mj_step(bus.model, d)
        applied.append(d.act[bus.index.lag_act].copy())
        force.append(d.actuator_force[bus.index.active].copy())
    t = h * np.arange(1, 51)[:, None]
    np.testing.assert_allclose(applied, f * (1 - np.exp(-t / tau)) * np.ones(4), rtol=1e-12)
    # the force of a physics step is the lagged value at its end (actearly)
    np.testing.assert_array_equal(force, applied)


def test_zero_lag_is_no_lag_and_a_rate_limit_slews_at_its_rate():
    p = _params()
    plain = BusModel(p)
    zero = BusModel(p, lag=ActuatorLag("active", 0.0, None, (-5e3, 5e3), (0.0,) * 4))
    slew = BusModel(p, lag=ActuatorLag("active", 0.0, 1e5, (-5e3, 5e3), (0.0,) * 4))
    d0, d1, d2 = plain.make_data(), zero.make_data(), slew.make_data()
    rng = np.random.default_rng(3)
    for _ in range(300):
        f = rng.uniform(-5e3, 5e3, 4)
        for bus, d in ((plain, d0), (zero, d1), (slew, d2)):
            d.ctrl[bus.index.active] = f
            d.ctrl[bus.index.tyre] = 0.01 * np.sin(d.time * 30.0)
        before = d2.act[slew.index.lag_act].copy()
        for bus, d in ((plain, d0), (zero, d1), (slew, d2)):
            mujoco.mj_step(bus.model, d)
        step = d2.act[slew.index.lag_act] - before
        # the slew: at most R h per step, the full way when the command is that close
        assert np.all(np.abs(step) <= 1e5 * 0.002 * (1 + 1e-12))
        near = np.abs(f - before) <= 200.0
        np.testing.assert_allclose(d2.act[slew.index.lag_act][near], f[near], rtol=1e-12)
    np.testing.assert_allclose(d1.qpos, d0.qpos, rtol=0, atol=1e-15)
    np.testing.assert_allclose(d1.qvel, d0.qvel, rtol=0, atol=1e-13)
    assert np.abs(d2.qvel - d0.qvel).max() > 1e-4  # the slew limit does change the ride


@pytest.mark.parametrize("mode", ["semi_active", "active"])
def test_delay_shifts_the_command_by_exactly_the_stated_steps(mode):
    d = 3
    env = BusAirSuspensionEnv(action_mode=mode, actuator_delay_steps=d, episode_duration_s=1.0)
    plain = BusAirSuspensionEnv(action_mode=mode, episode_duration_s=1.0)
    ix = env.bus.index
    cols = ix.damper if mode == "semi_active" else ix.active
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (100, 4)).astype(np.float32)
    env.reset(seed=4)
    plain.reset(seed=4)
    commands, applied = [], []
    for k in range(100):
        env.step(actions[k])
        plain.step(actions[k])
        commands.append(plain.data.ctrl[cols].copy())  # what each action commands
        applied.append(env.data.ctrl[cols].copy())
    commands, applied = np.array(commands), np.array(applied)
    np.testing.assert_array_equal(applied[d:], commands[:-d])
    np.testing.assert_array_equal(applied[:d], np.tile(rest_command(env.settings), (d, 1)))
    # and a reset refills the FIFO with the rest command
    env.reset(seed=5)
    env.step(actions[0])
    np.testing.assert_array_equal(env.data.ctrl[cols], rest_command(env.settings))


def test_semi_active_coefficient_stays_in_its_range_and_is_never_active():
    env = BusAirSuspensionEnv(realism="as_built", actuator_time_constant_s=0.05,
                              episode_duration_s=2.0, road_classes=("D",))
    ix = env.bus.index
    c0, c1 = env.settings.damping_range_n_s_per_m
    env.reset(seed=1)
    np.testing.assert_array_equal(env.data.act[ix.lag_act], rest_command(env.settings))
    statics = env.bus.static_state()
    rng = np.random.default_rng(1)
    seen, powers = [], []
    for k in range(200):
        if k % 15 == 0:  # bang-bang, held long enough for the lag to reach the extremes
            a = np.sign(rng.uniform(-1, 1, 4)).astype(np.float32)
        d = env.data
        env.core.controls(a[None].astype(float), d.ctrl[None])
        for _ in range(env.frame_skip):  # every physics step of the control step
            mujoco.mj_step(env.model, d)
            c = d.act[ix.lag_act].copy()
            assert np.all(c >= c0) and np.all(c <= c1)
            # the actuator's force is the air spring's (the polytropic law, computed here)
            # plus -c d' with c the lagged coefficient: so it only ever dissipates
            spring = spring_force(d.actuator_length[ix.damper], statics.area_m2,
                                  statics.pressure_pa, statics.height_m,
                                  statics.polytropic_index, statics.atmospheric_pressure_pa)
            rate = d.actuator_velocity[ix.damper]
            np.testing.assert_allclose(d.actuator_force[ix.damper] - spring, -c * rate,
                                       rtol=1e-9, atol=1e-6)
            seen.append(c)
            powers.append(-c * rate**2)
        env.core.k[0] += 1
    seen = np.array(seen)
    assert seen.min() < c0 + 2000 and seen.max() > c1 - 2000  # it does travel the range
    assert np.array(powers).min() < -10.0  # and it does dissipate


# --------------------------------------------------------------------------- sensors
def test_sensor_noise_has_its_statistics_and_is_the_only_difference():
    """The same episode with and without noise: the difference is the noise, white, with
    the stated std and its bias; the same seed gives the same noise, serial = vector."""
    kw = {"episode_duration_s": 40.0, "road_classes": ("B",)}
    steps = 4000
    quiet = BusAirSuspensionEnv(**kw)
    noisy = BusAirSuspensionEnv(**kw, **NOISE, **BIAS)
    o0, _ = _episode(quiet, 9, steps)
    o1, _ = _episode(noisy, 9, steps)
    diff = o1 - o0
    lay = quiet.obs_slices
    raw = noisy.core.sensor_noise_raw[0]
    biases = raw.mean(axis=0)  # the estimate of each reading's bias
    for name, cols, std, bstd in (
            ("corner_accel_mps2", slice(0, 4), 0.03, 0.05),
            ("deflection_m", slice(4, 8), 5e-4, 1e-3),
            ("wheel_accel_mps2", slice(8, 12), 0.1, 0.2)):
        e = diff[:, lay[name]]
        # up to the float32 rounding of the observations
        tol = 2 * np.finfo(np.float32).eps * np.abs(o0[:, lay[name]]).max()
        np.testing.assert_allclose(e, raw[:, cols], rtol=1e-5, atol=tol + 1e-3 * std)
        centred = e - e.mean(axis=0)
        assert np.all(np.abs(centred.std(axis=0) / std - 1) < 0.05), name
        lag1 = (centred[1:] * centred[:-1]).mean(axis=0) / centred.var(axis=0)
        assert np.all(np.abs(lag1) < 4 / np.sqrt(steps)), name  # white
        assert np.all(np.abs(e.mean(axis=0) - biases[cols]) < 4 * std / np.sqrt(steps))
        assert np.abs(biases[cols]).max() > 0.2 * bstd  # the biases are there
    # velocities are exact without a leak (the noise stays on the accelerometers)
    np.testing.assert_array_equal(diff[:, lay["corner_velocity_mps"]], 0.0)
    np.testing.assert_array_equal(diff[:, lay["deflection_rate_mps"]], 0.0)
    # reproducible by seed; the same noise in the vector env's row 1 (seed + 1)
    again, _ = _episode(BusAirSuspensionEnv(**kw, **NOISE, **BIAS), 9, 50)
    np.testing.assert_array_equal(again, o1[:51])
    venv = BusAirSuspensionVectorEnv(2, **kw, **NOISE, **BIAS)
    vo, _ = venv.reset(seed=8)
    rows = [vo[1]]
    for _ in range(50):
        vo, *_ = venv.step(np.zeros((2, 4)))
        rows.append(vo[1])
    np.testing.assert_array_equal(np.array(rows, dtype=np.float64), o1[:51])
    # and the noise does not touch the env's random stream: the same masses and roads
    assert quiet.core.mass_kg[0] == noisy.core.mass_kg[0]


def test_leaky_velocities_are_what_a_bus_integrates_from_its_accelerometers():
    tau_v = 1.0
    kw = {"episode_duration_s": 30.0, "road_classes": ("A",), "observe_full_state": True}
    exact = BusAirSuspensionEnv(**kw)
    leaky = BusAirSuspensionEnv(velocity_leak_time_constant_s=tau_v, **kw)
    biased = BusAirSuspensionEnv(velocity_leak_time_constant_s=tau_v,
                                 accel_bias_std_mps2=0.05, **kw)
    o_e, _ = _episode(exact, 2, 3000)
    o_l, _ = _episode(leaky, 2, 3000)
    o_b, _ = _episode(biased, 2, 3000)
    lay = exact.obs_slices
    dt = exact.dt
    lam = np.exp(-dt / tau_v)
    v = o_e[:, lay["corner_velocity_mps"]]
    # the leaky integral of the velocity's increments: a first-order high-pass of it
    expected = signal.lfilter([1.0, -1.0], [1.0, -lam], v, axis=0)
    np.testing.assert_allclose(o_l[:, lay["corner_velocity_mps"]], expected, atol=2e-6)
    rate = o_e[:, lay["deflection_rate_mps"]]
    np.testing.assert_allclose(o_l[:, lay["deflection_rate_mps"]],
                               signal.lfilter([1.0, -1.0], [1.0, -lam], rate, axis=0),
                               atol=2e-6)
    # a constant accelerometer bias b settles at b dt / (1 - lam) (about b tau_v), bounded
    b = biased.core.sensor_noise_raw[0, 0, 0:4]
    offset = (o_b - o_l)[-1, lay["corner_velocity_mps"]]
    np.testing.assert_allclose(offset, b * dt / (1 - lam), rtol=1e-3)
    assert np.abs(b).max() > 0.005


# --------------------------------------------------------------------------- camera
def test_camera_window_latency_and_bias():
    kw = {"preview": "lookahead", "preview_points": 7, "episode_duration_s": 2.0,
          "bump_probability": 1.0, "rear_track_offset_m": 0.0}
    lat = 0.05
    cam = BusAirSuspensionEnv(preview_range_m=(4.5, 15.0), preview_latency_s=lat,
                              preview_bias_std_m=0.004, **kw)
    x = cam.preview_distances_m
    np.testing.assert_allclose(x, 4.5 + np.arange(1, 8) * 10.5 / 7, rtol=1e-15)
    obs, info = cam.reset(seed=3)
    v = info["speed_mps"]
    core = cam.core
    bias = core.preview_bias_m[0]
    assert np.abs(bias).max() > 4e-4
    t = np.arange(core.horizon + 1)[:, None] * cam.dt
    # the road the front wheels meet, as the camera saw it lat s ago: the road
    # x_j - v lat ahead of the front axle now
    now = preview_positions_now_m(cam.settings, v)
    np.testing.assert_allclose(now, x - v * lat, rtol=1e-15)
    truth = core.road_profile(0, v * t + now)  # (H+1, P, 2)
    np.testing.assert_allclose(core.preview[0][:, :7], truth[..., 0] + bias[0], atol=1e-15)
    np.testing.assert_allclose(core.preview[0][:, 7:], truth[..., 1] + bias[1], atol=1e-15)
    # the observation hands that table over
    for k in range(20):
        np.testing.assert_array_equal(obs[cam.obs_slices["preview_left_m"]],
                                      core.preview[0][k, :7].astype(np.float32))
        obs, *_ = cam.step(np.zeros(4, np.float32))
    # a latency of whole steps is the zero-latency preview of that many steps ago
    steps = 5
    late = BusAirSuspensionEnv(preview_range_m=(4.5, 15.0), preview_latency_s=steps * 0.01,
                               **kw)
    prompt = BusAirSuspensionEnv(preview_range_m=(4.5, 15.0), **kw)
    late.reset(seed=3)
    prompt.reset(seed=3)
    np.testing.assert_allclose(late.core.preview[0][steps:], prompt.core.preview[0][:-steps],
                               atol=1e-15)


# --------------------------------------------------------------------------- rear tracks
def test_rear_wheels_run_in_their_own_correlated_tracks():
    delta = 0.1075
    kw = {"speed_mps": 10.0, "wheelbase_m": 8.85, "length_m": 8000.0}
    shared = Iso8608Road("C", seed=11, **kw)
    offset = Iso8608Road("C", seed=11, rear_track_offset_m=delta, **kw)
    t = np.linspace(0.0, 150.0, 30001)
    q0, q1 = shared.heights(t), offset.heights(t)
    np.testing.assert_array_equal(q1[:, :2], q0[:, :2])  # the front tracks do not move
    np.testing.assert_array_equal(offset.rear_profile(t * 10.0 - 8.85),
                                  q1[:, 2:].reshape(-1, 2) * 1.0)
    # the rear track has the same PSD and the isotropic coherence with the front track
    x = np.arange(0.0, 7900.0, 0.04)
    front, rear = offset.profile(x + 30.0)[:, 0], offset.rear_profile(x + 30.0)[:, 0]
    assert rear.std() == pytest.approx(front.std(), rel=0.05)
    f, coh = signal.coherence(front, rear, fs=25.0, nperseg=2048)
    theory = rear_track_coherence(f, delta) ** 2  # (magnitude-squared)
    for lo, hi in ((0.3, 0.6), (0.6, 1.2), (1.2, 2.4)):  # octave bands, cycles/m
        band = (f >= lo) & (f < hi)
        assert coh[band].mean() == pytest.approx(theory[band].mean(), abs=0.04), (lo, hi)
    # correlated at long wavelengths, nearly independent at the band's short ones
    assert coh[(f > 0.05) & (f < 0.3)].mean() > 0.85 and coh[(f > 2.0) & (f < 2.4)].mean() < 0.3
    # identical for the vector env and the single env (same seed, same rear road)
    env = BusAirSuspensionEnv()
    venv = BusAirSuspensionVectorEnv(1)
    env.reset(seed=4)
    venv.reset(seed=4)
    np.testing.assert_array_equal(env.core.road[0], venv.core.road[0])
    assert env.core.roads[0][0].rear_track_offset_m == env.settings.rear_track_offset_m > 0


# --------------------------------------------------------------------------- the whole
def test_as_built_episode_is_reproducible_copyable_and_serial_equals_vector():
    kw = {"realism": "as_built", "action_mode": "active", "preview": "lookahead",
          "episode_duration_s": 0.6, "actuator_delay_steps": 2}
    env = gym.make("BusAirSuspension-v0", **kw)
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (60, 4)).astype(np.float32)
    a, _ = _episode(env, 21, 59, actions)
    b, _ = _episode(env, 21, 59, actions)
    np.testing.assert_array_equal(a, b)
    # a copy mid-episode carries the lag state and the pending commands
    raw = env.unwrapped
    raw.reset(seed=21)
    for k in range(30):
        raw.step(actions[k])
    twin = copy.deepcopy(raw)
    for k in range(30, 59):
        o_raw = raw.step(actions[k])[0]
        o_twin = twin.step(actions[k])[0]
        np.testing.assert_array_equal(o_raw, o_twin)
    np.testing.assert_array_equal(o_raw, a[59].astype(np.float32))
    # the vector env: row 0 seeded 21 across a NextStep autoreset
    venv = BusAirSuspensionVectorEnv(2, **kw)
    vo, _ = venv.reset(seed=21)
    rows = [vo[0]]
    for k in range(59):
        vo, *_ = venv.step(np.stack([actions[k], actions[k]]))
        rows.append(vo[0])
    np.testing.assert_array_equal(np.array(rows, dtype=np.float64), a)
    for _ in range(2):  # truncation, then the autoreset step
        vo, r, term, trunc, _ = venv.step(np.zeros((2, 4)))
    # after the autoreset the lag and the FIFO are back at rest
    np.testing.assert_array_equal(venv._act[0][venv.bus.index.lag_act],
                                  rest_command(venv.settings))
    np.testing.assert_array_equal(venv.core.fifo[0], np.tile(rest_command(venv.settings),
                                                             (2, 1)))


def test_preview_positions_now_and_distances_agree_with_the_settings():
    s = EnvSettings.from_kwargs(realism="as_built", preview="lookahead", preview_points=4)
    np.testing.assert_allclose(preview_distances_m(s), [7.125, 9.75, 12.375, 15.0])
    np.testing.assert_allclose(preview_positions_now_m(s, 20.0),
                               [6.125, 8.75, 11.375, 14.0])
    wb = EnvSettings.from_kwargs(realism="as_built", preview="wheelbase", preview_points=2)
    np.testing.assert_array_equal(preview_positions_now_m(wb, 20.0), preview_distances_m(wb))


def test_full_state_of_the_bus_as_built_holds_the_actuators_and_the_true_road():
    kw = {"realism": "as_built", "action_mode": "active", "preview": "lookahead",
          "actuator_delay_steps": 2, "episode_duration_s": 1.0, "preview_points": 5}
    env = BusAirSuspensionEnv(observe_full_state=True, **kw)
    lay = env.obs_slices
    assert [n for n in lay][-4:] == ["actuator_applied", "actuator_pending",
                                     "preview_true_left_m", "preview_true_right_m"]
    assert lay["actuator_pending"].stop - lay["actuator_pending"].start == 8
    # the ideal bus's full state is unchanged
    assert "actuator_applied" not in BusAirSuspensionEnv(observe_full_state=True).obs_slices
    obs, info = env.reset(seed=2)
    f = env.settings.max_active_force_n
    np.testing.assert_array_equal(obs[lay["actuator_pending"]], 0.0)  # at rest
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (30, 4)).astype(np.float32)
    for k in range(30):
        obs, *_ = env.step(actions[k])
        np.testing.assert_allclose(obs[lay["actuator_applied"]],
                                   env.data.act[env.bus.index.lag_act], rtol=1e-6)
        pending = obs[lay["actuator_pending"]].reshape(2, 4)
        # the next to apply first: the commands of steps k - 1 and k
        for j, step in enumerate((k - 1, k)):
            want = actions[step] * f if step >= 0 else np.zeros(4)
            np.testing.assert_allclose(pending[j], want, rtol=1e-6)
        # the true road at the camera's points now (no noise, bias or latency)
        v = info["speed_mps"]
        x = env.preview_distances_m
        true = env.core.road_profile(0, v * (k + 1) * env.dt + x)
        np.testing.assert_allclose(obs[lay["preview_true_left_m"]], true[:, 0], atol=1e-7)
        assert np.abs(obs[lay["preview_left_m"]] - true[:, 0]).max() > 1e-4  # the camera's
