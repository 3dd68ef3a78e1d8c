"""``BusAirSuspension-v0``: the 7-DOF city bus with its fleet's load, one episode per trip.

The class docstring of :class:`BusAirSuspensionEnv` is the specification. The batched
episode logic (draws, observation, reward, termination) lives in :class:`EpisodeCore` and is
shared, row for row, by the single env (one row) and the native vector env
(:mod:`busuq.envs.vector_env`, ``n`` rows), so both give the same numbers for the same seeds.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from busuq.envs import names as N
from busuq.envs.episode_native import NativeCore
from busuq.envs.episode_native import address as _addr
from busuq.envs.iso2631 import wk_sos
from busuq.envs.mjcf import tyre_preload
from busuq.envs.model import BusModel, SimulationDiverged, check_diverged_userdata
from busuq.envs.params import MASS_RANGE_KG, BusParams, with_overrides
from busuq.envs.roads import ISO8608_GD_N0_M3, bump_road, iso8608_roads
from busuq.validation import check_number

__all__ = [
    "ACTION_MODES",
    "BusAirSuspensionEnv",
    "EnvSettings",
    "EpisodeCore",
    "MassSource",
    "REWARD_TERMS",
    "observation_layout",
]

#: Action modes of the env.
ACTION_MODES: tuple[str, ...] = ("semi_active", "active")
#: Reward terms, each reported in ``info`` as ``reward_<name>``; their sum is the reward.
REWARD_TERMS: tuple[str, ...] = ("comfort", "road_holding", "travel", "energy", "termination")

# Sensor ranges (saturation) of the observation entries: (name, count, unit, bound).
_SENSOR_OBS: tuple[tuple[str, int, str, float], ...] = (
    ("corner_accel_mps2", 4, "m/s^2", 50.0),
    ("deflection_m", 4, "m", 0.5),
    ("deflection_rate_mps", 4, "m/s", 10.0),
    ("wheel_accel_mps2", 4, "m/s^2", 500.0),
    ("corner_velocity_mps", 4, "m/s", 10.0),
)
_STATE_OBS: tuple[tuple[str, int, str, float], ...] = (
    ("body_qpos", 3, "m, rad, rad", 1.0),
    ("wheel_qpos_m", 4, "m", 1.0),
    ("body_qvel", 3, "m/s, rad/s, rad/s", 20.0),
    ("wheel_qvel_mps", 4, "m/s", 20.0),
    ("road_m", 4, "m", 1.0),
)
_MASS_OBS = ("mass_estimate_kg", 1, "kg", 60_000.0)


def observation_layout(observe_full_state: bool = False,
                       observe_mass: bool = False) -> dict[str, slice]:
    """Name -> slice of the observation vector for the given options."""
    entries = list(_SENSOR_OBS)
    if observe_full_state:
        entries += list(_STATE_OBS)
    if observe_mass:
        entries.append(_MASS_OBS)
    out, k = {}, 0
    for name, count, _, _ in entries:
        out[name] = slice(k, k + count)
        k += count
    return out


def _obs_bounds(observe_full_state: bool, observe_mass: bool) -> NDArray[np.float64]:
    entries = list(_SENSOR_OBS) + (list(_STATE_OBS) if observe_full_state else []) + (
        [_MASS_OBS] if observe_mass else [])
    return np.concatenate([np.full(c, b) for _, c, _, b in entries])


# --------------------------------------------------------------------------- validation
_number = check_number


def _range(name: str, value: Any, unit: str, lo: float, hi: float) -> tuple[float, float]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ValueError(f"{name}={value!r} must be a pair (min, max) in {unit}")
    a = _number(f"{name}[0]", value[0], unit, lo, hi)
    b = _number(f"{name}[1]", value[1], unit, lo, hi)
    if b < a:
        raise ValueError(f"{name}={value!r} {unit}: max {b:g} is below min {a:g}")
    return a, b


class MassSource:
    """Where each episode's sprung mass comes from: a distribution or a fixed mass.

    Args:
        mass_dist: ``"real"`` (the measured fleet distribution), ``"ass1"``, ``"ass2"``, a
            path to a ``busuq.distribution`` JSON file, a :class:`busuq.uq.Distribution`,
            or a fixed mass in kg (a number in [5,000, 40,000]).

    Draws outside [5,000, 40,000] kg (the model's range) are redrawn, i.e. the distribution
    is truncated to that range (for the shipped ones this happens with probability < 5e-4).
    """

    def __init__(self, mass_dist: Any) -> None:
        lo, hi = MASS_RANGE_KG
        self.fixed_kg: float | None = None
        self.dist = None
        if isinstance(mass_dist, bool):
            raise ValueError(f"mass_dist={mass_dist!r} is neither a distribution nor a mass")
        if isinstance(mass_dist, (int, float, np.integer, np.floating)):
            self.fixed_kg = _number("mass_dist", mass_dist, "kg", lo, hi)
            self.name = f"{self.fixed_kg:g} kg"
            return
        if isinstance(mass_dist, str) or hasattr(mass_dist, "__fspath__"):
            if isinstance(mass_dist, str) and not mass_dist.strip():
                raise ValueError("mass_dist='' is empty; allowed: 'real', 'ass1', 'ass2', a "
                                 "distribution file, or a mass in kg")
            from busuq.uq import load_distribution

            self.dist = load_distribution(mass_dist)
            self.name = str(mass_dist)
        elif hasattr(mass_dist, "ppf") and hasattr(mass_dist, "mean"):
            self.dist = mass_dist
            self.name = type(mass_dist).__name__
        else:
            raise ValueError(f"mass_dist={mass_dist!r} is neither a distribution nor a mass "
                             "in kg; allowed: 'real', 'ass1', 'ass2', a file, a number")
        # An empty or degenerate distribution: its probability mass must lie in the range.
        probe = np.asarray(self.dist.ppf(np.array([0.001, 0.5, 0.999])), dtype=float)
        if not np.all(np.isfinite(probe)) or probe[1] < lo or probe[1] > hi:
            raise ValueError(f"mass_dist={self.name!r}: its median {probe[1]!r} kg is outside "
                             f"the allowed range [{lo:g}, {hi:g}] kg (empty distribution?)")

    def draw(self, rng: np.random.Generator) -> float:
        """One mass in kg, from ``rng`` (one uniform per attempt, mapped by the ppf)."""
        if self.fixed_kg is not None:
            return self.fixed_kg
        lo, hi = MASS_RANGE_KG
        for _ in range(1000):
            m = float(np.asarray(self.dist.ppf(rng.random())).reshape(()))
            if lo <= m <= hi:
                return m
        raise ValueError(f"mass_dist={self.name!r}: 1000 draws all fell outside "
                         f"[{lo:g}, {hi:g}] kg")


@dataclass(frozen=True)
class EnvSettings:
    """Validated constructor arguments shared by the single and the vector env."""

    mass_dist: Any = "real"
    action_mode: str = "semi_active"
    control_period_s: float = 0.01
    timestep_s: float = 0.002
    episode_duration_s: float = 10.0
    road_classes: tuple[str, ...] = ("A", "B", "C")
    speed_range_mps: tuple[float, float] = (8.0, 20.0)
    bump_probability: float = 0.0
    bump_height_range_m: tuple[float, float] = (0.02, 0.06)
    damping_range_n_s_per_m: tuple[float, float] = (1_000.0, 30_000.0)
    max_active_force_n: float = 5_000.0
    comfort_weight: float = 1.0
    road_holding_weight: float = 1.0
    travel_weight: float = 0.1
    energy_weight: float = 0.01
    termination_penalty: float = 100.0
    stroke_limit_m: float = 0.10
    observe_full_state: bool = False
    observe_mass: bool = False
    mass_noise_std_kg: float = 0.0
    params: BusParams | None = None

    @classmethod
    def from_kwargs(cls, **kw: Any) -> EnvSettings:
        unknown = set(kw) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown argument(s) {sorted(unknown)} of BusAirSuspension-v0")
        s = cls(**kw)
        s.validate()
        return s

    def validate(self) -> None:
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode={self.action_mode!r} is not one of {ACTION_MODES}")
        _number("control_period_s", self.control_period_s, "s", 1e-3, 0.1)
        ts = _number("timestep_s", self.timestep_s, "s", 1e-4, 0.005)
        ratio = self.control_period_s / ts
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"control_period_s={self.control_period_s!r} s must be a whole "
                             f"multiple of timestep_s={ts!r} s")
        _number("episode_duration_s", self.episode_duration_s, "s", self.control_period_s,
                600.0)
        if (not isinstance(self.road_classes, Sequence) or isinstance(self.road_classes, str)
                or not self.road_classes
                or any(c not in ISO8608_GD_N0_M3 for c in self.road_classes)):
            raise ValueError(f"road_classes={self.road_classes!r} must be a non-empty list of "
                             f"ISO 8608 classes from {list(ISO8608_GD_N0_M3)}")
        _range("speed_range_mps", self.speed_range_mps, "m/s", 1.0, 40.0)
        _number("bump_probability", self.bump_probability, "", 0.0, 1.0)
        _range("bump_height_range_m", self.bump_height_range_m, "m", 0.0, 0.2)
        c0, c1 = _range("damping_range_n_s_per_m", self.damping_range_n_s_per_m, "N s/m",
                        0.0, 1e6)
        if c1 <= c0:
            raise ValueError(f"damping_range_n_s_per_m={self.damping_range_n_s_per_m!r} N s/m "
                             "must have max > min")
        _number("max_active_force_n", self.max_active_force_n, "N", 0.0, 1e6, lo_open=True)
        for name in ("comfort_weight", "road_holding_weight", "travel_weight", "energy_weight",
                     "termination_penalty"):
            _number(name, getattr(self, name), "", 0.0, 1e9)
        _number("stroke_limit_m", self.stroke_limit_m, "m", 0.0, 0.3, lo_open=True)
        _number("mass_noise_std_kg", self.mass_noise_std_kg, "kg", 0.0, 20_000.0)
        MassSource(self.mass_dist)  # names mass_dist if it is not a usable mass source

    @property
    def frame_skip(self) -> int:
        """Physics substeps per control step."""
        return int(round(self.control_period_s / self.timestep_s))

    @property
    def horizon(self) -> int:
        """Control steps per episode (truncation)."""
        return int(round(self.episode_duration_s / self.control_period_s))

    def bus_params(self) -> BusParams:
        p = self.params or BusParams()
        return with_overrides(p, {"sim.timestep_s": self.timestep_s})

    def to_kwargs(self) -> dict[str, Any]:
        """JSON-able constructor keywords (``params`` and non-name mass sources excluded)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__
               if k != "params"}
        for k, v in out.items():
            if isinstance(v, tuple):
                out[k] = list(v)
        if not isinstance(self.mass_dist, (str, int, float)):
            out["mass_dist"] = str(self.mass_dist)
        return out


