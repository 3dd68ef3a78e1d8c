"""The preview controllers' road ahead: resampled from the env's preview (and, for the rear
wheels in look-ahead mode, the remembered front road) against the road the wheels meet."""

from __future__ import annotations

import numpy as np
import pytest

from busuq.controllers import PreviewLQR
from busuq.controllers.linear import ROAD_LEAK_RAD_PER_S
from busuq.controllers.preview import RoadPreview
from busuq.envs.vector_env import BusAirSuspensionVectorEnv


def _road_ahead(mode, points, steps, seeds=(3, 4), **kw):
    # the rear wheels in the front tracks: then the road the front wheels crossed is exactly
    # the road the rear wheels meet (with the rear tracks offset it is a correlated guess)
    kw.setdefault("rear_track_offset_m", 0.0)
    env = BusAirSuspensionVectorEnv(len(seeds), action_mode="active", observe_full_state=True,
                                    preview=mode, preview_points=points, **kw)
    a = float(np.exp(-ROAD_LEAK_RAD_PER_S * env.settings.control_period_s))
    rp = RoadPreview(env.unwrapped, mode, a)
    obs, _ = env.reset(seed=list(seeds))
    rp.reset_rows(np.ones(len(seeds), dtype=bool))
    table = env.unwrapped.core.road  # (n, horizon + 1, 4): the heights at the control instants
    speed = env.unwrapped.core.speed_mps.copy()
    out = []
    for k in range(steps):
        seq = rp.samples(obs.astype(np.float64))
        out.append((k, seq))
        obs, *_ = env.step(np.zeros((len(seeds), 4), np.float32))
    return env, rp, table, speed, out


@pytest.mark.parametrize("mode", ["lookahead", "wheelbase"])
def test_road_ahead_is_the_road_the_wheels_meet(mode):
    """Every known sample is the height that wheel meets n steps later (within the
    interpolation between preview points, 0.06 m apart here); beyond it the random-walk
    prediction; the rear wheels in look-ahead mode know the whole wheelbase plus the range."""
    env, rp, table, speed, out = _road_ahead(mode, 100, 400)
    L, dt = rp.wheelbase_m, rp.dt
    errs, scale = [], []
    for k, seq in out[200:]:
        for row in range(seq.shape[0]):
            vdt = speed[row] * dt
            for wheel in range(4):
                reach = (rp.front_range_m if wheel < 2 else rp.rear_range_m)
                known = int(np.floor(reach / vdt + 1e-9))
                last = min(known, table.shape[1] - 1 - k)
                truth = table[row, k:k + last + 1, wheel]
                errs.append(seq[row, :last + 1, wheel] - truth)
                scale.append(truth)
                # beyond: the conditional mean of the road model from the last known sample
                beyond = seq[row, known:, wheel]
                np.testing.assert_allclose(beyond, seq[row, known, wheel]
                                           * rp.a ** np.arange(beyond.size), rtol=1e-12)
    err, ref = np.concatenate(errs), np.concatenate(scale)
    assert np.sqrt(np.mean(err ** 2)) < 0.02 * np.sqrt(np.mean(ref ** 2))
    assert np.abs(err).max() < 0.15 * np.abs(ref).max()
    if mode == "lookahead":
        assert rp.rear_range_m == pytest.approx(L + 6.0)
    else:
        assert rp.front_range_m == 0.0 and rp.rear_range_m == pytest.approx(L)


def test_lookahead_memory_starts_with_the_episode():
    """After a reset the remembered road is the flat start (0), not the last episode's."""
    env, rp, table, speed, out = _road_ahead("lookahead", 10, 3)
    k, seq = out[0]
    assert np.all(seq[:, 0, :] == 0.0)
    L = rp.wheelbase_m
    for row in range(seq.shape[0]):
        back = int(np.floor(L / (speed[row] * rp.dt)))  # rear samples on the front's past
        assert np.all(seq[row, 1:back - 1, 2:] == 0.0)


def test_preview_lqr_with_a_preview_equal_to_its_prediction_is_the_lqr():
    """If the road ahead is what the random-walk model predicts from the road now, the
    preview adds nothing: the preview LQR's force is the LQR's."""
    env = BusAirSuspensionVectorEnv(2, action_mode="active", observe_full_state=True,
                                    preview="wheelbase", preview_points=100)
    ctrl = PreviewLQR(env, preview="wheelbase", preview_points=100, q_tyre=1.0, q_roll=0.1,
                      q_pitch=0.1)  # the weights of lqr
    lqr_env = BusAirSuspensionVectorEnv(2, action_mode="active", observe_full_state=True)
    from busuq.controllers import LQR

    lqr = LQR(lqr_env)
    rng = np.random.default_rng(0)
    obs = np.zeros((2, env.single_observation_space.shape[0]))
    sl = env.unwrapped.obs_slices
    state = rng.normal(0, 0.01, (2, 18))
    for name, cols in (("body_qpos", state[:, :3]), ("wheel_qpos_m", state[:, 3:7]),
                       ("body_qvel", state[:, 7:10]), ("wheel_qvel_mps", state[:, 10:14]),
                       ("road_m", state[:, 14:18])):
        obs[:, sl[name]] = cols
    obs[:, sl["corner_accel_mps2"]] = 1.0  # not a reset observation
    v = 12.0
    obs[:, sl["speed_mps"]] = v
    # the rear wheels' road ahead: the model's prediction a^n r_rear (flat to rounding)
    x = env.unwrapped.preview_distances_m
    n = (x + rp_wheelbase(env)) / (v * env.settings.control_period_s)
    a = float(np.exp(-ROAD_LEAK_RAD_PER_S * env.settings.control_period_s))
    obs[:, sl["preview_left_m"]] = state[:, 16:17] * a ** n
    obs[:, sl["preview_right_m"]] = state[:, 17:18] * a ** n
    lobs = np.zeros((2, lqr_env.single_observation_space.shape[0]))
    lsl = lqr_env.unwrapped.obs_slices
    for name in ("body_qpos", "wheel_qpos_m", "body_qvel", "wheel_qvel_mps", "road_m",
                 "corner_accel_mps2"):
        lobs[:, lsl[name]] = obs[:, sl[name]]
    # (linear interpolation of a^n between the points is not a^n exactly: 1e-6 of a force)
    f = lqr.forces(lobs)
    np.testing.assert_allclose(ctrl.forces(obs), f, atol=1e-6 * np.abs(f).max())


def rp_wheelbase(env):
    return float(env.settings.bus_params().wheelbase_m)
