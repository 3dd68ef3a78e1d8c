"""Road preview of BusAirSuspension-v0: what it hands over, and that it changes nothing else.

The preview value at position ``x`` at step ``k`` must be the road the front wheel of its
track meets at ``t_k + x / v`` and the rear wheel at ``t_k + (x + L) / v``. It is checked
against two things the preview code does not compute: the road the simulated tyres are
driven with (their actuators' road input, pinned to the road height after every step) at
the step the wheel arrives, and the road object's ``heights(t)`` at the arrival time.
"""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import busuq.envs  # noqa: F401
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.episode_reference import observation_high, observation_layout
from busuq.envs.settings import EnvSettings, preview_distances_m
from busuq.envs.vector_env import BusAirSuspensionVectorEnv

L_M = 8.85  # the wheelbase l_f + l_r of Table 1
DT_S = 0.01


def _run(env: BusAirSuspensionEnv, seed: int, options: dict | None = None):
    """One passive episode: observations (H+1, dim) and the tyres' road input (H+1, 4)."""
    ix = env.bus.index
    obs, _ = env.reset(seed=seed, options=options)
    observations, road_input = [obs], [env.data.act[ix.tyre_act].copy()]
    done = False
    while not done:
        obs, _, term, trunc, _ = env.step(np.zeros(4, np.float32))
        observations.append(obs)
        road_input.append(env.data.act[ix.tyre_act].copy())
        done = term or trunc
    assert trunc and not term
    return np.array(observations), np.array(road_input)


# steps per wheelbase m: the speed v = L / (m dt) makes the rear lag L / v a whole number of
# control steps, and preview positions that are multiples of v dt make the front arrival one
@pytest.mark.parametrize("steps_per_wheelbase", [100, 60, 50])
@pytest.mark.parametrize("mode", ["lookahead", "wheelbase"])
def test_preview_is_the_road_the_tyres_get_when_the_wheels_arrive(mode, steps_per_wheelbase):
    m = steps_per_wheelbase
    v = L_M / (m * DT_S)
    points = 5 if mode == "lookahead" else 10
    env = BusAirSuspensionEnv(preview=mode, preview_points=points,
                              preview_distance_m=4 * points * v * DT_S,  # x_j = 4 j v dt
                              episode_duration_s=3.0, bump_probability=1.0,
                              road_classes=("C",), rear_track_offset_m=0.0)
    obs, road_in = _run(env, seed=m, options={"speed_mps": v})
    lay = env.obs_slices
    x = env.unwrapped.preview_distances_m
    front = np.rint(x / (v * DT_S)).astype(int)  # steps until the front wheel gets there
    np.testing.assert_allclose(front * v * DT_S, x, rtol=1e-12, atol=1e-12)
    horizon = len(obs) - 1
    checked = 0
    for k in range(horizon + 1):
        for track, name in ((0, "preview_left_m"), (1, "preview_right_m")):
            seen = obs[k, lay[name]]
            for j, (value, ahead) in enumerate(zip(seen, front, strict=True)):
                for arrival, corner in ((k + ahead, track), (k + ahead + m, track + 2)):
                    if arrival < 0:  # before the road starts
                        assert value == 0.0
                    elif arrival <= horizon:
                        np.testing.assert_allclose(value, road_in[arrival, corner],
                                                   rtol=2.5e-7, atol=1e-12,
                                                   err_msg=f"{k=} {j=} {corner=}")
                        checked += 1
    assert checked > 2 * horizon * points  # most points arrive within the episode
    np.testing.assert_array_equal(obs[:, lay["speed_mps"]], np.float32(v))
    # the bump (2-6 cm) is in the preview, not only the ISO road (class C: ~1 cm)
    assert np.abs(obs[:, lay["preview_left_m"]]).max() > 0.015
    if mode == "wheelbase":  # x_P = 0: the road under the front wheels now, bit for bit
        np.testing.assert_array_equal(obs[:, lay["preview_left_m"].stop - 1],
                                      road_in[:, 0].astype(np.float32))