#: Actuator group of the active force actuators in the env's model (disabled in
#: ``semi_active`` mode).
ACTIVE_ACTUATOR_GROUP = 3


def make_bus(settings: EnvSettings, *, visual: bool = True) -> BusModel:
    """The env's :class:`BusModel`: the settings' timestep, unused MuJoCo stages off.

    ``visual=False`` builds the physics alone (no geoms, sites, camera or light: same ids
    and trajectories, a cheaper step), for the vector env, which does not render.

    The bus has no constraints (no contacts, limits or equalities: the tyres are springs),
    so disabling MuJoCo's constraint stage changes no number and saves its fixed cost; it
    has no passive springs or dampers either (air springs, dampers and tyres are
    actuators), so the passive spring and damper stages are off too (7 % of ``mj_step``).
    In ``semi_active`` mode the four active force actuators (always zero force there) are
    put in :data:`ACTIVE_ACTUATOR_GROUP` and that group is disabled
    (``opt.disableactuator``), which again changes no number.
    """
    bus = BusModel(settings.bus_params(), visual=visual)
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


def _wk_state_space(fs_hz: float) -> tuple[NDArray, NDArray, NDArray, float]:
    """The W_k SOS cascade of :func:`wk_sos` as one state-space filter (8 states).

    Each direct-form-II-transposed section ``y = b0 x + z0, z0' = b1 x - a1 y + z1,
    z1' = b2 x - a2 y`` is ``z' = A_i z + B_i x, y = C_i z + D_i x`` with
    ``A_i = [[-a1, 1], [-a2, 0]]``, ``B_i = [b1 - a1 b0, b2 - a2 b0]``, ``C_i = [1, 0]``,
    ``D_i = b0``; the sections are chained (the output of one is the input of the next).
    The same filter as :class:`busuq.envs.iso2631.WkFilter`, in one matrix product per step.

    Returns:
        ``(A^T (8, 8), B (8,), C (8,), D)`` for row-vector states ``z' = z A^T + x B``.
    """
    sos = wk_sos(fs_hz)
    ns = sos.shape[0]
    A = np.zeros((2 * ns, 2 * ns))
    B = np.zeros(2 * ns)
    C = np.zeros(2 * ns)
    D = 1.0
    # Running output map of the cascade so far: y_prev = Cp z + Dp x.
    Cp = np.zeros(2 * ns)
    Dp = 1.0
    for i in range(ns):
        b0, b1, b2, _, a1, a2 = sos[i]
        r = slice(2 * i, 2 * i + 2)
        Ai = np.array([[-a1, 1.0], [-a2, 0.0]])
        Bi = np.array([b1 - a1 * b0, b2 - a2 * b0])
        A[r, r] = Ai
        A[r, :] += np.outer(Bi, Cp)  # input of section i is the previous output
        B[r] = Bi * Dp
        # output of section i: y_i = z_i0 + b0 y_{i-1}
        Cn = b0 * Cp
        Cn[2 * i] += 1.0
        Dp = b0 * Dp
        Cp = Cn
    C, D = Cp, Dp
    return A.T.copy(), B, C, float(D)


