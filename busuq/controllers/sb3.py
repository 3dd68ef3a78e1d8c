"""A trained Stable-Baselines3 policy behind the controllers' interface.

busuq trains SB3 models on observations divided by fixed typical magnitudes
(:data:`busuq.training.OBS_SCALE`, the training env's ``obs_scale``). The ``model.zip`` a run
saves takes **SI observations**: the scaling is folded into the first layer of each of its
networks (:func:`fold_obs_scale`; its config says ``"obs_scale_folded": true``), so
``PPO.load(".../model.zip").predict(obs)`` on the env's observations acts as the trained
policy, with no normaliser to load beside it. Older runs (no such field) took scaled
observations; :class:`SB3Policy` handles both.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.utils.textio import read_json

__all__ = ["SB3Policy", "fold_obs_scale"]

_ALGOS = ("sac", "ppo", "td3")


def _first_layers(model: Any) -> list[tuple[Any, int]]:
    """``(linear, obs_dim)``: every first layer that reads the observation (its first
    ``obs_dim`` input columns; a Q network reads the action after them)."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    dim = int(np.prod(model.observation_space.shape))
    pol = model.policy

    def first(seq: Any, fallback: Any) -> Any:
        mods = [m for m in seq.modules() if isinstance(m, torch.nn.Linear)] if seq else []
        return mods[0] if mods else fallback

    layers: list[Any] = []
    if isinstance(pol, ActorCriticPolicy):  # PPO (A2C): MLP extractor, else the heads
        ex = pol.mlp_extractor
        layers += [first(ex.policy_net, pol.action_net), first(ex.value_net, pol.value_net)]
    else:  # SAC, TD3: actor(s) and critic(s), the targets included
        for name in ("actor", "actor_target"):
            actor = getattr(pol, name, None)
            if actor is None:
                continue
            if hasattr(actor, "latent_pi"):  # SAC
                layers.append(first(actor.latent_pi, actor.mu))
            else:  # TD3
                layers.append(first(actor.mu, None))
        for name in ("critic", "critic_target"):
            critic = getattr(pol, name, None)
            if critic is not None:
                layers += [first(q, None) for q in critic.q_networks]
    if any(layer is None for layer in layers) or not layers:
        raise ValueError(f"{type(model).__name__}: cannot find the first layers of its "
                         f"networks to fold the observation scaling into")
    return [(layer, dim) for layer in dict.fromkeys(layers)]


def fold_obs_scale(model: Any, scale: NDArray, *, inverse: bool = False) -> None:
    """Make ``model`` (PPO, SAC, TD3 with MLP policies) take SI observations, in place.

    The network computes ``f(W (x / s) + b)``; with the observation columns of ``W``
    divided by ``s`` it computes the same on ``x`` itself. Every first layer that reads the
    observation is changed (the policy's, the value's, the critics' and the targets'), and
    the model's observation space is multiplied by ``s``. ``inverse`` undoes it (a model
    that takes SI observations back to scaled ones, for further training).

    Args:
        model: the SB3 model.
        scale: ``(obs_dim,)`` the divisors the model was trained with.
        inverse: multiply instead of divide.
    """
    import torch
    from gymnasium import spaces

    s = np.asarray(scale, np.float64).reshape(-1)
    space = model.observation_space
    if s.shape != (int(np.prod(space.shape)),):
        raise ValueError(f"scale has {s.size} entries; the model observes {space.shape}")
    factor = s if inverse else 1.0 / s
    with torch.no_grad():
        for layer, dim in _first_layers(model):
            w = layer.weight
            w[:, :dim] = (w[:, :dim].double() * torch.as_tensor(factor)).to(w.dtype)
    mult = (1.0 / s) if inverse else s
    high = (np.asarray(space.high, np.float64) * mult).astype(np.float32)
    new = spaces.Box(-high, high, dtype=np.float32)
    model.observation_space = new
    model.policy.observation_space = new


