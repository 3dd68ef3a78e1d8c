"""A trained Stable-Baselines3 policy behind the controllers' interface."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.utils.textio import read_json

__all__ = ["SB3Policy"]


class SB3Policy:
    """A Stable-Baselines3 model with the fixed observation scaling it was trained with.

    Args:
        model: the SB3 model (``predict(obs, deterministic=...)``).
        obs_scale: ``(dim,)`` divisors applied to SI observations before the model.
        config: the training configuration (``env_kwargs`` among others).
    """

    def __init__(self, model: Any, obs_scale: NDArray, config: dict[str, Any]) -> None:
        self.model = model
        self.obs_scale = np.asarray(obs_scale, np.float32)
        self.config = config

    @classmethod
    def load(cls, path: str | Path) -> SB3Policy:
        """Load ``DIR/model.zip`` + ``DIR/config.json`` (or a ``.zip`` next to its config).

        Raises:
            FileNotFoundError: no model or config there.
        """
        p = Path(path)
        zip_path = p / "model.zip" if p.is_dir() else p
        cfg_path = zip_path.with_name("config.json")
        if not zip_path.exists():
            raise FileNotFoundError(f"no SB3 model at {zip_path}")
        if not cfg_path.exists():
            raise FileNotFoundError(f"no training config at {cfg_path}")
        config = read_json(cfg_path)
        algo = config.get("algo", "sac").lower()
        import stable_baselines3 as sb3

        classes = {"sac": sb3.SAC, "ppo": sb3.PPO, "td3": sb3.TD3}
        if algo not in classes:
            raise ValueError(f"{cfg_path}: algo={algo!r} is not one of {sorted(classes)}")
        model = classes[algo].load(zip_path, device="cpu")
        return cls(model, np.asarray(config["obs_scale"], np.float32), config)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.config.get("env_kwargs", {}))

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        o = np.asarray(observation, np.float32) / self.obs_scale
        a, s = self.model.predict(o, state=state, episode_start=episode_start,
                                  deterministic=deterministic)
        return np.clip(a, -1.0, 1.0).astype(np.float32), s
