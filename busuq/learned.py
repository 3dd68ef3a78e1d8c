"""Learned suspension policies: a small torch network on the sensors a bus has.

A :class:`LearnedPolicy` maps the observation of an env *without* privileged entries (the
20 sensors, and where its env has a road preview the speed and the preview; never the full
state, the road under the wheels or the exact mass) to normalised actions. It keeps a
state per bus (row) between calls, reset where ``predict`` gets ``episode_start`` True and
where the 20 sensors are all exactly 0 (the observation of a reset: the bus at rest in its
equilibrium, which no step of a moving bus gives):

- the last ``sensor_history`` frames of the 20 sensors (the current one included) and the
  last ``action_history`` actions it applied (the accelerations respond to the actuator's
  force; the history lets the network infer what a frame alone does not show);
- with a road preview, the road it has seen ahead (:class:`RoadMemory`), resampled on a
  time grid per wheel: ``r_w(t_k + n dt_r)``, ``n = 0 .. road_points - 1``, for FL, FR, RL,
  RR. The front wheels of a track meet the preview position ``x`` at ``t_k + x / v``, the
  rear wheels at ``t_k + (x + L) / v`` (``L`` the wheelbase), so a wheel's road at time
  ``t_k + s`` is the track's profile at ``x = v s`` (front) or ``x = v s - L`` (rear)
  relative to the front axle: the preview itself where ``x`` lies within its points, the
  memory of the nearest point's past values where it lies behind (the road the front wheel
  has crossed), the farthest point's value beyond it (nothing is known there).

Features (``(n, F)``: current sensors, older sensor frames, past actions, the road grid,
the speed, the observer's estimates) are standardised with the mean and std of the first
training data (stored with the weights; a std is at least 5 % of the feature's RMS, so a
feature nearly constant in that data is not blown up), clamped to ``+-Z_LIMIT`` and fed to
an MLP with a linear skip connection, ``a = clip(W z + b + MLP(z), -1, 1)``.

A lost reading (a CAN frame that did not arrive: NaN or an infinite value in an entry of
the observation) does not reach the network or the state: the policy holds the entry's last
finite value of the episode (0 before the first, the reading of the bus at rest), as an ECU
holds the last good frame, and recovers with the next good one.

``predict`` runs its network on one torch thread (restoring the caller's setting after):
on a 2-core machine a small batch ran 8.5 times slower at torch's default thread count.

A saved policy is a folder with ``config.json`` (format ``busuq.learned``: the env keywords
of its observation and action, the feature definition, the network's sizes, the training
record) and ``policy.pt`` (a torch ``state_dict``: tensors only, loaded with
``weights_only=True``). :func:`load_learned_policy` reads it.
"""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.controllers.base import as_batch, episode_starts, sensor_columns
from busuq.utils.textio import read_json
from busuq.utils.validation import check_count, check_number

__all__ = ["FORMAT", "PRIVILEGED_ENTRIES", "Z_LIMIT", "FeatureSpec",
           "HeaveObserver", "LearnedPolicy", "RoadMap", "RoadMemory", "StateObserver",
           "feature_scaling",
           "is_learned_policy", "load_learned_policy", "one_torch_thread", "policy_config",
           "policy_env_kwargs", "save_learned_policy", "spec_dict"]

#: ``config.json``'s ``format`` of a learned policy.
FORMAT = "busuq.learned"
#: Standardised features are clamped to +-Z_LIMIT (a state far outside the training data
#: gives a bounded output).
Z_LIMIT = 8.0
#: Observation entries no deployable policy may see: the full state and the road under the
#: wheels (``observe_full_state``), with the as-built bus's extras (the actuators' state,
#: the true road ahead). The exact mass (``observe_mass`` with ``mass_noise_std_kg = 0``)
#: is refused by :func:`policy_env_kwargs` as well.
PRIVILEGED_ENTRIES = ("body_qpos", "wheel_qpos_m", "body_qvel", "wheel_qvel_mps", "road_m",
                      "actuator_applied", "actuator_pending", "preview_true_left_m",
                      "preview_true_right_m")
#: Env keywords that define what a policy observes and how it acts (kept in its config).
_POLICY_ENV_KEYS = ("action_mode", "control_period_s", "timestep_s",
                    "damping_range_n_s_per_m", "max_active_force_n", "stroke_limit_m",
                    "preview", "preview_distance_m", "preview_points", "preview_noise_std_m",
                    "observe_mass", "mass_noise_std_kg", "realism",
                    "actuator_time_constant_s", "actuator_delay_steps",
                    "max_force_rate_n_per_s", "accel_noise_std_mps2",
                    "wheel_accel_noise_std_mps2", "deflection_noise_std_m",
                    "accel_bias_std_mps2", "wheel_accel_bias_std_mps2",
                    "deflection_bias_std_m", "velocity_leak_time_constant_s",
                    "preview_range_m", "preview_bias_std_m", "preview_latency_s",
                    "rear_track_offset_m")


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run the block on one torch thread, then restore the caller's thread count.

    A policy's network is small: with torch's default thread count (one per core) the
    threads' start-up costs more than the product, and they compete with the env's batch
    for the same cores (a 256-observation MLP call took 20 times longer with two threads
    than with one on a loaded 2-core machine). Nothing is imported if torch is not loaded.
    """
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else 1
    if before == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def policy_env_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env keywords of a deployable policy: what it observes and how it acts.

    Keeps the action mode, the control timing and limits, the preview settings and the mass
    estimate (``observe_mass`` with its noise); drops the mass distribution, the episode
    and the reward settings (the training env's business).

    Raises:
        ValueError: ``observe_full_state`` is set (the full state and the road under the
            wheels are privileged), or ``observe_mass`` without noise (the exact mass).
    """
    kw = dict(env_kwargs)
    if kw.get("observe_full_state"):
        raise ValueError("observe_full_state=True: a deployable policy may not observe the "
                         "full state or the road under the wheels")
    if kw.get("observe_mass") and not kw.get("mass_noise_std_kg"):
        raise ValueError("observe_mass=True with mass_noise_std_kg=0: a deployable policy "
                         "may not observe the exact mass (give the estimator's error, e.g. "
                         "190 kg)")
    out = {k: kw[k] for k in _POLICY_ENV_KEYS if k in kw}
    for k, v in out.items():
        if isinstance(v, tuple):
            out[k] = list(v)
    return out


