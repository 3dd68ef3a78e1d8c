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
from the state it leaves, and from the body's heave velocity at each physics step of the
period (the W_k comfort filter runs at the physics step: the analogue W_k discretised
exactly for the Euler integrator's piecewise-constant acceleration, here with scipy's
``cont2discrete``). The actuators follow their command through the transport delay (a FIFO
of whole control periods) and the first-order lag, stated here at the control instants:
``u_{k+1} = u_in + (u_k - u_in) exp(-dt / tau)`` for the command ``u_in`` held over the
period (step by step at the physics step with a force-rate limit). The sensor readings
are the exact quantities plus the episode's noise; with ``velocity_leak_time_constant_s``
the velocity channels are leaky integrals of the (noisy) accelerometers
(:func:`leaky_integral`). Generalised coordinates are in the model's order::

    qpos = [z_s, theta_x, theta_y, z_t,FL, z_t,FR, z_t,RL, z_t,RR]

(body heave, roll, pitch; the four wheel heights; all 0 in the episode's static
equilibrium), ``qvel`` their rates. Corners are FL, FR, RL, RR.

Example:
    >>> from busuq.envs.settings import EnvSettings
    >>> s = EnvSettings.from_kwargs(episode_duration_s=0.02)
    >>> ref = ReferenceEpisode(s, mass_kg=15_000.0, road_m=np.zeros((3, 4)))
    >>> obs = ref.reset()
    >>> rest = {"qpos": np.zeros(7), "qvel": np.zeros(7), "heave_velocity_mps": np.zeros(5)}
    >>> step = ref.step(np.zeros(4), **rest)
    >>> step.reward, step.terminated, step.truncated
    (0.0, False, False)
    >>> ref.step(np.zeros(4), **rest).truncated
    True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from busuq.envs.iso2631 import wk_analogue_state_space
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
    "full_state_extras",
    "leaky_integral",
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


def full_state_extras(settings: Any) -> tuple[tuple[str, int, str, float], ...]:
    """The full state's entries of a bus with imperfections, after :data:`STATE_OBSERVATIONS`.

    With ``observe_full_state`` the full state includes what the bus as built adds to it:

    - ``actuator_applied`` (4; N s/m or N): the applied damping coefficients / forces, with
      an actuator lag (``actuator_time_constant_s > 0`` or a force-rate limit);
    - ``actuator_pending`` (4 d): the commands on their way, the one applied next first,
      with a transport delay of ``d = actuator_delay_steps`` > 0 periods;
    - ``preview_true_left_m``, ``preview_true_right_m`` (P each): the true road at the
      preview positions now (no noise, bias or latency), with a preview that has any.

    Empty for the ideal bus, so its layout is unchanged. All are privileged.
    """
    if not settings.observe_full_state:
        return ()
    unit = "N s/m" if settings.action_mode == "semi_active" else "N"
    out = []
    if settings.actuator_time_constant_s > 0 or settings.max_force_rate_n_per_s is not None:
        out.append(("actuator_applied", 4, unit, 1e6))
    if settings.actuator_delay_steps:
        out.append(("actuator_pending", 4 * int(settings.actuator_delay_steps), unit, 1e6))
    if settings.preview != "none" and (
            settings.preview == "map" or settings.preview_noise_std_m > 0
            or settings.preview_bias_std_m > 0 or settings.preview_latency_applied_s > 0):
        p = int(settings.preview_points)
        out += [("preview_true_left_m", p, "m", 1.0), ("preview_true_right_m", p, "m", 1.0)]
    return tuple(out)


def preview_observations(preview_points: int, preview: str = "lookahead"
                         ) -> tuple[tuple[str, int, str, float], ...]:
    """The road preview entries (``preview != "none"``), right after the sensor entries.

    ``speed_mps`` (the bus's speed, as on the CAN bus; the speed range's maximum as its
    range), then the left track's (FL, RL) and the right track's (FR, RR) road heights at
    the ``preview_points`` preview positions (:func:`busuq.envs.settings.preview_distances_m`).
    """
    p = check_count("preview_points", preview_points, 1, 100)
    out = (("speed_mps", 1, "m/s", 40.0),
           ("preview_left_m", p, "m", 1.0),
           ("preview_right_m", p, "m", 1.0))
    if preview == "map":  # the map's uncertainty at the same points
        out += (("preview_std_left_m", p, "m", 1.0), ("preview_std_right_m", p, "m", 1.0))
    return out


