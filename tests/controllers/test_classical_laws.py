"""The classical controllers: realisability logic, mappings, closed-loop effect."""

from __future__ import annotations

import numpy as np
import pytest

from busuq.controllers import (
    Groundhook,
    Hybrid,
    Passive,
    Skyhook,
    SkyhookADD,
    make_controller,
)
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.evaluation import evaluate_policy, improvement


@pytest.fixture(scope="module")
def env():
    return BusAirSuspensionEnv()


def _obs(env, vb, rate):
    o = np.zeros((len(vb), 20))
    o[:, env.obs_slices["corner_velocity_mps"]] = np.asarray(vb)[:, None]
    o[:, env.obs_slices["deflection_rate_mps"]] = np.asarray(rate)[:, None]
    return o


def test_passive_maps_to_nominal_damping(env):
    a, state = Passive(env).predict(np.zeros(20, np.float32))
    assert state is None and a.shape == (4,) and a.dtype == np.float32
    c0, c1 = env.settings.damping_range_n_s_per_m
    np.testing.assert_allclose(c0 + (a + 1) / 2 * (c1 - c0), 11_085.0, rtol=1e-6)
    active = BusAirSuspensionEnv(action_mode="active")
    np.testing.assert_array_equal(Passive(active).predict(np.zeros((3, 20)))[0], 0.0)


def test_passive_is_the_bus_own_dampers_per_axle():
    from busuq.envs.params import BusParams, with_overrides

    params = with_overrides(BusParams(), {"front.damper.damping_n_s_per_m": 9_000.0,
                                          "rear.damper.damping_n_s_per_m": 14_000.0})
    env = BusAirSuspensionEnv(params=params)
    env.reset(seed=0)
    env.step(Passive(env).predict(np.zeros(20, np.float32))[0])
    # the env's damper controls are the bus's coefficients (float32 actions: ~1e-6)
    np.testing.assert_allclose(env.data.ctrl[env.bus.index.damper],
                               [9_000.0, 9_000.0, 14_000.0, 14_000.0], rtol=1e-6)
    np.testing.assert_allclose(Passive(env, damping_n_s_per_m=20_000.0).coefficients(
        np.zeros((2, 20))), 20_000.0)
    soft = with_overrides(BusParams(), {"rear.damper.damping_n_s_per_m": 500.0})
    with pytest.raises(ValueError, match="damping_range_n_s_per_m"):
        Passive(BusAirSuspensionEnv(params=soft))
    # in the active mode the coefficients are not used: zero force, no error
    active = Passive(BusAirSuspensionEnv(params=soft, action_mode="active"))
    np.testing.assert_array_equal(active.predict(np.zeros(20, np.float32))[0], 0.0)


def test_skyhook_realisable_force_only(env):
    sky = Skyhook(env, c_sky_n_s_per_m=20_000.0)
    # v_b d' > 0: c = c_sky v_b / d' (clipped to the range); else c_min
    c = sky.coefficients(_obs(env, [0.1, 0.1, -0.1, 0.1, 0.5], [0.2, -0.2, -0.4, 0.0, 0.1]))
    np.testing.assert_allclose(c[:, 0], [10_000.0, 1_000.0, 5_000.0, 1_000.0, 100_000.0])
    a = sky.actions(_obs(env, [0.5], [0.1]))
    np.testing.assert_allclose(a, 1.0)  # clipped at c_max


def test_groundhook_and_hybrid_limits(env):
    # wheel velocity v_w = v_b - d'; groundhook c = -c_gnd v_w / d' when v_w d' < 0
    gnd = Groundhook(env, c_gnd_n_s_per_m=10_000.0)
    o = _obs(env, [0.0, 0.3], [0.2, 0.2])  # v_w = -0.2 -> c = 10,000; v_w = 0.1 -> c_min
    np.testing.assert_allclose(gnd.coefficients(o)[:, 0], [10_000.0, 1_000.0])
    o = _obs(env, np.linspace(-0.2, 0.2, 7), np.linspace(0.3, -0.1, 7))
    sky = Skyhook(env)
    np.testing.assert_allclose(Hybrid(env, alpha=1.0).coefficients(o), sky.coefficients(o))
    np.testing.assert_allclose(Hybrid(env, alpha=0.0).coefficients(o),
                               Groundhook(env).coefficients(o))
    with pytest.raises(ValueError, match="alpha"):
        Hybrid(env, alpha=1.5)