class EpisodeCore:
    """Episode draws, observation, reward and termination for ``n`` buses (rows).

    Physics is not done here: the env owning the core steps MuJoCo (one ``MjData`` or one
    ``mujoco.batch.Batch``) and hands the new state to :meth:`observe`.

    Everything the observation and the reward need is linear in the row vector
    ``S = [qpos (7), qvel (7), qvel_prev (7), road (4), wk_state (8), mass_estimate (1)]``
    (the W_k filter as a state-space system included), so one matrix product
    ``Y = S @ M`` per step gives the observation, the deflections, the wheel loads, the
    weighted acceleration and the filter's next state for all rows at once. The per-step
    arithmetic (:meth:`controls`, :meth:`observe`) runs in C (``envs/_episode.c`` through
    :class:`~busuq.envs.episode_native.NativeCore`, on this object's arrays, which are therefore
    never reallocated); draws and resets stay in Python.

    Args:
        settings: validated :class:`EnvSettings`.
        bus: the :class:`BusModel` (its timestep must be ``settings.timestep_s``).
        n: number of rows.
    """

    def __init__(self, settings: EnvSettings, bus: BusModel, n: int) -> None:
        self.s = settings
        self.bus = bus
        self.n = n
        self.mass_source = MassSource(settings.mass_dist)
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
        self.layout = observation_layout(settings.observe_full_state, settings.observe_mass)
        self.obs_high = _obs_bounds(settings.observe_full_state, settings.observe_mass)
        self.obs_dim = dim = int(self.obs_high.size)
        wk_at, wk_b, wk_c, wk_d = _wk_state_space(1.0 / self.dt)
        nz = wk_at.shape[0]

        # --- the linear map Y = S @ M
        S_QP, S_QV, S_QVP, S_RD, S_WK, S_M = 0, 7, 14, 21, 25, 25 + nz
        self.ns = S_M + 1
        self.s_cols = {"qpos": slice(S_QP, S_QP + 7), "qvel": slice(S_QV, S_QV + 7),
                       "qvel_prev": slice(S_QVP, S_QVP + 7), "road": slice(S_RD, S_RD + 4),
                       "wk": slice(S_WK, S_WK + nz), "mass": S_M}
        Y_DEF, Y_NDEF, Y_LOAD, Y_WK, Y_Z = dim, dim + 4, dim + 8, dim + 12, dim + 13
        ny = Y_Z + nz
        self.y_cols = {"deflection": slice(Y_DEF, Y_DEF + 4), "check": slice(Y_DEF, Y_WK),
                       "quad": slice(Y_NDEF, Y_WK + 1), "load": slice(Y_LOAD, Y_LOAD + 4),
                       "wk": Y_WK, "z": slice(Y_Z, Y_Z + nz)}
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
        L = self.layout
        M[:, L["corner_accel_mps2"]] = acc[:, bd] @ jac.T
        M[:, L["deflection_m"]] = defl
        M[:, L["deflection_rate_mps"]] = corner_v - vel[:, wd]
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
        M[:, Y_DEF:Y_DEF + 4] = defl
        M[:, Y_NDEF:Y_NDEF + 4] = -defl
        M[:, Y_LOAD:Y_LOAD + 4] = (pos[:, wd] - road) * self.kt
        x_wk = acc[:, bd[0]]  # CG vertical acceleration
        wk = np.zeros((self.ns, nz))
        wk[S_WK + np.arange(nz), np.arange(nz)] = 1.0
        M[:, Y_WK] = wk @ wk_c + wk_d * x_wk
        M[:, Y_Z:Y_Z + nz] = wk @ wk_at + np.outer(x_wk, wk_b)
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
        new.native = NativeCore(new)
        return new

    # ------------------------------------------------------------------ outputs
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

        Row ``rows[j]`` draws from ``rngs[j]`` only, in a fixed order (mass, road class,
        speed, road seed, bump, mass-estimate noise), so its episode does not depend on the
        other rows; the roads are then synthesised together
        (:func:`~busuq.envs.roads.iso8608_roads`, on ``workers`` threads), the same roads
        bit for bit as one at a time. ``options[j]`` may fix ``mass_kg``, ``road_class``,
        ``speed_mps`` (the draws are made all the same, so the random stream does not
        depend on the options).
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
        roads = iso8608_roads(classes, speeds_mps=speeds, seeds=seeds, wheelbase_m=wb,
                              length_m=1000.0, dx_m=0.04, ramp_length_m=10.0, workers=workers)
        t = np.arange(self.horizon + 1) * self.dt
        ft0 = tyre_preload(self.bus.params, np.array(masses)) if rows else np.empty((0, 4))
        for j, row in enumerate(rows):
            mass, speed = masses[j], speeds[j]
            table = roads[j].heights(t)
            if bumps[j] is not None:
                h0, h1 = s.bump_height_range_m
                bump_h, bump_t = bumps[j]
                tb = 1.0 + bump_t * max(s.episode_duration_s - 3.0, 0.0)
                table = table + bump_road(h0 + (h1 - h0) * bump_h, 0.5, time_s=tb,
                                          speed_mps=speed, wheelbase_m=wb).heights(t)
            self.road[row] = table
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
            self.Y[row] = self.S[row] @ self.M
            self.terms[row] = 0.0
            self.reward[row] = 0.0

    def _draw(self, rng: np.random.Generator, opts: dict[str, Any]) -> tuple:
        """One row's draws: ``(mass, road_class, speed, road_seed, bump, noise)``.

        ``bump`` is ``(height fraction, time fraction)`` or ``None`` (no bump this episode).
        """
        s = self.s
        unknown = set(opts) - {"mass_kg", "road_class", "speed_mps"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: "
                             "mass_kg, road_class, speed_mps")
        mass = self.mass_source.draw(rng)
        cls_i = int(rng.integers(len(s.road_classes)))
        v0, v1 = s.speed_range_mps
        speed = float(v0 + (v1 - v0) * rng.random())
        road_seed = int(rng.integers(0, 2**63))
        bump_u, bump_h, bump_t = rng.random(), rng.random(), rng.random()
        noise = float(rng.standard_normal())
        if "mass_kg" in opts:
            mass = _number("options['mass_kg']", opts["mass_kg"], "kg", *MASS_RANGE_KG)
        road_class = s.road_classes[cls_i]
        if "road_class" in opts:
            road_class = opts["road_class"]
            if road_class not in ISO8608_GD_N0_M3:
                raise ValueError(f"options['road_class']={road_class!r} is not one of "
                                 f"{list(ISO8608_GD_N0_M3)}")
        if "speed_mps" in opts:
            speed = _number("options['speed_mps']", opts["speed_mps"], "m/s", 1.0, 40.0)
        bump = (bump_h, bump_t) if bump_u < s.bump_probability else None
        return mass, road_class, speed, road_seed, bump, noise

    def obs_rows(self, rows: Any = slice(None)) -> NDArray[np.float32]:
        """Observations ``(m, dim)`` float32 of ``rows`` from the last map."""
        o = self.Y[rows, : self.obs_dim].astype(np.float32)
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

    def observe(self, qpos: NDArray, qvel: NDArray, road_q: NDArray,
                a: NDArray | None) -> tuple[NDArray[np.float32], NDArray, NDArray, NDArray]:
        """Advance every row's episode by one step given its new state.

        In native code (:class:`~busuq.envs.episode_native.NativeCore`), per row: ``S[qvel_prev] =
        S[qvel]``, ``S[qpos], S[qvel], S[road] = qpos, qvel, road_q``, ``Y = S M``,
        ``S[wk] = Y[z]``; the reward terms ``(Y[quad]^2 quad_scale) W`` (comfort, road
        holding, travel), ``energy_w sum a^2`` (active), ``-penalty`` if terminated;
        ``terminated = any(Y[check] >= check_thr)``, ``k += 1``,
        ``truncated = k >= horizon and not terminated``; the observation
        ``clip(Y[:dim], -high, high)`` as float32. :attr:`nonfinite` is the number of rows
        whose new state is not finite (the caller raises).

        Args:
            qpos, qvel: ``(n, 7)`` state after the step (float64, contiguous rows).
            road_q: ``(n, 4)`` road height under each wheel after the step, m.
            a: ``(n, 4)`` the normalised actions applied (for the energy term).

        Returns:
            ``(obs (n, dim) float32, reward (n,), terminated (n,), truncated (n,))``;
            the reward terms are in :attr:`terms` (columns in :data:`REWARD_TERMS` order).
        """
        n = self.n
        for name, x in (("qpos", qpos), ("qvel", qvel)):
            if x.shape != (n, 7) or x.dtype != np.float64 or x.strides[1] != 8:
                raise TypeError(f"{name} must be a float64 ({n}, 7) array with contiguous "
                                "rows")
        road_q = np.ascontiguousarray(road_q, dtype=np.float64).reshape(n, 4)
        if a is not None:
            a = np.ascontiguousarray(a, dtype=np.float64).reshape(n, 4)
        obs = np.empty((n, self.obs_dim), np.float32)
        terminated = np.empty(n, dtype=bool)
        truncated = np.empty(n, dtype=bool)
        self.nonfinite = self.native.observe(
            _addr(qpos), qpos.strides[0] // 8, _addr(qvel), qvel.strides[0] // 8,
            _addr(road_q), None if a is None else _addr(a), _addr(obs), _addr(terminated),
            _addr(truncated))
        return obs, self.reward, terminated, truncated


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


