"""Saved policies as a user meets them: malformed folders named by file and field, SB3 models
that take SI observations (``PPO.load`` as an SB3 user writes it), the learned policy's
behaviour on a lost reading, its torch threads, and the shipped PPO policy's README."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from busuq.cli import main
from busuq.evaluation import policy_runs, shipped_policies
from busuq.learned import load_learned_policy


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


@pytest.fixture
def learned(tmp_path) -> Path:
    """A copy of a shipped learned policy run (``active``, ``seed_0``)."""
    dest = tmp_path / "pol"
    shutil.copytree(policy_runs(shipped_policies()["active"])[0], dest)
    return dest


def _edit(folder: Path, change) -> None:
    cfg = json.loads((folder / "config.json").read_text())
    cfg = change(cfg)
    (folder / "config.json").write_text(json.dumps(cfg))


def _rehash(folder: Path) -> None:
    """Name the weights file as it is now (a save that went wrong, then was 'fixed')."""
    digest = hashlib.sha256((folder / "policy.pt").read_bytes()).hexdigest()
    _edit(folder, lambda c: {**c, "policy_sha256": digest})


def _drop(key):
    return lambda c: {k: v for k, v in c.items() if k != key}


def _truncate(folder: Path) -> None:
    data = (folder / "policy.pt").read_bytes()
    (folder / "policy.pt").write_bytes(data[: len(data) // 2])
    _rehash(folder)


def _garbage(folder: Path) -> None:
    (folder / "policy.pt").write_bytes(b"not a torch file at all" * 100)
    _rehash(folder)


@pytest.mark.parametrize("breakage, words", [
    (lambda f: (f / "config.json").write_text("[1, 2]"),
     ["config.json", "a JSON list", "expected a JSON object", "busuq.learned"]),
    (lambda f: _edit(f, _drop("env_kwargs")),
     ["config.json", "'env_kwargs' is missing", "expected a JSON object"]),
    (lambda f: _edit(f, lambda c: {**c, "env_kwargs": {**c["env_kwargs"],
                                                        "preview_points": "10"}}),
     ["config.json", "env_kwargs", "preview_points='10'"]),
    (lambda f: _edit(f, lambda c: {**c, "hidden": [128, 128]}),
     ["policy.pt", "do not fit", "hidden=[128, 128]", "size mismatch"]),
    (lambda f: _edit(f, lambda c: {**c, "hidden": [-256, 256]}),
     ["config.json", "hidden[0]=-256", "allowed range"]),
    (lambda f: _edit(f, lambda c: {**c, "features": {**c["features"], "frames": 3}}),
     ["config.json", "'features'", "frames", "allowed fields"]),
    (lambda f: _edit(f, _drop("policy_sha256")), ["config.json", "policy_sha256"]),
    (_truncate, ["policy.pt", "not a readable torch state_dict"]),
    (_garbage, ["policy.pt", "not a readable torch state_dict"]),
])
def test_a_malformed_learned_policy_is_one_line_naming_file_and_field(breakage, words,
                                                                      learned, capsys):
    load_learned_policy(learned)  # loads before the damage
    breakage(learned)
    assert main(["evaluate", "--policy", str(learned), "--episodes", "1"]) == 2
    err = _one_line(capsys)
    assert all(w in err for w in words), err
    with pytest.raises(ValueError):
        load_learned_policy(learned)


@pytest.mark.parametrize("name", ["policy.pt", "config.json"])
def test_a_file_of_a_learned_policy_names_its_folder(name, learned, capsys):
    assert main(["evaluate", "--policy", str(learned / name), "--episodes", "1"]) == 2
    err = _one_line(capsys)
    assert f"a file of the learned policy in {learned}" in err and f"--policy {learned}" in err


@pytest.fixture
def sb3_run(tmp_path) -> Path:
    dest = tmp_path / "ppo"
    shutil.copytree(shipped_policies()["ppo_semi_active"], dest)
    return dest


@pytest.mark.parametrize("breakage, words", [
    (lambda f: (f / "config.json").write_text('"ppo"'), ["config.json", "a JSON str"]),
    (lambda f: _edit(f, _drop("obs_scale")), ["config.json", "'obs_scale'", "20 positive"]),
    (lambda f: _edit(f, lambda c: {**c, "algo": "dqn"}), ["algo='dqn'"]),
    (lambda f: (f / "model.zip").write_bytes((f / "model.zip").read_bytes()[:5000]),
     ["model.zip", "not a readable ppo model"]),
    (lambda f: _edit(f, lambda c: {**c, "complete": False}),
     ["incomplete training run", "--allow-incomplete"]),
])
def test_a_malformed_sb3_run_is_one_line_naming_file_and_field(breakage, words, sb3_run,
                                                               capsys):
    breakage(sb3_run)
    assert main(["evaluate", "--policy", str(sb3_run), "--episodes", "1"]) == 2
    err = _one_line(capsys)
    assert all(w in err for w in words), err


# ------------------------------------------------------------ SB3: SI observations
def _sensor_obs(n: int = 64) -> np.ndarray:
    """Observations of a passive bus on the env's roads (realistic SI magnitudes)."""
    from busuq.envs.bus_env import BusAirSuspensionEnv

    env = BusAirSuspensionEnv(episode_duration_s=1.0)
    obs, _ = env.reset(seed=5)
    rows = []
    for _ in range(n):
        obs, *_ = env.step(np.zeros(4, np.float32))
        rows.append(obs)
    return np.asarray(rows)


