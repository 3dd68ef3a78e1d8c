"""The native episode core equals the plain NumPy reference step, step by step.

The env's per-step arithmetic runs in C (``envs/_episode.c``: one linear map ``Y = S M``
per step; the W_k filter, the actuator lags in MuJoCo's activations through a C callback);
:mod:`busuq.envs.episode_reference` computes the same step from the documented formulas
(named quantities, the W_k filter discretised by scipy from the heave velocity of every
physics step, which the tests get by replaying the step one physics step at a time, the
lag in closed form at the control instants, the leaky integrators as recursions). Both are
driven by the same MuJoCo states here, over whole episodes, in both action modes, ideal
and as built, across resets, terminations and truncations.
"""

from __future__ import annotations

import copy
import doctest

import mujoco
import numpy as np
import pytest

import busuq.envs.episode_reference as reference_module
from busuq.envs.bus_env import REWARD_TERMS, BusAirSuspensionEnv
from busuq.envs.episode import make_bus
from busuq.envs.episode_reference import ReferenceEpisode
from busuq.envs.vector_env import BusAirSuspensionVectorEnv

WEIGHTS = {"comfort_weight": 3.0, "road_holding_weight": 5.0, "travel_weight": 0.7,
           "energy_weight": 0.2, "termination_penalty": 7.0}
PREVIEW = {"preview": "lookahead", "preview_points": 8, "preview_distance_m": 9.0,
           "preview_noise_std_m": 0.002}
PREVIEW_WB = {"preview": "wheelbase", "preview_points": 5}
#: the bus as built, every imperfection on (biases too), a slew-limited active force
AS_BUILT = {"realism": "as_built", "accel_bias_std_mps2": 0.05, "deflection_bias_std_m": 0.001,
            "wheel_accel_bias_std_mps2": 0.2}
CAMERA = {"preview": "lookahead", "preview_points": 8, "preview_bias_std_m": 0.002}


def _reference(env, row: int = 0) -> ReferenceEpisode:
    """The reference episode of one row of an env's core, from the episode's draws.

    With a road preview the reference computes it from the episode's road at the front
    wheels' arrival times (``road_heights``), not from the core's preview table.
    """
    core = env.core
    iso, bump = core.roads[row]
    noise, bias, sensors = core.preview_noise_m, core.preview_bias_m, core.sensor_noise_raw

    def road_heights(t):
        q = iso.heights(t)
        return q if bump is None else q + bump.heights(t)

    return ReferenceEpisode(env.settings, mass_kg=float(core.mass_kg[row]),
                            road_m=core.road[row].copy(),
                            mass_estimate_kg=float(core.mass_estimate_kg[row]),
                            speed_mps=float(core.speed_mps[row]), road_heights=road_heights,
                            preview_noise_m=None if noise is None else noise[row].copy(),
                            preview_bias_m=None if bias is None else bias[row].copy(),
                            sensor_noise_raw=None if sensors is None else sensors[row].copy())


def _heave_velocities(model, before, ctrl, frame_skip: int, after) -> np.ndarray:
    """The heave velocity at the end of each physics step of a control step, by replaying it
    one physics step at a time from a copy of the state before it (bit for bit the same
    physics: checked against the state after it)."""
    d = copy.copy(before)
    d.ctrl[:] = ctrl
    v = []
    for _ in range(frame_skip):
        mujoco.mj_step(model, d)
        v.append(d.qvel[0])
    np.testing.assert_array_equal(d.qpos, after.qpos)
    np.testing.assert_array_equal(d.qvel, after.qvel)
    return np.array(v)