def _observation_entries(observe_full_state: bool, observe_mass: bool, preview: str,
                         preview_points: int, extras: tuple = ()
                         ) -> list[tuple[str, int, str, float]]:
    entries = list(SENSOR_OBSERVATIONS)
    if check_choice("preview", preview, PREVIEW_MODES) != "none":
        entries += list(preview_observations(preview_points, preview))
    if observe_full_state:
        entries += list(STATE_OBSERVATIONS) + list(extras)
    if observe_mass:
        entries.append(MASS_OBSERVATION)
    return entries


def observation_layout(observe_full_state: bool = False, observe_mass: bool = False, *,
                       preview: str = "none", preview_points: int = 10,
                       extras: tuple = ()) -> dict[str, slice]:
    """Name -> slice of the observation vector for the given options.

    The sensor entries, then (``preview != "none"``) :func:`preview_observations`, then
    (``observe_full_state``) :data:`STATE_OBSERVATIONS` and the full state's ``extras``
    (:func:`full_state_extras` of the env's settings), then (``observe_mass``)
    :data:`MASS_OBSERVATION`.

    Example:
        >>> lay = observation_layout(preview="lookahead", preview_points=3)
        >>> lay["speed_mps"], lay["preview_left_m"], lay["preview_right_m"]
        (slice(20, 21, None), slice(21, 24, None), slice(24, 27, None))
    """
    out, k = {}, 0
    for name, count, _, _ in _observation_entries(observe_full_state, observe_mass, preview,
                                                  preview_points, extras):
        out[name] = slice(k, k + count)
        k += count
    return out


def observation_high(observe_full_state: bool = False, observe_mass: bool = False, *,
                     preview: str = "none", preview_points: int = 10,
                     extras: tuple = ()) -> NDArray[np.float64]:
    """``(dim,)`` sensor ranges: the observation space is ``Box(-high, high)``."""
    entries = _observation_entries(observe_full_state, observe_mass, preview, preview_points,
                                   extras)
    return np.concatenate([np.full(count, bound) for _, count, _, bound in entries])


