"""busuq.learned and busuq.distillation: the sensor policies and their DAgger training."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from busuq.distillation import (
    Distiller,
    check_randomise,
    distill,
    draw_realism,
    reset_seeds,
)
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.vector_env import BusAirSuspensionVectorEnv
from busuq.learned import (
    PRIVILEGED_ENTRIES,
    FeatureSpec,
    HeaveObserver,
    LearnedPolicy,
    RoadMap,
    RoadMemory,
    load_learned_policy,
    policy_config,
    policy_env_kwargs,
    save_learned_policy,
)

SHORT = {"episode_duration_s": 0.3, "mass_dist": "real"}


def _policy(mode: str = "active", **spec) -> LearnedPolicy:
    cfg = policy_config({"action_mode": mode, **SHORT}, FeatureSpec(**spec), (16, 16),
                        init_seed=3)
    pol = LearnedPolicy(cfg)
    gen = torch.Generator().manual_seed(3)  # the same weights for the same spec
    with torch.no_grad():  # a policy that reacts to its inputs (not near zero everywhere)
        for p in pol.net.parameters():
            p.normal_(0.0, 0.3, generator=gen)
    return pol


def test_policy_env_kwargs_refuse_privileged_settings():
    with pytest.raises(ValueError, match="observe_full_state"):
        policy_env_kwargs({"observe_full_state": True})
    with pytest.raises(ValueError, match="exact mass"):
        policy_env_kwargs({"observe_mass": True, "mass_noise_std_kg": 0.0})
    kw = policy_env_kwargs({"observe_mass": True, "mass_noise_std_kg": 190.0,
                            "mass_dist": "ass1", "comfort_weight": 3.0,
                            "action_mode": "active"})
    assert kw == {"observe_mass": True, "mass_noise_std_kg": 190.0, "action_mode": "active"}


@pytest.mark.parametrize("mode", ["semi_active", "active"])
def test_observation_space_is_the_sensor_env_s(mode):
    pol = _policy(mode, mass_observer=True)
    assert not set(pol.layout) & set(PRIVILEGED_ENTRIES)
    env = BusAirSuspensionEnv(**pol.env_kwargs)
    assert pol.observation_space == env.observation_space
    assert pol.observation_space.shape == (20,)
    # the distiller's env has the teacher's privileged entries; the student gets its own
    d = Distiller(teacher="lqr", teacher_options={}, env_kwargs={"action_mode": "active",
                                                                  **SHORT},
                  features=FeatureSpec(), hidden=(8,), n_envs=2)
    assert "road_m" in d.venv.obs_slices and d.venv.observation_space.shape[1] > 20
    obs, _ = d.venv.reset(seed=5)
    np.testing.assert_array_equal(d.student_obs(obs, None), obs[:, :20])
    single, _ = BusAirSuspensionEnv(**d.student.env_kwargs, **SHORT).reset(seed=5)
    np.testing.assert_array_equal(d.student_obs(obs, None)[0], single)


def test_policy_acts_alike_in_single_and_vector_env():
    pol = _policy("active", sensor_history=3, action_history=2, mass_observer=True)
    kw = {**pol.env_kwargs, **SHORT}
    n = 3
    venv = BusAirSuspensionVectorEnv(n, **kw)
    obs, _ = venv.reset(seed=40)
    start = np.ones(n, dtype=bool)
    acts, seen = [], []
    for _ in range(venv.settings.horizon):
        a, state = pol.predict(obs, episode_start=start)
        assert state is None and a.shape == (n, 4) and a.dtype == np.float32
        assert np.all(np.abs(a) <= 1.0)
        acts.append(a)
        seen.append(obs)
        obs, *_ = venv.step(a)
        start[:] = False
    acts, seen = np.stack(acts, axis=1), np.stack(seen, axis=1)
    assert np.std(acts) > 0.01  # it reacts to the road
    for i in range(n):  # each row's history is its own: one row alone gives its actions
        alone = LearnedPolicy(pol.config, pol.net.state_dict())
        for k in range(acts.shape[1]):
            a, _ = alone.predict(seen[i, k], episode_start=k == 0)
            assert a.shape == (4,)
            np.testing.assert_allclose(a, acts[i, k], atol=1e-5)  # float32 batches
    # and it drives the single env (wrapped by gym.make)
    import gymnasium as gym

    env = gym.make("busuq.envs:BusAirSuspension-v0", **kw)
    o, _ = env.reset(seed=40)
    np.testing.assert_array_equal(o, seen[0, 0])
    a, _ = pol.predict(o, episode_start=True)
    np.testing.assert_allclose(a, acts[0, 0], atol=1e-5)
    env.step(a)


def test_history_resets_at_an_episode_start():
    pol = _policy("semi_active", sensor_history=4, action_history=2)
    env = BusAirSuspensionEnv(**pol.env_kwargs, **SHORT)
    obs, _ = env.reset(seed=2)
    for _ in range(10):
        a, _ = pol.predict(obs)
        obs, *_ = env.step(a)
    moving = obs.copy()
    fresh = _policy("semi_active", sensor_history=4, action_history=2)
    a_reset, _ = pol.predict(moving, episode_start=True)
    a_fresh, _ = fresh.predict(moving, episode_start=True)
    np.testing.assert_array_equal(a_reset, a_fresh)
    a_cont, _ = pol.predict(moving)  # continuing: the history differs from a fresh start
    assert not np.array_equal(a_cont, a_fresh)


def test_save_load_round_trip(tmp_path):
    pol = _policy("active", mass_observer=True)
    save_learned_policy(pol, tmp_path / "p", extra={"note": "x"})
    back = load_learned_policy(tmp_path / "p")
    assert back.config["note"] == "x"
    obs = np.random.default_rng(0).normal(size=(5, 20)).astype(np.float32)
    np.testing.assert_array_equal(pol.predict(obs, episode_start=np.ones(5, bool))[0],
                                  back.predict(obs, episode_start=np.ones(5, bool))[0])
    with pytest.raises(FileNotFoundError, match="config.json"):
        load_learned_policy(tmp_path)
    with pytest.raises(ValueError, match="takes"):
        back.predict(np.zeros((2, 21), np.float32))


def test_building_a_policy_leaves_the_callers_torch_rng_alone():
    torch.manual_seed(123)
    want = torch.rand(3)
    torch.manual_seed(123)
    _policy("active")
    torch.testing.assert_close(torch.rand(3), want, rtol=0, atol=0)


def test_load_refuses_weights_the_config_does_not_name(tmp_path):
    a = save_learned_policy(_policy("active", mass_observer=True), tmp_path / "a")
    b = save_learned_policy(_policy("active"), tmp_path / "b")
    mixed = tmp_path / "mixed"  # one run's config beside another run's weights
    mixed.mkdir()
    (mixed / "config.json").write_bytes((a / "config.json").read_bytes())
    (mixed / "policy.pt").write_bytes((b / "policy.pt").read_bytes())
    with pytest.raises(ValueError, match="policy_sha256"):
        load_learned_policy(mixed)
    cfg = json.loads((a / "config.json").read_text())
    cfg["training"] = {"complete": False, "iterations_done": 2, "iterations": 12}
    (a / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="incomplete training run"):
        load_learned_policy(a)


def test_feature_spec_and_road_memory_refuse_what_they_cannot_compute():
    with pytest.raises(ValueError, match="sensor_history=1"):
        FeatureSpec(sensor_history=1, mass_observer=True)
    mem = RoadMemory(np.arange(1, 11) * 0.6, 8.0, 0.01, min_speed_mps=8.0)
    mem.resize(1)
    pv = np.zeros((1, 2, 10))
    mem.push(pv)
    # at 5 m/s the rear wheels' road is older than the tape holds: refused, not clipped
    with pytest.raises(ValueError, match="speed_mps=5 m/s"):
        mem.heights(pv, np.array([5.0]), np.full((1, 2, 1), -8.0))


def test_heave_observer_recovers_the_heave_equation():
    """Data that obeys z'' = th . phi exactly: RLS (no forgetting) is the ridge solution
    ``(P0^-1 + F^T F)^-1 (P0^-1 th0 + F^T y)`` of its prior, close to th."""
    rng = np.random.default_rng(1)
    x = np.array([2.0, 2.0, -6.0, -6.0])
    y = np.array([1.0, -1.0, 1.0, -1.0])
    obs = HeaveObserver(x, y, "active", (1e3, 3e4), np.full(4, 1e4), 5e3, 15_742.0, lam=1.0,
                        p0=1e3)
    n = 3
    obs.resize(n)
    truth = np.array([[-0.3, -0.4, 1.25], [-0.2, -0.35, 1.0], [-0.4, -0.3, 0.8]])
    d_prev = rng.normal(0, 0.01, (n, 4))
    v_prev = rng.normal(0, 0.1, (n, 4))
    phis, ys = [], []
    for _ in range(200):
        d = rng.normal(0, 0.01, (n, 4))
        v = rng.normal(0, 0.1, (n, 4))
        a = rng.uniform(-1, 1, (n, 4))
        dm, vm = 0.5 * (d + d_prev), 0.5 * (v + v_prev)
        u = a * 5e3 - 1e4 * vm
        phi = np.stack([dm[:, :2].mean(1) / 0.01, dm[:, 2:].mean(1) / 0.01,
                        u.sum(1) / 15_742.0], axis=1)
        heave = np.sum(phi * truth, axis=1)
        accel = np.repeat(heave[:, None], 4, axis=1)  # a pure heave
        th = obs.update(accel, d, v, d_prev, v_prev, a, np.zeros(n, bool))
        d_prev, v_prev = d, v
        phis.append(phi)
        ys.append(heave)
    F, Y = np.stack(phis, axis=1), np.stack(ys, axis=1)  # (n, steps, 3), (n, steps)
    th0 = np.array([0.0, 0.0, 1.0])
    for i in range(n):
        ridge = np.linalg.solve(np.eye(3) / 1e3 + F[i].T @ F[i], th0 / 1e3 + F[i].T @ Y[i])
        np.testing.assert_allclose(th[i], ridge, rtol=1e-8)
    np.testing.assert_allclose(th, truth, rtol=1e-4)
    fresh = np.array([True, False, False])
    before = th.copy()
    th2 = obs.update(accel, d, v, d_prev, v_prev, a, fresh)
    np.testing.assert_array_equal(th2[0], before[0])  # a fresh row is not updated


def test_road_memory_gives_each_wheel_its_road():
    """A preview of a known profile: the memory returns the profile where it has seen it."""
    L, dt, v = 8.0, 0.01, 10.0
    xj = np.arange(1, 11) * 0.6  # look-ahead points, m

    def h(x):
        return np.where(x >= 0, 0.01 * np.sin(0.7 * x) + 0.004 * np.cos(2.1 * x), 0.0)

    bound = (0.01 * 0.7**2 + 0.004 * 2.1**2) * 0.6**2 / 8
    mem = RoadMemory(xj, L, dt, min_speed_mps=8.0)
    mem.resize(1)
    speed = np.array([v])
    q = np.linspace(-L, 6.0, 57)
    for k in range(200):
        s = v * dt * k  # front axle's distance along the road
        pv = np.stack([h(s + xj), 2 * h(s + xj)])[None]  # (1, 2, P)
        mem.push(pv)
        got = mem.heights(pv, speed, np.broadcast_to(q, (1, 2, q.size)))
        want = np.stack([h(s + q), 2 * h(s + q)])[None]
        # seen by the preview (from its first point on), or before the road (0)
        known = ((s + q >= xj[0]) | (s + q < 0)) & (q <= xj[-1])
        # linear interpolation between samples at most 0.6 m apart (the preview's; the
        # tape's are v dt = 0.1 m): error <= max|h''| 0.6^2 / 8, twice on the right track
        err = np.abs(got - want)[0]
        assert np.all(err[:, known] <= np.array([[1.0], [2.0]]) * bound + 1e-12)
        if k == 0:
            np.testing.assert_array_equal(got[..., q < 0], 0.0)  # behind the start
    np.testing.assert_allclose(mem.heights(pv, speed, np.full((1, 2, 1), 9.0))[0, :, 0],
                               pv[0, :, -1])  # beyond the preview: held


@pytest.mark.parametrize("noise", [0.0, 0.003])
def test_road_map_places_a_late_camera_and_remembers_the_near_field(noise):
    """A camera 4.5-15 m ahead, 50 ms late (reading j at step k is the road x_j - v tau
    ahead of the front axle now): the map returns the profile where the camera has shown
    it, the near field it no longer sees included, the noise averaged over the points."""
    L, dt, v, tau = 8.85, 0.01, 12.0, 0.05
    xj = 4.5 + np.arange(1, 11) * 1.05

    def h(x):
        return np.where(x >= 0, 0.01 * np.sin(0.7 * x) + 0.004 * np.cos(2.1 * x), 0.0)

    mem = RoadMap(xj, L, dt, min_speed_mps=3.0, latency_s=tau)
    mem.resize(1)
    speed = np.array([v])
    q = np.linspace(-L, 15.0 - v * tau, 80)
    rng = np.random.default_rng(0)
    errs = []
    for k in range(300):
        s = v * dt * k
        pos = s + xj - v * tau
        pv = np.stack([h(pos), 2 * h(pos)])[None] + noise * rng.normal(size=(1, 2, xj.size))
        mem.push(pv, speed)
        got = mem.heights(pv, speed, np.broadcast_to(q, (1, 2, q.size)))[0]
        want = np.stack([h(s + q), 2 * h(s + q)])
        if k == 0:  # before the road and the near field the camera has not seen: 0
            np.testing.assert_array_equal(got[:, q < xj[0] - v * tau], 0.0)
        if k >= 150:  # the road from L behind the front axle to the window's end seen
            errs.append(got - want)
    err = np.array(errs)
    rms = np.sqrt(np.mean(err ** 2, axis=(0, 1)))  # per position
    near = q < xj[0] - v * tau  # seen by all 10 points before it left the window
    if noise == 0:
        # a cell's mean of readings within a cell (v dt = 0.12 m) of it, then linear
        # between cells: twice max|h''| (v dt)^2 / 8, twice that on the right track (2 h),
        # where every point has passed the cell (the near field); within the window, a
        # cell a point is crossing holds part of its reading: within a cell's slope
        bound = 2 * 2 * (0.01 * 0.7 ** 2 + 0.004 * 2.1 ** 2) * (v * dt) ** 2 / 8
        assert np.abs(err[:, :, near]).max() <= bound
        assert np.abs(err).max() <= 2 * (0.01 * 0.7 + 0.004 * 2.1) * v * dt / 4
    else:  # 3 mm per reading; a near cell averages 10 readings (the right track 2 h)
        assert np.sqrt(np.mean(rms[near] ** 2)) < 1.2 * noise / np.sqrt(10)
    far = mem.heights(pv, speed, np.full((1, 2, 1), 20.0))[0, :, 0]  # beyond: held
    np.testing.assert_allclose(far, mem.heights(pv, speed, np.full((1, 2, 1), 15.0 - v * tau)
                                                 )[0, :, 0], atol=3 * noise + 1e-12)
    with pytest.raises(ValueError, match="speed_mps=2"):
        mem.push(pv, np.array([2.0]))
    mem.reset_rows(np.ones(1, bool))
    assert np.all(mem.w == 0.0) and mem.k[0] == -1


@pytest.mark.parametrize("realism", ["ideal", "as_built"])
def test_state_observer_is_the_lqg_filter_on_the_policys_own_actions(realism):
    """Fed the actions an LQG designed at the nominal mass applies, the policy's state
    observer's posterior is that LQG's (the same filter: as built its lag, delay, noise and
    the 12 sensors without the leaky velocities); semi-active it stays finite and bounded."""
    from busuq.controllers import LQG

    kw = {"action_mode": "active", "realism": realism, "episode_duration_s": 1.0}
    venv = BusAirSuspensionVectorEnv(3, **kw)
    lqg = LQG(venv, design_mass="nominal")
    pol = LearnedPolicy(policy_config(kw, FeatureSpec(sensor_history=1, action_history=0,
                                                      state_observer=True)))
    assert pol.n_features == 20 + 22
    obs, _ = venv.reset(seed=[1, 2, 3])
    start = np.ones(3, bool)
    for _ in range(venv.settings.horizon):
        a, _ = lqg.predict(obs, episode_start=start)
        post = pol.features(obs, start)[:, 20:].astype(np.float64)
        pol.remember_actions(a)
        np.testing.assert_allclose(post @ pol.state_observer.kf.T.T, lqg.posterior,
                                   rtol=1e-5, atol=1e-6 * np.abs(lqg.posterior).max())
        obs, *_ = venv.step(a)
        start[:] = False
    kw = {**kw, "action_mode": "semi_active"}
    venv = BusAirSuspensionVectorEnv(2, **kw)
    pol = LearnedPolicy(policy_config(kw, FeatureSpec(state_observer=True)))
    obs, _ = venv.reset(seed=[4, 5])
    rng = np.random.default_rng(0)
    for k in range(venv.settings.horizon):
        f = pol.features(obs, np.full(2, k == 0))
        a = rng.uniform(-1, 1, (2, 4)).astype(np.float32)
        pol.remember_actions(a)
        obs, *_ = venv.step(a)
    assert np.all(np.isfinite(f)) and np.abs(f[:, -22:]).max() < 1.0


def test_distillation_lowers_the_heldout_loss_and_resumes_exactly(tmp_path):
    kw = dict(teacher="lqr", env_kwargs={"action_mode": "active", "episode_duration_s": 2.0},
              features=FeatureSpec(sensor_history=2, action_history=1, mass_observer=True),
              hidden=(32,), n_envs=8, iterations=3, fit_steps=200, batch_size=256, stride=1,
              heldout_episodes=4, seed=7)
    cfg = distill(out=tmp_path / "a", **kw)
    log = cfg["training"]["log"]
    assert cfg["training"]["complete"] and len(log) == 3
    # DAgger's later iterations (the student's own states labelled) lower the imitation
    # loss on held-out episodes the student drives, below the first iteration's
    assert log[-1]["heldout_loss"] < log[0]["heldout_loss"]
    # interrupted after its first iteration, then resumed: the same weights
    part = distill(out=tmp_path / "b", max_wall_s=0.0, **kw)
    assert part["training"]["iterations_done"] == 1 and not part["training"]["complete"]
    full = distill(out=tmp_path / "b", resume=True, **kw)
    assert full["training"]["complete"]
    a = torch.load(tmp_path / "a" / "policy.pt", weights_only=True)
    b = torch.load(tmp_path / "b" / "policy.pt", weights_only=True)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    with pytest.raises(ValueError, match="other arguments"):
        distill(out=tmp_path / "b", resume=True, **{**kw, "fit_steps": 201})
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        distill(out=tmp_path / "c", resume=True, **kw)


def test_distiller_saves_the_student_with_the_env_its_teacher_needs():
    # the LQR needs the active mode; the student's keywords do not name it
    d = Distiller(teacher="lqr", teacher_options={}, env_kwargs=dict(SHORT),
                  features=FeatureSpec(), hidden=(8,), n_envs=2)
    assert d.config["env_kwargs"]["action_mode"] == "active"
    assert d.student.action_mode == "active"
    d.close()
    # a student that observes its own estimate and a teacher given a noisy one: refused
    with pytest.raises(ValueError, match="both errors"):
        Distiller(teacher="lqr", teacher_options={"design_mass": "estimate"},
                  env_kwargs={"action_mode": "active", "observe_mass": True,
                              "mass_noise_std_kg": 190.0, **SHORT},
                  features=FeatureSpec(mass_estimate=True), hidden=(8,), n_envs=2)


def test_randomise_is_checked_and_drawn_in_its_ranges():
    env = {"action_mode": "active", "realism": "as_built", "preview": "lookahead"}
    spec = {"actuator_time_constant_s": [0.01, 0.03], "actuator_delay_steps": [0, 1, 1, 2],
            "preview_latency_s": (0.03, 0.07)}
    checked = check_randomise(spec, env)
    assert list(checked) == sorted(spec) and checked["preview_latency_s"] == [0.03, 0.07]
    draws = [draw_realism(checked, np.random.default_rng([3, i, 1])) for i in range(200)]
    assert draws[5] == draw_realism(checked, np.random.default_rng([3, 5, 1]))
    tau = np.array([d["actuator_time_constant_s"] for d in draws])
    assert tau.min() >= 0.01 and tau.max() <= 0.03 and np.ptp(tau) > 0.015
    delays = [d["actuator_delay_steps"] for d in draws]
    assert set(delays) == {0, 1, 2} and 70 < delays.count(1) < 130  # half of them
    for bad, match in (({"stroke_limit_m": [0.1, 0.2]}, "not a randomised"),
                       ({"actuator_time_constant_s": [0.03, 0.01]}, "allowed range"),
                       ({"actuator_time_constant_s": [0.01]}, r"expected \[lo, hi\]"),
                       ({"actuator_delay_steps": []}, "non-empty list"),
                       ({"accel_noise_std_mps2": [0.0, 9.0]}, "accel_noise_std_mps2=9"),
                       ({}, "non-empty dict")):
        with pytest.raises(ValueError, match=match):
            check_randomise(bad, env)
    with pytest.raises(ValueError, match="needs preview='lookahead'"):  # the env's own check
        check_randomise(spec, {"action_mode": "active", "realism": "as_built"})


def test_distiller_rollout_groups_run_on_their_draws():
    """Each group of a randomised rollout runs on an env with its draw and a teacher
    designed for it that reads that env's actuators (busuq.controllers.privileged)."""
    d = Distiller(teacher="lqr", teacher_options={}, features=FeatureSpec(sensor_history=2),
                  env_kwargs={"action_mode": "active", "realism": "as_built", **SHORT},
                  hidden=(8,), n_envs=4)
    assert type(d.teacher).__name__ == "LQRReadsTrueState"
    assert d.config["env_kwargs"] == {"action_mode": "active", "realism": "as_built"}
    draws = [{"actuator_delay_steps": 0, "actuator_time_constant_s": 0.01},
             {"actuator_delay_steps": 2, "actuator_time_constant_s": 0.03}]
    parts = d._parts(5, draws)
    assert [(p.rows.start, p.rows.stop) for p in parts] == [(0, 3), (3, 5)]
    for p, draw in zip(parts, draws, strict=True):
        assert p.venv.settings.actuator_delay_steps == draw["actuator_delay_steps"]
        assert p.venv.settings.actuator_time_constant_s == draw["actuator_time_constant_s"]
        assert p.teacher.tracker.n_states == 4 + 4 * draw["actuator_delay_steps"]
        assert p.venv.settings.realism == "as_built"
        p.venv.close()
    ro = d.rollout([1, 2, 3, 4, 5], np.array([True, False, True, False, True]), realism=draws)
    assert ro["x"].shape[1] == d.student.n_features and ro["wk_rms"].shape == (5,)
    assert np.isfinite(ro["student_loss"])
    d.close()


