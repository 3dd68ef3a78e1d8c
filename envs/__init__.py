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

import gymnasium as _gym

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
        max_episode_steps=None,
    )


_register()

__all__ = ["ENV_ID"]