@dataclass(frozen=True)
class FeatureSpec:
    """What a learned policy feeds its network (see the module docstring).

    Attributes:
        sensor_history: frames of the 20 sensors, the current one included, >= 1.
        action_history: past applied actions, >= 0.
        road_points: time-grid points per wheel of the remembered road (preview envs only;
            0: none), >= 0.
        road_step_s: time step of that grid, s.
        mass_estimate: feed the observed mass estimate (envs with ``observe_mass``).
        mass_observer: feed the policy's own online estimate of the body's heave dynamics
            (:class:`HeaveObserver`: ``m_nominal / m`` and the spring terms, from the
            sensors and its own actions).
        road_map: remember the road as a map averaged along the road (:class:`RoadMap`:
            for a camera, with noise, a latency and a window that starts ahead of the
            bumper); False: the tape of the nearest point (:class:`RoadMemory`).
        state_observer: feed the state estimate of a Kalman filter of the sensors
            (:class:`StateObserver`: 22 values; for noisy sensors).
    """

    sensor_history: int = 4
    action_history: int = 2
    road_points: int = 0
    road_step_s: float = 0.02
    mass_estimate: bool = False
    mass_observer: bool = False
    road_map: bool = False
    state_observer: bool = False

    def __post_init__(self) -> None:
        check_count("sensor_history", self.sensor_history, 1, 100)
        check_count("action_history", self.action_history, 0, 100)
        check_count("road_points", self.road_points, 0, 200)
        check_number("road_step_s", self.road_step_s, "s", 0.0, 1.0, lo_open=True)
        if self.mass_observer and self.sensor_history < 2:
            raise ValueError(f"sensor_history={self.sensor_history} frames is outside the "
                             f"allowed range [2, 100] frames with mass_observer=True (the "
                             f"heave observer fits the period between the last two frames)")


def _uniform_points(distances_m: NDArray, *, increasing: bool) -> tuple[NDArray, float]:
    """The preview's positions ``(P,)`` and their spacing ``h`` (1 for one point), checked:
    a non-empty 1-D array (``increasing``: strictly), uniformly spaced."""
    x = np.asarray(distances_m, float)
    if increasing:
        if x.ndim != 1 or x.size < 1 or np.any(np.diff(x) <= 0):
            raise ValueError(f"distances_m has shape {x.shape}; expected (P,) increasing, "
                             f"P >= 1")
    elif x.ndim != 1 or x.size < 1:
        raise ValueError(f"distances_m has shape {x.shape}; expected (P,) with P >= 1")
    h = float(x[1] - x[0]) if x.size > 1 else 1.0
    if x.size > 2 and not np.allclose(np.diff(x), h, rtol=1e-9, atol=1e-12):
        raise ValueError("distances_m must be uniformly spaced")
    return x, h


def _check_memory_speed(speed: NDArray, min_speed_mps: float) -> None:
    """A road memory covers speeds from its training env's lowest: slower rows refused."""
    slow = speed < min_speed_mps * (1.0 - 1e-9)
    if np.any(slow):
        raise ValueError(
            f"speed_mps={float(np.min(speed[slow])):g} m/s is below the slowest speed "
            f"this policy's road memory covers, {min_speed_mps:g} m/s (the lower "
            f"end of its training env's speed_range_mps); allowed range "
            f"[{min_speed_mps:g}, inf) m/s")


class RoadMemory:
    """The road a preview has shown, per row and track, resampled for each wheel.

    Keeps a tape of the value at the nearest preview point ``x_1`` over the last
    ``tape_steps`` control steps (the tape entry ``m`` steps old lies at ``x_1 - m v dt``
    relative to the front axle now); 0 before the episode (the road is 0 before it starts,
    where the rear wheels stand at ``t = 0``).

    Args:
        distances_m: ``(P,)`` increasing preview positions relative to the front axle, m,
            uniformly spaced (the env's ``preview_distances_m``).
        wheelbase_m: ``L``, m.
        dt_s: control period, s.
        min_speed_mps: the slowest speed the tape must cover ``L + x_1`` at, m/s.
    """

    def __init__(self, distances_m: NDArray, wheelbase_m: float, dt_s: float,
                 min_speed_mps: float) -> None:
        self.x, self.h = _uniform_points(distances_m, increasing=False)
        self.x1 = float(self.x[0])
        self.L = float(wheelbase_m)
        self.dt = float(dt_s)
        self.min_speed_mps = check_number("min_speed_mps", min_speed_mps, "m/s", 0.0, 100.0,
                                          lo_open=True)
        back = max(self.L + self.x1, 0.0)
        self.tape_steps = int(math.ceil(back / (min_speed_mps * self.dt))) + 2
        self.tape = np.zeros((0, 2, self.tape_steps))
        self.head = np.zeros(0, dtype=np.int64)  # entries written per row (episode steps)

    def resize(self, n: int) -> None:
        self.tape = np.zeros((n, 2, self.tape_steps))
        self.head = np.zeros(n, dtype=np.int64)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        self.tape[rows] = 0.0
        self.head[rows] = 0

    def push(self, preview: NDArray) -> None:
        """Record the step's preview ``(n, 2, P)`` (left, right track)."""
        slot = self.head % self.tape_steps
        self.tape[np.arange(self.tape.shape[0]), :, slot] = preview[:, :, 0]
        self.head += 1

    def heights(self, preview: NDArray, speed: NDArray, x_rel: NDArray) -> NDArray:
        """Track heights at positions ``x_rel`` ``(n, 2, Q)`` relative to the front axle.

        ``preview`` ``(n, 2, P)`` is this step's (already pushed), ``speed`` ``(n,)``.
        """
        n, _, q = x_rel.shape
        p = self.x.size
        _check_memory_speed(speed, self.min_speed_mps)
        # ahead of x_1: the preview, linear between its points, held beyond the last
        u = np.clip((x_rel - self.x1) / self.h, 0.0, p - 1.0)
        j0 = np.minimum(np.floor(u).astype(np.int64), max(p - 2, 0))
        f = u - j0
        j1 = np.minimum(j0 + 1, p - 1)
        ahead = (np.take_along_axis(preview, j0, axis=2) * (1.0 - f)
                 + np.take_along_axis(preview, j1, axis=2) * f)
        # behind x_1: the tape, m = (x_1 - x) / (v dt) steps old
        vdt = np.maximum(speed, 1e-6)[:, None, None] * self.dt
        m = np.clip((self.x1 - x_rel) / vdt, 0.0, self.tape_steps - 1.0)
        m0 = np.minimum(np.floor(m).astype(np.int64), self.tape_steps - 2)
        g = m - m0
        newest = (self.head - 1)[:, None, None]

        def old(k: NDArray) -> NDArray:
            # entry k steps old: 0 where older than the episode (the road before its start)
            slot = (newest - k) % self.tape_steps
            v = np.take_along_axis(self.tape, slot, axis=2)
            return np.where(k <= newest, v, 0.0)

        behind = old(m0) * (1.0 - g) + old(m0 + 1) * g
        return np.where(x_rel >= self.x1, ahead, behind)


