"""The LQ controllers: LQR, preview LQR, clipped (semi-active) versions, LQG; options,
design masses, the semi-active realisation on every step of whole episodes."""

from __future__ import annotations

import numpy as np
import pytest

from busuq.controllers import (
    CONTROLLERS,
    ESTIMATED_MASS_NOISE_STD_KG,
    LQG,
    LQR,
    ClippedLQR,
    ClippedPreviewLQR,
    PreviewLQR,
    SemiActiveMPC,
)
from busuq.controllers.lq import clipped_coefficients
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.vector_env import BusAirSuspensionVectorEnv
from busuq.evaluation import evaluate_policy, improvement

FULL = {"action_mode": "active", "observe_full_state": True}


def _run(env, ctrl, seeds, steps=None, record=None):
    """Step ``env`` (vector) with ``ctrl``; ``record(obs, action, env)`` before each step."""
    obs, _ = env.reset(seed=seeds)
    steps = steps or env.unwrapped.settings.horizon
    out = []
    for _ in range(steps):
        a, _ = ctrl.predict(obs)
        if record is not None:
            record(obs.astype(np.float64), a, env)
        out.append(a)
        obs, *_ = env.step(a)
    return np.array(out)


def test_every_controller_builds_on_the_env_its_requirements_give():
    for name, cls in CONTROLLERS.items():
        env = BusAirSuspensionEnv(**cls.env_requirements())
        obs, _ = env.reset(seed=0)
        ctrl = cls(env)
        for _ in range(3):
            action, _ = ctrl.predict(obs)
            obs, *_ = env.step(action)
        assert action.shape == (4,) and np.all(np.abs(action) <= 1.0), name


def test_preview_lqr_without_preview_is_the_lqr():
    env = BusAirSuspensionVectorEnv(3, **FULL, episode_duration_s=3.0)
    w = {"q_tyre": 0.3, "r_force": 0.003}
    a = _run(env, LQR(env, **w), [5, 6, 7])
    b = _run(env, PreviewLQR(env, preview="none", **w), [5, 6, 7])
    np.testing.assert_array_equal(a, b)
    assert np.abs(a).max() > 0.05  # the forces are not trivial
    assert PreviewLQR.env_requirements(preview="none") == LQR.env_requirements()


def test_lqr_closed_loop_stable_and_better_than_passive():
    kw = {**FULL, "episode_duration_s": 4.0}
    lqr = LQR(BusAirSuspensionEnv(**kw))
    assert np.max(np.abs(lqr.closed_loop_eigenvalues)) < 1.0  # discrete time
    res_l = evaluate_policy(LQR, episodes=6, seed=3, env_kwargs=kw)
    res_p = evaluate_policy("passive", episodes=6, seed=3, env_kwargs=kw)
    gain = improvement(res_l["per_episode"]["wk_accel_rms_mps2"],
                       res_p["per_episode"]["wk_accel_rms_mps2"])
    wheel = -improvement(res_l["per_episode"]["wheel_load_rms_n"],
                         res_p["per_episode"]["wheel_load_rms_n"])
    assert gain > 0.25 and wheel < 0.1
    obs = np.random.default_rng(0).normal(0, 0.05, (50, 38))
    assert np.abs(lqr.predict(obs)[0]).max() <= 1.0


def test_clipped_law():
    # F d' < 0: c = -F / d' clipped to the range; otherwise c_min
    f = np.array([-2000.0, 2000.0, -2000.0, -1e6, 0.0, -5.0])
    rate = np.array([0.2, 0.2, -0.2, 0.2, 0.3, 0.0])
    np.testing.assert_allclose(clipped_coefficients(f, rate, 1000.0, 30000.0),
                               [10000.0, 1000.0, 1000.0, 30000.0, 1000.0, 1000.0])