def test_randomised_distillation_records_its_draws_and_resumes_exactly(tmp_path):
    kw = dict(teacher="lqr", env_kwargs={"action_mode": "active", "realism": "as_built",
                                         "episode_duration_s": 0.3},
              features=FeatureSpec(sensor_history=2, action_history=2), hidden=(16,),
              n_envs=4, iterations=2, fit_steps=20, batch_size=64, heldout_episodes=2,
              seed=5, randomise={"actuator_delay_steps": [0, 1, 2],
                                 "accel_noise_std_mps2": [0.01, 0.1]}, randomise_groups=2)
    cfg = distill(out=tmp_path / "a", **kw)
    log = cfg["training"]["log"]
    for it, row in enumerate(log):
        g = np.random.default_rng([5, it, 1])
        want = [draw_realism(check_randomise(kw["randomise"], kw["env_kwargs"]), g)
                for _ in range(2)]
        assert json.loads(row["realism_draws"]) == want
    assert cfg["training"]["randomise_groups"] == 2
    part = distill(out=tmp_path / "b", max_wall_s=0.0, **kw)
    assert part["training"]["iterations_done"] == 1
    distill(out=tmp_path / "b", resume=True, **kw)
    a = torch.load(tmp_path / "a" / "policy.pt", weights_only=True)
    b = torch.load(tmp_path / "b" / "policy.pt", weights_only=True)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    # the deployed policy's env is the profile's bus (no draw)
    assert load_learned_policy(tmp_path / "a").env_kwargs == {"action_mode": "active",
                                                              "realism": "as_built"}