class RoadMap:
    """The road a preview camera has shown, per row and track, averaged along the road.

    For a camera (``preview_range_m = (near, far)`` with ``near > 0``, white noise, a
    latency ``tau``): the value ``j`` reported at step ``k`` is the road ``x_j - v tau``
    ahead of the front axle now (:func:`busuq.envs.settings.preview_positions_now_m`). Each
    row keeps a map of its two tracks on a grid of one cell per control step along the road
    (cell ``i`` lies under the front axle at the row's step ``i``, the cell ``v dt`` long;
    the speed is constant over an episode, as the env's): every reading is added to the two
    cells around its position with linear weights, and a cell's height is the mean of what
    it received, so the noise averages over the ``P`` points that sweep over each cell, and
    the road between the bumper and the window (``near`` m, which the camera no longer
    sees) is the road it measured before. Where the map has no reading yet: this step's
    preview, linear between its points' positions now (in an episode's first steps, before
    the points have swept over every cell), the farthest point's value beyond them, and 0
    before the nearest point (the road before the episode and, in its first ``near / v``
    seconds, the near field, where the generated roads ramp in from 0). A query costs
    two cells per position (not the map).

    Args:
        distances_m: ``(P,)`` increasing preview positions ``x_j`` relative to the front
            axle at the time of the measurement, m (the env's ``preview_distances_m``).
        wheelbase_m: ``L``, m.
        dt_s: control period, s.
        min_speed_mps: the slowest speed the map must cover ``L`` behind and ``x_P`` ahead
            at, m/s.
        latency_s: ``tau``, s.
    """

    def __init__(self, distances_m: NDArray, wheelbase_m: float, dt_s: float,
                 min_speed_mps: float, latency_s: float = 0.0) -> None:
        x, self.h = _uniform_points(distances_m, increasing=True)
        self.x = x
        self.L = float(wheelbase_m)
        self.dt = float(dt_s)
        self.min_speed_mps = check_number("min_speed_mps", min_speed_mps, "m/s", 0.0, 100.0,
                                          lo_open=True)
        self.latency_s = check_number("latency_s", latency_s, "s", 0.0, 1.0)
        cell = self.min_speed_mps * self.dt
        self.back = int(math.ceil(self.L / cell)) + 2  # cells kept behind the front axle
        self.ahead = int(math.ceil(max(float(x[-1]), 0.0) / cell)) + 2  # and ahead of it
        self.size = self.back + self.ahead + 4  # the ring
        self.w = np.zeros((0, self.size, 2))
        self.wy = np.zeros((0, self.size, 2))
        self.k = np.zeros(0, dtype=np.int64)  # the row's step (-1 before its first push)

    def resize(self, n: int) -> None:
        self.w = np.zeros((n, self.size, 2))
        self.wy = np.zeros((n, self.size, 2))
        self.k = np.full(n, -1, dtype=np.int64)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        self.w[rows] = 0.0
        self.wy[rows] = 0.0
        self.k[rows] = -1

    def push(self, preview: NDArray, speed: NDArray) -> None:
        """Record the step's preview ``(n, 2, P)`` (left, right track) at speeds ``(n,)``."""
        _check_memory_speed(speed, self.min_speed_mps)
        n = preview.shape[0]
        rows = np.arange(n)
        self.k += 1
        k = self.k
        cell = np.maximum(speed, 1e-6) * self.dt
        # the cell about to come into reach holds an old one: clear it
        reach = np.minimum(np.ceil(float(self.x[-1]) / cell).astype(np.int64) + 2,
                           self.ahead)
        clear = (k + reach) % self.size
        self.w[rows, clear] = 0.0
        self.wy[rows, clear] = 0.0
        g = k[:, None] + (self.x[None, :] - speed[:, None] * self.latency_s) / cell[:, None]
        g = np.maximum(g, k[:, None].astype(float))  # not behind the front axle
        i0 = np.floor(g).astype(np.int64)
        f = g - i0
        meas = np.moveaxis(preview, 1, -1)  # (n, P, 2)
        r2 = np.broadcast_to(rows[:, None], i0.shape)
        for idx, wt in ((i0, 1.0 - f), (i0 + 1, f)):
            np.add.at(self.w, (r2, idx % self.size), np.repeat(wt[..., None], 2, axis=-1))
            np.add.at(self.wy, (r2, idx % self.size), wt[..., None] * meas)

    def heights(self, preview: NDArray, speed: NDArray, x_rel: NDArray) -> NDArray:
        """Track heights at positions ``x_rel`` ``(n, 2, Q)`` relative to the front axle.

        ``preview`` ``(n, 2, P)`` is this step's (already pushed): a cell without a reading
        yet takes it, linear between the points' positions now, where it lies between
        them (the points have not swept over it yet: the first steps of an episode), the
        farthest point's beyond them, and 0 before the nearest point (the road the camera
        has not seen: before the episode, and in its first steps the near field).
        """
        _check_memory_speed(speed, self.min_speed_mps)
        n = x_rel.shape[0]
        k = self.k[:, None, None]
        cell = (np.maximum(speed, 1e-6) * self.dt)[:, None, None]
        u = np.clip(x_rel / cell, -self.back, self.ahead)  # cells ahead of the front axle
        j0 = np.floor(u).astype(np.int64)
        g = u - j0
        rows = np.arange(n)[:, None, None]
        tracks = np.arange(2)[None, :, None]
        p = self.x.size
        first = (self.x[0] - speed * self.latency_s)[:, None, None]  # point 1 now

        def value(j: NDArray) -> NDArray:
            c = k + j  # the cell's index
            slot = c % self.size
            w = self.w[rows, slot, tracks]
            known = (w > 0.0) & (c >= 0) & (j <= self.ahead)
            mapped = self.wy[rows, slot, tracks] / np.where(known, w, 1.0)
            # not read yet: the preview now, linear between its points, held beyond them
            up = (j * cell - first) / self.h  # in preview points from the nearest
            i0 = np.clip(np.floor(up).astype(np.int64), 0, max(p - 2, 0))
            f = np.clip(up - i0, 0.0, 1.0)
            i1 = np.minimum(i0 + 1, p - 1)
            t = (np.take_along_axis(preview, i0, axis=2) * (1.0 - f)
                 + np.take_along_axis(preview, i1, axis=2) * f)
            return np.where(known, mapped, np.where(up < 0.0, 0.0, t))

        lo, hi = value(j0), value(j0 + 1)
        return lo + g * (hi - lo)