@pytest.mark.parametrize("name", ["ppo_semi_active", "ppo_semi_active_ass1"])
def test_ppo_load_of_a_shipped_model_acts_on_si_observations(name):
    """``PPO.load(model.zip).predict(obs)`` on the env's observations is the policy busuq
    evaluates (its scaling is folded into the network; no normaliser to load)."""
    import stable_baselines3 as sb3

    from busuq.controllers import SB3Policy
    from busuq.envs.bus_env import BusAirSuspensionEnv

    path = shipped_policies()[name]
    model = sb3.PPO.load(path / "model.zip", device="cpu")
    assert model.observation_space == BusAirSuspensionEnv().observation_space
    obs = _sensor_obs()
    a, _ = model.predict(obs, deterministic=True)
    b, _ = SB3Policy.load(path).predict(obs)
    np.testing.assert_array_equal(np.clip(a, -1, 1), b)
    # the scaling it was trained with: the unfolded network on obs / scale, to float32
    cfg = json.loads((path / "config.json").read_text())
    scale = np.asarray(cfg["obs_scale"], np.float32)
    from busuq.controllers.sb3 import fold_obs_scale

    fold_obs_scale(model, scale, inverse=True)
    c, _ = model.predict(obs / scale, deterministic=True)
    np.testing.assert_allclose(np.clip(c, -1, 1), b, atol=1e-5)


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_folding_the_scaling_gives_the_same_networks_on_si_observations(algo):
    import stable_baselines3 as sb3

    from busuq.controllers.sb3 import fold_obs_scale
    from busuq.envs.episode_reference import observation_layout
    from busuq.training import make_sb3_vec_env, obs_scale_for

    scale = obs_scale_for(observation_layout(False, False))
    venv = make_sb3_vec_env(2, seed=0, obs_scale=scale, episode_duration_s=0.2)
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]
    kw = {"n_steps": 16, "batch_size": 16} if algo == "ppo" else {"learning_starts": 10}
    model = cls("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"net_arch": [8, 8]},
                **kw)
    obs = _sensor_obs(16)
    x = torch.as_tensor(obs / scale)
    act = torch.as_tensor(np.zeros((16, 4), np.float32))
    pol = model.policy
    before = ([pol.predict_values(x)] if algo == "ppo" else
              [q(x, act)[0] for q in (pol.critic, pol.critic_target)])
    a0, _ = model.predict(obs / scale, deterministic=True)
    fold_obs_scale(model, scale)
    si = torch.as_tensor(obs)
    after = ([pol.predict_values(si)] if algo == "ppo" else
             [q(si, act)[0] for q in (pol.critic, pol.critic_target)])
    a1, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(a1, a0, atol=1e-5)
    for u, v in zip(before, after, strict=True):
        torch.testing.assert_close(v, u, atol=1e-4, rtol=1e-5)
    venv.close()