class SB3Policy:
    """A Stable-Baselines3 model with the observation scaling it takes.

    Args:
        model: the SB3 model (``predict(obs, deterministic=...)``).
        obs_scale: ``(dim,)`` divisors applied to SI observations before the model (ones
            for a model that takes SI observations).
        config: the training configuration (``env_kwargs`` among others).
    """

    def __init__(self, model: Any, obs_scale: NDArray, config: dict[str, Any]) -> None:
        self.model = model
        self.obs_scale = np.asarray(obs_scale, np.float32)
        self.config = config

    @classmethod
    def load(cls, path: str | Path, *, allow_incomplete: bool = False) -> SB3Policy:
        """Load ``DIR/model.zip`` + ``DIR/config.json`` (or a ``.zip`` next to its config).

        Args:
            path: the run's folder or its ``.zip``.
            allow_incomplete: load a run whose config says ``"complete": false`` (written
                at a checkpoint of a run that did not finish).

        Raises:
            FileNotFoundError: no model or config there.
            ValueError: the config is not a JSON object of format ``busuq.policy`` with a
                known ``algo`` and an ``obs_scale`` of the model's observation size, the
                model is not a readable SB3 file of that algorithm, or the run is
                incomplete.
        """
        p = Path(path)
        zip_path = p / "model.zip" if p.is_dir() else p
        cfg_path = zip_path.with_name("config.json")
        if not zip_path.exists():
            raise FileNotFoundError(f"no SB3 model at {zip_path}")
        if zip_path.suffix != ".zip":
            raise ValueError(f"{zip_path}: not an SB3 model (a .zip saved by "
                             f"stable-baselines3; a learned policy is its folder)")
        if not cfg_path.exists():
            raise FileNotFoundError(f"no training config at {cfg_path}")
        config = read_json(cfg_path)
        if not isinstance(config, dict):
            raise ValueError(f"{cfg_path}: a JSON {type(config).__name__}; expected a JSON "
                             f"object with format 'busuq.policy'")
        if config.get("format", "busuq.policy") != "busuq.policy":
            raise ValueError(f"{cfg_path}: format={config.get('format')!r} is not "
                             f"'busuq.policy' (an SB3 run's config)")
        algo = str(config.get("algo", "sac")).lower()
        if algo not in _ALGOS:
            raise ValueError(f"{cfg_path}: algo={algo!r} is not one of {list(_ALGOS)}")
        if config.get("complete") is False and not allow_incomplete:
            raise ValueError(f"{p} is an incomplete training run (timesteps_done="
                             f"{config.get('timesteps_done')} of "
                             f"{config.get('timesteps_requested')}); finish it with busuq "
                             f"train ... --resume, or evaluate it with --allow-incomplete")
        import stable_baselines3 as sb3

        classes = {"sac": sb3.SAC, "ppo": sb3.PPO, "td3": sb3.TD3}
        try:
            model = classes[algo].load(zip_path, device="cpu")
        except Exception as exc:  # a truncated zip, another algorithm's file, ...
            raise ValueError(f"{zip_path}: not a readable {algo} model "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})"
                             ) from None
        dim = int(np.prod(model.observation_space.shape))
        scale = config.get("obs_scale")
        if (not isinstance(scale, list) or len(scale) != dim
                or not all(isinstance(v, (int, float)) and v > 0 for v in scale)):
            raise ValueError(f"{cfg_path}: field 'obs_scale' must be a list of {dim} positive "
                             f"numbers (the model observes {dim} entries)")
        if config.get("obs_scale_folded"):
            scale = np.ones(dim, np.float32)  # the model takes SI observations
        return cls(model, np.asarray(scale, np.float32), config)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.config.get("env_kwargs", {}))

    @property
    def observation_space(self) -> Any:
        """The ``Box`` of the SI observations it takes."""
        from gymnasium import spaces

        high = np.asarray(self.model.observation_space.high, np.float32) * self.obs_scale
        return spaces.Box(-high, high, dtype=np.float32)

    @property
    def action_space(self) -> Any:
        """The ``Box`` of its actions (the env's normalised ``[-1, 1]^4``)."""
        return self.model.action_space

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        from busuq.learned import one_torch_thread

        o = np.asarray(observation, np.float32) / self.obs_scale
        with one_torch_thread():
            a, s = self.model.predict(o, state=state, episode_start=episode_start,
                                      deterministic=deterministic)
        return np.clip(a, -1.0, 1.0).astype(np.float32), s
