"""The controller interface: :class:`Controller` and :class:`SemiActiveController`.

Every controller maps observations of ``BusAirSuspension-v0`` (one ``(dim,)`` or a batch
``(n, dim)``, SI units as documented by the env) to normalised actions in [-1, 1] through
SB3's ``predict(obs, state=None, episode_start=None, deterministic=True)``. Semi-active
coefficients are clipped to the env's damping range and mapped to actions with
``a = 2 (c - c_min) / (c_max - c_min) - 1``. Controllers read the env's observation layout
(``env.unwrapped.obs_slices``) and settings, so they work for the single and vector envs.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Controller", "SemiActiveController", "coefficient_action", "env_settings",
           "realisable_ratio"]


def env_settings(env: Any) -> Any:
    """The unwrapped env (single or vector) with ``settings`` and ``obs_slices``."""
    u = getattr(env, "unwrapped", env)
    if not hasattr(u, "settings") or not hasattr(u, "obs_slices"):
        raise ValueError(f"env={env!r} is not a BusAirSuspension-v0 env (single or vector)")
    return u


class Controller(ABC):
    """Base class: ``predict(obs, state=None, episode_start=None, deterministic=True)``.

    Subclasses implement :meth:`actions`.

    Args:
        env: a ``BusAirSuspension-v0`` env (single or vector; wrappers allowed).
    """

    action_mode = "semi_active"

    @classmethod
    def env_requirements(cls, **options: Any) -> dict[str, Any]:
        """The env keywords this controller needs (e.g. ``{"action_mode": "active"}``).

        ``options`` are the controller's own choices that change what it observes (none
        for the classical laws); an evaluation builds the env with these keywords on top of
        its own, so every controller sees the episodes it can act on.
        """
        if options:
            raise ValueError(f"{cls.__name__} takes no options {sorted(options)}")
        return {} if cls.action_mode == "any" else {"action_mode": cls.action_mode}

    def __init__(self, env: Any) -> None:
        u = env_settings(env)
        s = u.settings
        if s.action_mode != self.action_mode and self.action_mode != "any":
            raise ValueError(f"{type(self).__name__} needs action_mode={self.action_mode!r}, "
                             f"the env has action_mode={s.action_mode!r}")
        self.settings = s
        self.slices = dict(u.obs_slices)
        self.c_min, self.c_max = s.damping_range_n_s_per_m

    @abstractmethod
    def actions(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """Normalised actions ``(n, 4)`` in [-1, 1] for observations ``(n, dim)``."""

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], None]:
        """Actions for one observation ``(dim,)`` or a batch ``(n, dim)``; SB3's signature."""
        o = np.asarray(observation, dtype=np.float64)
        single = o.ndim == 1
        o = o[None] if single else o
        starts = None
        if episode_start is not None:
            starts = np.broadcast_to(np.asarray(episode_start, bool).reshape(-1), (o.shape[0],))
        self.begin_step(o, starts)
        a = self.actions(o).astype(np.float32)
        return (a[0] if single else a), None

    def begin_step(self, obs: NDArray[np.float64], episode_start: NDArray[np.bool_] | None
                   ) -> None:
        """Called by :meth:`predict` before :meth:`actions` (a controller with a state per
        row resets the rows that start an episode here; nothing for the memoryless laws).

        Args:
            obs: ``(n, dim)`` observations.
            episode_start: ``(n,)`` SB3's episode-start flags, or None where not given.
        """
        return None

    def _v(self, obs: NDArray, name: str) -> NDArray:
        return obs[:, self.slices[name]]


class SemiActiveController(Controller):
    """A controller that sets the four damper coefficients.

    Subclasses implement :meth:`coefficients`; the actions are those coefficients clipped to
    the env's damping range and normalised, ``a = 2 (c - c_min) / (c_max - c_min) - 1``.
    """

    @abstractmethod
    def coefficients(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """Damper coefficients ``(n, 4)`` N s/m for observations ``(n, dim)``."""

    def actions(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        return coefficient_action(self.coefficients(obs), self.c_min, self.c_max)


def coefficient_action(c: NDArray, c_min: float, c_max: float) -> NDArray:
    """The env's semi-active action of damper coefficients ``c`` (N s/m), clipped to the
    damping range: ``a = 2 (c - c_min) / (c_max - c_min) - 1`` in [-1, 1] (the inverse of
    the env's ``c = c_min + (a + 1) (c_max - c_min) / 2``)."""
    c = np.clip(c, c_min, c_max)
    return np.clip(2.0 * (c - c_min) / (c_max - c_min) - 1.0, -1.0, 1.0)


def realisable_ratio(num: NDArray, den: NDArray) -> NDArray:
    """num / den where the sign allows it (num / den > 0), else 0; den = 0 gives 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(np.abs(den) > 1e-9, num / np.where(den == 0, 1.0, den), 0.0)
    return np.maximum(r, 0.0)


