"""The designs for the bus as built: the actuator's lag and delay in the design model, the
tracked actuator, the Kalman filter with the sensors' noise, the camera preview, and the
zero-imperfection designs equal to the ideal ones."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.signal
from scipy.integrate import solve_ivp

from busuq.controllers import LQG, LQR, ClippedLQR, ClippedPreviewLQR, PreviewLQR
from busuq.controllers.linear import (
    ActuatorTracker,
    discrete_model,
    filter_model,
    kalman_filter,
    rigid_shift,
    sensor_map,
)
from busuq.controllers.preview import CameraRoadPreview
from busuq.controllers.realism import DesignBus, design_bus
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.linear import system_matrices
from busuq.envs.mjcf import corner_geometry
from busuq.envs.params import BusParams

PARAMS = BusParams()
MASS = 15_742.0
DT = 0.01
#: the as-built profile's values (docs/env.md): active lag 20 ms and one period of delay,
#: accelerometers 0.03 m/s^2, wheel accelerometers 0.1 m/s^2, height sensors 0.5 mm, the
#: corner velocities a leaky integral (1 s), the camera 4.5-15 m, 3 mm, 50 ms
AS_BUILT = {"actuator_time_constant_s": 0.020, "actuator_delay_steps": 1,
            "accel_noise_std_mps2": 0.03, "wheel_accel_noise_std_mps2": 0.1,
            "deflection_noise_std_m": 0.0005, "velocity_leak_time_constant_s": 1.0,
            "preview_range_m": (4.5, 15.0), "preview_noise_std_m": 0.003,
            "preview_latency_s": 0.05}
ZERO = {"actuator_time_constant_s": 0.0, "actuator_delay_steps": 0,
        "accel_noise_std_mps2": 0.0, "wheel_accel_noise_std_mps2": 0.0,
        "deflection_noise_std_m": 0.0, "velocity_leak_time_constant_s": 0.0,
        "preview_noise_std_m": 0.0, "preview_latency_s": 0.0}


def _corner_jacobian():
    xs, ys = corner_geometry(PARAMS)
    return np.stack([np.ones(4), ys, xs], axis=1)


# ----------------------------------------------------------------------------- the model
def _continuous(mass_kg):
    M, C, K, Br = (a[0] if a.ndim == 3 else a for a in system_matrices(PARAMS, mass_kg))
    return np.linalg.inv(M), C, K, Br, discrete_model(PARAMS, mass_kg, DT).jacobian


@pytest.mark.parametrize("tau, delay", [(0.02, 1), (0.015, 0), (0.0, 2), (0.03, 3)])
def test_lagged_delayed_model_is_the_exact_integration(tau, delay):
    """Step by step, the continuous bus with the applied force ``u_a' = (u_in - u_a) /
    tau`` (``u_in`` the command ``d`` periods old, held over the period; no lag: ``u_a =
    u_in``) and the road linear in each period, integrated by an ODE solver, is the
    augmented discrete model."""
    model = discrete_model(PARAMS, MASS, DT, actuator_time_constant_s=tau,
                           actuator_delay_steps=delay)
    assert model.n_states == 14 + 4 * (tau > 0) + 4 * delay
    minv, C, K, Br, J = _continuous(MASS)
    rng = np.random.default_rng(0)
    x = np.r_[rng.normal(0, 0.01, 7), rng.normal(0, 0.1, 7)]
    ua = rng.normal(0, 500.0, 4)
    fifo = [rng.normal(0, 500.0, 4) for _ in range(delay)]
    z = np.r_[x, ua if tau > 0 else [], *fifo]
    r0 = rng.normal(0, 0.01, 4)
    for _ in range(6):
        u = rng.normal(0, 2000.0, 4)
        r1 = rng.normal(0, 0.01, 4)
        u_in = fifo[0] if delay else u

        def rhs(t, s, u_in=u_in, r0=r0, r1=r1):
            r = r0 + (r1 - r0) * t / DT
            q, qd, f = s[:7], s[7:14], (s[14:18] if tau > 0 else u_in)
            out = np.r_[qd, minv @ (-K @ q - C @ qd + Br @ r + J.T @ f)]
            return np.r_[out, (u_in - f) / tau] if tau > 0 else out

        s0 = np.r_[x, ua] if tau > 0 else x
        s1 = solve_ivp(rhs, (0.0, DT), s0, rtol=1e-12, atol=1e-14, method="DOP853").y[:, -1]
        x = s1[:14]
        if tau > 0:
            ua = s1[14:18]
        fifo = [*fifo[1:], u] if delay else []
        z = model.A @ z + model.B @ u + model.E0 @ r0 + model.E1 @ r1
        ref = np.r_[x, ua if tau > 0 else [], *fifo]
        np.testing.assert_allclose(z, ref, rtol=1e-8, atol=1e-10)
        r0 = r1


def test_lag_is_the_zoh_discretisation_of_the_lagged_bus():
    """Without road and delay, ``[x, u_a]`` is scipy's ZOH discretisation of the continuous
    lagged bus with the lag's input held."""
    tau = 0.015
    minv, C, K, _, J = _continuous(MASS)
    Ac = np.zeros((18, 18))
    Ac[:7, 7:14] = np.eye(7)
    Ac[7:14, :7] = -minv @ K
    Ac[7:14, 7:14] = -minv @ C
    Ac[7:14, 14:18] = minv @ J.T
    Ac[14:18, 14:18] = -np.eye(4) / tau
    Bc = np.zeros((18, 4))
    Bc[14:18] = np.eye(4) / tau
    Ad, Bd, *_ = scipy.signal.cont2discrete((Ac, Bc, np.eye(18), np.zeros((18, 4))), DT,
                                            method="zoh")
    model = discrete_model(PARAMS, MASS, DT, actuator_time_constant_s=tau)
    np.testing.assert_allclose(model.A, Ad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.B, Bd, rtol=1e-9, atol=1e-12)
    lam = np.exp(-DT / tau)
    np.testing.assert_allclose(model.A[14:, 14:], lam * np.eye(4), rtol=1e-12)
    np.testing.assert_allclose(model.B[14:], (1 - lam) * np.eye(4), rtol=1e-12)


