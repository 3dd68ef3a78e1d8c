"""BusAirSuspension-v0: registration, checkers, seeding, reward terms, physics, errors."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import mujoco
import numpy as np
import pytest
from scipy import signal

import busuq.envs  # noqa: F401
from busuq.envs.bus_env import INFO_KEYS, REWARD_TERMS, BusAirSuspensionEnv
from busuq.envs.iso2631 import wk_analogue_state_space
from busuq.envs.model import SimulationDiverged
from busuq.envs.simulate import simulate


def _fresh_python(code: str, **env: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env={**os.environ, **env})
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_registered_in_fresh_interpreter_and_import_is_light():
    code = (
        "import sys, gymnasium as gym\n"
        "import busuq.envs\n"
        "heavy = [m for m in ('busuq.envs.bus_env', 'torch', 'stable_baselines3') "
        "if m in sys.modules]\n"
        "print('heavy', heavy)\n"
        "spec = gym.spec('BusAirSuspension-v0')\n"
        "print(spec.entry_point, spec.vector_entry_point)\n"
        "env = gym.make('busuq.envs:BusAirSuspension-v0')\n"
        "print(type(env.unwrapped).__name__)\n"
    )
    out = _fresh_python(code)
    assert "heavy []" in out
    assert "busuq.envs.bus_env:BusAirSuspensionEnv" in out
    assert "busuq.envs.vector_env:BusAirSuspensionVectorEnv" in out
    assert "BusAirSuspensionEnv" in out.splitlines()[-1]


@pytest.mark.parametrize("mode", ["semi_active", "active"])
def test_gymnasium_and_sb3_checkers_zero_warnings(mode):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check(BusAirSuspensionEnv(action_mode=mode), skip_render_check=True)
        sb3_check(BusAirSuspensionEnv(action_mode=mode), warn=True)
    assert [str(w.message) for w in caught] == []


def test_reset_seed_reproducible_and_seeds_differ():
    env = BusAirSuspensionEnv()
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=123)
        traj = [obs]
        for k in range(30):
            obs, r, *_ = env.step(np.full(4, np.sin(k), np.float32))
            traj.append(obs)
        runs.append((np.array(traj), info))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert list(runs[0][1]) == list(runs[1][1])
    for key, value in runs[0][1].items():
        np.testing.assert_array_equal(runs[1][1][key], value, err_msg=key)
    _, info2 = env.reset(seed=124)
    assert info2["mass_kg"] != runs[0][1]["mass_kg"]


def test_reward_is_exact_sum_of_terms_and_info_fields():
    env = BusAirSuspensionEnv(action_mode="active")
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(50):
        _, r, term, trunc, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        assert r == sum(info[f"reward_{t}"] for t in REWARD_TERMS)
        assert all(info[f"reward_{t}"] <= 0 for t in REWARD_TERMS)
        assert info["reward_energy"] < 0
        assert list(info) == list(INFO_KEYS)
        assert info["wheel_load_n"].shape == info["deflection_m"].shape == (4,)
        np.testing.assert_array_equal(info["wheel_load_n"], env.core.wheel_load_n[0])
        np.testing.assert_array_equal(info["deflection_m"], env.core.deflection_m[0])
        assert not np.shares_memory(info["wheel_load_n"], env.core.Y)  # a copy per step


def test_native_core_rejects_arrays_it_cannot_address():
    env = BusAirSuspensionEnv()
    env.reset(seed=0)
    core, nu = env.core, env.model.nu
    ctrl = np.zeros((1, nu))
    with pytest.raises(ValueError, match="shape"):
        core.controls(np.zeros((2, 4)), ctrl)  # more rows than the core has
    with pytest.raises(TypeError, match="ctrl"):
        core.controls(np.zeros((1, 4)), np.zeros((1, nu - 1)))
    with pytest.raises(TypeError, match="ctrl"):
        core.controls(np.zeros((1, 4)), np.zeros((1, nu), np.float32))
    with pytest.raises(ValueError, match="rows"):
        core.controls(np.zeros((1, 4)), ctrl, rows=np.array([1]))
    na = env.model.na
    with pytest.raises(TypeError, match="qpos"):
        core.observe(np.zeros((1, 6)), np.zeros((1, 7)), np.zeros((1, na)), np.zeros((1, 4)),
                     None)
    with pytest.raises(TypeError, match="act"):
        core.observe(np.zeros((1, 7)), np.zeros((1, 7)), np.zeros((1, na - 1)),
                     np.zeros((1, 4)), None)
    with pytest.raises(ValueError, match="action"):
        core.controls(np.full((1, 4), 2.0), ctrl)
    np.testing.assert_array_equal(ctrl, 0.0)  # a rejected action writes nothing
    q1 = core.controls(np.zeros((1, 4)), ctrl)
    np.testing.assert_array_equal(q1, core.road[:, 1])
    assert ctrl[0, env.bus.index.damper].min() > 0


def test_deepcopy_mid_episode_is_independent_and_identical():
    import copy

    env = BusAirSuspensionEnv()
    env.reset(seed=2, options={"road_class": "C"})
    rng = np.random.default_rng(1)
    for _ in range(20):
        env.step(rng.uniform(-1, 1, 4).astype(np.float32))
    twin = copy.deepcopy(env)
    k0 = int(env.core.k[0])
    for _ in range(30):
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = twin.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    # stepping one does not move the other (each native core writes its own arrays)
    twin.step(np.zeros(4, np.float32))
    assert int(env.core.k[0]) == k0 + 30 and int(twin.core.k[0]) == k0 + 31
    assert twin.data.time > env.data.time


def test_mass_drawn_per_episode_and_model_reparameterised():
    env = BusAirSuspensionEnv(mass_dist="ass1")
    env.reset(seed=0)
    masses = []
    for _ in range(150):
        _, info = env.reset()
        masses.append(info["mass_kg"])
        body = env.bus.index.body
        assert env.model.body_mass[body] == info["mass_kg"]
        # the model rests in the static equilibrium of that mass
        assert np.abs(env.data.qacc).max() < 1e-6
        assert 8.0 <= info["speed_mps"] <= 20.0 and info["road_class"] in ("A", "B", "C")
    m = np.array(masses)
    # Ass1 = N(15,100, 1,510^2) truncated to the bus's 12,200-20,000 kg: the sample mean lies
    # within 4 standard errors of the truncated normal's
    from scipy import stats

    tn = stats.truncnorm((12_200 - 15_100) / 1510, (20_000 - 15_100) / 1510, 15_100, 1510)
    assert abs(m.mean() - tn.mean()) < 4 * tn.std() / np.sqrt(m.size)
    assert 0.75 * tn.std() < m.std() < 1.25 * tn.std()
    assert m.min() >= 12_200 and m.max() <= 20_000
    fixed = BusAirSuspensionEnv(mass_dist=20_000.0)
    assert fixed.reset(seed=1)[1]["mass_kg"] == 20_000.0
    opt = env.reset(seed=3, options={"mass_kg": 18_000.0, "road_class": "D"})[1]
    assert opt["mass_kg"] == 18_000.0 and opt["road_class"] == "D"


def test_episodes_draw_the_distribution_truncated_to_the_physical_range():
    from scipy import special, stats

    from busuq.envs.params import BusParams, with_overrides

    env = BusAirSuspensionEnv(mass_dist="ass2")  # N(15,100, 3,020^2): 22 % outside
    src = env.core.mass_source
    out = special.ndtr((12_200 - 15_100) / 3020) + special.ndtr(-(20_000 - 15_100) / 3020)
    assert src.mass_range_kg == (12_200.0, 20_000.0)
    assert src.outside_probability == pytest.approx(out, rel=1e-12)
    env.reset(seed=0)
    m = np.array([env.reset()[1]["mass_kg"] for _ in range(300)])
    assert m.min() >= 12_200 and m.max() <= 20_000
    tn = stats.truncnorm((12_200 - 15_100) / 3020, (20_000 - 15_100) / 3020, 15_100, 3020)
    assert stats.kstest(m, tn.cdf).pvalue > 1e-3
    # the model's range instead: buses outside the physical range appear
    wide = BusAirSuspensionEnv(mass_dist="ass2", mass_range_kg=(5_000.0, 40_000.0))
    wide.reset(seed=0)
    mw = np.array([wide.reset()[1]["mass_kg"] for _ in range(300)])
    assert np.mean((mw < 12_200) | (mw > 20_000)) > 0.1
    # another bus: its own laden mass bounds the draws
    p = with_overrides(BusParams(), {"body.laden_mass_kg": 17_000.0})
    own = BusAirSuspensionEnv(mass_dist="real", params=p)
    own.reset(seed=1)
    assert max(own.reset()[1]["mass_kg"] for _ in range(100)) <= 17_000.0
    # a fixed mass is used as given
    assert BusAirSuspensionEnv(mass_dist=25_000.0).reset(seed=0)[1]["mass_kg"] == 25_000.0
    for kw, match in (({"mass_range_kg": (1_000.0, 20_000.0)}, r"mass_range_kg\[0\]=1000"),
                      ({"mass_range_kg": (20_000.0, 15_000.0)}, "lower bound must be below"),
                      ({"mass_range_kg": 15_000.0}, "must be a pair"),
                      ({"mass_dist": "ass1", "mass_range_kg": (30_000.0, 40_000.0)},
                       r"puts no probability in the range \[30000, 40000\] kg")):
        with pytest.raises(ValueError, match=match):
            BusAirSuspensionEnv(**kw)


class _TableRoad:
    """The env's road table as a road for simulate(): linear between control instants."""

    def __init__(self, table, dt):
        self.table, self.dt = table, dt

    def heights(self, t):
        t = np.asarray(t, float)
        grid = np.arange(self.table.shape[0]) * self.dt
        return np.stack([np.interp(t, grid, self.table[:, i]) for i in range(4)], axis=-1)