class StateObserver:
    """The steady-state Kalman filter of the bus's sensors, per row (a state estimate).

    The filter of the as-built LQG (:class:`busuq.controllers.lq.LQG`,
    :func:`busuq.controllers.linear.kalman_filter`) for the policy's bus
    (:func:`busuq.controllers.realism.design_bus`: its actuator lag and delay, each
    sensor's noise; with leaky corner velocities the 12 sensors without them), designed at
    the nominal mass: ``z_post = z + L (y - C z)``, ``z' = F z_post + B [s, u]`` with the
    actuator's states ``s`` tracked from the policy's own commands
    (:class:`busuq.controllers.linear.ActuatorTracker`; the rest command at an episode's
    start) and ``u`` the force they ask for: active the command ``a F_max``; semi-active the
    force beyond the softest damper the commanded coefficient gives at the estimated
    extension rates (the model's dampers at ``c_min``, the lagged state that force at
    the tracked coefficient). The posterior ``z_post`` (22 values: the bus's state and the
    road under the wheels relative to the road's plane) is the feature: what the sensors'
    history says of the state the teacher acts on, filtered by the model, which a few
    noisy frames do not give.

    Args:
        settings: the policy's :class:`~busuq.envs.settings.EnvSettings`.
        nominal_mass_kg: the design mass of the filter.
    """

    def __init__(self, settings: Any, nominal_mass_kg: float) -> None:
        from busuq.controllers.linear import ActuatorTracker, discrete_model, kalman_filter
        from busuq.controllers.lq import LQG
        from busuq.controllers.realism import design_bus
        from busuq.envs.episode import rest_command
        from busuq.envs.mjcf import corner_geometry

        _, bus = design_bus(settings, None)
        params = settings.bus_params()
        self.semi = settings.action_mode == "semi_active"
        self.c0, self.c1 = (float(c) for c in settings.damping_range_n_s_per_m)
        self.fmax = float(settings.max_active_force_n)
        dt = float(settings.control_period_s)
        damping = np.full(4, self.c0) if self.semi else None
        model = discrete_model(params, float(nominal_mass_kg), dt, damping,
                               actuator_time_constant_s=bus.actuator_time_constant_s,
                               actuator_delay_steps=bus.actuator_delay_steps)
        xs, ys = corner_geometry(params)
        jac = np.stack([np.ones(4), ys, xs], axis=1)
        channels = (np.arange(20) if bus.velocity_leak_time_constant_s is None
                    else LQG.UNINTEGRATED_CHANNELS)
        floor = np.repeat(np.asarray(LQG.SENSOR_SCALE) * 0.01, 4)
        noise = np.repeat([bus.accel_noise_std_mps2, bus.deflection_noise_std_m, 0.0,
                           bus.wheel_accel_noise_std_mps2, 0.0], 4)
        self.kf = kalman_filter(model, jac, road_rate_std_mps=0.05, accel_noise_std_mps2=0.5,
                                sensor_std=np.hypot(noise, floor)[channels],
                                channels=channels)
        self.channels = np.asarray(channels)
        self.rate_map = model.jacobian @ self.kf.T[7:14]  # (4, 22): z -> extension rates
        self.tracker = ActuatorTracker(bus.actuator_time_constant_s, bus.actuator_delay_steps,
                                       dt, rest=float(rest_command(settings)[0]))
        self.n = self.kf.T.shape[1]
        self.z = np.zeros((0, self.n))
        self.post = np.zeros((0, self.n))

    def resize(self, n: int) -> None:
        self.z = np.zeros((n, self.n))
        self.post = np.zeros((n, self.n))
        self.tracker.reset_rows(np.ones(n, dtype=bool))

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        self.z[rows] = 0.0
        self.post[rows] = 0.0
        self.tracker.reset_rows(rows)

    def update(self, sensors: NDArray) -> NDArray:
        """The posterior ``(n, 22)`` of this step's 20 sensors ``(n, 20)``."""
        y = sensors[:, self.channels]
        self.post = self.z + (y - self.z @ self.kf.Cy.T) @ self.kf.L.T
        return self.post

    def act(self, actions: NDArray) -> None:
        """Predict the next step with the actions ``(n, 4)`` applied at this one."""
        a = np.asarray(actions, np.float64)
        st = self.tracker.state
        if self.semi:
            c = self.c0 + 0.5 * (a + 1.0) * (self.c1 - self.c0)
            rate = self.post @ self.rate_map.T
            u = -(c - self.c0) * rate
            s = -(st - self.c0) * np.tile(rate, st.shape[1] // 4) if st.shape[1] else st
            command = c
        else:
            u = a * self.fmax
            s = st
            command = u
        self.z = self.post @ self.kf.F.T + np.concatenate([s, u], axis=1) @ self.kf.Bf.T
        if self.tracker.n_states:
            self.tracker.advance(command)


class HeaveObserver:
    """Recursive least squares on the body's heave equation, per row (an online mass cue).

    The heave acceleration obeys ``m z'' = sum_i (spring_i + damper_i + actuator_i)``;
    with the air springs' stiffness roughly proportional to the load (their static
    pressure carries it), ``z'' = th_f dbar_f + th_r dbar_r + th_u U / m_nom`` with
    ``dbar`` the mean front and rear deflections, ``U`` the sum of the forces the policy
    knows (its actuators' ``a F_max`` and the passive dampers ``-c d'`` in active mode, its
    dampers ``-c(a) d'`` in semi-active mode) and ``th_u = m_nom / m``. Each step fits
    ``th`` by exponentially weighted RLS (forgetting factor ``lam``) on the period just
    ended: the heave part of the mean mount accelerations (least squares through the mount
    geometry), the means of the deflections and rates at its two ends, the action held
    over it. Started at ``th = (0, 0, 1)`` with covariance ``p0 I`` at each episode.

    Args:
        corner_x_m, corner_y_m: ``(4,)`` mount positions from the CG, m.
        action_mode: ``"semi_active"`` or ``"active"``.
        damping_range_n_s_per_m: the damper's range (semi-active).
        passive_damping_n_s_per_m: ``(4,)`` the bus's dampers (active mode).
        max_active_force_n: ``F_max``.
        nominal_mass_kg: ``m_nom``.
        lam: forgetting factor in (0, 1].
        p0: initial covariance.
    """

    def __init__(self, corner_x_m: NDArray, corner_y_m: NDArray, action_mode: str,
                 damping_range_n_s_per_m: tuple[float, float],
                 passive_damping_n_s_per_m: NDArray, max_active_force_n: float,
                 nominal_mass_kg: float, lam: float = 0.9995, p0: float = 10.0) -> None:
        jac = np.stack([np.ones(4), np.asarray(corner_y_m, float),
                        np.asarray(corner_x_m, float)], axis=1)
        self.heave = np.linalg.pinv(jac)[0]  # (4,) mount accelerations -> heave
        self.active = action_mode == "active"
        self.c0, self.c1 = (float(v) for v in damping_range_n_s_per_m)
        self.c_pass = np.asarray(passive_damping_n_s_per_m, float)
        self.fmax = float(max_active_force_n)
        self.m_nom = float(nominal_mass_kg)
        self.lam = float(lam)
        self.p0 = float(p0)
        self.theta = np.zeros((0, 3))
        self.P = np.zeros((0, 3, 3))

    def resize(self, n: int) -> None:
        self.theta = np.tile([0.0, 0.0, 1.0], (n, 1))
        self.P = np.tile(self.p0 * np.eye(3), (n, 1, 1))

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        self.theta[rows] = (0.0, 0.0, 1.0)
        self.P[rows] = self.p0 * np.eye(3)

    def update(self, accel: NDArray, defl: NDArray, rate: NDArray, defl_prev: NDArray,
               rate_prev: NDArray, action: NDArray, fresh: NDArray[np.bool_]) -> NDArray:
        """One RLS step per row (rows with ``fresh`` True skip it: no period has ended);
        returns the ``(n, 3)`` features ``th``."""
        d = 0.5 * (defl + defl_prev)
        v = 0.5 * (rate + rate_prev)
        if self.active:
            u = action * self.fmax - self.c_pass * v
        else:
            c = self.c0 + 0.5 * (action + 1.0) * (self.c1 - self.c0)
            u = -c * v
        phi = np.stack([d[:, :2].mean(1) / 0.01, d[:, 2:].mean(1) / 0.01,
                        u.sum(1) / self.m_nom], axis=1)
        y = accel @ self.heave
        P, th = self.P, self.theta
        Pphi = np.einsum("nij,nj->ni", P, phi)
        den = self.lam + np.einsum("ni,ni->n", phi, Pphi)
        gain = Pphi / den[:, None]
        err = y - np.einsum("ni,ni->n", phi, th)
        ok = ~fresh
        th_new = th + gain * err[:, None]
        P_new = (P - np.einsum("ni,nj->nij", gain, Pphi)) / self.lam
        self.theta = np.where(ok[:, None], th_new, th)
        self.P = np.where(ok[:, None, None], P_new, P)
        return self.theta


def _build_network(n_in: int, hidden: tuple[int, ...], n_out: int) -> Any:
    import torch
    from torch import nn

    class Net(nn.Module):
        """``y = W x + b + MLP(x)`` on standardised features (buffers: their mean, std)."""

        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("feature_mean", torch.zeros(n_in))
            self.register_buffer("feature_std", torch.ones(n_in))
            self.linear = nn.Linear(n_in, n_out)
            layers: list[nn.Module] = []
            k = n_in
            for h in hidden:
                layers += [nn.Linear(k, h), nn.Tanh()]
                k = h
            layers.append(nn.Linear(k, n_out))
            self.mlp = nn.Sequential(*layers)
            with torch.no_grad():  # start near the linear part
                self.mlp[-1].weight.mul_(0.1)
                self.mlp[-1].bias.zero_()

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            # standardised, and bounded where a state lies far outside the training data
            z = torch.clamp((x - self.feature_mean) / self.feature_std, -Z_LIMIT, Z_LIMIT)
            return self.linear(z) + self.mlp(z)

    return Net()


class LearnedPolicy:
    """A learned policy: features with a per-row state, then the network (module docstring).

    Args:
        config: the policy's configuration (``env_kwargs``: :func:`policy_env_kwargs`;
            ``features``: a :class:`FeatureSpec` as a dict; ``hidden``: the MLP's widths;
            ``geometry``: ``wheelbase_m``, ``min_speed_mps``, ``preview_distances_m``).
        state_dict: the network's weights (``None``: freshly initialised, for training).
    """

    def __init__(self, config: dict[str, Any], state_dict: dict[str, Any] | None = None) -> None:
        import torch

        from busuq.envs.episode_reference import observation_layout

        self.config = config
        kw = policy_env_kwargs(config["env_kwargs"])
        self.spec = FeatureSpec(**config["features"])
        self.action_mode = kw.get("action_mode", "semi_active")
        preview = kw.get("preview", "none")
        layout_kw: dict[str, Any] = {}
        if preview != "none":
            layout_kw = {"preview": preview, "preview_points": int(kw.get("preview_points", 10))}
        try:
            self.layout = observation_layout(False, bool(kw.get("observe_mass")), **layout_kw)
        except TypeError:  # an env without road preview
            if layout_kw:
                raise ValueError(f"preview={preview!r}: this busuq's env has no road "
                                 "preview") from None
            self.layout = observation_layout(False, bool(kw.get("observe_mass")))
        bad = sorted(set(self.layout) & set(PRIVILEGED_ENTRIES))
        if bad:  # pragma: no cover - policy_env_kwargs refuses the settings first
            raise ValueError(f"a learned policy may not observe {bad}")
        self.obs_dim = max(s.stop for s in self.layout.values())
        self._sensors = sensor_columns(self.layout)
        geo = config.get("geometry", {})
        self.memory: RoadMemory | RoadMap | None = None
        if preview != "none" and self.spec.road_points:
            args = (np.asarray(geo["preview_distances_m"], float), float(geo["wheelbase_m"]),
                    float(kw.get("control_period_s", 0.01)), float(geo["min_speed_mps"]))
            if self.spec.road_map:
                self.memory = RoadMap(*args, float(geo.get("preview_latency_s", 0.0)))
            else:
                self.memory = RoadMemory(*args)
            n_pts = self.spec.road_points
            s = np.arange(n_pts) * self.spec.road_step_s
            self._road_t = s
        self.observer: HeaveObserver | None = None
        if self.spec.mass_observer:
            self.observer = HeaveObserver(
                np.asarray(geo["corner_x_m"], float), np.asarray(geo["corner_y_m"], float),
                self.action_mode, tuple(kw.get("damping_range_n_s_per_m", (1_000.0, 30_000.0))),
                np.asarray(geo["passive_damping_n_s_per_m"], float),
                float(kw.get("max_active_force_n", 5_000.0)), float(geo["nominal_mass_kg"]))
        self.state_observer: StateObserver | None = None
        if self.spec.state_observer:
            from busuq.envs.settings import EnvSettings

            settings = EnvSettings.from_kwargs(**{k: tuple(v) if isinstance(v, list) else v
                                                  for k, v in kw.items()})
            self.state_observer = StateObserver(settings, float(geo["nominal_mass_kg"]))
        self.n_features = self._feature_count()
        self.hidden = tuple(int(h) for h in config.get("hidden", (256, 256)))
        with torch.random.fork_rng(devices=[]):  # the caller's torch RNG stays as it was
            torch.manual_seed(int(config.get("init_seed", 0)))
            self.net = _build_network(self.n_features, self.hidden, 4)
        if state_dict is not None:
            self.net.load_state_dict(state_dict)
        self.net.eval()
        self._n = -1

    # ----------------------------------------------------------------- structure
    def _feature_count(self) -> int:
        sp = self.spec
        n = 20 * sp.sensor_history + 4 * sp.action_history
        if self.memory is not None:
            n += 4 * sp.road_points + 1
        if sp.mass_observer:
            n += 3
        if self.state_observer is not None:
            n += self.state_observer.n
        if sp.mass_estimate:
            if "mass_estimate_kg" not in self.layout:
                raise ValueError("features.mass_estimate needs an env with observe_mass=True")
            n += 1
        return n

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The env keywords of the policy's observation and action (no privileged entry)."""
        return policy_env_kwargs(self.config["env_kwargs"])

    @property
    def observation_space(self) -> Any:
        """The ``Box`` of the observations it takes (the env of :attr:`env_kwargs`)."""
        from gymnasium import spaces

        from busuq.envs.settings import EnvSettings

        kw = self.env_kwargs
        s = EnvSettings.from_kwargs(**{k: tuple(v) if isinstance(v, list) else v
                                       for k, v in kw.items()})
        from busuq.envs.episode import EpisodeCore, make_bus

        core = EpisodeCore(s, make_bus(s, visual=False), 1)
        high = core.obs_high.astype(np.float32)
        return spaces.Box(-high, high, dtype=np.float32)

    @property
    def action_space(self) -> Any:
        """The ``Box`` of its actions: the env's normalised ``[-1, 1]^4`` (FL, FR, RL, RR;
        semi-active: the damper coefficients, active: the forces)."""
        from gymnasium import spaces

        return spaces.Box(-1.0, 1.0, (4,), np.float32)

    # ----------------------------------------------------------------- state
    def _resize(self, n: int) -> None:
        sp = self.spec
        self._last_obs = np.zeros((n, self.obs_dim))
        self._frames = np.zeros((n, sp.sensor_history, 20), np.float32)
        self._actions = np.zeros((n, max(sp.action_history, 1), 4), np.float32)
        if self.memory is not None:
            self.memory.resize(n)
        if self.observer is not None:
            self.observer.resize(n)
        if self.state_observer is not None:
            self.state_observer.resize(n)
        self._n = n

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        """Forget the history of ``rows`` ``(n,)`` (a new episode)."""
        self._last_obs[rows] = 0.0
        self._frames[rows] = 0.0
        self._actions[rows] = 0.0
        if self.memory is not None:
            self.memory.reset_rows(rows)
        if self.observer is not None:
            self.observer.reset_rows(rows)
        if self.state_observer is not None:
            self.state_observer.reset_rows(rows)

    def remember_actions(self, actions: NDArray) -> None:
        """Record the actions ``(n, 4)`` applied at this step (training: the executed ones)."""
        self._actions = np.roll(self._actions, 1, axis=1)
        self._actions[:, 0] = actions
        if self.state_observer is not None:
            self.state_observer.act(actions)

    def features(self, obs: NDArray, episode_start: NDArray | None = None) -> NDArray:
        """Advance the history with ``obs`` ``(n, obs_dim)`` and return the ``(n, F)`` features.

        Call once per env step, before :meth:`remember_actions`. A non-finite entry (a lost
        reading) is replaced by that entry's last finite value in the row's episode (0
        before the first): the last good frame is held.
        """
        o = np.asarray(obs, np.float64)
        if o.ndim != 2 or o.shape[1] != self.obs_dim:
            raise ValueError(f"observation has shape {o.shape}; this policy takes "
                             f"(n, {self.obs_dim}) (entries {list(self.layout)})")
        n = o.shape[0]
        if episode_start is not None:
            episode_start = np.broadcast_to(np.asarray(episode_start, bool).reshape(-1), (n,))
        starts = episode_starts(o, self._sensors, episode_start)
        if n != self._n:
            self._resize(n)
            starts[:] = True
        if starts.any():
            self.reset_rows(starts)
        lost = ~np.isfinite(o)
        if lost.any():  # hold the last good value of every lost entry
            o = np.where(lost, self._last_obs, o)
        self._last_obs = o
        sp = self.spec
        self._frames = np.roll(self._frames, 1, axis=1)
        self._frames[:, 0] = o[:, self._sensors]
        parts = [self._frames.reshape(n, -1)]
        if sp.action_history:
            parts.append(self._actions[:, :sp.action_history].reshape(n, -1))
        if self.memory is not None:
            parts += list(self._road_features(o))
        if self.observer is not None:
            f0, f1 = self._frames[:, 0], self._frames[:, 1]
            parts.append(self.observer.update(f0[:, 0:4], f0[:, 4:8], f0[:, 8:12], f1[:, 4:8],
                                              f1[:, 8:12], self._actions[:, 0], starts))
        if self.state_observer is not None:
            parts.append(self.state_observer.update(o[:, self._sensors]))
        if sp.mass_estimate:
            parts.append(o[:, self.layout["mass_estimate_kg"]])
        return np.concatenate(parts, axis=1).astype(np.float32)

    def _road_features(self, o: NDArray) -> tuple[NDArray, NDArray]:
        mem = self.memory
        assert mem is not None
        p = mem.x.size
        pv = np.stack([o[:, self.layout["preview_left_m"]],
                       o[:, self.layout["preview_right_m"]]], axis=1)  # (n, 2, P)
        assert pv.shape[2] == p
        v = o[:, self.layout["speed_mps"]][:, 0]
        if isinstance(mem, RoadMap):
            mem.push(pv, v)
        else:
            mem.push(pv)
        xs = v[:, None] * self._road_t[None, :]  # (n, Q) distance covered by then
        x_rel = np.stack([xs, xs], axis=1)  # front wheels of the left, right track
        front = mem.heights(pv, v, x_rel)
        rear = mem.heights(pv, v, x_rel - mem.L)
        # FL, FR, RL, RR
        grid = np.stack([front[:, 0], front[:, 1], rear[:, 0], rear[:, 1]], axis=1)
        return grid.reshape(o.shape[0], -1), v[:, None]

    # ----------------------------------------------------------------- acting
    def forward(self, feats: NDArray) -> NDArray[np.float32]:
        """Actions ``(n, 4)`` in [-1, 1] for features ``(n, F)`` (no state change)."""
        import torch

        with torch.no_grad(), one_torch_thread():
            y = self.net(torch.as_tensor(feats, dtype=torch.float32))
        return np.clip(y.numpy(), -1.0, 1.0).astype(np.float32)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], None]:
        """SB3's signature: actions for one observation ``(dim,)`` or a batch ``(n, dim)``.

        The history is kept inside the policy (``state`` is not used and None is
        returned); call once per env step, with ``episode_start`` where episodes begin.
        """
        o, starts, single = as_batch(observation, episode_start, np.float32)
        a = self.forward(self.features(o, starts))
        self.remember_actions(a)
        return (a[0] if single else a), None