@pytest.mark.parametrize("name", ["semi_active_as_built", "semi_active_preview_as_built",
                                  "active_as_built", "active_preview_as_built"])
def test_as_built_recipes_randomise_around_the_profile(name):
    """Each as-built recipe trains on the as-built bus over a band that holds the profile's
    value of every randomised argument, with a teacher that reads the true state."""
    from busuq.distillation import _teacher_class
    from busuq.envs.settings import EnvSettings
    from busuq.recipes import RECIPES, recipe_arguments

    args = recipe_arguments(name)
    assert args["env_kwargs"]["realism"] == "as_built"
    assert RECIPES[name.removesuffix("_as_built")]["teacher"] == args["teacher"]
    band = check_randomise(args["randomise"], args["env_kwargs"])
    profile = EnvSettings.from_kwargs(**args["env_kwargs"])
    for arg, values in band.items():
        v = getattr(profile, arg)
        assert (v in values) if arg == "actuator_delay_steps" else values[0] <= v <= values[1]
    cls, _ = _teacher_class(args["teacher"], args["teacher_options"])
    assert cls.__name__.endswith("ReadsTrueState")
    if "preview" in name:  # the camera, from 3 m/s, its road remembered as a map
        assert profile.preview_range_m == (4.5, 15.0) and profile.speed_range_mps[0] == 3.0
        assert args["features"].road_map and "preview_latency_s" in band