def test_passive_episode_matches_simulate_and_offline_wk():
    """Independent reference: the batched open-loop simulator over the same road."""
    env = BusAirSuspensionEnv(episode_duration_s=3.0)
    obs, info = env.reset(seed=11, options={"road_class": "C", "speed_mps": 15.0})
    c0, c1 = env.settings.damping_range_n_s_per_m
    a = np.full(4, 2 * (11_085.0 - c0) / (c1 - c0) - 1, np.float32)
    defl, wk = [obs[4:8]], []
    for _ in range(env.core.horizon):
        obs, r, term, trunc, info = env.step(a)
        defl.append(obs[4:8])
        wk.append(info["wk_accel_mps2"])
        assert not term
    assert trunc
    c = env.data.ctrl[env.bus.index.damper].copy()
    np.testing.assert_allclose(c, 11_085.0, rtol=1e-8)  # float32 action
    dt, fs = env.dt, env.frame_skip
    res = simulate([info["mass_kg"]], _TableRoad(env.core.road[0], dt), 3.0,
                   params=env.settings.bus_params(),
                   channels=["deflection_m", "cg_accel_mps2"], damping_n_s_per_m=c)
    ref = res["deflection_m"][0, ::fs]
    assert np.abs(ref).max() > 1e-3  # a real excitation
    np.testing.assert_allclose(np.array(defl), ref, atol=1e-7)
    # comfort: the env's W_k (at the physics step, in MuJoCo's activations) equals scipy's
    # zero-order-hold discretisation of the analogue W_k run offline over the simulator's
    # acceleration of every physics step
    A, B, C, D = wk_analogue_state_space()
    h = env.model.opt.timestep
    acc = res["cg_accel_mps2"][0]
    sys_d = signal.cont2discrete((A, B[:, None], C[None], [[D]]), h, method="zoh")
    _, y, _ = signal.dlsim(sys_d[:4] + (h,), np.append(acc[:-1], 0.0))
    offline = y[fs::fs, 0]
    assert np.sqrt(np.mean(offline**2)) > 0.05
    np.testing.assert_allclose(wk, offline, rtol=0, atol=2e-6)