@pytest.mark.slow
@pytest.mark.parametrize("cls,options", [
    (ClippedLQR, {}),
    (ClippedPreviewLQR, {"preview": "lookahead"}),
    (ClippedPreviewLQR, {"preview": "wheelbase"}),
    (SemiActiveMPC, {"preview": "lookahead", "horizon": 8}),
])
def test_semi_active_controllers_never_command_an_active_force(cls, options):
    """On every step of whole episodes: the action only selects a damper coefficient in
    the damping range (checked in MuJoCo's controls), the damper force it causes opposes
    the extension rate, and the coefficient is the clipped-optimal one of the desired
    force (c_min where the force would push, -F/d' clipped where it can be dissipated)."""
    kw = cls.env_requirements(**options)
    env = BusAirSuspensionVectorEnv(4, **kw)
    ctrl = cls(env, **options)
    probe = cls(env, **options)  # the same design and state: reads the desired forces
    c0, c1 = env.settings.damping_range_n_s_per_m
    damper = env.unwrapped.core.damper_sl
    obs, _ = env.reset(seed=[11, 12, 13, 14])
    start = np.ones(4, dtype=bool)
    coefs, wanted = [], []
    for _ in range(env.settings.horizon):  # whole episodes (no bump: none terminates)
        a, _ = ctrl.predict(obs, episode_start=start)
        o = obs.astype(np.float64)
        probe.begin_step(o, start)
        u = probe.forces(o)  # the force the law wants, along the extension
        rate = probe.realisation_rate(o, u)  # the rate it is realised at
        start = np.zeros(4, dtype=bool)
        # the clipped law, written out here: the desired damper force beyond the reference
        # damping, realised as -c d' where it opposes d', else the softest damper
        desired = u - probe.reference_damping_n_s_per_m * rate
        with np.errstate(divide="ignore", invalid="ignore"):
            c_law = np.where(desired * rate < 0.0, np.clip(-desired / rate, c0, c1), c0)
        obs, _, term, _, _ = env.step(a)
        assert not term.any()
        coefs.append(np.array(env.unwrapped._ctrl[:, damper]))  # what MuJoCo's dampers got
        wanted.append(c_law)
    c, c_law = np.array(coefs), np.array(wanted)
    assert c.shape == (env.settings.horizon, 4, 4)
    assert np.all((c >= c0) & (c <= c1))  # dissipative: -c d' with c > 0 opposes d'
    # the coefficient is the clipped-optimal one of the desired force (to the action's
    # float32 rounding)
    np.testing.assert_allclose(c, c_law, rtol=1e-5, atol=0.05)
    assert np.mean(c > c0 * 1.01) > 0.2  # the dampers are controlled, not left soft
    assert np.mean((c > c0 * 1.01) & (c < c1 * 0.99)) > 0.05  # and not only bang-bang


def test_clipped_lqr_realises_its_force_where_dissipative():
    env = BusAirSuspensionVectorEnv(2, **ClippedLQR.env_requirements(), episode_duration_s=3.0)
    ctrl = ClippedLQR(env)
    probe = ClippedLQR(env)  # the same design, to read the desired forces
    c0, c1 = env.settings.damping_range_n_s_per_m
    checked = []

    def record(obs, action, env):
        rate = obs[:, ctrl.slices["deflection_rate_mps"]]
        want = probe.forces(obs) - probe.reference_damping_n_s_per_m * rate
        c = c0 + (action.astype(np.float64) + 1.0) / 2.0 * (c1 - c0)
        push = want * rate >= 0.0
        np.testing.assert_allclose(c[push], c0, rtol=1e-6)
        inside = ~push & (-want / np.where(rate == 0, 1, rate) < c1 * 0.999) & (
            -want / np.where(rate == 0, 1, rate) > c0 * 1.001)
        np.testing.assert_allclose((-c * rate)[inside], want[inside], rtol=1e-5, atol=1e-3)
        checked.append(inside.sum())

    _run(env, ctrl, [3, 4], record=record)
    assert sum(checked) > 100


def test_design_mass_true_and_estimate():
    req = LQR.env_requirements(design_mass="true")
    assert req["observe_mass"] and req["mass_noise_std_kg"] == 0.0
    req_e = LQR.env_requirements(design_mass="estimate")
    assert req_e["mass_noise_std_kg"] == ESTIMATED_MASS_NOISE_STD_KG == 190.0
    assert "observe_mass" not in LQR.env_requirements(design_mass="nominal")
    env = BusAirSuspensionVectorEnv(3, **req, episode_duration_s=0.5)
    obs, info = env.reset(seed=[1, 2, 3])
    ctrl = LQR(env, design_mass="true")
    f = ctrl.forces(obs.astype(np.float64))
    # the observed mass (float32 in the observation)
    np.testing.assert_array_equal(ctrl.schedule.row_mass_kg,
                                  info["mass_kg"].astype(np.float32))
    # each row is the LQR designed at that row's mass
    for i, m in enumerate(ctrl.schedule.row_mass_kg):
        ref = LQR(env, mass_kg=float(m))
        np.testing.assert_allclose(f[i], ref.forces(obs[i:i + 1].astype(np.float64))[0],
                                   rtol=1e-12, atol=1e-9)
    assert not np.allclose(ctrl.schedule.row_designs[0].K, LQR(env).gain)
    assert ctrl.schedule.designs_built == 3
    with pytest.raises(ValueError, match="design_mass='true' needs the exact mass"):
        LQR(BusAirSuspensionEnv(**FULL), design_mass="true")
    with pytest.raises(ValueError, match="design_mass='true' needs the exact mass"):
        LQR(BusAirSuspensionEnv(**req_e), design_mass="true")
    with pytest.raises(ValueError, match="observe_mass=True"):
        LQG(BusAirSuspensionEnv(action_mode="active"), design_mass="estimate")
    LQG(BusAirSuspensionEnv(**LQG.env_requirements(design_mass="estimate")),
        design_mass="estimate")


