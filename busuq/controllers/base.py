"""The policy contract (:class:`Policy`) and the controller interface: :class:`Controller` and
:class:`SemiActiveController`.

Every policy busuq evaluates, records or benchmarks (the controllers here, the learned
policies of :mod:`busuq.learned`, a saved SB3 model as :class:`~busuq.controllers.sb3.SB3Policy`)
meets :class:`Policy`, SB3's ``PolicyPredictor``: ``predict(observation, state=None,
episode_start=None, deterministic=True) -> (actions, state)``, one observation ``(dim,)`` or
a batch ``(n, dim)`` read the same way (:func:`as_batch`), a row's episode starting where
``episode_start`` says so or where its 20 sensors are all exactly 0 (:func:`episode_starts`).

Every controller maps observations of ``BusAirSuspension-v0`` (one ``(dim,)`` or a batch
``(n, dim)``, SI units as documented by the env) to normalised actions in [-1, 1] through
SB3's ``predict(obs, state=None, episode_start=None, deterministic=True)``. Semi-active
coefficients are clipped to the env's damping range and mapped to actions with
``a = 2 (c - c_min) / (c_max - c_min) - 1``. Controllers read the env's observation layout
(``env.unwrapped.obs_slices``) and settings, so they work for the single and vector envs.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["Controller", "Policy", "SemiActiveController", "as_batch", "coefficient_action",
           "env_settings", "episode_starts", "realisable_ratio", "sensor_columns",
           "sensor_entries"]


@functools.cache
def sensor_entries() -> tuple[str, ...]:
    """The sensor entries of every observation (its first 20 values): the env's
    :data:`~busuq.envs.episode_reference.SENSOR_OBSERVATIONS` (read when first needed: the
    CLI's parser imports no env module)."""
    from busuq.envs.episode_reference import SENSOR_OBSERVATIONS

    return tuple(name for name, *_ in SENSOR_OBSERVATIONS)


@runtime_checkable
class Policy(Protocol):
    """What maps the env's observations to actions: SB3's ``PolicyPredictor``.

    ``predict`` takes one observation ``(dim,)`` or a batch ``(n, dim)`` and returns the
    normalised actions ``(4,)`` or ``(n, 4)`` (float32, in [-1, 1]) and the recurrent state
    (None for every busuq policy: a policy with a history keeps it per row inside itself,
    and resets a row where ``episode_start`` is True or its sensors are all 0). Call it
    once per env step.
    """

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        ...  # pragma: no cover - a protocol


def as_batch(observation: Any, episode_start: Any = None, dtype: Any = np.float64
             ) -> tuple[NDArray, NDArray[np.bool_] | None, bool]:
    """One observation or a batch as a batch: ``(obs (n, dim), starts (n,) or None,
    single)``; ``episode_start`` a scalar or ``(n,)`` (a scalar holds for every row).

    Raises:
        ValueError: an observation that is not ``(dim,)`` or ``(n, dim)``, or
            ``episode_start`` of another length than the batch.
    """
    o = np.asarray(observation, dtype=dtype)
    single = o.ndim == 1
    if single:
        o = o[None]
    if o.ndim != 2:
        raise ValueError(f"observation of shape {np.shape(observation)}: expected (dim,) or "
                         "(n, dim)")
    starts = None
    if episode_start is not None:
        e = np.asarray(episode_start, bool).reshape(-1)
        if e.size not in (1, o.shape[0]):
            raise ValueError(f"episode_start of {e.size} flags for {o.shape[0]} "
                             "observation(s): give one flag, or one per observation")
        starts = np.broadcast_to(e, (o.shape[0],))
    return o, starts, single


def sensor_columns(slices: Mapping[str, slice]) -> NDArray[np.int64]:
    """The columns of :func:`sensor_entries` in an observation layout."""
    return np.r_[tuple(np.arange(slices[k].start, slices[k].stop) for k in sensor_entries())]


def episode_starts(obs: NDArray, sensors: NDArray[np.int64],
                   episode_start: NDArray[np.bool_] | None) -> NDArray[np.bool_]:
    """``(n,)`` the rows that start an episode: where ``episode_start`` is True, and where
    the sensors (columns ``sensors``) are all exactly 0 (the observation of a reset of a bus
    without sensor noise: the bus at rest in its equilibrium, which no step of a moving bus
    gives)."""
    starts = np.all(obs[:, sensors] == 0.0, axis=1)
    return starts if episode_start is None else starts | episode_start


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
        """Actions for one observation ``(dim,)`` or a batch ``(n, dim)``; SB3's signature
        (:class:`Policy`)."""
        o, starts, single = as_batch(observation, episode_start)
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


