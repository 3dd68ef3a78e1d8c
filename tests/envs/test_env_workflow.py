"""What a Gymnasium user does with BusAirSuspension-v0: gym.make's spec, the checker on a
headless machine, keyword types, and the files MuJoCo leaves behind."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import busuq.envs
from busuq.envs.bus_env import BusAirSuspensionEnv


def _run(code: str, cwd, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize(("kwargs", "steps"), [({}, 1000), ({"episode_duration_s": 0.5}, 50),
                                               ({"episode_duration_s": 12.0}, 1200)])
def test_spec_states_the_episode_length_and_episodes_run_to_it(kwargs, steps) -> None:
    env = gym.make(busuq.envs.ENV_ID, **kwargs)
    assert env.spec.max_episode_steps == steps
    assert isinstance(env.unwrapped, BusAirSuspensionEnv)
    env.reset(seed=0)
    n, done = 0, False
    action = np.zeros(4, np.float32)
    while not done:
        _, _, term, trunc, _ = env.step(action)
        n += 1
        done = term or trunc
    assert n == steps and trunc and not term  # not cut short by a wrapper of another length


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"preview": "lookahead", "preview_distance_m": "6"}, "preview_distance_m='6' m"),
    ({"preview_distance_m": "6"}, "preview_distance_m='6' m"),
    ({"episode_duration_s": "1.0"}, "episode_duration_s='1.0' s"),
    ({"speed_range_mps": ("8", 20)}, "speed_range_mps[0]='8' m/s"),
    ({"preview_points": "10"}, "preview_points='10'"),
    ({"max_active_force_n": None}, "max_active_force_n=None N"),
])
def test_a_number_given_as_text_is_refused_by_name(kwargs, field) -> None:
    with pytest.raises(ValueError) as info:
        gym.make(busuq.envs.ENV_ID, **kwargs)
    assert field in str(info.value) and "not a" in str(info.value)


def test_check_env_passes_on_a_headless_machine_and_leaves_no_mujoco_log(tmp_path) -> None:
    """Gymnasium's checker makes an env for every declared render mode; without a display
    ``human`` is not declared (MuJoCo's viewer would end the interpreter), asking for it
    is a ValueError, and ``rgb_array`` renders offscreen (EGL, chosen by busuq where the
    user chose no ``MUJOCO_GL``). MuJoCo writes no ``MUJOCO_LOG.TXT`` into the working
    folder, not even for a diverging state's warning."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    res = _run("""
        import warnings
        import gymnasium as gym
        import busuq.envs  # before mujoco: the headless backend is chosen at its import
        import mujoco
        from busuq.envs.bus_env import BusAirSuspensionEnv
        from gymnasium.utils.env_checker import check_env

        env = gym.make(busuq.envs.ENV_ID)
        assert env.metadata["render_modes"] == ["rgb_array"], env.metadata
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped)
        try:
            BusAirSuspensionEnv(render_mode="human")
        except ValueError as exc:
            assert "needs a display" in str(exc), exc
        else:
            raise AssertionError("render_mode='human' accepted without a display")
        m = mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody>"
            "</mujoco>")
        d = mujoco.MjData(m)
        d.qpos[0] = float("nan")
        mujoco.mj_step(m, d)  # a MuJoCo warning (bad qpos)
        print("checked")
    """, tmp_path, env)
    assert res.returncode == 0 and "checked" in res.stdout, res.stderr[-2000:]
    assert "QPOS" in res.stderr  # the warning still reaches the console
    assert list(tmp_path.iterdir()) == []


def test_human_mode_is_declared_where_there_is_a_display(monkeypatch) -> None:
    from busuq.envs.bus_env import render_modes

    monkeypatch.setenv("DISPLAY", ":0")
    assert render_modes() == ["human", "rgb_array"]
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert render_modes() == (["rgb_array"] if sys.platform.startswith("linux")
                              else ["human", "rgb_array"])