def test_bad_options_rejected():
    with pytest.raises(ValueError, match=r"no option\(s\) \['horizon'\].*options are"):
        LQR.env_requirements(horizon=3)
    with pytest.raises(ValueError, match="design_mass='exact' is not one of"):
        PreviewLQR.env_requirements(design_mass="exact")
    with pytest.raises(ValueError, match="design_realism='real' is not one of"):
        LQG.env_requirements(design_realism="real")
    with pytest.raises(ValueError, match="design_realism='real' is not one of"):
        LQR(BusAirSuspensionEnv(**FULL), design_realism="real")
    with pytest.raises(ValueError, match="preview='ahead' is not one of"):
        PreviewLQR.env_requirements(preview="ahead")
    with pytest.raises(ValueError, match="preview_points=0 is outside"):
        PreviewLQR.env_requirements(preview_points=0)
    with pytest.raises(ValueError, match="preview_distance_m=-1.0 m is outside"):
        PreviewLQR.env_requirements(preview_distance_m=-1)
    with pytest.raises(ValueError, match="r_force=0.0 +is outside"):
        LQR(BusAirSuspensionEnv(**FULL), r_force=0.0)
    with pytest.raises(ValueError, match="observe_full_state=True"):
        LQR(BusAirSuspensionEnv(action_mode="active"))
    with pytest.raises(ValueError, match="needs action_mode='semi_active'"):
        ClippedLQR(BusAirSuspensionEnv(**FULL))
    with pytest.raises(ValueError, match="preview='lookahead' needs an env with preview"):
        PreviewLQR(BusAirSuspensionEnv(**FULL))
    env = BusAirSuspensionEnv(**PreviewLQR.env_requirements(preview_distance_m=4.0))
    with pytest.raises(ValueError, match="preview_distance_m=6.0 differs"):
        PreviewLQR(env, preview_distance_m=6.0)
    PreviewLQR(env)  # the env's own preview by default
    with pytest.raises(ValueError, match="reference_damping_n_s_per_m=50000.0 N s/m"):
        ClippedLQR(BusAirSuspensionEnv(observe_full_state=True),
                   reference_damping_n_s_per_m=50_000.0)
    with pytest.raises(ValueError, match="road_rate_std_mps"):
        LQG(BusAirSuspensionEnv(action_mode="active"), road_rate_std_mps=0.0)


def test_lqg_tracks_the_state_and_resets_with_the_episode():
    """The filter's estimate follows the env's true state (observed here only to check), and
    after an autoreset the controller acts as a fresh one would."""
    kw = {**FULL, "episode_duration_s": 2.0}
    env = BusAirSuspensionVectorEnv(2, **kw)
    ctrl = LQG(env)  # reads only the 20 sensors (the full state is there for the check)
    sl = env.unwrapped.obs_slices
    errs, defl = [], []

    def record(obs, action, env):
        if ctrl.posterior is not None:
            x = np.concatenate([obs[:, sl[k]] for k in ("body_qpos", "wheel_qpos_m")], 1)
            J = ctrl.schedule.fixed.lq.model.jacobian
            errs.append((ctrl.posterior[:, :7] - x) @ J.T)
            defl.append(x @ J.T)

    ctrl.posterior = None
    obs, _ = env.reset(seed=[8, 9])
    for _ in range(env.settings.horizon):
        a, _ = ctrl.predict(obs)
        record(obs.astype(np.float64), a, env)
        obs, *_ = env.step(a)
    e = np.array(errs[50:])
    d = np.array(defl[50:])
    assert np.sqrt(np.mean(e ** 2)) < 0.1 * np.sqrt(np.mean(d ** 2))
    # after the truncation the env resets the buses on the next step (NextStep autoreset,
    # the action ignored); from the reset observation on, the controller acts as a fresh one
    a, _ = ctrl.predict(obs)
    obs, *_ = env.step(a)
    assert np.all(obs[:, :20] == 0.0)
    fresh = LQG(env)
    following = []
    for _ in range(20):
        a, _ = ctrl.predict(obs)
        b, _ = fresh.predict(obs)
        following.append((a, b))
        obs, *_ = env.step(a)
    for a, b in following:
        np.testing.assert_array_equal(a, b)