# --------------------------------------------------------------------------- quantities
def leaky_integral(x: NDArray, leak: float) -> NDArray[np.float64]:
    """``y_k = leak y_{k-1} + x_k`` along the first axis, from ``y_{-1} = 0``.

    What a bus computes from an accelerometer to get a velocity: the increments ``x_k = dt
    a_k`` summed with a leak ``exp(-dt / tau_v)`` per step, so that a bias or the noise
    cannot drift away (a first-order high-pass with corner ``1 / (2 pi tau_v)``).

    Example:
        >>> leaky_integral(np.ones(3), 0.5).tolist()
        [1.0, 1.5, 1.75]
    """
    return signal.lfilter([1.0], [1.0, -float(leak)], np.asarray(x, float), axis=0)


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
        preview_bias_m: ``(2,)`` the preview's bias per track, m (left, right); default 0.
        sensor_noise_raw: ``(horizon + 1, 12)`` the sensors' noise per step, bias included
            (corner accelerometers, height sensors, wheel accelerometers; row ``k``: the
            observation after step ``k``); default none.

    With a road preview the observation's ``preview_left_m[j]`` at step ``k`` is the left
    front wheel's road at the time it reaches the preview position ``x_j`` measured
    ``tau`` (the camera's latency) ago, ``road_heights(t_k - tau + x_j / v)[FL]`` (``x_j``
    from :func:`~busuq.envs.settings.preview_distances_m`), ``preview_right_m[j]`` the same
    for FR, plus the bias and the noise.
    """

    def __init__(self, settings: Any, *, mass_kg: float, road_m: NDArray,
                 mass_estimate_kg: float | None = None, speed_mps: float | None = None,
                 road_heights: Callable[[NDArray], NDArray] | None = None,
                 preview_noise_m: NDArray | None = None,
                 preview_bias_m: NDArray | None = None,
                 sensor_noise_raw: NDArray | None = None) -> None:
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
        if s.preview == "map":
            raise ValueError("preview='map': the reference step does not state the map "
                             "preview yet (its table: EpisodeCore.map_preview_table)")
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
        self.preview_bias_m = (np.zeros(2) if preview_bias_m is None
                               else np.asarray(preview_bias_m, float).reshape(2))
        self.sensor_noise_raw = np.zeros((s.horizon + 1, 12))
        if sensor_noise_raw is not None:
            self.sensor_noise_raw = np.asarray(sensor_noise_raw, float)
            if self.sensor_noise_raw.shape != (s.horizon + 1, 12):
                raise ValueError(f"sensor_noise_raw has shape {self.sensor_noise_raw.shape}; "
                                 f"expected ({s.horizon + 1}, 12)")
        # the W_k filter at the physics step h, and the velocity integrators' leak
        self.h = float(s.timestep_s)
        A, B, C, D = wk_analogue_state_space()
        phi, gamma, c, _, _ = signal.cont2discrete((A, B[:, None], C[None], np.array([[D]])),
                                                   self.h, method="zoh")
        self._wk = (phi, gamma[:, 0], c[0])
        tau_v = s.velocity_leak_time_constant_s
        self.leak = float(np.exp(-self.dt / tau_v)) if tau_v > 0 else 0.0
        # the actuators: delay FIFO, lag (tau, rate limit), the command at rest
        if s.action_mode == "semi_active":
            c_lo, c_hi = s.damping_range_n_s_per_m
            damping = np.array([params.front.damper.damping_n_s_per_m] * 2
                               + [params.rear.damper.damping_n_s_per_m] * 2)
            self.rest_command = np.clip(damping, c_lo, c_hi)
        else:
            self.rest_command = np.zeros(4)
        self.reset()

    def reset(self) -> NDArray[np.float32]:
        """The first observation: at rest in the static equilibrium (zero accelerations)."""
        s = self.settings
        self.k = 0
        self.qpos = np.zeros(7)
        self.qvel = np.zeros(7)
        self.wk_state = np.zeros(8)
        self.heave_velocity_prev = 0.0
        self.corner_velocity_est = np.zeros(4)
        self.rate_est = np.zeros(4)
        self.pending = [self.rest_command.copy() for _ in range(s.actuator_delay_steps)]
        #: ``(4,)`` the applied damping coefficients (N s/m) or active forces (N)
        self.applied = self.rest_command.copy()
        return self._observation(self.qvel)

    def controls(self, action: NDArray) -> dict[str, NDArray[np.float64]]:
        """What an action sets for the coming step (the MuJoCo controls and the road).

        Call it once per step, before :meth:`step`: it moves the delay's FIFO and the lag.

        Returns:
            ``damping_n_s_per_m`` (semi-active) or ``active_force_n`` (active): the command
            reaching the actuators this step (the MuJoCo controls), the commanded ``c =
            c_min + (a + 1) / 2 (c_max - c_min)`` or ``F = a F_max`` of ``actuator_delay_steps``
            steps ago (before the first: the command at rest); ``applied_end``: the lagged
            value the actuators apply at the end of the step; ``road_rate_mps``, the road's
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
            command = c_min + (a + 1.0) / 2.0 * (c_max - c_min)
        else:
            command = a * s.max_active_force_n
        if self.pending:
            self.pending.append(command)
            command = self.pending.pop(0)
        out["damping_n_s_per_m" if s.action_mode == "semi_active" else "active_force_n"] = \
            command
        self.applied = self._lag(self.applied, command)
        out["applied_end"] = self.applied.copy()
        out["road_rate_mps"] = (self.road_m[k + 1] - self.road_m[k]) / self.dt
        out["road_end_m"] = self.road_m[k + 1].copy()
        return out

    def _lag(self, u: NDArray, command: NDArray) -> NDArray[np.float64]:
        """The applied values after one control period of ``command`` from ``u``."""
        s = self.settings
        tau, rate = s.actuator_time_constant_s, s.max_force_rate_n_per_s
        if tau == 0.0 and rate is None:
            return np.array(command, float)
        if rate is None:  # the exact lag at the control instants
            return command + (u - command) * np.exp(-self.dt / tau)
        u = np.array(u, float)
        for _ in range(s.frame_skip):  # the rate limit acts at the physics step
            target = command + (u - command) * np.exp(-self.h / tau) if tau > 0 else command
            u = u + np.clip(target - u, -rate * self.h, rate * self.h)
        return u

    def step(self, action: NDArray, *, qpos: NDArray, qvel: NDArray,
             heave_velocity_mps: NDArray) -> ReferenceStep:
        """The step that applied ``action`` and left the bus in ``(qpos, qvel)``.

        Args:
            heave_velocity_mps: the body's heave (CG) velocity at the end of each physics
                step of the period, ``(frame_skip,)``, m/s (the last is ``qvel[0]``); the
                W_k filter weights the acceleration of each physics step.
        """
        s = self.settings
        qvel_prev = self.qvel
        self.qpos = np.array(qpos, float)
        self.qvel = np.array(qvel, float)
        self.k += 1
        road = self.road_m[self.k]
        v_sub = np.asarray(heave_velocity_mps, float)
        if v_sub.shape != (s.frame_skip,):
            raise ValueError(f"heave_velocity_mps has shape {v_sub.shape}; expected "
                             f"({s.frame_skip},)")
        phi, gamma, c = self._wk
        for v in v_sub:  # the acceleration of each physics step
            self.wk_state = phi @ self.wk_state + gamma * (v - self.heave_velocity_prev) / self.h
            self.heave_velocity_prev = float(v)
        a_w = float(c @ self.wk_state)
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
        t = self.k * self.dt - self.settings.preview_latency_applied_s + x / self.speed_mps
        q = np.asarray(self.road_heights(t), float)
        noise = self.preview_noise_m[self.k]
        bl, br = self.preview_bias_m
        return q[:, 0] + bl + noise[:p], q[:, 1] + br + noise[p:]

    def _observation(self, qvel_prev: NDArray) -> NDArray[np.float32]:
        """The observation of the current state (``qvel_prev``: the rates one period ago)."""
        s, J = self.settings, self.corner_jacobian
        qp, qv = self.qpos, self.qvel
        accel = (qv - qvel_prev) / self.dt  # mean accelerations over the last period
        noise = self.sensor_noise_raw[self.k]
        corner_accel = J @ accel[:3] + noise[0:4]  # the accelerometers' readings
        wheel_accel = accel[3:] + noise[8:12]
        corner_velocity = J @ qv[:3]
        rate = corner_velocity - qv[3:]
        if self.leak > 0.0:  # what the bus integrates from its accelerometers' readings
            self.corner_velocity_est = self.leak * self.corner_velocity_est + self.dt * corner_accel
            self.rate_est = self.leak * self.rate_est + self.dt * (corner_accel - wheel_accel)
            corner_velocity, rate = self.corner_velocity_est, self.rate_est
        values = {
            "corner_accel_mps2": corner_accel,
            "deflection_m": deflection_m(J, qp) + noise[4:8],
            "deflection_rate_mps": rate,
            "wheel_accel_mps2": wheel_accel,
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
            x = self.preview_distances_m  # the true road there now: no noise, no latency
            q = np.asarray(self.road_heights(self.k * self.dt + x / self.speed_mps), float)
            values.update(preview_true_left_m=q[:, 0], preview_true_right_m=q[:, 1])
        values["actuator_applied"] = self.applied
        values["actuator_pending"] = (np.concatenate(self.pending) if self.pending
                                      else np.zeros(0))
        kw = {"preview": s.preview, "preview_points": s.preview_points,
              "extras": full_state_extras(s)}
        layout = observation_layout(s.observe_full_state, s.observe_mass, **kw)
        obs = np.concatenate([values[name] for name in layout])
        high = observation_high(s.observe_full_state, s.observe_mass, **kw)
        return np.clip(obs, -high, high).astype(np.float32)