@pytest.mark.parametrize("mode", ["lookahead", "wheelbase"])
def test_preview_is_the_road_objects_heights_at_the_arrival_times(mode):
    """At any speed (arrivals between control instants) and beyond the horizon."""
    env = BusAirSuspensionEnv(preview=mode, preview_points=7, preview_distance_m=13.3,
                              episode_duration_s=2.0, bump_probability=1.0,
                              speed_range_mps=(5.0, 25.0), rear_track_offset_m=0.0)
    core = env.unwrapped.core
    x = env.unwrapped.preview_distances_m
    lay = env.obs_slices
    speeds = []
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        v = info["speed_mps"]
        speeds.append(v)
        t = np.arange(core.horizon + 1)[:, None] * env.dt
        q_front = core.road_heights(0, t + x / v)  # (H+1, P, 4)
        q_rear = core.road_heights(0, t + (x + L_M) / v)
        table = core.preview[0]
        for track, cols in ((0, slice(0, 7)), (1, slice(7, 14))):
            np.testing.assert_allclose(table[:, cols], q_front[..., track], rtol=1e-12,
                                       atol=1e-15)
            np.testing.assert_allclose(table[:, cols], q_rear[..., track + 2], rtol=1e-12,
                                       atol=1e-15)
        # the road table the tyres are driven with is the same road at the control instants
        np.testing.assert_array_equal(core.road[0], core.road_heights(0, t[:, 0]))
        # the observation hands over the table's row of the step, as float32
        for k in range(40):
            np.testing.assert_array_equal(obs[lay["preview_left_m"]],
                                          table[k, :7].astype(np.float32))
            np.testing.assert_array_equal(obs[lay["preview_right_m"]],
                                          table[k, 7:].astype(np.float32))
            obs, *_ = env.step(np.zeros(4, np.float32))
    assert len(set(speeds)) == 3
    if mode == "lookahead":  # the last step looks beyond the horizon: not all zero
        assert np.abs(table[-1]).min() > 0.0
    else:  # and the wheelbase preview starts at 0 before the front wheels moved
        assert np.all(table[0] == 0.0)


def test_preview_positions_follow_the_contract_and_the_settings():
    for kw, expected in (
        ({"preview": "lookahead", "preview_distance_m": 6.0, "preview_points": 10},
         np.arange(1, 11) * 6.0 / 10),
        ({"preview": "lookahead", "preview_distance_m": 2.5, "preview_points": 1}, [2.5]),
        ({"preview": "wheelbase", "preview_points": 5}, -L_M + np.arange(1, 6) * L_M / 5),
        ({"preview": "none"}, np.zeros(0)),
    ):
        env = gym.make("busuq.envs:BusAirSuspension-v0", **kw)
        venv = BusAirSuspensionVectorEnv(2, **kw)
        x = env.unwrapped.preview_distances_m
        assert x.dtype == np.float64 and x.shape == (len(expected),)
        np.testing.assert_allclose(x, expected, rtol=1e-15, atol=1e-15)
        np.testing.assert_array_equal(venv.preview_distances_m, x)
        np.testing.assert_array_equal(preview_distances_m(EnvSettings.from_kwargs(**kw)), x)
        assert np.all(np.diff(x) > 0)
        p = len(expected)
        dim = 20 + (1 + 2 * p if p else 0)
        assert env.observation_space.shape == (dim,)
        assert venv.single_observation_space.shape == (dim,)
    wb = preview_distances_m(EnvSettings.from_kwargs(preview="wheelbase", preview_points=7))
    assert wb[-1] == 0.0 and not np.signbit(wb[-1])
    # a bus with another wheelbase
    from busuq.envs.params import BusParams, with_overrides

    params = with_overrides(BusParams(), {"front.cg_distance_m": 3.0})
    s = EnvSettings.from_kwargs(preview="wheelbase", preview_points=4, params=params)
    np.testing.assert_allclose(preview_distances_m(s)[0], -0.75 * params.wheelbase_m)


