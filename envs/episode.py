"""The episode logic of ``BusAirSuspension-v0``, shared by the single and the vector env.

:func:`make_bus` builds the env's MuJoCo model from its settings. :class:`EpisodeCore` does,
for ``n`` buses (rows), everything that is not physics: the episode draws (mass, road class,
speed, road), the controls an action sets, the observation, the reward terms, termination
and truncation. The single env (:class:`~busuq.envs.bus_env.BusAirSuspensionEnv`) is one
row, the native vector env (:class:`~busuq.envs.vector_env.BusAirSuspensionVectorEnv`)
``n`` rows, so both give the same numbers for the same seeds.

The per-step arithmetic runs in C (``envs/_episode.c`` through
:class:`~busuq.envs.episode_native.NativeCore`); its specification is the plain NumPy step of
:mod:`busuq.envs.episode_reference`, which a test checks it against step by step.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from busuq.envs.episode_native import NativeCore
from busuq.envs.episode_native import address as _addr
from busuq.envs.episode_reference import (
    REWARD_TERMS,
    full_state_extras,
    leaky_integral,
    observation_high,
    observation_layout,
)
from busuq.envs.iso2631 import wk_zoh
from busuq.envs.mjcf import ActuatorLag, tyre_preload
from busuq.envs.model import BusModel, SimulationDiverged
from busuq.envs.params import MASS_RANGE_KG
from busuq.envs.roads import ISO8608_GD_N0_M3, BumpRoad, iso8608_roads
from busuq.envs.routes import RouteRun
from busuq.envs.settings import MAP_UNKNOWN_STD_M, EnvSettings, MassSource, preview_distances_m
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = [
    "ACTIVE_ACTUATOR_GROUP",
    "PREVIEW_BIAS_SPAWN_KEY",
    "PREVIEW_NOISE_SPAWN_KEY",
    "RESET_WARNINGS",
    "SENSOR_NOISE_FIELDS",
    "SENSOR_NOISE_KINDS",
    "SENSOR_NOISE_SPAWN_KEY",
    "EpisodeCore",
    "actuator_lag",
    "check_finite_state",
    "load_actions",
    "make_bus",
    "preview_bias",
    "preview_noise",
    "raise_bad_action",
    "rest_command",
    "sensor_noise",
]

#: Actuator group of the active force actuators in the env's model (disabled in
#: ``semi_active`` mode).
ACTIVE_ACTUATOR_GROUP = 3


def rest_command(settings: EnvSettings) -> NDArray[np.float64]:
    """The actuators' command at rest, ``(4,)``: what they apply before an episode's first
    command has arrived (the delay's FIFO and the lag start there).

    Semi-active: the bus's passive damper coefficients (the ``damping_n_s_per_m`` of
    ``params``) within ``damping_range_n_s_per_m``, N s/m; active: 0 N.
    """
    if settings.action_mode != "semi_active":
        return np.zeros(4)
    p = settings.bus_params()
    c = np.array([p.front.damper.damping_n_s_per_m] * 2 + [p.rear.damper.damping_n_s_per_m] * 2)
    return np.clip(c, *settings.damping_range_n_s_per_m)


def actuator_lag(settings: EnvSettings) -> ActuatorLag | None:
    """The lag of the env's controlled actuators, or None (``actuator_time_constant_s = 0``
    and no force-rate limit: the command applies at once)."""
    tau, rate = settings.actuator_time_constant_s, settings.max_force_rate_n_per_s
    if tau == 0.0 and rate is None:
        return None
    rest = tuple(float(v) for v in rest_command(settings))
    if settings.action_mode == "semi_active":
        return ActuatorLag("damper", tau, None, tuple(settings.damping_range_n_s_per_m), rest)
    f = settings.max_active_force_n
    return ActuatorLag("active", tau, rate, (-f, f), rest)


def make_bus(settings: EnvSettings, *, visual: bool = True) -> BusModel:
    """The env's :class:`BusModel`: the settings' timestep and actuator lag, the W_k comfort
    filter at the physics step, unused MuJoCo stages off.

    ``visual=False`` builds the physics alone (no geoms, sites, camera or light: same ids
    and trajectories, a cheaper step), for the vector env, which does not render.

    The bus has no constraints (no contacts, limits or equalities: the tyres are springs),
    so disabling MuJoCo's constraint stage changes no number and saves its fixed cost; it
    has no passive springs or dampers either (air springs, dampers and tyres are
    actuators), so the passive spring and damper stages are off too (what each saves:
    docs/env.md, measured by ``benchmarks/bench_env.py``).
    In ``semi_active`` mode the four active force actuators (always zero force there) are
    put in :data:`ACTIVE_ACTUATOR_GROUP` and that group is disabled
    (``opt.disableactuator``), which again changes no number.
    """
    bus = BusModel(settings.bus_params(), visual=visual, lag=actuator_lag(settings),
                   wk_filter=True)
    m = bus.model
    if m.neq or m.jnt_limited.any() or m.tendon_limited.any():
        raise ValueError("the bus model has constraints; the env cannot disable the solver")
    passive = (m.jnt_stiffness, m.dof_damping, m.tendon_stiffness, m.tendon_damping,
               m.actuator_damping)
    if any(np.any(a != 0) for a in passive):
        raise ValueError("the bus model has passive springs or dampers; the env cannot "
                         "disable MuJoCo's passive spring and damper stages")
    bits = mujoco.mjtDisableBit
    m.opt.disableflags |= int(bits.mjDSBL_CONSTRAINT | bits.mjDSBL_SPRING
                              | bits.mjDSBL_DAMPER)
    if settings.action_mode == "semi_active":
        m.actuator_group[bus.index.active] = ACTIVE_ACTUATOR_GROUP
        m.opt.disableactuator |= 1 << ACTIVE_ACTUATOR_GROUP
    return bus


class EpisodeCore:
    """Episode draws, observation, reward and termination for ``n`` buses (rows).

    Physics is not done here: the env owning the core steps MuJoCo (one ``MjData`` or one
    ``mujoco.batch.Batch``) and hands the new state to :meth:`observe`.

    Everything the observation and the reward need is linear in the row vector
    ``S = [qpos (7), qvel (7), qvel_prev (7), road (4), filters (0 or 8), mass_estimate (1),
    wk_act (9)]`` (+ speed and preview with a road preview): ``filters`` are the leaky
    velocity integrators of the as-built sensors (``velocity_leak_time_constant_s > 0``),
    ``wk_act`` the W_k comfort filter's activations as MuJoCo leaves them after a step (the
    filter runs at the physics step, one step behind; the map completes its last step from
    the heave velocity). So one matrix product ``Y = S @ M`` per step gives the
    observation, the deflections, the wheel loads, the weighted acceleration and the
    filters' next states for all rows at once; the sensor noise (drawn per episode) is
    added to the observation's sensor entries. The per-step
    arithmetic (:meth:`controls`, :meth:`observe`) runs in C (``envs/_episode.c`` through
    :class:`~busuq.envs.episode_native.NativeCore`, on this object's arrays, which are therefore
    never reallocated); draws and resets stay in Python. What each step computes is
    specified, one bus and one named quantity at a time, by
    :class:`~busuq.envs.episode_reference.ReferenceEpisode` (tested equal step by step).

    Args:
        settings: validated :class:`EnvSettings`.
        bus: the :class:`BusModel` (its timestep must be ``settings.timestep_s``).
        n: number of rows.
    """

    def __init__(self, settings: EnvSettings, bus: BusModel, n: int) -> None:
        self.s = settings
        self.bus = bus
        self.n = n
        self.mass_source = MassSource(settings.mass_dist, settings.mass_range())
        #: the route (``road="route"``), or None
        self.route = settings.load_route() if settings.road == "route" else None
        ix = bus.index
        nq, nv = bus.model.nq, bus.model.nv
        if nq != 7 or nv != 7:
            raise ValueError(f"the bus model must have 7 dofs, got nq={nq}, nv={nv}")
        self.frame_skip = settings.frame_skip
        self.dt = float(bus.model.opt.timestep) * self.frame_skip
        self.inv_dt = 1.0 / self.dt
        self.horizon = settings.horizon
        self.kt = bus.tyre_stiffness_n_per_m
        self.damper_sl = _as_slice(ix.damper)
        self.active_sl = _as_slice(ix.active)
        self.tyre_sl = _as_slice(ix.tyre)
        self.tyre_act_sl = _as_slice(ix.tyre_act)
        self.c0, self.c1 = settings.damping_range_n_s_per_m
        self.semi = settings.action_mode == "semi_active"
        #: the transport delay, control periods, and the commands at rest
        self.delay_steps = int(settings.actuator_delay_steps)
        self.rest_command = rest_command(settings)
        obs_kw = {"preview": settings.preview, "preview_points": settings.preview_points,
                  "extras": full_state_extras(settings)}
        self.layout = observation_layout(settings.observe_full_state, settings.observe_mass,
                                         **obs_kw)
        self.obs_high = observation_high(settings.observe_full_state, settings.observe_mass,
                                         **obs_kw)
        self.obs_dim = dim = int(self.obs_high.size)
        #: ``(P,)`` preview positions relative to the front axle, m (empty: no preview)
        self.preview_distances_m = preview_distances_m(settings)
        npv = 2 * self.preview_distances_m.size  # left track's P points, then the right's
        if settings.preview == "map":  # and the map's std at them
            npv *= 2
        tau_v = settings.velocity_leak_time_constant_s
        #: the leak factor of the velocity integrators per control period (0: exact)
        self.leak = float(np.exp(-self.dt / tau_v)) if tau_v > 0 else 0.0
        nflt = 8 if tau_v > 0 else 0

        # --- the linear map Y = S @ M
        S_QP, S_QV, S_QVP, S_RD, S_F = 0, 7, 14, 21, 25
        S_M = S_F + nflt
        S_WKA = S_M + 1
        self.ns = S_WKA + 9
        self.s_cols = {"qpos": slice(S_QP, S_QP + 7), "qvel": slice(S_QV, S_QV + 7),
                       "qvel_prev": slice(S_QVP, S_QVP + 7), "road": slice(S_RD, S_RD + 4),
                       "filter": slice(S_F, S_F + nflt), "mass": S_M,
                       "wk_act": slice(S_WKA, S_WKA + 9)}
        if npv:  # the speed and the preview (the row of the speed-and-preview table)
            S_V, S_PV = self.ns, self.ns + 1
            self.ns = S_PV + npv
            self.s_cols.update(speed=S_V, preview=slice(S_PV, S_PV + npv))
        # the full state's extras of the bus as built: the true preview, the applied
        # actuator values, the pending commands (each copied into S by the native core)
        extras = {name: count for name, count, _, _ in obs_kw["extras"]}
        npvt = 2 * extras.get("preview_true_left_m", 0)
        nlag = extras.get("actuator_applied", 0)
        npend = extras.get("actuator_pending", 0)
        for name, count in (("preview_true", npvt), ("lag", nlag), ("pending", npend)):
            self.s_cols[name] = slice(self.ns, self.ns + count)
            self.ns += count
        Y_DEF, Y_NDEF, Y_LOAD, Y_WK, Y_F = dim, dim + 4, dim + 8, dim + 12, dim + 13
        ny = Y_F + nflt
        self.y_cols = {"deflection": slice(Y_DEF, Y_DEF + 4), "check": slice(Y_DEF, Y_WK),
                       "quad": slice(Y_NDEF, Y_WK + 1), "load": slice(Y_LOAD, Y_LOAD + 4),
                       "wk": Y_WK, "filter": slice(Y_F, Y_F + nflt)}
        M = np.zeros((self.ns, ny))
        bd, wd = ix.body_dofs, ix.wheel_dofs
        jac = bus.corner_jacobian  # (4, 3)
        acc = np.zeros((self.ns, 7))  # S -> qacc (mean over the period)
        acc[S_QV + np.arange(7), np.arange(7)] = self.inv_dt
        acc[S_QVP + np.arange(7), np.arange(7)] = -self.inv_dt
        vel = np.zeros((self.ns, 7))
        vel[S_QV + np.arange(7), np.arange(7)] = 1.0
        pos = np.zeros((self.ns, 7))
        pos[S_QP + np.arange(7), np.arange(7)] = 1.0
        road = np.zeros((self.ns, 4))
        road[S_RD + np.arange(4), np.arange(4)] = 1.0
        defl = pos[:, bd] @ jac.T - pos[:, wd]
        corner_v = vel[:, bd] @ jac.T
        rate = corner_v - vel[:, wd]
        if nflt:  # the leaky integrals of the velocity changes over the period
            dv = vel.copy()  # S -> qvel - qvel_prev
            dv[S_QVP + np.arange(7), np.arange(7)] = -1.0
            corner_dv = dv[:, bd] @ jac.T
            flt = np.zeros((self.ns, nflt))
            flt[S_F + np.arange(nflt), np.arange(nflt)] = self.leak
            flt[:, :4] += corner_dv
            flt[:, 4:] += corner_dv - dv[:, wd]
            corner_v, rate = flt[:, :4], flt[:, 4:]
            M[:, Y_F:Y_F + nflt] = flt
        L = self.layout
        M[:, L["corner_accel_mps2"]] = acc[:, bd] @ jac.T
        M[:, L["deflection_m"]] = defl
        M[:, L["deflection_rate_mps"]] = rate
        M[:, L["wheel_accel_mps2"]] = acc[:, wd]
        M[:, L["corner_velocity_mps"]] = corner_v
        if settings.observe_full_state:
            M[:, L["body_qpos"]] = pos[:, bd]
            M[:, L["wheel_qpos_m"]] = pos[:, wd]
            M[:, L["body_qvel"]] = vel[:, bd]
            M[:, L["wheel_qvel_mps"]] = vel[:, wd]
            M[:, L["road_m"]] = road
        if settings.observe_mass:
            M[S_M, L["mass_estimate_kg"]] = 1.0
        if npv:
            M[S_V, L["speed_mps"]] = 1.0
            o_pv = L["preview_left_m"].start  # preview_right_m follows preview_left_m
            M[S_PV + np.arange(npv), o_pv + np.arange(npv)] = 1.0
        for s_name, o_name, count in (("preview_true", "preview_true_left_m", npvt),
                                      ("lag", "actuator_applied", nlag),
                                      ("pending", "actuator_pending", npend)):
            if count:  # (preview_true_right_m follows preview_true_left_m)
                s0, o0 = self.s_cols[s_name].start, L[o_name].start
                M[s0 + np.arange(count), o0 + np.arange(count)] = 1.0
        M[:, Y_DEF:Y_DEF + 4] = defl
        M[:, Y_NDEF:Y_NDEF + 4] = -defl
        M[:, Y_LOAD:Y_LOAD + 4] = (pos[:, wd] - road) * self.kt
        # W_k: y = C x(t), x(t) = Phi x(t - h) + Gamma (v(t) - v(t - h)) / h from the filter's
        # activations [x(t - h), v(t - h)] and the heave (CG) velocity v(t)
        h = float(bus.model.opt.timestep)
        phi, gamma, c_wk = wk_zoh(h)
        M[S_WKA:S_WKA + 8, Y_WK] = c_wk @ phi
        g = float(c_wk @ gamma) / h
        M[S_WKA + 8, Y_WK] = -g
        M[S_QV + bd[0], Y_WK] = g
        self.M = M
        # quadratic reward weights on Y[:, quad] ** 2 * quad_scale -> (comfort, road, travel)
        W = np.zeros((9, 3))
        W[8, 0] = -settings.comfort_weight
        W[4:8, 1] = -settings.road_holding_weight / 4.0
        W[0:4, 2] = -settings.travel_weight / (4.0 * settings.stroke_limit_m**2)
        self.W = W

        # --- per-row episode state
        self.S = np.zeros((n, self.ns))
        self.Y = np.zeros((n, ny))
        self.quad_scale = np.ones((n, 9))
        self.check_thr = np.full((n, 12), settings.stroke_limit_m)
        self.mass_kg = np.zeros(n)
        self.mass_estimate_kg = np.zeros(n)
        self.speed_mps = np.zeros(n)
        self.road_class = np.array(["A"] * n, dtype=object)
        self.road = np.zeros((n, self.horizon + 1, 4))
        #: ``(n, horizon + 1, 2 P)`` per row the road preview of each control step (left
        #: track's P points, then the right's; noise included)
        #: ``(n, horizon + 1, 1 + 2 P)`` per row the speed and the road preview of each
        #: control step (the native core copies a row into ``S[speed, preview]``)
        self.speed_preview = np.zeros((n, self.horizon + 1, npv + 1 if npv else 0))
        self.preview = self.speed_preview[..., 1:]
        #: ``(n,)`` the last step of each row's episode (truncation): the horizon, or the
        #: route's end
        self.end_k = np.full(n, self.horizon, dtype=np.int64)
        #: route mode: ``(n, horizon + 1)`` speed, true and reported position of the front
        #: axle at each control step (held after the route's end); None otherwise
        self.route_tables = ({name: np.zeros((n, self.horizon + 1)) for name in
                              ("speed_mps", "position_m", "position_reported_m")}
                             if self.route is not None else None)
        #: the route map of the map preview (``preview="map"``), or None
        self.route_map = settings.load_route_map() if settings.preview == "map" else None
        #: ``(n, horizon + 1, 2 P)`` the preview's noise (``preview_noise_std_m > 0``), or None
        self.preview_noise_m = (np.zeros((n, self.horizon + 1, npv))
                                if npv and settings.preview_noise_std_m > 0 else None)
        #: ``(n, 2)`` the preview's bias per track (``preview_bias_std_m > 0``), or None
        self.preview_bias_m = (np.zeros((n, 2)) if npv and settings.preview_bias_std_m > 0
                               else None)
        noisy = any(getattr(settings, f) > 0 for f in SENSOR_NOISE_FIELDS)
        #: ``(n, horizon + 1, 12)`` the sensors' raw noise per step (bias included): corner
        #: accelerometers (4), height sensors (4), wheel accelerometers (4)
        #: (:func:`sensor_noise`); None without sensor noise
        self.sensor_noise_raw = np.zeros((n, self.horizon + 1, 12)) if noisy else None
        #: ``(n, horizon + 1, 20)`` what the noise adds to the 20 sensor entries (the
        #: velocity channels: its leaky integral), or None
        self.sensor_noise = np.zeros((n, self.horizon + 1, 20)) if noisy else None
        #: ``(n, delay, 4)`` the commands on their way to the actuators (transport delay)
        self.fifo = np.zeros((n, max(self.delay_steps, 1), 4))
        #: ``(n, horizon + 1, 2 P)`` the true preview of the full state (noise-free, no
        #: latency), with ``full_state_extras``' true preview; else ``(n, 1, 0)``
        self.preview_true = np.zeros((n, self.horizon + 1, npvt) if npvt else (n, 1, 0))
        #: per row the episode's road: ``(ISO 8608 road, bump road or None)``
        self.roads: list[tuple[Any, Any]] = [(None, None)] * n
        self.k = np.zeros(n, dtype=np.int64)
        self.terms = np.zeros((n, len(REWARD_TERMS)))
        self.reward = np.zeros(n)
        self.obs_lo32 = (-self.obs_high).astype(np.float32)
        self.obs_hi32 = self.obs_high.astype(np.float32)
        self._rows = np.arange(n)
        self._energy = -settings.energy_weight / 4.0
        self._penalty = -settings.termination_penalty
        #: rows whose state was not finite after the last :meth:`observe`
        self.nonfinite = 0
        # the per-step arithmetic in C, on these arrays (never reallocated)
        self.native = NativeCore(self)

    def __deepcopy__(self, memo: dict) -> EpisodeCore:
        # the native struct holds this core's array addresses: bind the copy to its own
        new = type(self).__new__(type(self))
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            if k != "native":
                new.__dict__[k] = copy.deepcopy(v, memo)
        new.preview = new.speed_preview[..., 1:]  # a view of the copy's own table
        new.native = NativeCore(new)
        return new

    # ------------------------------------------------------------------ outputs
    def route_info(self, rows: Any = slice(None)) -> dict[str, NDArray[np.float64]]:
        """Route mode: ``speed_mps``, ``position_m`` (true) and ``position_reported_m`` (the
        bus's localisation) of the front axle of ``rows`` now, ``(m,)`` each."""
        idx = self._rows[rows]
        k = np.minimum(self.k[idx], self.horizon)
        return {name: table[idx, k] for name, table in self.route_tables.items()}

    @property
    def wk_accel(self) -> NDArray[np.float64]:
        """W_k-weighted CG acceleration of the last step, ``(n,)``, m/s^2."""
        return self.Y[:, self.y_cols["wk"]]

    @property
    def wheel_load_n(self) -> NDArray[np.float64]:
        """Dynamic wheel loads ``k_t (z_t - q)`` of the last step, ``(n, 4)``, N."""
        return self.Y[:, self.y_cols["load"]]

    @property
    def deflection_m(self) -> NDArray[np.float64]:
        """Suspension deflections of the last step, ``(n, 4)``, m."""
        return self.Y[:, self.y_cols["deflection"]]

    # ------------------------------------------------------------------ episodes
    def draw_episodes(self, rows: Sequence[int], rngs: Sequence[np.random.Generator],
                      options: Sequence[dict[str, Any] | None] | None = None, *,
                      workers: int = 1) -> None:
        """Draw mass, road class, speed and road for each row from its rng; zero its state.

        The sensor noise and the preview's bias and noise come from generators seeded by
        the episode's road seed (:func:`sensor_noise`, :func:`preview_bias`,
        :func:`preview_noise`), not from ``rngs[j]``; the delay's FIFO starts full of
        :func:`rest_command`.

        Row ``rows[j]`` draws from ``rngs[j]`` only, in a fixed order (mass, road class,
        speed, road seed, bump, mass-estimate noise), so its episode does not depend on the
        other rows; the roads are then synthesised together
        (:func:`~busuq.envs.roads.iso8608_roads`, on ``workers`` threads), the same roads
        bit for bit as one at a time. ``options[j]`` may fix ``mass_kg``, ``road_class``,
        ``speed_mps`` (the draws are made all the same, so the random stream does not
        depend on the options).

        With a road preview, the row's preview table (:attr:`preview`) is the road profile
        (bump included) at ``v t_k + x_j`` for every control instant ``t_k`` and preview
        position ``x_j`` (:meth:`preview_table`), plus, with ``preview_noise_std_m > 0``,
        white noise from a generator seeded by the episode's road seed
        (:func:`preview_noise`), so the preview draws nothing from ``rngs[j]``: the random
        stream, and with it every episode, is the same with and without a preview.
        """
        s = self.s
        rows = [int(r) for r in rows]
        opts_list = [None] * len(rows) if options is None else list(options)
        if not len(rows) == len(rngs) == len(opts_list):
            raise ValueError(f"draw_episodes: {len(rows)} rows, {len(rngs)} rngs and "
                             f"{len(opts_list)} options")
        draws = [self._draw(rng, opts or {}) for rng, opts in zip(rngs, opts_list, strict=True)]
        masses, classes, speeds, seeds, bumps, noises = (zip(*draws, strict=True) if draws
                                                         else ((),) * 6)
        wb = self.bus.params.wheelbase_m
        t = np.arange(self.horizon + 1) * self.dt
        if self.route is None:
            roads = iso8608_roads(classes, speeds_mps=speeds, seeds=seeds, wheelbase_m=wb,
                                  length_m=1000.0, dx_m=0.04, ramp_length_m=10.0,
                                  rear_track_offset_m=s.rear_track_offset_m, workers=workers)
        else:  # the route, and each row's run of it (its seed: the speed draw's place)
            roads = [RouteRun(self.route, int(v), dt_s=self.dt) for v in speeds]
        ft0 = tyre_preload(self.bus.params, np.array(masses)) if rows else np.empty((0, 4))
        for j, row in enumerate(rows):
            mass, speed = masses[j], speeds[j]
            bump = None
            if self.route is not None:
                run = roads[j]
                self.end_k[row] = min(self.horizon, run.steps)
                for name in self.route_tables:
                    src = {"speed_mps": run.v_mps, "position_m": run.x_m,
                           "position_reported_m": run.x_reported_m}[name]
                    self.route_tables[name][row] = _held(src, self.horizon + 1)
                table = self.route.wheel_heights(self.route_tables["position_m"][row])
                speed = float(run.v_mps[0])
                classes = list(classes)
                classes[j] = "route"
            else:
                table = roads[j].heights(t)
            if bumps[j] is not None:
                h0, h1 = s.bump_height_range_m
                bump_h, bump_t = bumps[j]
                tb = 1.0 + bump_t * max(s.episode_duration_s - 3.0, 0.0)
                bump = BumpRoad(h0 + (h1 - h0) * bump_h, 0.5, time_s=tb, speed_mps=speed,
                                wheelbase_m=wb)
                table = table + bump.heights(t)
            self.road[row] = table
            self.roads[row] = (roads[j], bump)
            self.mass_kg[row] = mass
            self.mass_estimate_kg[row] = mass + s.mass_noise_std_kg * noises[j]
            self.speed_mps[row] = speed
            self.road_class[row] = classes[j]
            self.quad_scale[row, 4:8] = 1.0 / ft0[j]**2
            self.check_thr[row, 8:12] = ft0[j]
            self.k[row] = 0
            self.S[row] = 0.0
            self.S[row, self.s_cols["road"]] = table[0]
            self.S[row, self.s_cols["mass"]] = self.mass_estimate_kg[row]
            self.fifo[row] = self.rest_command
            self.S[row, self.s_cols["lag"]] = self.rest_command[:self.s_cols["lag"].stop
                                                                 - self.s_cols["lag"].start]
            self.S[row, self.s_cols["pending"]] = np.tile(
                self.rest_command, self.delay_steps)[:self.s_cols["pending"].stop
                                                     - self.s_cols["pending"].start]
            if self.sensor_noise is not None:
                raw = sensor_noise(seeds[j], s)
                self.sensor_noise_raw[row] = raw
                self.sensor_noise[row] = self._noise_entries(raw)
            if self.preview_distances_m.size:
                pv = (self.preview_table(row) if self.route_map is None
                      else self.map_preview_table(row, seeds[j]))
                if self.preview_true.shape[2]:
                    self.preview_true[row] = self.preview_table(row, latency_s=0.0)
                    self.S[row, self.s_cols["preview_true"]] = self.preview_true[row, 0]
                if self.preview_bias_m is not None:
                    bias = s.preview_bias_std_m * preview_bias(seeds[j])
                    self.preview_bias_m[row] = bias
                    pv = pv + np.repeat(bias, pv.shape[1] // 2)
                if self.preview_noise_m is not None:
                    noise = s.preview_noise_std_m * preview_noise(seeds[j], pv.shape)
                    self.preview_noise_m[row] = noise
                    pv = pv + noise
                self.preview[row] = pv
                self.speed_preview[row, :, 0] = (speed if self.route is None
                                                 else self.route_tables["speed_mps"][row])
                self.S[row, self.s_cols["speed"]] = speed
                self.S[row, self.s_cols["preview"]] = pv[0]
            self.Y[row] = self.S[row] @ self.M
            self.terms[row] = 0.0
            self.reward[row] = 0.0

    def _draw(self, rng: np.random.Generator, opts: dict[str, Any]) -> tuple:
        """One row's draws: ``(mass, road_class, speed, road_seed, bump, noise)``.

        ``bump`` is ``(height fraction, time fraction)`` or ``None`` (no bump this episode).
        """
        s = self.s
        allowed = ({"mass_kg", "run"} if self.route is not None
                   else {"mass_kg", "road_class", "speed_mps"})
        unknown = set(opts) - allowed
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: "
                             f"{', '.join(sorted(allowed))}")
        mass = self.mass_source.draw(rng)
        cls_i = int(rng.integers(len(s.road_classes)))
        v0, v1 = s.speed_range_mps
        speed = float(v0 + (v1 - v0) * rng.random())
        road_seed = int(rng.integers(0, 2**63))
        bump_u, bump_h, bump_t = rng.random(), rng.random(), rng.random()
        noise = float(rng.standard_normal())
        if "mass_kg" in opts:
            mass = check_number("options['mass_kg']", opts["mass_kg"], "kg", *MASS_RANGE_KG)
        road_class = s.road_classes[cls_i]
        if "road_class" in opts:
            road_class = check_choice("options['road_class']", opts["road_class"],
                                      tuple(ISO8608_GD_N0_M3))
        if "speed_mps" in opts:
            speed = check_number("options['speed_mps']", opts["speed_mps"], "m/s", 1.0, 40.0)
        bump = (bump_h, bump_t) if bump_u < s.bump_probability else None
        if self.route is not None:  # the run's seed in the speed's place
            run = int(rng.integers(0, 2**63)) if s.run is None else s.run
            if "run" in opts:
                run = check_count("options['run']", opts["run"], 0, 2**63 - 1)
            return mass, "route", run, road_seed, None, noise
        return mass, road_class, speed, road_seed, bump, noise

    def road_heights(self, row: int, t_s: NDArray | float) -> NDArray[np.float64]:
        """Road heights under FL, FR, RL, RR of row ``row``'s episode at times ``t_s``.

        The road the episode's table :attr:`road` samples at the control instants (ISO 8608
        profile plus the bump), at any times (also beyond the horizon).

        Returns:
            ``t_s.shape + (4,)`` heights, m.
        """
        iso, bump = self.roads[row]
        if iso is None:
            raise ValueError(f"row {row} has no episode yet (draw_episodes first)")
        if self.route is not None:
            return self.route.wheel_heights(self.road_position(row, t_s))
        q = iso.heights(t_s)
        return q if bump is None else q + bump.heights(t_s)

    def road_position(self, row: int, t_s: NDArray | float) -> NDArray[np.float64]:
        """Where the front axle of row ``row``'s bus is along its road at times ``t_s``, m.

        ``v t`` on a random road; a route's run: its position (held before its start and
        after its end).
        """
        t = np.asarray(t_s, float)
        if self.route is None:
            return self.speed_mps[row] * t
        run = self.roads[row][0]
        return np.interp(t, run.t_s, run.x_m)

    def road_profile(self, row: int, x_m: NDArray | float) -> NDArray[np.float64]:
        """Left and right track heights of row ``row``'s road at distances ``x_m``.

        ``x`` is along the road from the front wheels' start (front wheels at ``v t``, rear
        wheels at ``v t - L``), any shape; the ISO 8608 profile plus the bump.

        Returns:
            ``x_m.shape + (2,)`` heights, m (left: FL and RL, right: FR and RR).
        """
        iso, bump = self.roads[row]
        if iso is None:
            raise ValueError(f"row {row} has no episode yet (draw_episodes first)")
        if self.route is not None:
            return self.route.profile(x_m, "front")
        q = iso.profile(x_m)
        if bump is not None:  # where it is not 0: on its length
            x = np.asarray(x_m, dtype=float)
            on = (x >= bump.position_m) & (x <= bump.position_m + bump.length_m)
            q[on] += bump.profile(x[on])
        return q

    def preview_table(self, row: int, latency_s: float | None = None) -> NDArray[np.float64]:
        """Row ``row``'s noise-free road preview at every control instant, ``(horizon + 1, 2 P)``.

        Entry ``[k, j]`` (left track) and ``[k, P + j]`` (right track) is the road profile at
        ``v (t_k - tau) + x_j`` (``x_j`` the preview positions :attr:`preview_distances_m`,
        ``v`` the row's speed, ``tau`` the look-ahead camera's ``preview_latency_s``): what
        the camera measured ``tau`` ago at ``x_j`` ahead of the front axle, the height the
        front wheel of that track meets at ``t_k + x_j / v - tau`` (0 before the road
        starts). ``latency_s`` replaces ``tau`` (0: the true road at ``x_j`` now).
        """
        t = np.arange(self.horizon + 1) * self.dt
        lat = self.s.preview_latency_applied_s if latency_s is None else latency_s
        if lat > 0.0:
            t = t - lat
        # by point, then by step: each point's distances increase, which np.interp's
        # search of the profile grid follows (twice as fast as step by step)
        x = self.road_position(row, t) + self.preview_distances_m[:, None]
        q = self.road_profile(row, x)  # (P, horizon + 1, 2)
        return np.concatenate([q[..., 0].T, q[..., 1].T], axis=1)

    def map_preview_table(self, row: int, road_seed: int) -> NDArray[np.float64]:
        """Row ``row``'s map preview at every control instant, ``(horizon + 1, 4 P)``.

        The route map's front-track shape and its std at ``x_map(t_k) + x_j`` (left track's
        P points, right's, then the two stds), where ``x_map`` is the bus's position on the
        map: its true position moved into the map's frame by the map's own frame estimate
        (:meth:`busuq.envs.route_map.RouteMap.frame_error_m`) plus the localisation
        error, a Gauss-Markov process (``map_localisation_std_m``,
        ``map_localisation_time_constant_s``) from the road seed's stream ``(4,)``. Where
        the map has no data the height is 0 and the std :data:`MAP_UNKNOWN_STD_M`.
        """
        s, m = self.s, self.route_map
        x = self.route_tables["position_m"][row]
        x_map = x + m.frame_error_m(x)
        if s.map_localisation_std_m > 0:
            g = np.random.default_rng(np.random.SeedSequence(int(road_seed),
                                                             spawn_key=MAP_LOCALISATION_KEY))
            a = float(np.exp(-self.dt / s.map_localisation_time_constant_s))
            w = g.standard_normal(x.size) * s.map_localisation_std_m
            w[1:] *= np.sqrt(1.0 - a * a)
            from scipy.signal import lfilter

            x_map = x_map + lfilter([1.0], [1.0, -a], w)
        pts = x_map[None, :] + self.preview_distances_m[:, None]  # (P, T)
        parts = []
        for track in (0, 1):
            mean, std = m.lookup(pts, track)
            parts.append((np.nan_to_num(mean, nan=0.0).T,
                          np.where(np.isfinite(std), std, MAP_UNKNOWN_STD_M).T))
        return np.concatenate([parts[0][0], parts[1][0], parts[0][1], parts[1][1]], axis=1)

    def _noise_entries(self, raw: NDArray[np.float64]) -> NDArray[np.float64]:
        """What raw sensor noise ``(T, 12)`` adds to the 20 sensor entries, ``(T, 20)``."""
        out = np.zeros((raw.shape[0], 20))
        L = self.layout
        acc, defl, wheel = raw[:, 0:4], raw[:, 4:8], raw[:, 8:12]
        out[:, L["corner_accel_mps2"]] = acc
        out[:, L["deflection_m"]] = defl
        out[:, L["wheel_accel_mps2"]] = wheel
        if self.leak > 0.0:  # the velocity channels integrate the accelerometers' noise
            out[:, L["corner_velocity_mps"]] = leaky_integral(self.dt * acc, self.leak)
            out[:, L["deflection_rate_mps"]] = leaky_integral(self.dt * (acc - wheel),
                                                              self.leak)
        return out

    def obs_rows(self, rows: Any = slice(None)) -> NDArray[np.float32]:
        """Observations ``(m, dim)`` float32 of ``rows`` from the last map (sensor noise
        included)."""
        y = self.Y[rows, : self.obs_dim]
        if self.sensor_noise is not None:
            idx = self._rows[rows]
            y = y.copy()
            y[..., :20] += self.sensor_noise[idx, np.minimum(self.k[idx], self.horizon)]
        o = y.astype(np.float32)
        return np.clip(o, self.obs_lo32, self.obs_hi32, out=o)

    # ------------------------------------------------------------------ stepping
    def controls(self, a: NDArray[np.float64], ctrl: NDArray[np.float64],
                 rows: NDArray[np.int_] | None = None) -> NDArray[np.float64]:
        """Write dampers / active forces and road slopes of ``rows`` into ``ctrl``.

        ``ctrl[r, damper] = c_min + (a + 1) (c_max - c_min) / 2`` (semi-active) or
        ``ctrl[r, active] = a F_max`` (active), and ``ctrl[r, tyre] = (q(k+1) - q(k)) / dt``
        (the road slope over the step), in native code
        (:class:`~busuq.envs.episode_native.NativeCore`).

        Args:
            a: ``(m, 4)`` normalised actions of those rows (ValueError if NaN or |a| > 1).
            ctrl: ``(n, nu)`` control array of all rows (e.g. a view of the MuJoCo controls;
                float64, contiguous rows).
            rows: the ``m`` rows of the core (default all).

        Returns:
            ``(m, 4)`` road heights at the end of the step (to pin the activations to).
        """
        a = np.ascontiguousarray(a, dtype=np.float64)
        m = a.shape[0] if a.ndim == 2 else -1
        if a.ndim != 2 or a.shape[1] != 4 or (rows is None and m != self.n):
            raise ValueError(f"actions have shape {a.shape}; expected "
                             f"({'len(rows)' if rows is not None else self.n}, 4)")
        nu = self.bus.model.nu
        if (ctrl.dtype != np.float64 or ctrl.ndim != 2 or ctrl.shape != (self.n, nu)
                or ctrl.strides[1] != 8):
            raise TypeError(f"ctrl must be a float64 ({self.n}, {nu}) array with contiguous "
                            "rows")
        r = None
        if rows is not None:
            r = np.ascontiguousarray(rows, dtype=np.int64)
            if r.shape != (m,) or (m and (r.min() < 0 or r.max() >= self.n)):
                raise ValueError(f"rows must be {m} indices in [0, {self.n})")
        q1 = np.empty((m, 4))
        bad = self.native.controls(_addr(a), _addr(ctrl), ctrl.strides[0] // 8,
                                   None if r is None else _addr(r), m, _addr(q1))
        if bad:
            raise_bad_action(a.reshape(-1)[bad - 1])
        return q1

    def road_next(self) -> NDArray[np.float64]:
        """Road heights at the end of every row's current step, ``(n, 4)``, m."""
        return self.road[self._rows, np.minimum(self.k + 1, self.horizon)]

    def observe(self, qpos: NDArray, qvel: NDArray, act: NDArray, road_q: NDArray,
                a: NDArray | None) -> tuple[NDArray[np.float32], NDArray, NDArray, NDArray]:
        """Advance every row's episode by one step given its new state.

        In native code (:class:`~busuq.envs.episode_native.NativeCore`), per row: ``S[qvel_prev] =
        S[qvel]``, ``S[qpos], S[qvel], S[wk_act], S[road] = qpos, qvel, act[W_k], road_q``,
        ``Y = S M``, ``S[filter] = Y[filter]``; the reward terms ``(Y[quad]^2 quad_scale) W``
        (comfort, road holding, travel), ``energy_w sum a^2`` (active), ``-penalty`` if terminated;
        ``terminated = any(Y[check] >= check_thr)``, ``k += 1``,
        ``truncated = k >= horizon and not terminated``; the observation
        ``clip(Y[:dim] + noise, -high, high)`` as float32. :attr:`nonfinite` is the number of
        rows whose new state is not finite (the caller raises).

        Args:
            qpos, qvel: ``(n, 7)`` state after the step (float64, contiguous rows).
            act: ``(n, na)`` MuJoCo's activations after the step (float64, contiguous rows).
            road_q: ``(n, 4)`` road height under each wheel after the step, m.
            a: ``(n, 4)`` the normalised actions applied (for the energy term).

        Returns:
            ``(obs (n, dim) float32, reward (n,), terminated (n,), truncated (n,))``;
            the reward terms are in :attr:`terms` (columns in :data:`REWARD_TERMS` order).
        """
        n = self.n
        na = self.bus.model.na
        for name, x, w in (("qpos", qpos, 7), ("qvel", qvel, 7), ("act", act, na)):
            if x.shape != (n, w) or x.dtype != np.float64 or x.strides[1] != 8:
                raise TypeError(f"{name} must be a float64 ({n}, {w}) array with contiguous "
                                "rows")
        road_q = np.ascontiguousarray(road_q, dtype=np.float64).reshape(n, 4)
        if a is not None:
            a = np.ascontiguousarray(a, dtype=np.float64).reshape(n, 4)
        obs = np.empty((n, self.obs_dim), np.float32)
        terminated = np.empty(n, dtype=bool)
        truncated = np.empty(n, dtype=bool)
        self.nonfinite = self.native.observe(
            _addr(qpos), qpos.strides[0] // 8, _addr(qvel), qvel.strides[0] // 8,
            _addr(act), act.strides[0] // 8, _addr(road_q), None if a is None else _addr(a),
            _addr(obs), _addr(terminated), _addr(truncated))
        return obs, self.reward, terminated, truncated


#: Spawn key of the preview noise's generator below the episode's road seed (the ISO 8608
#: road draws its phases from the road seed itself, spawn key ``()``; its offset rear
#: tracks from ``(5,)``).
PREVIEW_NOISE_SPAWN_KEY: tuple[int, ...] = (1,)
#: Spawn key of the sensors' noise (biases, then the white noise).
SENSOR_NOISE_SPAWN_KEY: tuple[int, ...] = (2,)
#: Spawn key of the preview's per-episode bias.
PREVIEW_BIAS_SPAWN_KEY: tuple[int, ...] = (3,)
#: Spawn key of the map preview's localisation error.
MAP_LOCALISATION_KEY: tuple[int, ...] = (4,)

#: The sensor noise arguments, ``(white noise std, bias std)`` per kind of reading, in the
#: order of the raw noise's columns (corner accelerometers, height sensors, wheel
#: accelerometers; 4 each).
SENSOR_NOISE_KINDS: tuple[tuple[str, str], ...] = (
    ("accel_noise_std_mps2", "accel_bias_std_mps2"),
    ("deflection_noise_std_m", "deflection_bias_std_m"),
    ("wheel_accel_noise_std_mps2", "wheel_accel_bias_std_mps2"),
)
SENSOR_NOISE_FIELDS: tuple[str, ...] = tuple(f for pair in SENSOR_NOISE_KINDS for f in pair)


def sensor_noise(road_seed: int, settings: EnvSettings) -> NDArray[np.float64]:
    """An episode's raw sensor noise, ``(horizon + 1, 12)``, from its road seed.

    ``numpy.random.default_rng(SeedSequence(road_seed, spawn_key=SENSOR_NOISE_SPAWN_KEY))``
    draws 12 standard normals (one bias per reading: 4 corner accelerometers, 4 height
    sensors, 4 wheel accelerometers), then ``(horizon + 1, 12)`` (the white noise per
    step); column ``i`` is ``bias_std b_i + noise_std w_{k,i}`` with the stds of its kind
    (:data:`SENSOR_NOISE_KINDS`). Row ``k`` is the noise of the observation after step
    ``k`` (row 0: the reset observation).
    """
    seq = np.random.SeedSequence(int(road_seed), spawn_key=SENSOR_NOISE_SPAWN_KEY)
    g = np.random.default_rng(seq)
    b = g.standard_normal(12)
    w = g.standard_normal((settings.horizon + 1, 12))
    noise_std = np.repeat([getattr(settings, name) for name, _ in SENSOR_NOISE_KINDS], 4)
    bias_std = np.repeat([getattr(settings, name) for _, name in SENSOR_NOISE_KINDS], 4)
    return bias_std * b + noise_std * w


def preview_bias(road_seed: int) -> NDArray[np.float64]:
    """An episode's standard normal preview bias per track, ``(2,)`` (left, right), from its
    road seed (``spawn_key=PREVIEW_BIAS_SPAWN_KEY``)."""
    seq = np.random.SeedSequence(int(road_seed), spawn_key=PREVIEW_BIAS_SPAWN_KEY)
    return np.random.default_rng(seq).standard_normal(2)


def preview_noise(road_seed: int, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Standard normal preview noise of an episode, from its road seed.

    ``numpy.random.default_rng(SeedSequence(road_seed, spawn_key=PREVIEW_NOISE_SPAWN_KEY))``
    draws ``shape`` values: reproducible, independent of the road's own phases (another
    spawn key of the same seed), and drawn without touching the env's random stream.
    """
    seq = np.random.SeedSequence(int(road_seed), spawn_key=PREVIEW_NOISE_SPAWN_KEY)
    return np.random.default_rng(seq).standard_normal(shape)


def load_actions(actions: Any, out: NDArray[np.float64], shape: tuple[int, ...]) -> None:
    """Copy ``actions`` (shape ``shape``) into the float64 buffer ``out``.

    Raises ValueError on another shape; the range and NaN check is the native core's
    (:meth:`NativeCore.check_actions`, or :meth:`NativeCore.controls`).
    """
    a = actions if type(actions) is np.ndarray else np.asarray(actions)
    if a.shape != shape:
        raise ValueError(f"action has shape {a.shape}; expected {shape} (normalised "
                         "actions in [-1, 1])")
    out.reshape(shape)[...] = a


def raise_bad_action(value: Any) -> None:
    """Raise the ValueError of an action entry outside [-1, 1] (or NaN)."""
    raise ValueError(f"action={float(value)!r} is outside the action space [-1, 1] "
                     "(or NaN); actions are not clipped")


def _held(values: NDArray, size: int) -> NDArray[np.float64]:
    """The first ``size`` values, the last one held beyond them."""
    v = np.asarray(values, float)
    if v.size >= size:
        return v[:size].copy()
    return np.concatenate([v, np.full(size - v.size, v[-1])])


def _as_slice(idx: NDArray[np.int_]) -> slice | NDArray[np.int_]:
    i = np.asarray(idx)
    if i.size and np.all(np.diff(i) == 1):
        return slice(int(i[0]), int(i[-1]) + 1)
    return i


def check_finite_state(qpos: NDArray, qvel: NDArray, warnings: NDArray, time_s: float,
                       sims: NDArray | None = None) -> None:
    """Raise :class:`SimulationDiverged` on a non-finite state or a MuJoCo warning.

    Args:
        qpos, qvel: ``(n, nq)``, ``(n, nv)``.
        warnings: ``(n,)`` number of MuJoCo warnings of the kinds that reset the state.
        time_s: simulated time for the message.
        sims: simulation indices (default ``0..n-1``).
    """
    finite = np.isfinite(qpos).all(axis=1) & np.isfinite(qvel).all(axis=1)
    bad = ~finite | (warnings > 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        sim = int(sims[i]) if sims is not None else i
        raise SimulationDiverged("non-finite or out-of-range state (the physics diverged "
                                 "before a termination condition caught it)", time_s=time_s,
                                 sim=sim)


RESET_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                   mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL)