def test_sh_add_switches_between_skyhook_and_acceleration_laws(env):
    ctrl = SkyhookADD(env, alpha_rad_per_s=10.0, c_sky_n_s_per_m=20_000.0, k_add_kg=5_000.0)
    vb = np.array([0.1, 0.1, 0.01, 0.01, -0.01])
    rate = np.array([0.2, 0.2, 0.1, -0.1, 0.2])
    acc = np.array([0.5, -0.5, 0.4, 0.4, 0.5])
    o = _obs(env, vb, rate)
    o[:, env.obs_slices["corner_accel_mps2"]] = acc[:, None]
    c = ctrl.coefficients(o)[:, 0]
    # |a| <= alpha |v|: skyhook (20,000 * 0.1 / 0.2); else ADD (5,000 a / d' if a d' > 0)
    np.testing.assert_allclose(c, [10_000.0, 10_000.0, 20_000.0, 1_000.0, 12_500.0])
    # the modal weighting: heave passes, roll and pitch are scaled by roll_pitch_weight
    jac = env.bus.corner_jacobian
    for w in (0.0, 0.3, 1.0):
        P = SkyhookADD(env, roll_pitch_weight=w).projection
        np.testing.assert_allclose(P @ jac[:, 0], jac[:, 0], atol=1e-12)
        np.testing.assert_allclose(P @ jac[:, 1], w * jac[:, 1], atol=1e-12)
        np.testing.assert_allclose(P @ jac[:, 2], w * jac[:, 2], atol=1e-12)
    with pytest.raises(ValueError, match="k_add_kg"):
        SkyhookADD(env, k_add_kg=-1.0)
    with pytest.raises(ValueError, match="roll_pitch_weight"):
        SkyhookADD(env, roll_pitch_weight=1.5)
    assert isinstance(make_controller("sh_add", env), SkyhookADD)


def test_mode_and_name_errors(env):
    with pytest.raises(ValueError, match="action_mode"):
        Skyhook(BusAirSuspensionEnv(action_mode="active"))
    with pytest.raises(ValueError, match="'bangbang' is not one of the controllers"):
        make_controller("bangbang", env)
    with pytest.raises(ValueError, match="takes no options"):
        Skyhook.env_requirements(preview="lookahead")
    with pytest.raises(ValueError, match="damping_n_s_per_m"):
        Passive(env, damping_n_s_per_m=50_000.0)


def test_skyhook_and_sh_add_improve_comfort_over_passive_on_paired_roads():
    kw = {"episode_duration_s": 4.0}
    sky = evaluate_policy(lambda e: Skyhook(e, 60_000.0), episodes=6, seed=2, env_kwargs=kw)
    pas = evaluate_policy("passive", episodes=6, seed=2, env_kwargs=kw)
    mix = evaluate_policy("sh_add", episodes=6, seed=2, env_kwargs=kw)
    np.testing.assert_array_equal(sky["mass_kg"], pas["mass_kg"])  # paired episodes
    wk = {k: r["per_episode"]["wk_accel_rms_mps2"] for k, r in
          (("sky", sky), ("pas", pas), ("mix", mix))}
    assert improvement(wk["sky"], wk["pas"]) > 0.05
    # SH-ADD adds the acceleration-driven law above the crossover: better than skyhook
    assert improvement(wk["mix"], wk["sky"]) > 0.0


def test_controller_bases_refuse_incomplete_subclasses():
    from busuq.controllers import Controller, SemiActiveController

    env = BusAirSuspensionEnv()

    class NoCoefficients(SemiActiveController):
        pass

    class NoActions(Controller):
        pass

    with pytest.raises(TypeError, match="coefficients"):
        NoCoefficients(env)
    with pytest.raises(TypeError, match="actions"):
        NoActions(env)


def test_coefficient_action_inverts_the_env_s_damper_mapping_and_clips():
    """One coefficient-to-action scaling for every semi-active controller: the inverse of the
    env's ``c = c_min + (a + 1) (c_max - c_min) / 2`` (written out here), clipped to the
    damping range."""
    from busuq.controllers.base import coefficient_action

    c_min, c_max = 1_000.0, 30_000.0
    a = np.linspace(-1.0, 1.0, 41)
    c = c_min + (a + 1.0) / 2.0 * (c_max - c_min)
    np.testing.assert_allclose(coefficient_action(c, c_min, c_max), a, atol=1e-12)
    out = coefficient_action(np.array([[0.0, 500.0, 40_000.0, 15_500.0]]), c_min, c_max)
    np.testing.assert_allclose(out, [[-1.0, -1.0, 1.0, 0.0]], atol=1e-12)