def test_semi_active_maps_actions_to_damping_and_active_to_force():
    env = BusAirSuspensionEnv()
    env.reset(seed=0)
    env.step(np.array([-1, 1, 0, 0.5], np.float32))
    np.testing.assert_allclose(env.data.ctrl[env.bus.index.damper],
                               [1000, 30000, 15500, 22750], rtol=1e-12)
    act = BusAirSuspensionEnv(action_mode="active", max_active_force_n=4000.0)
    act.reset(seed=0)
    act.step(np.array([-1, 1, 0, 0.5], np.float32))
    np.testing.assert_allclose(act.data.ctrl[act.bus.index.active], [-4000, 4000, 0, 2000])
    np.testing.assert_allclose(act.data.ctrl[act.bus.index.damper], 11_085.0)


def test_truncation_and_step_after_end():
    env = BusAirSuspensionEnv(episode_duration_s=0.05)
    env.reset(seed=0)
    flags = [env.step(np.zeros(4, np.float32))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, np.float32))


def test_termination_on_stroke_and_lift_off_before_divergence():
    env = BusAirSuspensionEnv(stroke_limit_m=0.001, termination_penalty=7.0)
    env.reset(seed=0, options={"road_class": "E"})
    for _ in range(1000):
        _, r, term, trunc, info = env.step(np.full(4, -1.0, np.float32))
        if term:
            break
    assert term and info["reward_termination"] == -7.0
    assert np.abs(env.core.deflection_m).max() >= 0.001
    lift = BusAirSuspensionEnv(stroke_limit_m=0.3)
    lift.reset(seed=0)
    lift.data.qpos[lift.bus.index.wheel_dofs[0]] = 0.08  # tyre unloaded by k_t 0.08 > F_t0
    _, _, term, _, _ = lift.step(np.zeros(4, np.float32))
    assert term
    assert lift.core.wheel_load_n[0, 0] >= lift.core.check_thr[0, 8]