def feature_scaling(x: NDArray) -> tuple[NDArray, NDArray]:
    """``(mean, std)`` of features ``(m, F)``: the std at least 5 % of the RMS (and 1e-9)."""
    x = np.asarray(x, np.float64)
    mean = x.mean(0)
    std = x.std(0)
    rms = np.sqrt(np.mean(x * x, axis=0))
    return mean.astype(np.float32), np.maximum(std, np.maximum(0.05 * rms, 1e-9)).astype(
        np.float32)


def policy_config(env_kwargs: dict[str, Any], features: FeatureSpec,
                  hidden: tuple[int, ...] = (128, 128), init_seed: int = 0) -> dict[str, Any]:
    """The config of a new (untrained) learned policy for an env's keywords.

    ``env_kwargs`` are reduced to the policy's own (:func:`policy_env_kwargs`, which refuses
    privileged settings); the geometry its features need (wheelbase, mounts, the bus's
    dampers, the preview positions) comes from the env's bus parameters.
    """
    from busuq.controllers.scheduling import NOMINAL_MASS_KG
    from busuq.envs.mjcf import corner_geometry
    from busuq.envs.settings import EnvSettings, preview_distances_m

    kw = policy_env_kwargs(env_kwargs)
    s = EnvSettings.from_kwargs(**{k: tuple(v) if isinstance(v, list) else v
                                   for k, v in env_kwargs.items()})
    params = s.bus_params()
    cx, cy = corner_geometry(params)
    dist = [float(x) for x in preview_distances_m(s)]
    geometry = {
        "wheelbase_m": float(params.wheelbase_m), "corner_x_m": cx.tolist(),
        "corner_y_m": cy.tolist(),
        "passive_damping_n_s_per_m": [float(params.front.damper.damping_n_s_per_m)] * 2
        + [float(params.rear.damper.damping_n_s_per_m)] * 2,
        "nominal_mass_kg": NOMINAL_MASS_KG, "min_speed_mps": float(s.speed_range_mps[0]),
        "preview_distances_m": dist,
    }
    if s.preview_latency_applied_s > 0.0:  # (earlier configs have none: no latency)
        geometry["preview_latency_s"] = float(s.preview_latency_applied_s)
    return {"env_kwargs": kw, "features": spec_dict(features),
            "hidden": [int(h) for h in hidden], "init_seed": int(init_seed),
            "geometry": geometry}


