"""Evaluate suspension controllers on BusAirSuspension-v0.

:func:`evaluate_policy` runs ``episodes`` full episodes (in one native vector env, one bus
per episode) on **evaluation roads**: episode ``j`` is reset with seed
``EVAL_SEED_BASE + 1000 seed + j``, a range no training run uses (training seeds are below
``2**31``; every road is drawn from the env's seeded generator, so disjoint seeds give
disjoint roads). Each controller sees exactly the same masses and roads for the same
``seed`` (paired comparison).

Metrics per episode (then averaged):

- ``wk_accel_rms_mps2``: ISO 2631-1 W_k weighted RMS of the CG vertical acceleration;
- ``wheel_load_rms_n``: RMS over time and the four wheels of the dynamic wheel load;
- ``deflection_rms_m``: RMS over time and corners of the suspension deflection;
- ``return``: the sum of rewards.

The metrics come from what ``step`` returns and its ``info`` (``wk_accel_mps2``,
``wheel_load_n``, ``deflection_m``; the env's Info table), nothing inside the env, as
Stable-Baselines3's ``evaluate_policy`` does. A policy given by name is loaded once
(:func:`resolve_policy`). The mass-robustness study is :mod:`busuq.robustness`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.validation import check_count

__all__ = ["EVAL_SEED_BASE", "METRICS", "evaluate_policy", "improvement", "load_policy",
           "record_policy_episodes", "resolve_policy", "summarize"]

#: First evaluation seed; every training reset seed is below ``2**31``
#: (:data:`busuq.training.TRAIN_SEED_LIMIT`).
EVAL_SEED_BASE = 2**31 + 7_000_000
#: Metric names of :func:`evaluate_policy`.
METRICS = ("wk_accel_rms_mps2", "wheel_load_rms_n", "deflection_rms_m", "return")
#: The shipped policy's folder in ``busuq.assets``.
DEFAULT_POLICY = ("policies", "ppo_semi_active")


def resolve_policy(name: str) -> tuple[Any, dict[str, Any]]:
    """A policy by name and the env keywords it needs, loading a saved policy once.

    Args:
        name: a controller of :data:`busuq.controllers.CONTROLLERS` (``passive``,
            ``skyhook``, ``sh_add``, ``lqr``, ...), ``"default"`` (the shipped policy) or the
            path of a trained policy.

    Returns:
        ``(policy, env_kwargs)``: for a controller its class (a factory
        ``env -> controller``) and the env keywords it needs
        (:meth:`~busuq.controllers.Controller.env_requirements`); for a
        trained policy the loaded :class:`~busuq.controllers.SB3Policy` and its training
        env's keywords without the mass distribution and the reward weights (evaluation
        uses the real distribution and the env's default weights, so returns compare
        across policies; what the policy's inputs and outputs depend on is kept).

    Raises:
        FileNotFoundError: ``name`` is neither a controller, ``default``, nor a path.
    """
    from busuq.controllers import CONTROLLERS, SB3Policy

    if name in CONTROLLERS:
        cls = CONTROLLERS[name]
        return cls, cls.env_requirements()
    from busuq.learned import is_learned_policy, load_learned_policy

    if name == "default":
        from busuq.assets import path as asset_path

        p = Path(asset_path(*DEFAULT_POLICY))
    else:
        p = Path(name)
        if not p.exists():
            raise FileNotFoundError(f"policy={name!r} is neither a controller "
                                    f"{sorted(CONTROLLERS)}, 'default', nor an existing path")
    pol = load_learned_policy(p) if is_learned_policy(p) else SB3Policy.load(p)
    kw = pol.env_kwargs
    for key in ("mass_dist", *_REWARD_KEYS):
        kw.pop(key, None)
    return pol, {k: tuple(v) if isinstance(v, list) else v for k, v in kw.items()}


_REWARD_KEYS = ("comfort_weight", "road_holding_weight", "travel_weight", "energy_weight",
                "termination_penalty")


def load_policy(name: str, env: Any) -> Any:
    """A controller by name (:func:`resolve_policy`), a baseline built for ``env``."""
    policy, _ = resolve_policy(name)
    return policy(env) if isinstance(policy, type) else policy


def _eval_seeds(seed: int, episodes: int) -> list[int]:
    return [EVAL_SEED_BASE + 1000 * int(seed) + j for j in range(episodes)]


def evaluate_policy(policy: Any | str, *, episodes: int = 32, seed: int = 0,
                    mass_kg: float | Sequence[float] | None = None,
                    env_kwargs: dict[str, Any] | None = None, batch_size: int = 64,
                    seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Run ``episodes`` evaluation episodes of a controller and return per-episode metrics.

    Args:
        policy: a controller with ``predict(obs, deterministic=True)``, a callable
            ``env -> controller`` (e.g. a controller class), or a name for
            :func:`resolve_policy` (loaded once).
        episodes: number of episodes (>= 1).
        seed: evaluation seed index (episodes get seeds ``EVAL_SEED_BASE + 1000 seed + j``).
        mass_kg: fix the mass (scalar, or one per episode) instead of drawing it.
        env_kwargs: env keyword arguments (e.g. ``mass_dist``, ``action_mode``).
        batch_size: buses per native vector env call.
        seeds: explicit reset seeds (overrides ``seed``).

    Returns:
        ``{"episodes", "per_episode": {metric: (episodes,)}, "mass_kg", "road_class",
        "speed_mps", "terminated", "seeds"}``.
    """
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    check_count("episodes", episodes)
    check_count("batch_size", batch_size)
    if seeds is None:
        seeds = _eval_seeds(check_count("seed", seed, 0), episodes)
    seeds = list(seeds)
    if not seeds:
        raise ValueError("seeds=[] is empty; give at least one reset seed")
    if isinstance(policy, str):
        policy, _ = resolve_policy(policy)
    episodes = len(seeds)
    masses = None
    if mass_kg is not None:
        masses = np.broadcast_to(np.asarray(mass_kg, float), (episodes,))
    kw = dict(env_kwargs or {})
    out = {m: np.zeros(episodes) for m in METRICS}
    info_mass = np.zeros(episodes)
    info_speed = np.zeros(episodes)
    info_class: list[str] = [""] * episodes
    terminated_any = np.zeros(episodes, dtype=bool)
    venv = None
    ctrl = None
    for start in range(0, episodes, batch_size):
        rows = slice(start, min(episodes, start + batch_size))
        n = rows.stop - rows.start
        if venv is None or venv.num_envs != n:
            venv = BusAirSuspensionVectorEnv(n, **kw)
            ctrl = _resolve(policy, venv)
        options = None if masses is None else {"mass_kg": masses[rows]}
        obs, info = venv.reset(seed=list(seeds[rows]), options=options)
        # the episodes' draws (after the last step a terminated bus has been reset already)
        info_mass[rows] = info["mass_kg"]
        info_speed[rows] = info["speed_mps"]
        info_class[rows] = list(info["road_class"])
        alive = np.ones(n, dtype=bool)
        wk2 = np.zeros(n)
        load2 = np.zeros(n)
        defl2 = np.zeros(n)
        ret = np.zeros(n)
        steps = np.zeros(n)
        while alive.any():  # every episode ends (truncation at the env's horizon)
            act, _ = ctrl.predict(obs, deterministic=True)
            obs, rew, term, trunc, info = venv.step(np.asarray(act, np.float32))
            a = alive.astype(float)
            wk2 += a * info["wk_accel_mps2"]**2
            load2 += a * (info["wheel_load_n"]**2).mean(axis=1)
            defl2 += a * (info["deflection_m"]**2).mean(axis=1)
            ret += a * rew
            steps += a
            terminated_any[rows] |= alive & term
            alive &= ~(term | trunc)
        out["wk_accel_rms_mps2"][rows] = np.sqrt(wk2 / steps)
        out["wheel_load_rms_n"][rows] = np.sqrt(load2 / steps)
        out["deflection_rms_m"][rows] = np.sqrt(defl2 / steps)
        out["return"][rows] = ret
    return {"episodes": episodes, "per_episode": out, "mass_kg": info_mass,
            "speed_mps": info_speed, "road_class": info_class, "terminated": terminated_any,
            "seeds": seeds}