def test_divergence_raises_named_error():
    env = BusAirSuspensionEnv(stroke_limit_m=0.3)
    env.reset(seed=0)
    env.data.qpos[env.bus.index.body_dofs[0]] = -0.6  # crushes the springs
    with pytest.raises(SimulationDiverged, match="crushed"):
        env.step(np.zeros(4, np.float32))
    env.reset(seed=0)
    env.data.qvel[0] = np.nan
    with pytest.raises(SimulationDiverged):
        env.step(np.zeros(4, np.float32))
    # a huge velocity: MuJoCo resets the data to a finite state and counts a warning
    env.reset(seed=0)
    env.data.qvel[3] = 1e11
    with pytest.raises(SimulationDiverged, match="out-of-range"):
        env.step(np.zeros(4, np.float32))
    assert np.isfinite(env.data.qpos).all() and env.data.warning.number.any()


@pytest.mark.parametrize("bad", [np.array([0, 0, 0, 1.01]), np.array([0, np.nan, 0, 0]),
                                 np.zeros(3), np.array([-2.0, 0, 0, 0])])
def test_bad_actions_raise(bad):
    env = BusAirSuspensionEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad.astype(np.float32))


@pytest.mark.parametrize("kwargs, word", [
    ({"action_mode": "fully_active"}, "action_mode"),
    ({"mass_dist": -3.0}, "mass_dist"),
    ({"mass_dist": ""}, "mass_dist"),
    ({"mass_dist": 50_000}, "mass_dist"),
    ({"road_classes": []}, "road_classes"),
    ({"speed_range_mps": (20, 5)}, "speed_range_mps"),
    ({"control_period_s": 0.011}, "control_period_s"),
    ({"stroke_limit_m": -1}, "stroke_limit_m"),
    ({"comfort_weight": float("nan")}, "comfort_weight"),
    ({"no_such_argument": 1}, "no_such_argument"),
])
def test_bad_arguments_name_the_argument(kwargs, word):
    with pytest.raises(ValueError, match=word):
        BusAirSuspensionEnv(**kwargs)


def test_bad_reset_options_and_missing_file():
    env = BusAirSuspensionEnv()
    with pytest.raises(ValueError, match="mass_kg"):
        env.reset(seed=0, options={"mass_kg": -1.0})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(seed=0, options={"mass": 1.0})
    with pytest.raises(FileNotFoundError):
        BusAirSuspensionEnv(mass_dist="/nonexistent/dist.json")