def save_learned_policy(policy: LearnedPolicy, out: str | Path,
                        extra: dict[str, Any] | None = None) -> Path:
    """Write ``out/config.json`` and ``out/policy.pt`` (atomically); returns ``out``."""
    import torch

    from busuq.utils.atomic import atomic_path, nan_to_none, write_json

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = {**policy.config, **(extra or {})}
    config["format"] = FORMAT
    config["n_features"] = policy.n_features
    with atomic_path(out / "policy.pt", suffix=".pt") as tmp:
        torch.save({k: v.detach().clone() for k, v in policy.net.state_dict().items()}, tmp)
        # the config names its weights: a stop between the two files is detected on load
        config["policy_sha256"] = _sha256(Path(tmp))
    write_json(out / "config.json", nan_to_none(config))  # strict JSON: NaN as null
    return out


def is_learned_policy(path: str | Path) -> bool:
    """True if ``path`` is a folder holding a learned policy (``config.json`` + ``policy.pt``)."""
    p = Path(path)
    return p.is_dir() and (p / "policy.pt").is_file() and (p / "config.json").is_file()


def load_learned_policy(path: str | Path, *, allow_incomplete: bool = False) -> LearnedPolicy:
    """Load a learned policy folder (``config.json`` + ``policy.pt``).

    Args:
        path: the folder.
        allow_incomplete: load a run whose training stopped before its last iteration
            (``--max-wall-s``, an interrupt); its config's ``training.complete`` is false
            (the caller should say so).

    Raises:
        FileNotFoundError: the folder or either file is missing.
        ValueError: a file that is not what a learned policy's is (each message names the
            file, the field and what was expected): ``config.json`` not a JSON object of
            format ``busuq.learned``, a missing or malformed field (``env_kwargs``,
            ``features``, ``hidden``, ``geometry``, ``n_features``), weights that are not a
            torch ``state_dict`` or do not fit the network the config describes, weights
            the config does not name (``policy_sha256``), or an incomplete training run.
    """
    import torch

    p = Path(path)
    if p.is_file():
        raise ValueError(f"{p}: a file; a learned policy is its folder ({p.parent}, with "
                         f"config.json and policy.pt)")
    for name in ("config.json", "policy.pt"):
        if not (p / name).is_file():
            raise FileNotFoundError(f"no {name} in {p} (a learned policy folder)")
    cfg_path, pt_path = p / "config.json", p / "policy.pt"
    config = read_json(cfg_path)
    _check_config(config, cfg_path)
    digest = _sha256(pt_path)
    if config.get("policy_sha256") != digest:
        raise ValueError(f"{pt_path} (sha256 {digest[:12]}...) is not the weights "
                         f"{cfg_path} names (policy_sha256="
                         f"{str(config.get('policy_sha256'))[:12]}...): an interrupted save "
                         f"or files from two runs")
    training = config.get("training", {})
    if training.get("complete") is False and not allow_incomplete:
        raise ValueError(f"{p} is an incomplete training run (iterations_done="
                         f"{training.get('iterations_done')} of {training.get('iterations')}); "
                         f"finish it with busuq train ... --resume, or evaluate it as it is "
                         f"with --allow-incomplete")
    try:
        state = torch.load(pt_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or corrupt file: zip, pickle or torch errors
        raise ValueError(f"{pt_path}: not a readable torch state_dict "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor)
                                              for v in state.values()):
        raise ValueError(f"{pt_path}: holds a {type(state).__name__}; expected a torch "
                         f"state_dict (tensors by name)")
    try:
        policy = LearnedPolicy(config)
    except (KeyError, TypeError, IndexError) as exc:
        raise ValueError(f"{cfg_path}: does not describe a learned policy "
                         f"({type(exc).__name__}: {exc})") from None
    except ValueError as exc:
        raise ValueError(f"{cfg_path}: {exc}") from None
    if int(config["n_features"]) != policy.n_features:
        raise ValueError(f"{cfg_path}: n_features={config['n_features']} but its "
                         f"features give {policy.n_features}")
    try:
        policy.net.load_state_dict(state)
    except RuntimeError as exc:  # missing, unexpected or differently shaped tensors
        first = "; ".join(line.strip() for line in str(exc).splitlines()[1:3])
        raise ValueError(f"{pt_path}: the weights do not fit the network {cfg_path} "
                         f"describes (hidden={config['hidden']}, n_features="
                         f"{config['n_features']}): {first[:300]}") from None
    return policy


