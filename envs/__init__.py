"""busuq.envs: the bus model, roads, ISO 2631 weighting and the Gymnasium environment.

Importing this package registers ``BusAirSuspension-v0`` with Gymnasium (lazy string entry
points: nothing heavy is imported until the env is made), so both

    >>> import gymnasium as gym
    >>> env = gym.make("busuq.envs:BusAirSuspension-v0")  # doctest: +SKIP
    >>> vec = gym.make_vec("busuq.envs:BusAirSuspension-v0", num_envs=64,
    ...                    vectorization_mode="vector_entry_point")  # doctest: +SKIP

work in a fresh interpreter (Gymnasium 1.x imports the module before the colon).
"""

from __future__ import annotations

import os as _os
import sys as _sys

import gymnasium as _gym


def _headless_gl() -> None:
    """Offscreen rendering on a machine without a display.

    MuJoCo's default OpenGL backend (GLFW) needs a display, and MuJoCo reads its choice
    (``MUJOCO_GL``) when it is imported. On Linux without ``DISPLAY`` or
    ``WAYLAND_DISPLAY``, where the user has chosen no backend, mujoco is not imported yet
    and libEGL is installed, busuq selects EGL (``MUJOCO_GL=egl``), so that
    ``render_mode="rgb_array"`` works headless (``"human"`` is not offered there:
    :func:`busuq.envs.bus_env.render_modes`).
    """
    if (not _sys.platform.startswith("linux") or "MUJOCO_GL" in _os.environ
            or "mujoco" in _sys.modules
            or _os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY")):
        return
    import ctypes.util

    if ctypes.util.find_library("EGL"):
        _os.environ["MUJOCO_GL"] = "egl"


_headless_gl()

ENV_ID = "BusAirSuspension-v0"
"""The registered, versioned environment id."""


def _register() -> None:
    if ENV_ID in _gym.registry:
        return
    _gym.register(
        id=ENV_ID,
        entry_point="busuq.envs.bus_env:BusAirSuspensionEnv",
        vector_entry_point="busuq.envs.vector_env:BusAirSuspensionVectorEnv",
        # The env truncates at its own horizon (episode_duration_s); no TimeLimit wrapper.
        # Its spec states that horizon as max_episode_steps (BusAirSuspensionEnv.spec): a
        # registered number would be wrong for every other episode_duration_s.
        max_episode_steps=None,
    )


_register()

__all__ = ["ENV_ID"]