def test_reset_seeds_stay_in_the_training_range():
    from busuq.evaluation import EVAL_SEED_BASE
    from busuq.training import TRAIN_SEED_LIMIT

    s = reset_seeds(19_999, 99, 1000)
    assert max(s) < TRAIN_SEED_LIMIT < EVAL_SEED_BASE
    assert len(set(reset_seeds(1, 0, 64)) & set(reset_seeds(0, 1, 64))) == 0
    with pytest.raises(ValueError, match="seed"):
        reset_seeds(20_000, 0, 1)


@pytest.mark.parametrize("preview", ["lookahead", "wheelbase"])
def test_road_features_are_the_road_each_wheel_meets(preview):
    """The policy's road grid against the road under each wheel (the env's own profile;
    the rear wheels in the front tracks, where the front road is the rear wheels' road)."""
    q, step = 12, 0.03
    kw = {"action_mode": "semi_active", "preview": preview, "preview_points": 60,
          "preview_distance_m": 6.0, "episode_duration_s": 2.0, "road_classes": ("C",),
          "rear_track_offset_m": 0.0}
    pol = LearnedPolicy(policy_config(kw, FeatureSpec(sensor_history=1, action_history=0,
                                                      road_points=q, road_step_s=step)))
    assert not set(pol.layout) & set(PRIVILEGED_ENTRIES)
    assert pol.n_features == 20 + 4 * q + 1
    venv = BusAirSuspensionVectorEnv(2, **kw)
    obs, info = venv.reset(seed=11)
    v = info["speed_mps"]
    wb = venv.settings.bus_params().wheelbase_m
    x_far = venv.unwrapped.preview_distances_m[-1]
    x_near = venv.unwrapped.preview_distances_m[0]
    err, ref = [], []
    for k in range(venv.settings.horizon):
        f = pol.features(obs, np.full(2, k == 0))
        grid = f[:, 20:20 + 4 * q].reshape(2, 4, q)
        np.testing.assert_array_equal(f[:, -1], v.astype(np.float32))
        for i in range(2):
            t = k * venv.dt + np.arange(q) * step
            want = venv.core.road_heights(i, t)  # (q, 4): FL, FR, RL, RR
            # a wheel's road is known where the preview has shown it: from the nearest
            # point on (x relative to the front axle now: front x = v s, rear v s - L)
            xs = v[i] * (t - k * venv.dt)
            for w, x in enumerate((xs, xs, xs - wb, xs - wb)):
                absolute = v[i] * k * venv.dt + x
                known = (absolute >= x_near) & (x <= x_far)
                err.append(grid[i, w, known] - want[known, w])
                ref.append(want[known, w])
                if k == 0 and w >= 2:  # the rear wheels' road before it starts: 0
                    np.testing.assert_array_equal(grid[i, w, absolute < 0], 0.0)
        obs, *_ = venv.step(np.zeros((2, 4), np.float32))
    err, ref = np.concatenate(err), np.concatenate(ref)
    assert ref.size > 1000
    # linear interpolation of 0.1 m preview spacing and v dt tape spacing on a class-C road
    assert np.sqrt(np.mean(err**2)) < 0.04 * np.sqrt(np.mean(ref**2))