def test_observation_options_and_dt():
    env = BusAirSuspensionEnv(observe_full_state=True, observe_mass=True,
                              mass_noise_std_kg=500.0)
    obs, info = env.reset(seed=2)
    assert obs.shape == (39,) and obs.dtype == np.float32
    assert abs(obs[-1] - info["mass_kg"]) < 5 * 500
    assert env.dt == pytest.approx(0.01) and env.frame_skip == 5
    for _ in range(20):
        obs, *_ = env.step(np.zeros(4, np.float32))
    np.testing.assert_allclose(obs[20:27], env.data.qpos, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(obs[27:34], env.data.qvel, rtol=1e-6, atol=1e-8)


def test_render_rgb_array_headless():
    code = (
        "import numpy as np\n"
        "from busuq.envs.bus_env import BusAirSuspensionEnv\n"
        "env = BusAirSuspensionEnv(render_mode='rgb_array', width=160, height=90)\n"
        "env.reset(seed=0)\n"
        "img = env.render()\n"
        "print(img.shape, img.dtype, int(img.std() > 1))\n"
        "env.close()\n"
    )
    out = _fresh_python(code, MUJOCO_GL="egl")
    assert "(90, 160, 3) uint8 1" in out


def test_unused_stages_off_change_nothing(monkeypatch):
    """The env disables MuJoCo's constraint and passive spring/damper stages: same
    trajectory as the plain model."""
    from busuq.envs.model import BusModel

    env = BusAirSuspensionEnv()
    _, info = env.reset(seed=4)
    ref = BusModel(env.settings.bus_params())
    ref.set_mass(info["mass_kg"])
    bits = mujoco.mjtDisableBit
    off = int(bits.mjDSBL_CONSTRAINT | bits.mjDSBL_SPRING | bits.mjDSBL_DAMPER)
    assert env.model.opt.disableflags & off == off
    assert not ref.model.opt.disableflags & off
    d1, d2 = env.data, ref.make_data()
    for d in (d1, d2):
        d.ctrl[env.bus.index.tyre] = [0.02, -0.01, 0.015, 0.0]
    d1.ctrl[env.bus.index.damper] = d2.ctrl[env.bus.index.damper] = 11_085.0
    mujoco.mj_step(env.model, d1, nstep=50)
    mujoco.mj_step(ref.model, d2, nstep=50)
    assert np.abs(d1.qpos).max() > 1e-4 and np.abs(d1.actuator_force).max() > 100.0
    np.testing.assert_array_equal(d1.qpos, d2.qpos)
    # semi-active mode also disables the (zero-force) active actuators' group
    assert env.model.opt.disableactuator and not ref.model.opt.disableactuator
    np.testing.assert_array_equal(d1.qvel, d2.qvel)
    assert not BusAirSuspensionEnv(action_mode="active").model.opt.disableactuator
    # a model with a passive damper cannot have its damper stage switched off
    import busuq.envs.episode as be

    class Damped(BusModel):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.model.dof_damping[0] = 1.0

    monkeypatch.setattr(be, "BusModel", Damped)
    with pytest.raises(ValueError, match="passive springs or dampers"):
        be.make_bus(env.settings)


def test_episode_masses_keep_the_fleet_files_atom_when_truncated():
    """A fleet distribution with 25 % at the empty bus, truncated to a narrower range than
    its support: the atom stays (renormalised by the cut) and episodes draw it that often."""
    from busuq.envs.settings import MassSource
    from busuq.uq import Mixture, Normal, PointMass

    dist = Mixture([PointMass(12_200.0), Normal(16_000.0, 2_500.0)], [0.25, 0.75])
    src = MassSource(dist, (12_200.0, 19_000.0))
    (v, p), = src.dist.atoms
    inside = 0.25 + 0.75 * float(Normal(16_000.0, 2_500.0).cdf(19_000.0)
                                  - Normal(16_000.0, 2_500.0).cdf(12_200.0))
    assert v == 12_200.0 and p == pytest.approx(0.25 / inside, rel=1e-12)
    assert src.outside_probability == pytest.approx(1.0 - inside, rel=1e-10)
    rng = np.random.default_rng(5)
    draws = np.array([src.draw(rng) for _ in range(4_000)])
    assert draws.min() == 12_200.0 and draws.max() <= 19_000.0
    share = float(np.mean(draws == 12_200.0))
    assert abs(share - p) < 5.0 * np.sqrt(p * (1 - p) / draws.size)