def test_layout_names_the_entries_after_the_sensors_and_before_the_optional_blocks():
    lay = observation_layout(True, True, preview="wheelbase", preview_points=3)
    names = list(lay)
    assert names[5:8] == ["speed_mps", "preview_left_m", "preview_right_m"]
    assert names[-1] == "mass_estimate_kg" and names[8] == "body_qpos"
    assert (lay["speed_mps"], lay["preview_left_m"], lay["preview_right_m"]) == (
        slice(20, 21), slice(21, 24), slice(24, 27))
    assert lay["body_qpos"].start == 27 and lay["mass_estimate_kg"] == slice(45, 46)
    high = observation_high(True, True, preview="wheelbase", preview_points=3)
    assert high.shape == (46,) and high[20] == 40.0 and np.all(high[21:27] == 1.0)
    # without a preview: today's layout (the defaults)
    assert observation_layout(True, True, preview="none", preview_points=3) == \
        observation_layout(True, True)
    env = BusAirSuspensionEnv(preview="lookahead", preview_points=4, observe_full_state=True,
                              observe_mass=True)
    assert env.obs_slices == observation_layout(True, True, preview="lookahead",
                                                preview_points=4)
    with pytest.raises(ValueError, match="preview"):
        observation_layout(preview="ahead")
    with pytest.raises(ValueError, match="preview_points"):
        observation_high(preview="lookahead", preview_points=0)


@pytest.mark.parametrize("action_mode", ["semi_active", "active"])
def test_a_preview_changes_no_other_number(action_mode):
    """Same seeds: the same episodes, sensor observations, rewards and infos, bit for bit,
    with no preview, a noise-free and a noisy one (also over resets without a seed)."""
    kw = {"action_mode": action_mode, "episode_duration_s": 0.3, "bump_probability": 0.5,
          "observe_full_state": True, "observe_mass": True, "mass_noise_std_kg": 500.0}
    envs = [BusAirSuspensionEnv(**kw),
            BusAirSuspensionEnv(preview="lookahead", **kw),
            BusAirSuspensionEnv(preview="wheelbase", preview_points=3,
                                preview_noise_std_m=0.01, **kw)]
    base = envs[0].obs_slices
    rng = np.random.default_rng(4)
    for episode in range(4):
        first = [e.reset(seed=20 + episode if episode % 2 == 0 else None) for e in envs]
        steps = [[(o, 0.0, False, False, info)] for o, info in first]
        for _ in range(envs[0].core.horizon):
            a = rng.uniform(-1, 1, 4).astype(np.float32)
            for e, out in zip(envs, steps, strict=True):
                out.append(e.step(a))
        for e, out in zip(envs[1:], steps[1:], strict=True):
            for (o0, r0, te0, tr0, i0), (o, r, te, tr, i) in zip(steps[0], out, strict=True):
                for name, sl in base.items():
                    np.testing.assert_array_equal(o[e.obs_slices[name]], o0[sl], err_msg=name)
                assert (r, te, tr) == (r0, te0, tr0)
                assert list(i) == list(i0)
                for key, value in i0.items():
                    np.testing.assert_array_equal(i[key], value, err_msg=key)
            np.testing.assert_array_equal(e.data.qpos, envs[0].data.qpos)