def _check_config(config: Any, path: Path) -> None:
    """The fields of a learned policy's config, each with what it must be (ValueError naming
    the file and the field)."""
    if not isinstance(config, dict):
        raise ValueError(f"{path}: a JSON {type(config).__name__}; expected a JSON object "
                         f"with format {FORMAT!r}")
    if config.get("format") != FORMAT:
        raise ValueError(f"{path}: format={config.get('format')!r} is not {FORMAT!r}")
    for field in ("env_kwargs", "features", "geometry"):
        if not isinstance(config.get(field), dict):
            what = "missing" if field not in config else f"a {type(config[field]).__name__}"
            raise ValueError(f"{path}: field {field!r} is {what}; expected a JSON object "
                             f"(the policy's {_FIELDS[field]})")
    hidden = config.get("hidden")
    if not isinstance(hidden, list) or not hidden:
        raise ValueError(f"{path}: field 'hidden'={hidden!r}; expected a non-empty list of "
                         f"layer widths (integers >= 1)")
    try:
        for i, h in enumerate(hidden):
            check_count(f"hidden[{i}]", h, 1, 100_000)
        check_count("n_features", config.get("n_features"), 1)
        FeatureSpec(**config["features"])
    except TypeError as exc:  # a feature field FeatureSpec does not have
        raise ValueError(f"{path}: field 'features': {exc}; allowed fields "
                         f"{sorted(FeatureSpec.__dataclass_fields__)}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    from busuq.envs.settings import EnvSettings

    try:
        EnvSettings.from_kwargs(**{k: tuple(v) if isinstance(v, list) else v
                                   for k, v in config["env_kwargs"].items()})
    except (TypeError, ValueError) as exc:  # TypeError: a keyword the env does not have
        raise ValueError(f"{path}: field 'env_kwargs': {exc}") from None
    if not isinstance(config.get("policy_sha256"), str):
        raise ValueError(f"{path}: field 'policy_sha256' is missing; expected the sha256 of "
                         f"policy.pt (a saved policy names its weights)")


_FIELDS = {"env_kwargs": "env keywords", "features": "feature definition",
           "geometry": "bus geometry"}


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def spec_dict(spec: FeatureSpec) -> dict[str, Any]:
    """A :class:`FeatureSpec` as the JSON-able dict of a config."""
    return asdict(spec)