def test_teacher_with_a_mass_scheduled_tyre_weight():
    """q_tyre_mass_exponent p: the design at mass m is the LQR with q_tyre (m / m_nom)^p."""
    import dataclasses

    from busuq.controllers import LQR
    from busuq.controllers.linear import LQDesign, discrete_model
    from busuq.distillation import _teacher_class, _teacher_requirements

    opts = {"design_mass": "true", "q_tyre_mass_exponent": 3.0}
    cls, own = _teacher_class("lqr", opts)
    assert issubclass(cls, LQR) and "q_tyre_mass_exponent" not in own
    assert _teacher_requirements("lqr", opts) == LQR.env_requirements(design_mass="true")
    venv = BusAirSuspensionVectorEnv(1, **LQR.env_requirements(design_mass="true"), **SHORT)
    teacher = cls(venv, **own)
    m = 12_600.0
    got = teacher.schedule.design(m).K
    w = dataclasses.replace(teacher.weights, q_tyre=teacher.weights.q_tyre
                            * (m / 15_742.0) ** 3)
    model = discrete_model(teacher.params, m, teacher.dt, None)
    want = LQDesign(model, w, venv.settings.stroke_limit_m, teacher.fmax).K
    np.testing.assert_allclose(got, want, rtol=1e-10)
    plain = LQR(venv, design_mass="true").schedule.design(m).K
    assert not np.allclose(got, plain, rtol=1e-3)  # the schedule changed the design
    with pytest.raises(ValueError, match="model-based"):
        _teacher_class("sh_add", {"q_tyre_mass_exponent": 1.0})