def test_preview_noise_is_white_reproducible_and_from_its_own_stream():
    std = 0.004
    kw = {"preview": "lookahead", "preview_points": 10, "episode_duration_s": 4.0}
    noisy = BusAirSuspensionEnv(preview_noise_std_m=std, **kw)
    clean = BusAirSuspensionEnv(**kw)
    noises = []
    for seed in (1, 2):
        _, info = noisy.reset(seed=seed)
        clean.reset(seed=seed)
        core = noisy.core
        e = core.preview[0] - clean.core.preview[0]
        np.testing.assert_allclose(e, core.preview_noise_m[0], rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(core.preview[0] - core.preview_noise_m[0],
                                   core.preview_table(0), rtol=0, atol=1e-16)
        noises.append(core.preview_noise_m[0].copy())
        z = e.ravel() / std  # 8,008 values: std of the sample std ~0.8 %
        assert abs(z.mean()) < 0.06 and abs(z.std() - 1.0) < 0.05
        # white: no correlation between steps or between neighbouring points
        assert abs(np.corrcoef(e[1:].ravel(), e[:-1].ravel())[0, 1]) < 0.06
        assert abs(np.corrcoef(e[:, 1:].ravel(), e[:, :-1].ravel())[0, 1]) < 0.06
    assert not np.allclose(noises[0], noises[1])  # a new draw per episode
    noisy.reset(seed=1)
    np.testing.assert_array_equal(noisy.core.preview_noise_m[0], noises[0])  # same seed
    again = BusAirSuspensionEnv(preview_noise_std_m=std, **kw)
    again.reset(seed=1)
    np.testing.assert_array_equal(again.core.preview, noisy.core.preview)  # reproducible
    # the observation saturates at the documented range, never beyond
    assert np.all(np.abs(again.core.obs_rows()) <= again.core.obs_hi32)


@pytest.mark.parametrize("kwargs, text", [
    ({"preview": "ahead"}, "preview='ahead' is not one of the allowed values"),
    ({"preview": None}, "preview=None is not one of"),
    ({"preview_distance_m": 0.0}, "preview_distance_m=0.0 m is outside the allowed range "
                                  r"\(0, 50\] m"),
    ({"preview_distance_m": 50.5}, r"preview_distance_m=50.5 m is outside .*\(0, 50\] m"),
    ({"preview_distance_m": float("nan")}, "preview_distance_m=nan m is not finite"),
    ({"preview_distance_m": "far"}, "preview_distance_m='far' m is not a number"),
    ({"preview_points": 0}, r"preview_points=0 is outside the allowed range \[1, 100\]"),
    ({"preview_points": 101}, r"preview_points=101 is outside the allowed range \[1, 100\]"),
    ({"preview_points": 2.0}, r"preview_points=2.0 is not an integer; allowed range "
                              r"\[1, 100\]"),
    ({"preview_points": True}, "preview_points=True is not an integer"),
    ({"preview_noise_std_m": -0.001}, r"preview_noise_std_m=-0.001 m is outside the "
                                      r"allowed range \[0, 0.1\] m"),
    ({"preview_noise_std_m": 0.2}, r"preview_noise_std_m=0.2 m is outside .*\[0, 0.1\] m"),
])
@pytest.mark.parametrize("preview", ["none", "lookahead"])
def test_bad_preview_arguments_name_argument_value_unit_and_range(kwargs, text, preview):
    kw = {"preview": preview, **kwargs}
    for make in (lambda: BusAirSuspensionEnv(**kw),
                 lambda: BusAirSuspensionVectorEnv(2, **kw),
                 lambda: gym.make("busuq.envs:BusAirSuspension-v0", **kw)):
        with pytest.raises(ValueError, match=text):
            make()


def test_preview_settings_round_trip_through_kwargs_and_json():
    s = EnvSettings.from_kwargs(preview="wheelbase", preview_distance_m=12.5,
                                preview_points=17, preview_noise_std_m=0.003)
    kw = json.loads(json.dumps(s.to_kwargs()))
    assert {k: kw[k] for k in ("preview", "preview_distance_m", "preview_points",
                               "preview_noise_std_m")} == {
        "preview": "wheelbase", "preview_distance_m": 12.5, "preview_points": 17,
        "preview_noise_std_m": 0.003}
    again = EnvSettings.from_kwargs(**kw)
    assert again.to_kwargs() == kw
    assert preview_distances_m(again).tolist() == preview_distances_m(s).tolist()
    defaults = EnvSettings()
    assert (defaults.preview, defaults.preview_distance_m, defaults.preview_points,
            defaults.preview_noise_std_m) == ("none", 6.0, 10, 0.0)


@pytest.mark.parametrize("mode", ["lookahead", "wheelbase"])
def test_checkers_pass_with_zero_warnings_with_a_preview(mode):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    kw = {"preview": mode, "preview_points": 6, "preview_noise_std_m": 0.002}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check(BusAirSuspensionEnv(**kw), skip_render_check=True)
        sb3_check(BusAirSuspensionEnv(action_mode="active", **kw), warn=True)
    assert [str(w.message) for w in caught] == []


def test_deepcopy_with_a_preview_reads_its_own_preview_table():
    import copy

    env = BusAirSuspensionEnv(preview="lookahead", preview_points=3)
    env.reset(seed=8)
    for _ in range(10):
        env.step(np.zeros(4, np.float32))
    twin = copy.deepcopy(env)
    pv = env.obs_slices["preview_left_m"]
    o1, *_ = env.step(np.zeros(4, np.float32))
    o2, *_ = twin.step(np.zeros(4, np.float32))
    np.testing.assert_array_equal(o1, o2)
    twin.core.preview[...] = 0.25  # the twin's table only
    o1, *_ = env.step(np.zeros(4, np.float32))
    o2, *_ = twin.step(np.zeros(4, np.float32))
    np.testing.assert_array_equal(o1[pv], env.core.preview[0, 12, :3].astype(np.float32))
    assert np.all(o2[pv] == 0.25) and np.all(o1[pv] != 0.25)