def test_tracker_is_the_models_actuator_and_the_envs_formula():
    """The tracker's states are the model's actuator rows driven by the commands; a step
    command reaches ``1 - exp(-(k - d) dt / tau)`` of its value at the control instants."""
    tau, delay = 0.02, 1
    model = discrete_model(PARAMS, MASS, DT, actuator_time_constant_s=tau,
                           actuator_delay_steps=delay)
    tr = ActuatorTracker(tau, delay, DT, rest=0.0)
    tr.reset_rows(np.ones(2, dtype=bool))
    s = np.zeros((2, 8))
    rng = np.random.default_rng(1)
    for _ in range(10):
        u = rng.normal(0, 1000.0, (2, 4))
        tr.advance(u)
        s = s @ model.A[14:, 14:].T + u @ model.B[14:].T
        np.testing.assert_allclose(tr.state, s, rtol=1e-12, atol=1e-9)
    tr.reset_rows(np.array([True, False]))
    assert np.all(tr.state[0] == 0.0) and np.any(tr.state[1] != 0.0)
    step = ActuatorTracker(tau, delay, DT, rest=0.0)
    step.reset_rows(np.ones(1, dtype=bool))
    got = []
    for _ in range(6):
        step.advance(np.full((1, 4), 1000.0))
        got.append(step.state[0, 0])
    k = np.arange(1, 7)
    np.testing.assert_allclose(got, 1000.0 * (1 - np.exp(-np.maximum(k - delay, 0) * DT / tau)),
                               rtol=1e-12)
    rest = np.array([11_085.0, 11_085.0, 9_000.0, 9_000.0])
    semi = ActuatorTracker(0.015, 0, DT, rest=rest)
    semi.reset_rows(np.ones(2, dtype=bool))
    assert np.all(semi.state == rest)  # the passive coefficients before the first command