def _as_slice(idx: NDArray[np.int_]) -> slice | NDArray[np.int_]:
    i = np.asarray(idx)
    if i.size and np.all(np.diff(i) == 1):
        return slice(int(i[0]), int(i[-1]) + 1)
    return i


def _is_prefix(idx: NDArray[np.int_]) -> bool:
    return bool(np.array_equal(idx, np.arange(3)))


def _is_suffix(idx: NDArray[np.int_]) -> bool:
    return bool(np.array_equal(idx, np.arange(3, 7)))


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


_RESET_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                   mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL)


class BusAirSuspensionEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """## Description

    A 12 m city bus on four air springs (the 7-DOF model of Li, Jing & Ni 2023: sprung body
    heave, roll and pitch, four unsprung wheels) drives over a random ISO 8608 road. The
    controller sets the four dampers (``semi_active``) or four actuator forces in parallel
    with the passive dampers (``active``) every control period. Unlike other suspension
    environments, the **sprung mass changes every episode**: it is drawn from a fleet mass
    distribution (by default the measured distribution of the paper's bus, mean 15,742 kg,
    std 1,773 kg, left-skewed), and the model is re-parameterised in place for that mass
    (body mass and inertia, air-spring static pressure and height, tyre preloads), starting
    in its static equilibrium. A good controller works for every load the bus carries.

    The air springs are polytropic (``p V^1.3 = const``), evaluated at every physics
    substep by a native MuJoCo callback. The road enters through the tyres and is exactly
    piecewise linear between control instants (sampled at the control rate).

    ## Action Space

    ``Box(-1, 1, (4,), float32)``, corners FL, FR, RL, RR. Actions outside the space or NaN
    raise ``ValueError`` (never clipped).

    | Num | Action                                  | Min | Max | Type (Unit)            |
    |-----|-----------------------------------------|-----|-----|------------------------|
    | 0-3 | ``semi_active``: damper coefficient c_i | -1  | 1   | damping (N s/m)        |
    | 0-3 | ``active``: actuator force F_i          | -1  | 1   | force (N)              |

    ``semi_active``: ``c_i = c_min + (a_i + 1) / 2 (c_max - c_min)`` with the default range
    1,000-30,000 N s/m; the damper force is ``-c_i d'_i`` (``d'`` the extension rate), so it
    is dissipative only. ``active``: ``F_i = a_i F_max`` (default F_max = 5,000 N) along the
    extension (positive pushes the body up and the wheel down), in parallel with the passive
    damper (11,085 N s/m).

    ## Observation Space

    ``Box(-high, high, (20,), float32)`` (38 with ``observe_full_state``, +1 with
    ``observe_mass``), finite always; values beyond a sensor's range saturate at ``high``.
    Accelerations are the mean over the last control period (velocity change / period: an
    anti-aliased accelerometer sample); the reset observation has zero accelerations.

    | Num   | Observation                                         | high   | Type (Unit) |
    |-------|-----------------------------------------------------|--------|-------------|
    | 0-3   | body vertical acceleration at the 4 mounts          | 50     | accel. (m/s^2) |
    | 4-7   | deflection d_i = z_s,i - z_t,i (extension +)        | 0.5    | position (m) |
    | 8-11  | suspension deflection rate d'_i                     | 10     | velocity (m/s) |
    | 12-15 | wheel vertical acceleration                         | 500    | accel. (m/s^2) |
    | 16-19 | body vertical velocity at the mounts (*)            | 10     | velocity (m/s) |
    | 20-22 | *(full state)* body heave, roll, pitch              | 1      | m, rad, rad    |
    | 23-26 | *(full state)* wheel heights z_t                    | 1      | position (m) |
    | 27-29 | *(full state)* body heave, roll, pitch rates        | 20     | m/s, rad/s     |
    | 30-33 | *(full state)* wheel vertical velocities            | 20     | velocity (m/s) |
    | 34-37 | *(full state)* road height under each wheel         | 1      | position (m) |
    | last  | *(observe_mass)* mass estimate (**)                 | 60,000 | mass (kg)      |

    (*) an integrated accelerometer, as skyhook hardware uses. (**) ``m + e`` with
    ``e ~ N(0, mass_noise_std_kg^2)`` drawn once per episode.

    Positions are measured from the static equilibrium of the episode's mass. The sampled
    (true) mass is privileged: it is in ``info["mass_kg"]``, not in the observation.

    ## Rewards

    ``reward = reward_comfort + reward_road_holding + reward_travel + reward_energy +
    reward_termination`` (each term is in ``info`` as ``reward_<term>``, all <= 0):

    - ``reward_comfort = -comfort_weight * a_w(t)^2`` with ``a_w`` the ISO 2631-1 W_k
      weighted vertical CG acceleration (m/s^2, streaming filter at the control rate);
      its episode mean is minus the squared W_k-weighted RMS.
    - ``reward_road_holding = -road_holding_weight * mean_i (F_d,i / F_t0,i)^2``, dynamic
      wheel load ``F_d = k_t (z_t - q)`` relative to the static tyre load ``F_t0``.
    - ``reward_travel = -travel_weight * mean_i (d_i / stroke_limit_m)^2``.
    - ``reward_energy = -energy_weight * mean_i a_i^2`` (``active`` only, else 0).
    - ``reward_termination = -termination_penalty`` on the step that terminates, else 0.

    ## Starting State

    Rest in the exact static equilibrium of the drawn mass (``qpos = qvel = 0``) on a road
    at height 0 (the ISO profile fades in over its first 10 m). Each reset draws, from the
    env's ``np_random``: the mass (``mass_dist``), a road class (uniform over
    ``road_classes``), a speed (uniform over ``speed_range_mps``), the road's seed, and with
    probability ``bump_probability`` a 0.5 m long (1 - cos) bump. ``reset(options=...)`` may
    fix ``mass_kg``, ``road_class`` and ``speed_mps`` (the random stream is unchanged).

    ## Episode End

    - Termination: a suspension travel ``|d_i| > stroke_limit_m`` (the bump stops), or a
      wheel lifts off (dynamic wheel load ``F_d,i >= F_t0,i``: the tyre force reaches 0).
    - Truncation: after ``episode_duration_s`` (default 10 s = 1,000 steps).
    - If the physics still diverges (non-finite state, crushed spring), ``step`` raises
      :class:`busuq.envs.model.SimulationDiverged`; it never returns NaN.

    ## Arguments

    | Parameter | Default | Description |
    |-----------|---------|-------------|
    | ``mass_dist`` | ``"real"`` | name, file, ``busuq.uq`` distribution or fixed mass (kg) |
    | ``action_mode`` | ``"semi_active"`` | ``"semi_active"`` or ``"active"`` |
    | ``control_period_s`` | 0.01 | control period (s), a multiple of ``timestep_s`` |
    | ``timestep_s`` | 0.002 | physics step (s); sine maxima within 0.26 % at 2 ms |
    | ``episode_duration_s`` | 10.0 | horizon (s) |
    | ``road_classes`` | ``("A", "B", "C")`` | ISO 8608 classes drawn uniformly |
    | ``speed_range_mps`` | (8, 20) | bus speed range (m/s), uniform |
    | ``bump_probability`` | 0.0 | probability of one bump per episode |
    | ``bump_height_range_m`` | (0.02, 0.06) | bump height range (m) |
    | ``damping_range_n_s_per_m`` | (1,000, 30,000) | semi-active damper range (N s/m) |
    | ``max_active_force_n`` | 5,000 | active force limit F_max (N) |
    | ``comfort_weight`` | 1.0 | weight of the W_k comfort term (1/(m/s^2)^2) |
    | ``road_holding_weight`` | 1.0 | weight of the relative wheel-load term |
    | ``travel_weight`` | 0.1 | weight of the relative travel term |
    | ``energy_weight`` | 0.01 | weight of the active force term |
    | ``termination_penalty`` | 100.0 | penalty on termination |
    | ``stroke_limit_m`` | 0.10 | suspension travel to the bump stops (m; assumed) |
    | ``observe_full_state`` | False | append the full state and the road heights |
    | ``observe_mass`` | False | append a noisy mass estimate |
    | ``mass_noise_std_kg`` | 0.0 | std of the mass estimate's error (kg) |
    | ``params`` | Table 1 | :class:`busuq.envs.params.BusParams` |
    | ``render_mode`` | None | ``"rgb_array"`` or ``"human"`` (``MUJOCO_GL=egl`` headless) |
    | ``width``, ``height`` | 480, 270 | image size (pixels) |

    ``dt = timestep_s * frame_skip`` is the control period (``env.unwrapped.dt``).

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(self, *, render_mode: str | None = None, width: int = 480, height: int = 270,
                 **kwargs: Any) -> None:
        self.settings = EnvSettings.from_kwargs(**kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not one of "
                             f"{self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.bus = make_bus(self.settings)
        self.model = self.bus.model
        self.data = self.bus.make_data()
        self.frame_skip = self.settings.frame_skip
        self.core = EpisodeCore(self.settings, self.bus, 1)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        high = self.core.obs_high.astype(np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.obs_slices = self.core.layout
        self._warn_ids = np.array([int(w) for w in _RESET_WARNINGS])
        self._bind_data()
        self._info_keys = ("mass_kg", "road_class", "speed_mps", "wk_accel_mps2",
                           *(f"reward_{t}" for t in REWARD_TERMS))
        self._wk_col = self.core.y_cols["wk"]
        self._episode_info: list[Any] = []
        self._renderer = None
        self._viewer = None
        self._needs_reset = True

    #: attributes that are views of, or addresses into, this env's MjData and buffers
    _BOUND = ("_userdata", "_warn_number", "_a", "_q1", "_obs", "_flags", "_act_tyre",
              "_step_args", "_obs_args", "_renderer", "_viewer")

    def _bind_data(self) -> None:
        """Views of ``self.data`` and the step buffers with their addresses (native core)."""
        d = self.data
        self._userdata = d.userdata
        # live view of MuJoCo's warning counters (a bad qpos/qvel/qacc resets the data and
        # counts a warning; reset_data clears them)
        self._warn_number = d.warning.number
        self._a = np.zeros((1, 4))
        self._q1 = np.zeros((1, 4))
        self._obs = np.zeros((1, self.core.obs_dim), np.float32)
        self._flags = np.zeros(2, dtype=bool)  # terminated, truncated
        self._act_tyre = d.act[None, :][:, self.core.tyre_act_sl]
        if not np.shares_memory(self._act_tyre, d.act):  # pragma: no cover - model layout
            raise ValueError("the tyre activations must be consecutive actuators")
        self._step_args = (_addr(self._a), _addr(d.ctrl), d.ctrl.size, _addr(self._q1))
        self._obs_args = (_addr(d.qpos), 7, _addr(d.qvel), 7, _addr(self._q1),
                          _addr(self._a), _addr(self._obs), _addr(self._flags),
                          _addr(self._flags) + 1)

    def __deepcopy__(self, memo: dict) -> BusAirSuspensionEnv:
        new = type(self).__new__(type(self))
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            if k not in self._BOUND:
                new.__dict__[k] = copy.deepcopy(v, memo)
        new._renderer = new._viewer = None
        new._bind_data()
        return new

    @property
    def dt(self) -> float:
        """Control period, s (``timestep * frame_skip``)."""
        return float(self.model.opt.timestep) * self.frame_skip

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict]:
        super().reset(seed=seed)
        core = self.core
        core.draw_episodes([0], [self.np_random], [options])
        self.bus.set_mass(core.mass_kg[0])
        self.bus.reset_data(self.data)
        self._needs_reset = False
        self._episode_info = [float(core.mass_kg[0]), str(core.road_class[0]),
                              float(core.speed_mps[0])]
        return core.obs_rows()[0], self._info()

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ended)")
        core = self.core
        load_actions(action, self._a, (4,))
        a_ptr, ctrl_ptr, nu, q1_ptr = self._step_args
        bad = core.native.controls(a_ptr, ctrl_ptr, nu, None, 1, q1_ptr)
        if bad:
            raise_bad_action(self._a[0, bad - 1])
        d = self.data
        mujoco.mj_step(self.model, d, nstep=self.frame_skip)
        self._act_tyre[...] = self._q1
        if self._userdata[0] != 0.0:
            check_diverged_userdata(self._userdata)
        nonfinite = core.native.observe(*self._obs_args)
        if nonfinite or self._warn_number.any():
            check_finite_state(d.qpos[None], d.qvel[None],
                               self._warn_number[self._warn_ids][None].sum(axis=1), d.time)
        term, trunc = bool(self._flags[0]), bool(self._flags[1])
        if term or trunc:
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return self._obs[0].copy(), float(core.reward[0]), term, trunc, self._info()

    def _info(self) -> dict[str, Any]:
        c = self.core
        values = self._episode_info + [c.Y[0, self._wk_col].item()] + c.terms[0].tolist()
        return dict(zip(self._info_keys, values, strict=True))

    # ------------------------------------------------------------------ rendering
    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to "
                            "BusAirSuspension-v0")
            return None
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            self._renderer.update_scene(self.data, camera=N.TRACKING_CAMERA)
            return self._renderer.render()
        if self._viewer is None:  # pragma: no cover - needs a display
            from mujoco import viewer

            self._viewer = viewer.launch_passive(self.model, self.data)
        self._viewer.sync()  # pragma: no cover
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:  # pragma: no cover
            self._viewer.close()
            self._viewer = None