def test_a_trained_model_zip_takes_si_observations(tmp_path, capsys):
    import stable_baselines3 as sb3

    from busuq.controllers import SB3Policy

    d = tmp_path / "ppo"
    assert main(["train", "--algo", "ppo", "--timesteps", "64", "--n-envs", "2",
                 "--out", str(d), "--env-kwargs", '{"episode_duration_s": 0.2}',
                 "--hyperparams", '{"n_steps": 32, "policy_kwargs": {"net_arch": [8]}}',
                 "--json"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["obs_scale_folded"] is True and cfg["complete"] is True
    obs = _sensor_obs(16)
    a, _ = sb3.PPO.load(d / "model.zip", device="cpu").predict(obs, deterministic=True)
    b, _ = SB3Policy.load(d).predict(obs)
    np.testing.assert_array_equal(np.clip(a, -1, 1), b)


def test_the_ppo_readme_names_the_policy_and_the_benchmark_s_numbers():
    readme = (shipped_policies()["ppo_semi_active"] / "README.md").read_text()
    assert "--policy default" not in readme and "--policy ppo_semi_active" in readme
    assert "PPO.load(" in readme and "obs_scale_folded" in readme
    bench = json.loads((Path(__file__).parents[1] / "docs" / "benchmark" /
                        "benchmark.json").read_text())
    # the ideal bus's table (a two-bus report holds one per bus)
    rows = {c["label"]: c for c in bench.get("buses", {}).get("ideal", bench)["controllers"]}
    for label in ("ppo_semi_active", "skyhook", "sh_add"):
        wk = 100 * rows[label]["wk_change_vs_passive"]["value"]
        load = 100 * rows[label]["wheel_load_change_vs_passive"]["value"]
        assert f"{wk:.1f} %" in readme and f"{load:+.1f} %" in readme, label
    worst = rows["ppo_semi_active"]["worst_decile"]
    assert f"D{worst['decile']} {100 * worst['wk_change_vs_passive']['value']:.1f} %" in readme


# ------------------------------------------------------------- learned: lost readings
def _episode_observations(policy, steps: int = 150) -> np.ndarray:
    from busuq.envs.bus_env import BusAirSuspensionEnv

    env = BusAirSuspensionEnv(**policy.env_kwargs)
    obs, _ = env.reset(seed=11)
    rows = [obs]
    policy.predict(obs, episode_start=np.ones(1, bool))
    for _ in range(steps):
        a, _ = policy.predict(obs)
        obs, *_ = env.step(a)
        rows.append(obs)
    return np.asarray(rows)


def _act(policy, observations: np.ndarray) -> np.ndarray:
    out = []
    for k, obs in enumerate(observations):
        a, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        out.append(a)
    return np.asarray(out)


@pytest.mark.parametrize("lost", ["frame", "entry"])
def test_a_lost_reading_holds_the_last_good_frame_and_the_policy_recovers(lost):
    """A NaN reading (a lost CAN frame, or one lost signal) is replaced by the last good
    value: the actions are those of the same episode with that reading held, finite on
    every step, where they used to be NaN for the rest of the episode."""
    policy = load_learned_policy(policy_runs(shipped_policies()["semi_active"])[0])
    obs = _episode_observations(policy)
    k = 60
    broken = obs.copy()
    held = obs.copy()
    if lost == "frame":
        broken[k] = np.nan
        held[k] = obs[k - 1]
    else:
        broken[k, 5] = np.inf
        held[k, 5] = obs[k - 1, 5]
    a = _act(policy, broken)
    assert np.all(np.isfinite(a))
    np.testing.assert_array_equal(a, _act(policy, held))
    clean = _act(policy, obs)
    np.testing.assert_array_equal(a[:k], clean[:k])
    assert np.max(np.abs(a[-20:] - clean[-20:])) < 0.05  # the episode goes on alike
    # lost from the episode's first step: held at the reading of a bus at rest (0)
    first = obs.copy()
    first[1] = np.nan
    assert np.all(np.isfinite(_act(policy, first)))


# ---------------------------------------------------------------------- torch threads
def test_predict_runs_on_one_torch_thread_and_restores_the_caller_s(monkeypatch):
    from busuq.controllers import SB3Policy

    learned = load_learned_policy(policy_runs(shipped_policies()["semi_active"])[0])
    ppo = SB3Policy.load(shipped_policies()["ppo_semi_active"])
    seen: list[int] = []

    def spy(*_a):
        seen.append(torch.get_num_threads())

    learned.net.register_forward_pre_hook(spy)
    ppo.model.policy.mlp_extractor.policy_net.register_forward_pre_hook(spy)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        obs = _sensor_obs(2)
        learned.predict(obs)
        ppo.predict(obs)
        assert seen == [1, 1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_recording_runs_its_controller_on_one_torch_thread(tmp_path):
    from busuq.evaluation import record_policy_episodes

    seen: list[int] = []

    class Probe:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            seen.append(torch.get_num_threads())
            return np.zeros(4, np.float32), None

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        record_policy_episodes(Probe(), tmp_path / "r.rrd", seeds=[1],
                               env_kwargs={"episode_duration_s": 0.05})
        assert set(seen) == {1} and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    assert (tmp_path / "r.rrd").stat().st_size > 0


def test_a_learned_policy_states_its_spaces():
    from gymnasium import spaces

    from busuq.envs.bus_env import BusAirSuspensionEnv

    policy = load_learned_policy(policy_runs(shipped_policies()["active"])[0])
    env = BusAirSuspensionEnv(**policy.env_kwargs)
    assert policy.action_space == env.action_space == spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert policy.observation_space == env.observation_space