# ----------------------------------------------------------------------------- zero = ideal
def test_zero_lag_and_delay_is_the_ideal_model():
    a = discrete_model(PARAMS, MASS, DT)
    b = discrete_model(PARAMS, MASS, DT, actuator_time_constant_s=0.0, actuator_delay_steps=0)
    for k in ("A", "B", "E0", "E1"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert b.n_actuator_states == 0


@pytest.mark.parametrize("cls, kw", [
    (LQR, {}), (PreviewLQR, {}), (ClippedLQR, {}), (ClippedPreviewLQR, {}), (LQG, {}),
])
def test_as_built_design_of_a_bus_without_imperfections_is_the_ideal_design(cls, kw, with_realism):
    """On a bus whose realism values are all zero, the as-built design is the ideal one,
    exactly (the same gains, filter and preview gains)."""
    env = BusAirSuspensionEnv(**cls.env_requirements(**kw))
    zero = with_realism(env, **ZERO)
    ideal = cls(env, design_realism="ideal", **kw)
    built = cls(zero, design_realism="as_built", **kw)
    own = cls(zero, **kw)
    assert built.design_realism == "as_built" and own.design_realism == "ideal"
    assert built.bus == DesignBus() and built.tracker.n_states == 0
    assert ideal.design_mass_kg == built.design_mass_kg == own.design_mass_kg
    for c in (built, own):
        d0, d1 = ideal.schedule.fixed, c.schedule.fixed
        np.testing.assert_array_equal(d0.K, d1.K)
        if cls is LQG:
            for k in ("F", "Bf", "Cy", "L", "covariance"):
                np.testing.assert_array_equal(getattr(d0.kf, k), getattr(d1.kf, k))
        else:
            np.testing.assert_array_equal(d0.road_gains(40), d1.road_gains(40))
            assert type(c.preview) is type(ideal.preview)


def test_design_bus_reads_the_env_settings(with_realism):
    env = BusAirSuspensionEnv(**PreviewLQR.env_requirements())
    s = with_realism(env, **AS_BUILT).settings
    name, bus = design_bus(s, None)
    assert name == "as_built" and bus.actuator_delay_steps == 1
    assert bus.camera and bus.preview_range_m == (4.5, 15.0)
    assert design_bus(s, "ideal") == ("ideal", DesignBus())
    assert design_bus(env.unwrapped.settings, None) == ("ideal", DesignBus())
    with pytest.raises(ValueError, match="design_realism='x' is not one of"):
        design_bus(s, "x")


# ----------------------------------------------------------------------------- the filter
def test_as_built_lqg_filters_12_sensors_weighted_by_their_noise(with_realism):
    env = BusAirSuspensionEnv(**LQG.env_requirements())
    ctrl = LQG(with_realism(env, **AS_BUILT))
    assert ctrl.design_realism == "as_built"
    np.testing.assert_array_equal(ctrl.channels, np.r_[0:8, 12:16])
    floor = np.repeat(np.array(LQG.SENSOR_SCALE) * 0.01, 4)[np.r_[0:8, 12:16]]
    noise = np.repeat([0.03, 0.0005, 0.1], 4)
    np.testing.assert_allclose(ctrl.sensor_std, np.hypot(noise, floor), rtol=1e-15)
    d = ctrl.schedule.fixed
    assert d.K.shape == (4, 14 + 4 + 4) and d.kf.Bf.shape == (22, 12)
    np.testing.assert_allclose(d.kf.sensor_noise, np.diag(ctrl.sensor_std ** 2))
    # without the leak the filter keeps all 20 sensors
    ctrl20 = LQG(with_realism(env, **{**AS_BUILT, "velocity_leak_time_constant_s": 0.0}))
    assert ctrl20.channels.size == 20


def test_as_built_filter_covariance_is_its_estimation_error():
    """Monte Carlo on the linear model with the filter's own noise model and the as-built
    sensor noise on 12 sensors: the error of the filter's prediction (modulo the rigid
    shift), in its coordinates, has the covariance the filter's Riccati equation gives."""
    model = discrete_model(PARAMS, MASS, DT, actuator_time_constant_s=0.02,
                           actuator_delay_steps=1)
    ch = np.r_[0:8, 12:16]
    std = np.hypot(np.repeat([0.03, 0.0005, 0.1], 4), 0.01 * np.repeat([0.1, 1e-3, 1.0], 4))
    Jb = _corner_jacobian()
    kf = kalman_filter(model, Jb, road_rate_std_mps=0.05, accel_noise_std_mps2=0.5,
                       sensor_std=std, channels=ch)
    F, Bf = filter_model(model, road_leak=1.0)
    Cy = sensor_map(model, Jb)[ch]
    S = rigid_shift(Jb)
    pinv = np.linalg.pinv(Jb)
    rng = np.random.default_rng(3)
    n = 60_000
    w_road = rng.normal(0, 0.05 * DT, (n, 4))
    w_acc = rng.normal(0, 0.5, (n, 7))
    v = rng.normal(0, 1.0, (n, ch.size)) * std
    xi = np.zeros(25)
    z = np.zeros(22)
    errs = np.empty((n, 22))
    for k in range(n):
        e = kf.T @ z - xi
        errs[k] = kf.T.T @ (e - S @ (pinv @ e[14:18]))
        y = Cy @ xi + v[k]
        z = z + kf.L @ (y - kf.Cy @ z)
        # no force (known inputs cancel exactly in the error)
        xi = F @ xi
        xi[:14] += model.E1[:14] @ w_road[k]
        xi[14:18] += w_road[k]
        xi[7:14] += DT * w_acc[k]
        z = kf.F @ z
    emp = np.cov(errs[2_000:].T)
    P = kf.covariance
    J = model.jacobian
    T = kf.T
    for rows in (J @ T[:7], J @ T[7:14], T[3:7] - T[14:18]):  # deflection, rate, tyre
        want = np.diag(rows @ P @ rows.T)
        got = np.diag(rows @ emp @ rows.T)
        np.testing.assert_allclose(got, want, rtol=0.12)
    assert np.trace(emp) == pytest.approx(np.trace(P), rel=0.1)


# ----------------------------------------------------------------------------- the camera
def _camera(v=12.0, latency=0.05, points=10, near_far=(4.5, 15.0), n=1):
    near, far = near_far
    x = near + np.arange(1, points + 1) * (far - near) / points
    dim = 10 + 2 * points
    slices = {"road_m": slice(0, 4), "speed_mps": slice(4, 5),
              "preview_left_m": slice(10, 10 + points),
              "preview_right_m": slice(10 + points, 10 + 2 * points)}
    settings = SimpleNamespace(preview="lookahead", control_period_s=DT,
                               speed_range_mps=(8.0, 20.0), preview_distance_m=far,
                               preview_points=points, bus_params=lambda: PARAMS)
    env = SimpleNamespace(settings=settings, obs_slices=slices, preview_distances_m=x)
    rp = CameraRoadPreview(env, float(np.exp(-DT)), noise_std_m=0.003, latency_s=latency)
    return rp, env, dim


def _profile(s, track):
    return (0.01 * np.sin(2 * np.pi * s / 7.0 + track) + 0.005 * np.sin(2 * np.pi * s / 2.9)
            + 0.004 * np.cos(2 * np.pi * s / 13.0 + 2 * track))


@pytest.mark.parametrize("noise", [0.0, 0.003])
def test_camera_preview_is_the_road_the_wheels_meet(noise):
    """Fed what a camera 4.5-15 m ahead measures 50 ms late (with its noise), the preview's
    sequence is the road each wheel meets at the next steps (within the noise averaged
    over the measurements of each cell), the front wheels' near road included."""
    v, lat = 12.0, 0.05
    rp, env, dim = _camera(v, lat)
    L = PARAMS.wheelbase_m
    x = env.preview_distances_m
    rng = np.random.default_rng(4)
    errs_front, errs_rear = [], []
    reach_f = int((15.0 - v * lat) / (v * DT))
    for k in range(400):
        s = k * v * DT
        obs = np.zeros((1, dim))
        obs[0, 0:4] = [_profile(s, 0), _profile(s, 1), _profile(s - L, 0), _profile(s - L, 1)]
        obs[0, 4] = v
        for tr, sl in ((0, "preview_left_m"), (1, "preview_right_m")):
            obs[0, env.obs_slices[sl]] = (_profile(s + x - v * lat, tr)
                                          + noise * rng.normal(size=x.size))
        seq = rp.samples(obs)
        if k < 150:  # the near road and L behind it seen
            continue
        n = np.arange(reach_f)
        errs_front.append(seq[0, n, 0] - _profile(s + n * v * DT, 0))
        errs_rear.append(seq[0, n, 2] - _profile(s + n * v * DT - L, 0))
    ef, er = np.array(errs_front), np.array(errs_rear)
    rms = np.sqrt(np.mean(ef ** 2, axis=0))
    if noise == 0:
        assert rms.max() < 2e-4 and np.sqrt(np.mean(er ** 2)) < 2e-4
    else:  # a cell seen by all 10 points: 3 mm / sqrt(10); the far end by one or two
        near = int((4.5 - v * lat) / (v * DT))
        assert np.sqrt(np.mean(rms[1:near] ** 2)) < 1.1e-3
        assert np.sqrt(np.mean(ef ** 2)) < 1.6e-3 and np.sqrt(np.mean(er ** 2)) < 1.6e-3
    assert np.all(ef[:, 0] == 0.0)  # the road under the wheels is the full state's


def test_camera_preview_beyond_its_reach_is_the_random_walk_prediction():
    rp, env, dim = _camera()
    obs = np.zeros((1, dim))
    obs[0, 4] = 12.0
    obs[0, 10:] = 0.02
    seq = rp.samples(obs)
    a = float(np.exp(-DT))
    # the farthest cell the camera saw, then a^m
    tail = seq[0, -5:, 0]
    np.testing.assert_allclose(tail[1:] / tail[:-1], a, rtol=1e-9)
    rp.reset_rows(np.ones(1, dtype=bool))
    assert np.all(rp._w == 0.0)


@pytest.mark.parametrize("name", ["lqr", "clipped_lqr", "lqg", "preview_lqr",
                                  "clipped_preview_lqr", "mpc_active", "mpc_semi_active"])
def test_as_built_designs_act_and_track_their_actuator(name, with_realism):
    """Each model-based controller designed as built (lag and delay per action mode, noisy
    sensors, the camera) builds, is stable on the fleet, gives actions in [-1, 1] (a
    semi-active one only coefficients in the damping range), and tracks the actuator from
    the actions it returned."""
    from busuq.controllers import CONTROLLERS
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    cls = CONTROLLERS[name]
    req = cls.env_requirements()
    semi = req["action_mode"] == "semi_active"
    values = {**AS_BUILT, **({"actuator_time_constant_s": 0.015, "actuator_delay_steps": 0}
                             if semi else {})}
    env = BusAirSuspensionVectorEnv(2, **req, episode_duration_s=0.3)
    ctrl = cls(with_realism(env, **values))
    assert ctrl.design_realism == "as_built"
    assert ctrl.tracker.n_states == (4 if semi else 8)
    assert ctrl.fleet_spectral_radius() <= np.exp(-DT / 5.0)
    obs, _ = env.reset(seed=[3, 4])
    first = np.ones(2, dtype=bool)
    lam = np.exp(-DT / values["actuator_time_constant_s"])
    applied = np.tile(ctrl.tracker.rest, (2, 1))
    fifo = [np.tile(ctrl.tracker.rest, (2, 1))] * values["actuator_delay_steps"]
    for _ in range(20):
        a, _ = ctrl.predict(obs, episode_start=first)
        first = np.zeros(2, dtype=bool)
        assert a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
        cmd = ctrl.commands(a.astype(np.float64))
        if semi:
            assert np.all((cmd >= ctrl.c_min - 1e-6) & (cmd <= ctrl.c_max + 1e-6))
        u_in = fifo[0] if fifo else cmd
        applied = u_in + (applied - u_in) * lam
        fifo = [*fifo[1:], cmd] if fifo else []
        np.testing.assert_allclose(ctrl.tracker.state[:, :4], applied, rtol=1e-12)
        obs, *_ = env.step(a)


# ----------------------------------------------------------------------------- the env
@pytest.mark.parametrize("name", ["lqr", "clipped_lqr", "lqg", "clipped_preview_lqr"])
def test_tracked_actuator_is_the_as_built_envs_own(name):
    """On the as-built env (active: 20 ms lag after one period's delay; semi-active: the
    damper's 15 ms lag), the actuator's states a controller tracks from its actions are
    the env's applied values and pending commands (its full state), across an autoreset."""
    from busuq.controllers import CONTROLLERS
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    cls = CONTROLLERS[name]
    env = BusAirSuspensionVectorEnv(2, **{**cls.env_requirements(), "observe_full_state": True},
                                    realism="as_built", episode_duration_s=0.5)
    ctrl = cls(env)
    assert ctrl.design_realism == "as_built"
    sl = env.unwrapped.obs_slices
    obs, _ = env.reset(seed=[1, 2])
    first, ended = np.ones(2, dtype=bool), np.zeros(2, dtype=bool)
    worst, scale = 0.0, 0.0
    for _ in range(110):  # two episodes of 50 steps and the reset step between
        a, _ = ctrl.predict(obs, episode_start=first)
        obs, _, term, trunc, _ = env.step(a)
        first, ended = ended, term | trunc
        if ended.any() or first.any():
            # an episode's last observation (the next step resets, its action ignored) or
            # the next one's first (the controller resets its tracker when it sees it)
            continue
        o = obs.astype(np.float64)
        got = [o[:, sl["actuator_applied"]]]
        if "actuator_pending" in sl:
            got.append(o[:, sl["actuator_pending"]])
        got = np.concatenate(got, axis=1)
        worst = max(worst, np.abs(ctrl.tracker.state - got).max())
        scale = max(scale, np.abs(got).max())
    assert scale > 100.0 and worst < 2e-6 * scale, (worst, scale)


def test_camera_preview_on_the_as_built_env():
    """The camera (4.5-15 m, 3 mm, 50 ms) remembered along the road: the road the wheels
    meet within about 1 mm over the camera's reach, where the ideal design's preview (the
    points taken as the road at their own distance now) is off by 3-4 mm."""
    from busuq.controllers.linear import ROAD_LEAK_RAD_PER_S
    from busuq.controllers.preview import RoadPreview
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    seeds = [3, 4, 5]
    env = BusAirSuspensionVectorEnv(3, **PreviewLQR.env_requirements(), realism="as_built")
    s = env.settings
    a = float(np.exp(-ROAD_LEAK_RAD_PER_S * s.control_period_s))
    ctrl = PreviewLQR(env)
    cam = ctrl.preview
    assert isinstance(cam, CameraRoadPreview) and cam.latency_s == 0.05
    naive = RoadPreview(env.unwrapped, "lookahead", a)
    obs, _ = env.reset(seed=seeds)
    for p in (cam, naive):
        p.reset_rows(np.ones(3, dtype=bool))
    table, speed = env.unwrapped.core.road, env.unwrapped.core.speed_mps.copy()
    err = {"cam": [], "naive": []}
    for k in range(500):
        o = obs.astype(np.float64)
        seqs = {"cam": cam.samples(o), "naive": naive.samples(o)}
        if k > 200:
            for row in range(3):
                vdt = speed[row] * DT
                n = int((15.0 - speed[row] * 0.05) / vdt)
                for key, seq in seqs.items():
                    err[key].append(seq[row, :n, :] - table[row, k:k + n, :])
        obs, *_ = env.step(np.zeros((3, 4), np.float32))
    rms = {k: np.sqrt(np.mean(np.concatenate(v) ** 2)) for k, v in err.items()}
    assert rms["cam"] < 1.5e-3 and rms["cam"] < 0.5 * rms["naive"], rms


def test_the_design_is_for_the_bus_it_runs_on():
    env = BusAirSuspensionEnv(**LQG.env_requirements(), realism="as_built")
    own, ideal = LQG(env), LQG(env, design_realism="ideal")
    assert own.design_realism == "as_built" and ideal.design_realism == "ideal"
    assert own.bus.actuator_delay_steps == 1 and own.bus.actuator_time_constant_s == 0.02
    assert own.channels.size == 12 and ideal.channels.size == 20
    assert LQG(BusAirSuspensionEnv(**LQG.env_requirements())).design_realism == "ideal"
    semi = ClippedLQR(BusAirSuspensionEnv(**ClippedLQR.env_requirements(), realism="as_built"))
    assert semi.bus.actuator_time_constant_s == 0.015 and semi.tracker.n_states == 4


@pytest.mark.parametrize("name", ["lqr", "clipped_lqr", "lqg", "preview_lqr",
                                  "clipped_preview_lqr", "mpc_active", "mpc_semi_active"])
def test_as_built_design_on_the_ideal_bus_acts_as_the_ideal_design(name):
    """On the ideal bus the as-built design is today's design: the same actions, bit for
    bit, over whole steps of a vector env."""
    from busuq.controllers import CONTROLLERS
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    cls = CONTROLLERS[name]
    env = BusAirSuspensionVectorEnv(2, **cls.env_requirements(), episode_duration_s=0.3)
    a_ctrl, b_ctrl = cls(env, design_realism="ideal"), cls(env, design_realism="as_built")
    obs, _ = env.reset(seed=[5, 6])
    first = np.ones(2, dtype=bool)
    for _ in range(30):
        a, _ = a_ctrl.predict(obs, episode_start=first)
        b, _ = b_ctrl.predict(obs, episode_start=first)
        np.testing.assert_array_equal(a, b)
        first = np.zeros(2, dtype=bool)
        obs, *_ = env.step(a)


def test_semi_active_realisation_rate_is_the_next_instants():
    """Designed for the damper's lag, the clipped law turns its force into a coefficient at
    the extension rate its model predicts for the next control instant, where the lagged
    coefficient mostly applies: closer to the rate the bus then has than the rate now."""
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    env = BusAirSuspensionVectorEnv(4, **ClippedLQR.env_requirements(), realism="as_built")
    ctrl = ClippedLQR(env)
    sl = env.unwrapped.obs_slices
    J = ctrl.plant(MASS).jacobian

    def true_rate(o):
        return np.concatenate([o[:, sl["body_qvel"]], o[:, sl["wheel_qvel_mps"]]], 1) @ J.T

    obs, _ = env.reset(seed=[1, 2, 3, 4])
    first = np.ones(4, dtype=bool)
    err_pred, err_now = [], []
    for k in range(300):
        o = obs.astype(np.float64)
        if k:  # the state predict acts on (the tracked actuator before this command)
            pred = ctrl.realisation_rate(o, ctrl.forces(o))
        a, _ = ctrl.predict(obs, episode_start=first)
        first = np.zeros(4, dtype=bool)
        now = true_rate(o)
        obs, *_ = env.step(a)
        if k > 20:
            err_pred.append(pred - true_rate(obs.astype(np.float64)))
            err_now.append(now - true_rate(obs.astype(np.float64)))
    rms = [np.sqrt(np.mean(np.square(e))) for e in (err_pred, err_now)]
    assert rms[0] < 0.5 * rms[1], rms