SHIPPED = ("semi_active", "semi_active_preview", "active", "active_preview")
#: the policies for the bus as built (their own training runs, not aliases)
SHIPPED_AS_BUILT = tuple(f"{n}_as_built" for n in SHIPPED)


@pytest.mark.parametrize("name", SHIPPED + SHIPPED_AS_BUILT)
def test_shipped_policies_load_and_act_on_sensors_only(name):
    """Every run of a shipped policy: its observation space is its sensor env's (no
    privileged entry), and it acts in the single and the vector env of its settings."""
    from busuq.evaluation import policy_runs, resolve_policy, shipped_policies

    shipped = shipped_policies()
    runs = policy_runs(shipped[name])
    assert len(runs) >= 1 and all(r.name.startswith("seed_") for r in runs)
    pol, kw = resolve_policy(name)
    assert isinstance(pol, LearnedPolicy)
    assert [r.name for r in runs] == ["seed_0", "seed_1", "seed_2"]  # three training seeds
    for run in runs:
        p = load_learned_policy(run)
        assert not set(p.layout) & set(PRIVILEGED_ENTRIES)
        raw = json.loads((run / "config.json").read_text())  # as saved, not as reduced
        assert set(raw["env_kwargs"]) <= {"action_mode", "preview", "preview_distance_m",
                                          "preview_points", "preview_noise_std_m", "realism"}
        # trained with a privileged teacher (full state, exact mass), deployed without
        teacher_env = raw["training"]["teacher_env_kwargs"]
        assert teacher_env["observe_full_state"] and teacher_env["mass_noise_std_kg"] == 0.0
        as_built = name.endswith("_as_built")
        assert raw["env_kwargs"].get("realism", "ideal") == ("as_built" if as_built
                                                            else "ideal")
        # as built: trained over a band of lags, delays and noise levels (the profile's
        # values inside it), the camera's window and latency placed by the road map
        assert ("randomise" in raw["training"]) == as_built
        if as_built:
            band = raw["training"]["randomise"]
            assert {"actuator_time_constant_s", "actuator_delay_steps",
                    "accel_noise_std_mps2"} <= set(band)
            assert raw["features"]["state_observer"]
            if "preview" in name:
                assert raw["features"]["road_map"] and "preview_latency_s" in band
                assert raw["geometry"]["preview_latency_s"] == 0.05
                assert raw["geometry"]["preview_distances_m"][0] == pytest.approx(5.55)
        n_preview = raw["env_kwargs"].get("preview_points", 0) if "preview" in name else 0
        assert p.observation_space.shape == ((20,) if n_preview == 0
                                             else (20 + 1 + 2 * n_preview,))
        assert p.env_kwargs.get("preview", "none") == ("lookahead" if "preview" in name
                                                        else "none")
        assert p.action_mode == ("active" if name.startswith("active") else "semi_active")
        env = BusAirSuspensionEnv(**kw, episode_duration_s=0.05)
        assert env.unwrapped.settings.realism == ("as_built" if as_built else "ideal")
        assert p.observation_space == env.observation_space
        obs, _ = env.reset(seed=1)
        first = True
        for _ in range(5):
            a, _ = p.predict(obs, episode_start=first)
            assert a.shape == (4,) and np.all(np.abs(a) <= 1.0)
            obs, *_ = env.step(a)
            first = False
    venv = BusAirSuspensionVectorEnv(3, **kw, episode_duration_s=0.05)
    obs, _ = venv.reset(seed=1)
    for _ in range(5):
        a, _ = pol.predict(obs, episode_start=np.zeros(3, bool))
        assert a.shape == (3, 4) and np.all(np.abs(a) <= 1.0)
        obs, *_ = venv.step(a)


def test_default_is_the_learned_semi_active_policy():
    from busuq.evaluation import shipped_policies

    shipped = shipped_policies()
    assert shipped["default"] == shipped["semi_active"]
