"""The specification of one control step of ``BusAirSuspension-v0``, in plain NumPy.

The env does its per-step arithmetic in C (``envs/_episode.c``, driven by
:class:`~busuq.envs.episode.EpisodeCore`) as one linear map of a state row, which is fast
but does not read like the quantities it computes. This module computes the same step the
way the env's class docstring states it, one bus and one named quantity at a time: the
controls an action sets, the observation, the reward terms, termination and truncation.
It is the readable truth of the env (as ``_get_rew`` is for Gymnasium's Hopper and
``get_reward`` for a dm_control task); a test runs the native core and this reference side
by side over whole episodes and checks they agree step by step
(``tests/envs/test_episode_reference.py``).

It also holds the tables both follow: the observation entries (:data:`SENSOR_OBSERVATIONS`,
:data:`STATE_OBSERVATIONS`, :data:`MASS_OBSERVATION`) and :data:`REWARD_TERMS`.

The physics between two control instants is MuJoCo's (``mj_step``); this module starts
from the state it leaves. Generalised coordinates are in the model's order::

    qpos = [z_s, theta_x, theta_y, z_t,FL, z_t,FR, z_t,RL, z_t,RR]

(body heave, roll, pitch; the four wheel heights; all 0 in the episode's static
equilibrium), ``qvel`` their rates. Corners are FL, FR, RL, RR.

Example:
    >>> from busuq.envs.settings import EnvSettings
    >>> s = EnvSettings.from_kwargs(episode_duration_s=0.02)
    >>> ref = ReferenceEpisode(s, mass_kg=15_000.0, road_m=np.zeros((3, 4)))
    >>> obs = ref.reset()
    >>> step = ref.step(np.zeros(4), qpos=np.zeros(7), qvel=np.zeros(7))
    >>> step.reward, step.terminated, step.truncated
    (0.0, False, False)
    >>> ref.step(np.zeros(4), qpos=np.zeros(7), qvel=np.zeros(7)).truncated
    True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.envs.iso2631 import WkFilter
from busuq.envs.mjcf import corner_geometry, tyre_preload
from busuq.envs.settings import PREVIEW_MODES, preview_distances_m
from busuq.utils.validation import check_choice, check_count

__all__ = [
    "MASS_OBSERVATION",
    "REWARD_TERMS",
    "SENSOR_OBSERVATIONS",
    "STATE_OBSERVATIONS",
    "ReferenceEpisode",
    "ReferenceStep",
    "deflection_m",
    "observation_high",
    "observation_layout",
    "preview_observations",
    "reward_terms",
    "terminated",
    "wheel_load_n",
]

#: Reward terms, each reported in ``info`` as ``reward_<name>``; their sum is the reward.
REWARD_TERMS: tuple[str, ...] = ("comfort", "road_holding", "travel", "energy", "termination")

#: The sensor observation, in order: ``(name, count, unit, sensor range)``; beyond the range
#: a value saturates.
SENSOR_OBSERVATIONS: tuple[tuple[str, int, str, float], ...] = (
    ("corner_accel_mps2", 4, "m/s^2", 50.0),
    ("deflection_m", 4, "m", 0.5),
    ("deflection_rate_mps", 4, "m/s", 10.0),
    ("wheel_accel_mps2", 4, "m/s^2", 500.0),
    ("corner_velocity_mps", 4, "m/s", 10.0),
)
#: Appended with ``observe_full_state=True``.
STATE_OBSERVATIONS: tuple[tuple[str, int, str, float], ...] = (
    ("body_qpos", 3, "m, rad, rad", 1.0),
    ("wheel_qpos_m", 4, "m", 1.0),
    ("body_qvel", 3, "m/s, rad/s, rad/s", 20.0),
    ("wheel_qvel_mps", 4, "m/s", 20.0),
    ("road_m", 4, "m", 1.0),
)
#: Appended last with ``observe_mass=True``.
MASS_OBSERVATION: tuple[str, int, str, float] = ("mass_estimate_kg", 1, "kg", 60_000.0)


def preview_observations(preview_points: int) -> tuple[tuple[str, int, str, float], ...]:
    """The road preview entries (``preview != "none"``), right after the sensor entries.

    ``speed_mps`` (the bus's speed, as on the CAN bus; the speed range's maximum as its
    range), then the left track's (FL, RL) and the right track's (FR, RR) road heights at
    the ``preview_points`` preview positions (:func:`busuq.envs.settings.preview_distances_m`).
    """
    p = check_count("preview_points", preview_points, 1, 100)
    return (("speed_mps", 1, "m/s", 40.0),
            ("preview_left_m", p, "m", 1.0),
            ("preview_right_m", p, "m", 1.0))


def _observation_entries(observe_full_state: bool, observe_mass: bool, preview: str,
                         preview_points: int) -> list[tuple[str, int, str, float]]:
    entries = list(SENSOR_OBSERVATIONS)
    if check_choice("preview", preview, PREVIEW_MODES) != "none":
        entries += list(preview_observations(preview_points))
    if observe_full_state:
        entries += list(STATE_OBSERVATIONS)
    if observe_mass:
        entries.append(MASS_OBSERVATION)
    return entries


def observation_layout(observe_full_state: bool = False, observe_mass: bool = False, *,
                       preview: str = "none", preview_points: int = 10) -> dict[str, slice]:
    """Name -> slice of the observation vector for the given options.

    The sensor entries, then (``preview != "none"``) :func:`preview_observations`, then
    (``observe_full_state``) :data:`STATE_OBSERVATIONS`, then (``observe_mass``)
    :data:`MASS_OBSERVATION`.

    Example:
        >>> lay = observation_layout(preview="lookahead", preview_points=3)
        >>> lay["speed_mps"], lay["preview_left_m"], lay["preview_right_m"]
        (slice(20, 21, None), slice(21, 24, None), slice(24, 27, None))
    """
    out, k = {}, 0
    for name, count, _, _ in _observation_entries(observe_full_state, observe_mass, preview,
                                                  preview_points):
        out[name] = slice(k, k + count)
        k += count
    return out


def observation_high(observe_full_state: bool = False, observe_mass: bool = False, *,
                     preview: str = "none", preview_points: int = 10) -> NDArray[np.float64]:
    """``(dim,)`` sensor ranges: the observation space is ``Box(-high, high)``."""
    entries = _observation_entries(observe_full_state, observe_mass, preview, preview_points)
    return np.concatenate([np.full(count, bound) for _, count, _, bound in entries])


# --------------------------------------------------------------------------- quantities
def deflection_m(corner_jacobian: NDArray, qpos: NDArray) -> NDArray[np.float64]:
    """Suspension deflections ``d_i = z_s,i - z_t,i`` (extension positive), ``(4,)``, m.

    ``z_s,i = J_i [z_s, theta_x, theta_y]`` is the body height at mount ``i`` (``J`` the
    ``(4, 3)`` corner Jacobian, rows ``[1, y_i, x_i]``).
    """
    return corner_jacobian @ qpos[:3] - qpos[3:]


def wheel_load_n(tyre_stiffness_n_per_m: NDArray, qpos: NDArray,
                 road_m: NDArray) -> NDArray[np.float64]:
    """Dynamic wheel loads ``F_d,i = k_t,i (z_t,i - q_i)`` (positive unloads), ``(4,)``, N."""
    return tyre_stiffness_n_per_m * (qpos[3:] - road_m)


def reward_terms(settings: Any, *, wk_accel_mps2: float, wheel_load_n: NDArray,
                 static_tyre_load_n: NDArray, deflection_m: NDArray, action: NDArray,
                 terminated: bool) -> dict[str, float]:
    """The reward terms of one step (all <= 0), in :data:`REWARD_TERMS` order.

    Args:
        settings: the env's :class:`~busuq.envs.settings.EnvSettings` (weights, stroke).
        wk_accel_mps2: ISO 2631-1 W_k weighted CG vertical acceleration a_w, m/s^2.
        wheel_load_n: dynamic wheel loads F_d, N; ``static_tyre_load_n`` F_t0, N.
        deflection_m: suspension deflections d, m.
        action: the normalised action applied (energy term, ``active`` mode only).
        terminated: whether this step terminates the episode.
    """
    s = settings
    return {
        "comfort": -s.comfort_weight * wk_accel_mps2**2,
        "road_holding": -s.road_holding_weight * np.mean((wheel_load_n / static_tyre_load_n)**2),
        "travel": -s.travel_weight * np.mean((deflection_m / s.stroke_limit_m)**2),
        "energy": (-s.energy_weight * np.mean(np.square(action))
                   if s.action_mode == "active" else 0.0),
        "termination": -s.termination_penalty if terminated else 0.0,
    }


def terminated(settings: Any, *, deflection_m: NDArray, wheel_load_n: NDArray,
               static_tyre_load_n: NDArray) -> bool:
    """A corner at its bump stop (``|d_i| >= stroke_limit_m``) or a wheel lifting off (the
    dynamic load reaches the static one, ``F_d,i >= F_t0,i``: no tyre force left)."""
    stroke = settings.stroke_limit_m
    return bool(np.any(np.abs(deflection_m) >= stroke)
                or np.any(wheel_load_n >= static_tyre_load_n))


# --------------------------------------------------------------------------- one episode
@dataclass(frozen=True)
class ReferenceStep:
    """What one control step returns (the env's ``step`` and the ``info`` it documents)."""

    observation: NDArray[np.float32]
    reward: float
    terms: dict[str, float]
    terminated: bool
    truncated: bool
    wk_accel_mps2: float
    wheel_load_n: NDArray[np.float64]
    deflection_m: NDArray[np.float64]


class ReferenceEpisode:
    """One bus's episode, step by step, as the env's documentation states it.

    Args:
        settings: the env's :class:`~busuq.envs.settings.EnvSettings`.
        mass_kg: the episode's sprung mass, kg (sets the static tyre loads F_t0).
        road_m: ``(horizon + 1, 4)`` road heights under FL, FR, RL, RR at the control
            instants ``k dt``, m (the road is linear in between).
        mass_estimate_kg: the observed mass estimate (``observe_mass``); default ``mass_kg``.
        speed_mps: the bus's speed, m/s (needed with a road preview).
        road_heights: the episode's road, ``t_s -> (..., 4)`` heights under FL, FR, RL, RR
            at any times (e.g. :meth:`busuq.envs.episode.EpisodeCore.road_heights`; needed
            with a road preview).
        preview_noise_m: ``(horizon + 1, 2 P)`` the preview's noise, m (left track's P
            points, then the right track's); default none.

    With a road preview the observation's ``preview_left_m[j]`` at step ``k`` is the left
    front wheel's road at the time it reaches the preview position ``x_j``,
    ``road_heights(t_k + x_j / v)[FL]`` (``x_j`` from
    :func:`~busuq.envs.settings.preview_distances_m`; the rear wheel meets the same
    height ``L / v`` later), ``preview_right_m[j]`` the same for FR, plus the noise.
    """

    def __init__(self, settings: Any, *, mass_kg: float, road_m: NDArray,
                 mass_estimate_kg: float | None = None, speed_mps: float | None = None,
                 road_heights: Callable[[NDArray], NDArray] | None = None,
                 preview_noise_m: NDArray | None = None) -> None:
        self.settings = s = settings
        params = s.bus_params()
        xs, ys = corner_geometry(params)
        #: ``(4, 3)``: corner heights ``J [z_s, theta_x, theta_y]`` (roll lifts the left
        #: side, +y; pitch the front, +x).
        self.corner_jacobian = np.stack([np.ones(4), ys, xs], axis=1)
        self.tyre_stiffness_n_per_m = np.array([params.front.tyre.stiffness_n_per_m] * 2
                                               + [params.rear.tyre.stiffness_n_per_m] * 2)
        self.static_tyre_load_n = tyre_preload(params, mass_kg)
        self.mass_estimate_kg = float(mass_kg if mass_estimate_kg is None else mass_estimate_kg)
        self.dt = s.timestep_s * s.frame_skip  # the control period
        self.road_m = np.asarray(road_m, float)
        if self.road_m.shape != (s.horizon + 1, 4):
            raise ValueError(f"road_m has shape {self.road_m.shape}; expected "
                             f"({s.horizon + 1}, 4)")
        #: ``(P,)`` the preview positions relative to the front axle, m (empty: no preview)
        self.preview_distances_m = preview_distances_m(s)
        p = self.preview_distances_m.size
        self.speed_mps = speed_mps
        self.road_heights = road_heights
        self.preview_noise_m = np.zeros((s.horizon + 1, 2 * p))
        if p:
            if speed_mps is None or road_heights is None:
                raise ValueError(f"preview={s.preview!r} needs speed_mps and road_heights")
            if preview_noise_m is not None:
                self.preview_noise_m = np.asarray(preview_noise_m, float)
                if self.preview_noise_m.shape != (s.horizon + 1, 2 * p):
                    raise ValueError(f"preview_noise_m has shape {self.preview_noise_m.shape};"
                                     f" expected ({s.horizon + 1}, {2 * p})")
        self.wk = WkFilter(1.0 / self.dt)
        self.k = 0
        self.qpos = np.zeros(7)
        self.qvel = np.zeros(7)

    def reset(self) -> NDArray[np.float32]:
        """The first observation: at rest in the static equilibrium (zero accelerations)."""
        self.wk.reset()
        self.k = 0
        self.qpos = np.zeros(7)
        self.qvel = np.zeros(7)
        return self._observation(self.qvel)

    def controls(self, action: NDArray) -> dict[str, NDArray[np.float64]]:
        """What an action sets for the coming step (the MuJoCo controls and the road).

        Returns:
            ``damping_n_s_per_m`` (semi-active: ``c = c_min + (a + 1) / 2 (c_max - c_min)``)
            or ``active_force_n`` (active: ``F = a F_max``); ``road_rate_mps``, the road's
            slope over the step ``(q(k+1) - q(k)) / dt`` (the tyre actuators' control), and
            ``road_end_m`` = ``q(k+1)``, to which the tyre activations are pinned after it.
        """
        s, k = self.settings, self.k
        a = np.asarray(action, float)
        if a.shape != (4,) or not np.all(np.abs(a) <= 1.0):
            raise ValueError(f"action={a!r} is not 4 normalised values in [-1, 1]")
        out: dict[str, NDArray[np.float64]] = {}
        if s.action_mode == "semi_active":
            c_min, c_max = s.damping_range_n_s_per_m
            out["damping_n_s_per_m"] = c_min + (a + 1.0) / 2.0 * (c_max - c_min)
        else:
            out["active_force_n"] = a * s.max_active_force_n
        out["road_rate_mps"] = (self.road_m[k + 1] - self.road_m[k]) / self.dt
        out["road_end_m"] = self.road_m[k + 1].copy()
        return out

    def step(self, action: NDArray, *, qpos: NDArray, qvel: NDArray) -> ReferenceStep:
        """The step that applied ``action`` and left the bus in ``(qpos, qvel)``."""
        s = self.settings
        qvel_prev = self.qvel
        self.qpos = np.array(qpos, float)
        self.qvel = np.array(qvel, float)
        self.k += 1
        road = self.road_m[self.k]
        cg_accel = (self.qvel[0] - qvel_prev[0]) / self.dt  # mean over the period
        a_w = float(self.wk.step(cg_accel))
        defl = deflection_m(self.corner_jacobian, self.qpos)
        load = wheel_load_n(self.tyre_stiffness_n_per_m, self.qpos, road)
        term = terminated(s, deflection_m=defl, wheel_load_n=load,
                          static_tyre_load_n=self.static_tyre_load_n)
        terms = reward_terms(s, wk_accel_mps2=a_w, wheel_load_n=load,
                             static_tyre_load_n=self.static_tyre_load_n, deflection_m=defl,
                             action=np.asarray(action, float), terminated=term)
        return ReferenceStep(
            observation=self._observation(qvel_prev),
            reward=float(sum(terms[t] for t in REWARD_TERMS)),
            terms={t: float(v) for t, v in terms.items()},
            terminated=term,
            truncated=not term and self.k >= s.horizon,
            wk_accel_mps2=a_w,
            wheel_load_n=load,
            deflection_m=defl,
        )

    def preview_m(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The road preview of the current step: left (FL) and right (FR) track, ``(P,)`` each.

        The front wheel reaches ``x_j`` (relative to the front axle now) at
        ``t_k + x_j / v``; the preview is the road under it then, plus the noise.
        """
        x = self.preview_distances_m
        p = x.size
        if not p:
            return np.zeros(0), np.zeros(0)
        q = np.asarray(self.road_heights(self.k * self.dt + x / self.speed_mps), float)
        noise = self.preview_noise_m[self.k]
        return q[:, 0] + noise[:p], q[:, 1] + noise[p:]

    def _observation(self, qvel_prev: NDArray) -> NDArray[np.float32]:
        """The observation of the current state (``qvel_prev``: the rates one period ago)."""
        s, J = self.settings, self.corner_jacobian
        qp, qv = self.qpos, self.qvel
        accel = (qv - qvel_prev) / self.dt  # mean accelerations over the last period
        corner_velocity = J @ qv[:3]
        values = {
            "corner_accel_mps2": J @ accel[:3],
            "deflection_m": deflection_m(J, qp),
            "deflection_rate_mps": corner_velocity - qv[3:],
            "wheel_accel_mps2": accel[3:],
            "corner_velocity_mps": corner_velocity,
            "body_qpos": qp[:3],
            "wheel_qpos_m": qp[3:],
            "body_qvel": qv[:3],
            "wheel_qvel_mps": qv[3:],
            "road_m": self.road_m[self.k],
            "mass_estimate_kg": np.array([self.mass_estimate_kg]),
        }
        if self.preview_distances_m.size:
            left, right = self.preview_m()
            values.update(speed_mps=np.array([self.speed_mps], float), preview_left_m=left,
                          preview_right_m=right)
        kw = {"preview": s.preview, "preview_points": s.preview_points}
        layout = observation_layout(s.observe_full_state, s.observe_mass, **kw)
        obs = np.concatenate([values[name] for name in layout])
        high = observation_high(s.observe_full_state, s.observe_mass, **kw)
        return np.clip(obs, -high, high).astype(np.float32)