def _assert_step_equal(obs, reward, terminated, truncated, info, step) -> None:
    # the float32 observation: equal up to the last float32 bit
    np.testing.assert_allclose(obs, step.observation, rtol=2.5e-7, atol=1e-12)
    assert obs.shape == step.observation.shape
    assert (bool(terminated), bool(truncated)) == (step.terminated, step.truncated)
    for t in REWARD_TERMS:
        assert info[f"reward_{t}"] == pytest.approx(step.terms[t], rel=1e-9, abs=1e-12), t
    assert reward == pytest.approx(step.reward, rel=1e-9, abs=1e-12)
    assert info["wk_accel_mps2"] == pytest.approx(step.wk_accel_mps2, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(info["wheel_load_n"], step.wheel_load_n, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(info["deflection_m"], step.deflection_m, rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize("mode, preview", [
    ("semi_active", {}), ("active", {}), ("semi_active", PREVIEW), ("active", PREVIEW_WB),
    ("semi_active", {**AS_BUILT, **CAMERA}),
    ("active", {**AS_BUILT, **CAMERA, "max_force_rate_n_per_s": 2e5,
                "actuator_delay_steps": 3}),
    ("active", {**AS_BUILT, "actuator_time_constant_s": 0.0, "max_force_rate_n_per_s": 1e5}),
])
def test_single_env_equals_the_reference_over_whole_episodes(mode, preview):
    env = BusAirSuspensionEnv(action_mode=mode, observe_full_state=True, observe_mass=True,
                              mass_noise_std_kg=400.0, bump_probability=0.5,
                              stroke_limit_m=0.03, episode_duration_s=2.0,
                              road_classes=("B", "D"), **WEIGHTS, **preview)
    ix = env.bus.index
    rng = np.random.default_rng(7)
    ends = {"terminated": 0, "truncated": 0, "lift_off": 0}
    for episode in range(6):
        obs, info = env.reset(seed=300 + episode)
        ref = _reference(env)
        np.testing.assert_array_equal(obs, ref.reset())
        assert info["wk_accel_mps2"] == 0.0 and not info["wheel_load_n"].any()
        done, k = False, 0
        while not done:
            a = rng.uniform(-1, 1, 4).astype(np.float32)
            if episode == 5 and k == 40:  # unload the FL tyre beyond its static load
                env.data.qpos[ix.wheel_dofs[0]] = 0.08
            controls = ref.controls(a)
            before = copy.copy(env.data)
            obs, reward, term, trunc, info = env.step(a)
            v = _heave_velocities(env.model, before, env.data.ctrl, env.frame_skip, env.data)
            step = ref.step(a, qpos=env.data.qpos, qvel=env.data.qvel, heave_velocity_mps=v)
            if ix.lag_act.size:  # the lag: the closed form at the control instants
                np.testing.assert_allclose(env.data.act[ix.lag_act], controls["applied_end"],
                                           rtol=1e-9, atol=1e-9)
            if mode == "semi_active":
                np.testing.assert_allclose(env.data.ctrl[ix.damper],
                                           controls["damping_n_s_per_m"], rtol=1e-14)
            else:
                np.testing.assert_allclose(env.data.ctrl[ix.active],
                                           controls["active_force_n"], rtol=1e-14)
            np.testing.assert_allclose(env.data.ctrl[ix.tyre], controls["road_rate_mps"],
                                       rtol=1e-12, atol=1e-12)
            np.testing.assert_array_equal(env.data.act[ix.tyre_act], controls["road_end_m"])
            _assert_step_equal(obs, reward, term, trunc, info, step)
            done, k = term or trunc, k + 1
        if episode == 5:
            assert term and np.any(step.wheel_load_n >= ref.static_tyre_load_n)
            ends["lift_off"] += 1
        else:
            ends["terminated" if term else "truncated"] += 1
    # the episodes cover every way to end one
    assert ends["terminated"] >= 1 and ends["truncated"] >= 1 and ends["lift_off"] == 1
    assert step.terms["termination"] == -7.0


@pytest.mark.parametrize("preview", [{}, PREVIEW, {**AS_BUILT, **CAMERA}])
def test_vector_env_rows_equal_the_reference_across_autoresets(preview):
    n = 3
    venv = BusAirSuspensionVectorEnv(n, action_mode="active", stroke_limit_m=0.04,
                                     episode_duration_s=0.5, road_classes=("C", "E"),
                                     **WEIGHTS, **preview)
    # one bus of the batch replayed alone (its mass set on a model of its own)
    solo = make_bus(venv.settings, visual=False)
    solo_data = mujoco.MjData(solo.model)
    obs, _ = venv.reset(seed=60)
    refs = [_reference(venv, i) for i in range(n)]
    for i in range(n):
        np.testing.assert_array_equal(obs[i], refs[i].reset())
    rng = np.random.default_rng(2)
    pending = np.zeros(n, dtype=bool)
    counts = {"reset": 0, "terminated": 0, "truncated": 0}
    for _ in range(160):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        state = {name: np.array(getattr(venv, f"_{name}")) for name in ("qpos", "qvel", "act")}
        masses = venv.core.mass_kg.copy()
        obs, reward, term, trunc, info = venv.step(a)
        for i in range(n):
            row_info = {key: info[key][i] for key in info if not key.startswith("_")}
            if pending[i]:  # NextStep autoreset: a new episode, reward 0
                refs[i] = _reference(venv, i)
                np.testing.assert_array_equal(obs[i], refs[i].reset())
                assert reward[i] == 0.0 and not (term[i] or trunc[i])
                counts["reset"] += 1
                continue
            solo.set_mass(masses[i])
            for name in ("qpos", "qvel", "act"):
                getattr(solo_data, name)[:] = state[name][i]
            after = copy.copy(solo_data)
            after.qpos[:], after.qvel[:] = venv._qpos[i], venv._qvel[i]
            v = _heave_velocities(solo.model, solo_data, venv._ctrl[i], venv.frame_skip, after)
            step = refs[i].step(a[i], qpos=venv._qpos[i], qvel=venv._qvel[i],
                                heave_velocity_mps=v)
            _assert_step_equal(obs[i], reward[i], term[i], trunc[i], row_info, step)
            counts["terminated"] += int(step.terminated)
            counts["truncated"] += int(step.truncated)
        pending = term | trunc
    assert counts["reset"] >= 3 and counts["terminated"] >= 1 and counts["truncated"] >= 1


def test_reference_refuses_what_the_env_refuses_and_runs_its_doctest():
    env = BusAirSuspensionEnv(episode_duration_s=0.05)
    env.reset(seed=0)
    ref = _reference(env)
    ref.reset()
    with pytest.raises(ValueError, match="action"):
        ref.controls(np.array([0.0, 0.0, 1.5, 0.0]))
    with pytest.raises(ValueError, match="road_m"):
        ReferenceEpisode(env.settings, mass_kg=15_000.0, road_m=np.zeros((3, 4)))
    pv = BusAirSuspensionEnv(episode_duration_s=0.05, preview="wheelbase", preview_points=2)
    road = np.zeros((6, 4))
    with pytest.raises(ValueError, match="needs speed_mps and road_heights"):
        ReferenceEpisode(pv.settings, mass_kg=15_000.0, road_m=road)
    with pytest.raises(ValueError, match="preview_noise_m"):
        ReferenceEpisode(pv.settings, mass_kg=15_000.0, road_m=road, speed_mps=10.0,
                         road_heights=lambda t: np.zeros(np.shape(t) + (4,)),
                         preview_noise_m=np.zeros((6, 2)))
    result = doctest.testmod(reference_module)
    assert result.attempted > 0 and result.failed == 0