def _resolve(policy: Any, venv: Any) -> Any:
    """The controller of ``policy`` for ``venv`` (names: :func:`load_policy`)."""
    if isinstance(policy, str):
        return load_policy(policy, venv)
    if isinstance(policy, type):  # a controller class: build it for this env
        return policy(venv)
    if hasattr(policy, "predict"):
        return policy
    if callable(policy):
        return policy(venv)
    raise ValueError(f"policy={policy!r} has no predict(obs) and is not a name or factory")


def record_policy_episodes(policy: Any | str, path: str | Path, *, seeds: Sequence[int],
                           mass_kg: float | None = None,
                           env_kwargs: dict[str, Any] | None = None,
                           label: str = "") -> Path:
    """Replay evaluation episodes of a controller in a single env and record them to rerun.

    The single env gives the same trajectories as the vector env :func:`evaluate_policy`
    uses (tested step by step), so the recorded episodes are the evaluated ones with the
    same ``seeds``. Written atomically; nothing is left behind on error.

    Args:
        policy: as for :func:`evaluate_policy`.
        path: the ``.rrd`` file.
        seeds: reset seeds of the episodes to record (e.g. the first evaluation seeds).
        mass_kg: fix the mass (as in :func:`evaluate_policy`).
        env_kwargs: env keyword arguments.
        label: text added to the episode labels (e.g. the policy name).
    """
    from busuq.envs.bus_env import BusAirSuspensionEnv
    from busuq.envs.recording import RecordEpisodes

    if len(seeds) < 1:
        raise ValueError("seeds=[] is empty; record at least 1 episode")
    env = RecordEpisodes(BusAirSuspensionEnv(**dict(env_kwargs or {})), path, label=label)
    ok = False
    try:
        ctrl = _resolve(policy, env)
        options = None if mass_kg is None else {"mass_kg": float(mass_kg)}
        for s in seeds:
            obs, _ = env.reset(seed=int(s), options=options)
            done = False
            while not done:
                act, _ = ctrl.predict(obs, deterministic=True)
                obs, _, term, trunc, _ = env.step(np.asarray(act, np.float32))
                done = bool(term or trunc)
        ok = True
    finally:
        if ok:
            env.close()
        else:
            env.discard()
    return Path(path)


def summarize(result: dict[str, Any]) -> dict[str, float]:
    """Mean of each metric over the episodes."""
    return {m: float(np.mean(v)) for m, v in result["per_episode"].items()}


def improvement(policy: NDArray, passive: NDArray) -> float:
    """Relative improvement of a paired metric: ``1 - mean(policy) / mean(passive)``."""
    return float(1.0 - np.mean(policy) / np.mean(passive))
