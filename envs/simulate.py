"""Batched open-loop simulation of the bus over a road: many masses in one native call.

:func:`simulate` runs ``n`` sprung masses (each its own simulation of one
``mujoco.batch.Batch``, per-simulation model fields, ``mj_setConst`` per simulation) over a
road for ``duration_s`` with the passive (or given) dampers, and returns the named output
channels of :data:`CHANNELS` on the physics time grid ``t_k = k dt``, ``k = 0..T``.

The road enters as the tyre actuators' activation: between physics steps it is exactly
linear, and at every ``t_k`` it equals the road's height. Accelerations are MuJoCo's
``qacc`` at the same instants as positions. A crushed spring, a non-finite state or a MuJoCo
state warning raises :class:`~busuq.envs.model.SimulationDiverged` with the time, the corner
and the simulation index; no NaN is ever returned.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from numpy.typing import ArrayLike, NDArray

from busuq.envs import names as N
from busuq.envs.airspring import StaticState, check_mass, static_state
from busuq.envs.model import BusModel, SimulationDiverged, check_diverged_userdata
from busuq.envs.params import BusParams
from busuq.envs.timers import timers_off
from busuq.utils.atomic import atomic_open
from busuq.utils.validation import check_count, check_number

__all__ = ["CHANNELS", "Road", "SimResult", "simulate", "channel_values"]


class Road(Protocol):
    """A road: heights under the four wheels (FL, FR, RL, RR) at given times, m."""

    def heights(self, t_s: NDArray[np.float64]) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class Channel:
    """An output channel: unit, per-corner or scalar, description."""

    unit: str
    per_corner: bool
    description: str


#: Output channels :func:`simulate` can record (all SI).
CHANNELS: dict[str, Channel] = {
    "cg_accel_mps2": Channel("m/s^2", False, "vertical acceleration of the sprung CG"),
    "corner_accel_mps2": Channel("m/s^2", True, "vertical acceleration of the body corners"),
    "wheel_accel_mps2": Channel("m/s^2", True, "vertical acceleration of the wheels"),
    "heave_m": Channel("m", False, "CG heave z_s from equilibrium, up positive"),
    "roll_rad": Channel("rad", False, "roll theta_x, positive lifts the left side"),
    "pitch_rad": Channel("rad", False, "pitch theta_y, positive lifts the front"),
    "wheel_z_m": Channel("m", True, "wheel heights z_t from equilibrium, up positive"),
    "deflection_m": Channel("m", True, "suspension extension d = z_s,i - z_t,i"),
    "deflection_rate_mps": Channel("m/s", True, "extension rate d'(t)"),
    "wheel_load_n": Channel("N", True, "dynamic wheel load k_t (z_t - q); positive unloads"),
    "spring_height_m": Channel("m", True, "air-spring height h_m0 + d"),
    "spring_pressure_pa": Channel("Pa", True, "absolute air-spring (chamber) pressure"),
    "road_m": Channel("m", True, "road height under each wheel"),
}

_DEFAULT_SEGMENT_ELEMENTS = 400_000  # sims x steps per native call (bounds memory)


def channel_values(bus: BusModel, name: str, qpos: NDArray, qvel: NDArray, qacc: NDArray,
                   act: NDArray, statics: StaticState | None = None, *,
                   kt: NDArray | None = None) -> NDArray[np.float64]:
    """Compute one channel from raw states.

    Args:
        bus: the model (for element ids and constants).
        name: a key of :data:`CHANNELS`.
        qpos, qvel, qacc: ``(..., nv)`` arrays.
        act: ``(..., na)`` activations.
        statics: the springs' static state, arrays broadcastable to ``(..., 4)`` (default:
            the model's at its current mass).
        kt: tyre stiffnesses broadcastable to ``(..., 4)`` (default: the model's).

    Returns:
        ``(...)`` for scalar channels, ``(..., 4)`` for per-corner ones.
    """
    ix = bus.index
    jac = bus.corner_jacobian
    if name == "cg_accel_mps2":
        return qacc[..., ix.body_dofs[0]]
    if name == "corner_accel_mps2":
        return qacc[..., ix.body_dofs] @ jac.T
    if name == "wheel_accel_mps2":
        return qacc[..., ix.wheel_dofs]
    if name == "heave_m":
        return qpos[..., ix.body_dofs[0]]
    if name == "roll_rad":
        return qpos[..., ix.body_dofs[1]]
    if name == "pitch_rad":
        return qpos[..., ix.body_dofs[2]]
    if name == "wheel_z_m":
        return qpos[..., ix.wheel_dofs]
    if name in ("deflection_m", "spring_height_m", "spring_pressure_pa"):
        d = qpos[..., ix.body_dofs] @ jac.T - qpos[..., ix.wheel_dofs]
        if name == "deflection_m":
            return d
        st = bus.static_state() if statics is None else statics
        if name == "spring_height_m":
            return st.height_m + d
        res = act[..., bus.index.reservoir_act] if bus.has_reservoir else None
        return st.spring_pressure(d, res, bus.timestep_s)
    if name == "deflection_rate_mps":
        return qvel[..., ix.body_dofs] @ jac.T - qvel[..., ix.wheel_dofs]
    if name == "wheel_load_n":
        kt = bus.tyre_stiffness_n_per_m if kt is None else kt
        return kt * (qpos[..., ix.wheel_dofs] - act[..., ix.tyre_act])
    if name == "road_m":
        return act[..., ix.tyre_act]
    raise ValueError(f"unknown channel {name!r}; known: {', '.join(CHANNELS)}")


@dataclass
class SimResult:
    """Outputs of :func:`simulate`.

    Attributes:
        time_s: ``(T+1,)`` time grid, s.
        mass_kg: ``(n,)`` sprung masses.
        channels: name -> ``(n, T+1)`` or ``(n, T+1, 4)`` arrays (corners FL, FR, RL, RR).
        meta: road description, timestep, integrator.
    """

    time_s: NDArray[np.float64]
    mass_kg: NDArray[np.float64]
    channels: dict[str, NDArray[np.float64]]
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        try:
            return self.channels[name]
        except KeyError:
            have = list(self.channels)
            raise KeyError(f"channel {name!r} was not recorded; have {have}") from None

    @property
    def n(self) -> int:
        return int(self.mass_kg.shape[0])

    @property
    def dt_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])

    def wk_rms(self, channel: str = "cg_accel_mps2") -> NDArray[np.float64]:
        """ISO 2631-1 W_k weighted RMS over time of a (scalar) acceleration channel, (n,)."""
        from busuq.envs.iso2631 import wk_weighted_rms

        return np.asarray(wk_weighted_rms(self[channel], 1.0 / self.dt_s), dtype=float)

    def summary(self, sim: int = 0) -> dict[str, dict[str, float]]:
        """``{"max_abs": {...}, "rms": {...}}`` of acceleration, deflection, wheel load.

        Deflection and wheel load are taken as the maximum over time and over the four
        corners; ``rms`` is the largest per-corner RMS. Also ``wk_rms.cg_accel_mps2``.
        """
        out: dict[str, dict[str, float]] = {"max_abs": {}, "rms": {}}
        for name in ("cg_accel_mps2", "deflection_m", "wheel_load_n"):
            if name not in self.channels:
                continue
            x = self.channels[name][sim]
            out["max_abs"][name] = float(np.max(np.abs(x)))
            rms = np.sqrt(np.mean(x**2, axis=0))
            out["rms"][name] = float(np.max(rms))
        if "cg_accel_mps2" in self.channels:
            out["wk_rms"] = {"cg_accel_mps2": float(self.wk_rms()[sim])}
        return out

    def to_csv(self, path: str | Path, sim: int = 0) -> Path:
        """Write one simulation's channels as CSV (atomically). Returns the path."""
        path = Path(path)
        cols = [self.time_s]
        header = ["time_s"]
        for name, arr in self.channels.items():
            a = arr[sim]
            if a.ndim == 1:
                cols.append(a)
                header.append(name)
            else:
                for k, c in enumerate(N.CORNERS):
                    cols.append(a[:, k])
                    header.append(f"{name.rsplit('_', 1)[0]}_{c}_{name.rsplit('_', 1)[1]}")
        table = np.column_stack(cols)
        with atomic_open(path) as fh:
            np.savetxt(fh, table, delimiter=",", header=",".join(header), comments="",
                       fmt="%.9g")
        return path


def _road_heights(road: Road | Sequence[Road], t: NDArray, n: int) -> NDArray[np.float64]:
    if isinstance(road, (list, tuple)):
        if len(road) != n:
            raise ValueError(f"road: got {len(road)} roads for {n} simulations")
        q = np.stack([np.asarray(r.heights(t), float) for r in road])
    else:
        q = np.broadcast_to(np.asarray(road.heights(t), float), (n, t.size, 4))
    if q.shape != (n, t.size, 4):
        raise ValueError(f"road.heights(t) must have shape ({t.size}, 4), got {q.shape[1:]}")
    if not np.all(np.isfinite(q)):
        raise ValueError("road: heights contain NaN or inf")
    return q


def simulate(masses_kg: ArrayLike, road: Road | Sequence[Road], duration_s: float, *,
             params: BusParams | None = None, bus: BusModel | None = None,
             channels: Sequence[str] | None = None,
             damping_n_s_per_m: ArrayLike | None = None,
             per_sim_params: Sequence[BusParams] | None = None,
             nthread: int | None = None, segment_steps: int | None = None) -> SimResult:
    """Simulate ``n`` buses (one per mass) over ``road`` from rest in equilibrium.

    Args:
        masses_kg: scalar or ``(n,)`` sprung masses, kg, each within 5,000-40,000 kg.
        road: a :class:`Road` shared by all runs, or a sequence of ``n`` roads.
        duration_s: simulated time, s (> 0).
        params: bus parameters (default Table 1); ignored if ``bus`` is given.
        bus: an existing :class:`BusModel` to reuse (its current mass is not changed).
        channels: names from :data:`CHANNELS` to record (default: all).
        damping_n_s_per_m: damper coefficients, scalar or ``(4,)`` or ``(n, 4)``
            (default: the nominal passive c of each simulation's parameters).
        per_sim_params: ``n`` parameter sets, one per simulation (their sprung mass is
            replaced by ``masses_kg``): air springs, tyres, dampers, unsprung masses and
            inertias may differ; the geometry must equal the model's
            (:meth:`BusModel.params_fields`).
        nthread: threads for the batch (default: all cores; results do not depend on it).
        segment_steps: physics steps per native call (default: bounded by memory).

    Returns:
        :class:`SimResult` with every channel on the grid ``t_k = k dt``.

    Raises:
        ValueError: bad masses, duration, channels or road.
        SimulationDiverged: a crushed spring, a non-finite state or a MuJoCo warning.
    """
    m = np.atleast_1d(check_mass(masses_kg, "masses_kg")).astype(float)
    if m.ndim != 1 or m.size == 0:
        raise ValueError(f"masses_kg must be a scalar or a non-empty 1-D array, got {m.shape}")
    duration_s = check_number("duration_s", duration_s, "s", 0.0, math.inf, lo_open=True,
                              hi_open=True)
    names = list(CHANNELS) if channels is None else list(channels)
    for name in names:
        if name not in CHANNELS:
            raise ValueError(f"unknown channel {name!r}; known: {', '.join(CHANNELS)}")
    bus = bus or BusModel(params)
    model = bus.model
    n = m.size
    dt = bus.timestep_s
    nstep = int(round(duration_s / dt))
    if nstep < 1:
        raise ValueError(f"duration_s={duration_s!r} s is shorter than one step ({dt} s)")
    t = np.arange(nstep + 1) * dt
    q = _road_heights(road, t, n)
    if per_sim_params is not None:
        if len(per_sim_params) != n:
            raise ValueError(f"per_sim_params: got {len(per_sim_params)} parameter sets for "
                             f"{n} masses")
        sims = [p.with_mass(mk) for p, mk in zip(per_sim_params, m, strict=True)]
    else:
        sims = [bus.params.with_mass(mk) for mk in m]
    if damping_n_s_per_m is None:
        c = np.array([[p.front.damper.damping_n_s_per_m] * 2
                      + [p.rear.damper.damping_n_s_per_m] * 2 for p in sims])
    else:
        c = np.broadcast_to(np.asarray(damping_n_s_per_m, float), (n, 4))
    if np.any(~np.isfinite(c)) or np.any(c < 0):
        raise ValueError("damping_n_s_per_m must be finite and >= 0 N s/m")

    nthread = (os.cpu_count() or 1) if nthread is None else check_count("nthread", nthread)
    nthread = min(nthread, n)
    b = mjbatch.Batch(model, n, nthread)
    for name, value in bus.params_fields(sims).items():
        b.expand(name)[...] = value
    b.set_const()
    b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE.value)
    ctrl0 = np.zeros((n, model.nu))
    ctrl0[:, bus.index.damper] = c
    b.ctrl[...] = ctrl0
    b.act[:, bus.index.tyre_act] = q[:, 0]
    b.forward()

    statics = StaticState.stack([static_state(p, p.body.sprung_mass_kg) for p in sims]
                                ).map(lambda x: x[:, None])
    kt = np.array([[p.front.tyre.stiffness_n_per_m] * 2 + [p.rear.tyre.stiffness_n_per_m] * 2
                   for p in sims])[:, None, :]
    out = {name: np.empty((n, nstep + 1) + ((4,) if CHANNELS[name].per_corner else ()))
           for name in names}

    def store(sl: slice, qpos, qvel, qacc, act) -> None:
        for name in names:
            out[name][:, sl] = channel_values(bus, name, qpos, qvel, qacc, act, statics, kt=kt)

    # state at t_0 (qacc from the forward pass)
    state0 = [np.array(b.qpos)[:, None], np.array(b.qvel)[:, None], np.array(b.qacc)[:, None],
              np.array(b.act)[:, None]]
    seg = (check_count("segment_steps", segment_steps) if segment_steps is not None
           else max(1, min(nstep, _DEFAULT_SEGMENT_ELEMENTS // n)))
    prev = state0
    k0 = 0  # steps done
    tyre = bus.index.tyre
    while k0 < nstep:
        k1 = min(nstep, k0 + seg)
        ns = k1 - k0
        control = np.empty((n, ns, model.nu))
        control[...] = ctrl0[:, None, :]
        control[:, :, tyre] = np.diff(q[:, k0:k1 + 1], axis=1) / dt
        with timers_off:
            rec = b.rollout(ns, control, record=("qpos", "qvel", "qacc", "act"))
        _check_batch(b, rec["qpos"], rec["qvel"], t, k0)
        # records: state after each substep; qacc recorded at substep j is the acceleration
        # at the state before it, i.e. at t_{k0+j}.
        qpos_all = np.concatenate([prev[0], rec["qpos"]], axis=1)
        qvel_all = np.concatenate([prev[1], rec["qvel"]], axis=1)
        act_all = np.concatenate([prev[3], rec["act"]], axis=1)
        qacc_all = rec["qacc"]  # t_{k0} .. t_{k1-1}
        # rows t_{k0} .. t_{k1-1}
        store(slice(k0, k1), qpos_all[:, :-1], qvel_all[:, :-1], qacc_all, act_all[:, :-1])
        # pin the road activation to its exact value (no drift from summing slopes)
        b.act[:, bus.index.tyre_act] = q[:, k1]
        prev = [qpos_all[:, -1:], qvel_all[:, -1:], None, np.array(b.act)[:, None]]
        k0 = k1
    b.forward()
    _check_batch(b, np.array(b.qpos)[:, None], np.array(b.qvel)[:, None], t, nstep)
    store(slice(nstep, nstep + 1), np.array(b.qpos)[:, None], np.array(b.qvel)[:, None],
          np.array(b.qacc)[:, None], np.array(b.act)[:, None])
    for name, arr in out.items():
        if not np.all(np.isfinite(arr)):
            sim = int(np.flatnonzero(~np.isfinite(arr).reshape(n, -1).all(axis=1))[0])
            raise SimulationDiverged(f"non-finite {name}", time_s=float("nan"), sim=sim)
    desc = road.describe() if hasattr(road, "describe") else {"road": type(road).__name__}
    meta = {"timestep_s": dt, "integrator": bus.params.sim.integrator, "road": desc,
            "duration_s": float(nstep * dt)}
    return SimResult(time_s=t, mass_kg=m, channels=out, meta=meta)


def _check_batch(b: mjbatch.Batch, qpos: NDArray, qvel: NDArray, t: NDArray, k0: int) -> None:
    check_diverged_userdata(np.asarray(b.userdata))
    warn = np.asarray(b.warning)[:, :, 0]
    bad = np.flatnonzero(warn[:, :6].sum(axis=1))
    finite = np.isfinite(qpos).all(axis=(1, 2)) & np.isfinite(qvel).all(axis=(1, 2))
    if bad.size or not finite.all():
        sim = int(bad[0]) if bad.size else int(np.flatnonzero(~finite)[0])
        rows = np.flatnonzero(~(np.isfinite(qpos[sim]).all(axis=1)
                                & np.isfinite(qvel[sim]).all(axis=1)))
        time_s = float(t[k0 + 1 + rows[0]]) if rows.size else float(t[k0])
        kinds = [mujoco.mjtWarning(i).name for i in range(6) if warn[sim, i]]
        raise SimulationDiverged(
            "non-finite or out-of-range state" + (f" (MuJoCo {', '.join(kinds)})" if kinds
                                                   else ""), time_s=time_s, sim=sim)
