"""The compiled MuJoCo bus model, re-parameterisable in place for any sprung mass.

:class:`BusModel` compiles the MJCF of :mod:`busuq.envs.mjcf` once, installs the native
air-spring callback, and maps a sprung mass onto the model's fields without rebuilding XML:
the body mass and inertias, the springs' static pressure and height (``biasprm``), the tyre
preloads, then ``mj_setConst``. ``qpos = qvel = 0`` (with the road at zero) is then the exact
static equilibrium of that mass.

Example:
    >>> bus = BusModel()
    >>> bus.set_mass(15_742.0)
    >>> data = bus.make_data()
    >>> bool(abs(data.qacc).max() < 1e-6)
    True
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.envs import mjcf, native
from busuq.envs import names as N
from busuq.envs.airspring import StaticState, check_mass, static_state
from busuq.envs.params import BusParams


def _console_log_only() -> None:
    """Keep MuJoCo's warnings and errors on stderr, out of the working folder.

    By default MuJoCo also appends every warning (a diverging state) and error to
    ``MUJOCO_LOG.TXT`` in the current folder: a file busuq users did not ask for, in
    whatever folder they ran a command. Set once when busuq's model module is imported.
    """
    config_cls = getattr(mujoco, "MjLogConfig", None)
    if config_cls is None:  # pragma: no cover - MuJoCo before the log configuration
        return
    config = config_cls.get()
    config.logto_file = False
    config.set()


_console_log_only()

__all__ = ["BusModel", "ModelIndex", "SimulationDiverged", "check_diverged_userdata"]


class SimulationDiverged(RuntimeError):
    """A simulation left the physical domain (non-finite state or a crushed spring).

    Attributes:
        time_s: simulated time of the event, s.
        corner: corner name (``"fl"``, ...) or None when not corner-specific.
        sim: index of the simulation in a batch (0 for a single run).
        reason: short description.
    """

    def __init__(self, reason: str, *, time_s: float, corner: str | None = None,
                 sim: int = 0) -> None:
        self.reason, self.time_s, self.corner, self.sim = reason, float(time_s), corner, sim
        where = f" at corner {corner}" if corner else ""
        super().__init__(f"simulation {sim} diverged at t={time_s:.4f} s{where}: {reason}")


def check_diverged_userdata(userdata: NDArray, *, sims: ArrayLike | None = None) -> None:
    """Raise :class:`SimulationDiverged` if the C callback flagged a crushed spring.

    Args:
        userdata: ``(n, >=4)`` (or ``(4,)``) userdata rows of the simulations.
        sims: their indices for the message (default ``0..n-1``).
    """
    u = np.atleast_2d(np.asarray(userdata))
    hit = np.flatnonzero(u[:, 0] != 0)
    if hit.size:
        i = int(hit[0])
        idx = int(np.asarray(sims)[i]) if sims is not None else i
        corner = N.CORNERS[int(u[i, 0]) - 1]
        raise SimulationDiverged(
            f"air-spring height {u[i, 2]:.4g} m <= 0 (extension {u[i, 3]:.4g} m): the spring "
            "is crushed", time_s=u[i, 1], corner=corner, sim=idx)


@dataclass(frozen=True)
class ModelIndex:
    """Integer ids of the model's elements, looked up once by name."""

    body: int
    body_dofs: NDArray[np.int_]
    """dof addresses of heave, roll, pitch."""
    wheel_dofs: NDArray[np.int_]
    """dof addresses of the four wheel slides (FL, FR, RL, RR)."""
    spring: NDArray[np.int_]
    damper: NDArray[np.int_]
    """the actuators whose ctrl is the damping coefficient: the spring actuators (one
    actuator carries spring and damper)."""
    active: NDArray[np.int_]
    tyre: NDArray[np.int_]
    tyre_act: NDArray[np.int_]
    """addresses of the tyre actuators' activations (the road heights) in ``act``."""
    reservoir: NDArray[np.int_]
    """the ``reservoir_*`` actuators (empty in a model without orifice reservoirs)."""
    reservoir_act: NDArray[np.int_]
    """addresses of their activations (the reservoirs' relative gas densities minus 1)."""
    lagged: NDArray[np.int_]
    """the actuators with a lag (the dampers or the active forces; empty without a lag)."""
    lag_act: NDArray[np.int_]
    """addresses of their activations (the applied damping coefficients or forces)."""
    wk: int
    """the ``wk_filter`` actuator (-1 if the model has none)."""
    wk_act: NDArray[np.int_]
    """addresses of its 9 activations (the W_k filter state, the heave velocity one physics
    step ago; empty without one)."""

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ModelIndex:
        def aid(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

        def dof(name: str) -> int:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            return int(model.jnt_dofadr[j])

        tyre = np.array([aid(n) for n in N.TYRE_ACTUATORS])
        reservoir = np.array([aid(n) for n in N.RESERVOIR_ACTUATORS])
        reservoir = reservoir[reservoir >= 0]
        controlled = np.array([aid(n) for n in N.SPRING_ACTUATORS + N.ACTIVE_ACTUATORS])
        tag = model.actuator_dynprm[controlled, 0]
        lagged = controlled[tag == mjcf.LAG_TAG]
        wk = aid(N.WK_FILTER_ACTUATOR)
        wk_act = np.zeros(0, dtype=int)
        if wk >= 0:
            nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, N.WK_FILTER_NUMERIC)
            prm = model.actuator_dynprm[wk]
            if (prm[0] != mjcf.WK_TAG or int(prm[1]) != nid or int(prm[2]) != dof(N.HEAVE_JOINT)
                    or model.actuator_actnum[wk] != 9):  # pragma: no cover - model layout
                raise ValueError("the wk_filter actuator does not name its numeric field and "
                                 "the heave dof")
            wk_act = model.actuator_actadr[wk] + np.arange(9)
        return cls(
            body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, N.SPRUNG_BODY),
            body_dofs=np.array([dof(n) for n in N.BODY_JOINTS]),
            wheel_dofs=np.array([dof(n) for n in N.WHEEL_JOINTS]),
            spring=np.array([aid(n) for n in N.SPRING_ACTUATORS]),
            damper=np.array([aid(n) for n in N.SPRING_ACTUATORS]),
            active=np.array([aid(n) for n in N.ACTIVE_ACTUATORS]),
            tyre=tyre,
            tyre_act=np.array([model.actuator_actadr[i] for i in tyre]),
            reservoir=reservoir,
            reservoir_act=np.array([model.actuator_actadr[i] for i in reservoir], dtype=int),
            lagged=lagged,
            lag_act=np.array([model.actuator_actadr[i] for i in lagged], dtype=int),
            wk=int(wk),
            wk_act=wk_act,
        )


class BusModel:
    """The 7-DOF bus as a MuJoCo model whose sprung mass can be changed in place.

    Args:
        params: bus parameters (default: the paper's Table 1); ``params.body.sprung_mass_kg``
            is the initial mass.
        spring_model: ``"polytropic"`` (default, the paper's air spring through the native
            callback) or ``"linear"`` (same static state and stiffness, for comparison).
        visual: build the renderable model (default) or the physics alone
            (:func:`busuq.envs.mjcf.build_xml`: same ids and dynamics, no geoms, sites,
            camera or light; for batches that are never rendered).
        lag: a lag between the damper or active controls and the applied values
            (:class:`busuq.envs.mjcf.ActuatorLag`; the env's as-built actuators); None: none.
        wk_filter: carry the W_k comfort filter at the physics step in the activations
            (the env's models; :func:`busuq.envs.mjcf.build_xml`).

    Attributes:
        model: the ``mujoco.MjModel`` (mutated by :meth:`set_mass`).
        index: element ids (:class:`ModelIndex`).
        corner_jacobian: ``(4, 3)`` map from body (heave, roll, pitch) to corner heights.
    """

    def __init__(self, params: BusParams | None = None, *,
                 spring_model: str = "polytropic", visual: bool = True,
                 lag: mjcf.ActuatorLag | None = None, wk_filter: bool = False) -> None:
        self.params = params or BusParams()
        self.spring_model = spring_model
        self.visual = bool(visual)
        self.lag = lag
        reservoir = spring_model == "polytropic" and mjcf.has_reservoir(self.params)
        native.install(bias=spring_model == "polytropic",
                       dynamics=reservoir or lag is not None or wk_filter)
        self.model = mujoco.MjModel.from_xml_string(
            mjcf.build_xml(self.params, spring_model=spring_model, visual=self.visual,
                           lag=lag, wk_filter=wk_filter)
        )
        self.index = ModelIndex.of(self.model)
        self.has_reservoir = self.index.reservoir.size > 0
        xs, ys = mjcf.corner_geometry(self.params)
        self.corner_jacobian = np.stack([np.ones(4), ys, xs], axis=1)
        self._scratch = mujoco.MjData(self.model)
        self._mass_kg = float("nan")
        self.set_mass(self.params.body.sprung_mass_kg)

    # ------------------------------------------------------------------ parameters
    @property
    def mass_kg(self) -> float:
        """The sprung mass the model is currently set to, kg."""
        return self._mass_kg

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def passive_damping_n_s_per_m(self) -> NDArray[np.float64]:
        """Nominal damper coefficients per corner (4,), N s/m."""
        p = self.params
        return np.array([p.front.damper.damping_n_s_per_m] * 2
                        + [p.rear.damper.damping_n_s_per_m] * 2)

    @property
    def tyre_stiffness_n_per_m(self) -> NDArray[np.float64]:
        p = self.params
        return np.array([p.front.tyre.stiffness_n_per_m] * 2 + [p.rear.tyre.stiffness_n_per_m] * 2)

    def static_state(self, mass_kg: ArrayLike | None = None) -> StaticState:
        """Static spring state for ``mass_kg`` (default: the current mass)."""
        return static_state(self.params, self._mass_kg if mass_kg is None else mass_kg)

    def mass_fields(self, masses_kg: ArrayLike) -> dict[str, NDArray[np.float64]]:
        """Model fields that depend on the sprung mass, for each mass.

        Returns:
            ``{"body_mass": (n, nbody), "body_inertia": (n, nbody, 3),
            "actuator_biasprm": (n, nu, 10)}``; write them into a model (or a
            ``mujoco.batch.Batch`` via ``expand``) and run ``mj_setConst`` afterwards.

        Raises:
            ValueError: a mass outside the allowed range.
        """
        m = np.atleast_1d(check_mass(masses_kg)).astype(float)
        if m.ndim != 1:
            raise ValueError(f"masses_kg must be a scalar or 1-D, got shape {m.shape}")
        fields = self._fields(self.params, m)
        del fields["actuator_gainprm"]  # does not depend on the mass
        return fields

    def params_fields(self, params: Sequence[BusParams]) -> dict[str, NDArray[np.float64]]:
        """Model fields of buses that differ from this model's in any physical parameter.

        Each entry of ``params`` may change the sprung mass, the gyration radii, the unsprung
        masses, the air springs and the tyre stiffness (the dampers are controls: pass their
        coefficients to the simulation); the geometry (CG distances, track
        widths), gravity and the numerical settings must equal the model's, since they are
        compiled into its structure.

        Returns:
            the fields of :meth:`mass_fields` and ``"actuator_gainprm": (n, nu, 10)`` (the
            tyre stiffness), one row per entry of ``params``.

        Raises:
            ValueError: a geometry, gravity or simulation setting differs from the model's
                (names the field).
        """
        rows = []
        for p in params:
            self._check_compatible(p)
            rows.append(self._fields(p, np.array([p.body.sprung_mass_kg])))
        if not rows:
            return self._fields(self.params, np.empty(0))
        return {name: np.concatenate([r[name] for r in rows]) for name in rows[0]}

    def _fields(self, p: BusParams, m: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """The model fields of buses with parameters ``p`` and sprung masses ``m`` (n,).

        Every expression is elementwise in the mass, so a bus gets the same numbers alone
        or among others (tested).
        """
        ix, model, n = self.index, self.model, m.size
        body_mass = np.broadcast_to(model.body_mass, (n, model.nbody)).copy()
        body_inertia = np.broadcast_to(model.body_inertia, (n, model.nbody, 3)).copy()
        biasprm = np.broadcast_to(model.actuator_biasprm, (n, model.nu, 10)).copy()
        gainprm = np.broadcast_to(model.actuator_gainprm, (n, model.nu, 10)).copy()
        body_mass[:, ix.body] = m
        body_mass[:, [model.dof_bodyid[d] for d in ix.wheel_dofs]] = \
            [p.front.unsprung_mass_kg] * 2 + [p.rear.unsprung_mass_kg] * 2
        body_inertia[:, ix.body] = mjcf.body_inertia(p, m).T
        if self.spring_model == "polytropic":
            act = ix.reservoir_act if self.has_reservoir else None
            biasprm[:, ix.spring] = mjcf.spring_biasprm(p, m, act)
            if self.has_reservoir:
                biasprm[:, ix.reservoir] = mjcf.reservoir_biasprm(p, m)
        else:
            biasprm[:, ix.spring] = mjcf.linear_spring_biasprm(p, m)
        kt = np.array([p.front.tyre.stiffness_n_per_m] * 2 + [p.rear.tyre.stiffness_n_per_m] * 2)
        biasprm[:, ix.tyre, 0] = mjcf.tyre_preload(p, m)
        biasprm[:, ix.tyre, 1] = -kt
        gainprm[:, ix.tyre, 0] = kt
        return {"body_mass": body_mass, "body_inertia": body_inertia,
                "actuator_biasprm": biasprm, "actuator_gainprm": gainprm}

    def _check_compatible(self, p: BusParams) -> None:
        mine = self.params
        pairs = [("front.cg_distance_m", p.front.cg_distance_m, mine.front.cg_distance_m),
                 ("rear.cg_distance_m", p.rear.cg_distance_m, mine.rear.cg_distance_m),
                 ("front.track_width_m", p.front.track_width_m, mine.front.track_width_m),
                 ("rear.track_width_m", p.rear.track_width_m, mine.rear.track_width_m),
                 ("gravity_mps2", p.gravity_mps2, mine.gravity_mps2),
                 ("sim", p.sim, mine.sim)]
        for name, a, b in pairs:
            if a != b:
                raise ValueError(f"{name}={a!r} differs from the compiled model's {b!r}; "
                                 "build a BusModel with these parameters instead")
        if self.spring_model == "polytropic" and mjcf.has_reservoir(p) != self.has_reservoir:
            raise ValueError(
                "orifice_conductance_m3_per_s_pa: a bus with an orifice reservoir and one "
                "without have different model structures (reservoir states); build a "
                "BusModel with these parameters instead")

    def set_mass(self, mass_kg: float) -> None:
        """Re-parameterise the model for sprung mass ``mass_kg`` in place (no XML rebuild).

        Raises:
            ValueError: a mass outside the allowed range (names value, unit, range).
        """
        fields = self.mass_fields([mass_kg])
        for name, value in fields.items():
            getattr(self.model, name)[...] = value[0]
        mujoco.mj_setConst(self.model, self._scratch)
        self._mass_kg = float(mass_kg)

    # ------------------------------------------------------------------ state
    def nominal_ctrl(self) -> NDArray[np.float64]:
        """Controls for a passive run: dampers at their nominal c, no active force, flat road."""
        u = np.zeros(self.model.nu)
        u[self.index.damper] = self.passive_damping_n_s_per_m
        return u

    def rest_act(self) -> NDArray[np.float64]:
        """The activations at rest: 0, except the lagged actuators' applied values
        (:attr:`busuq.envs.mjcf.ActuatorLag.rest`)."""
        act = np.zeros(self.model.na)
        if self.lag is not None:
            act[self.index.lag_act] = self.lag.rest
        return act

    def make_data(self, road_m: ArrayLike | None = None) -> mujoco.MjData:
        """A fresh ``MjData`` at rest in the static equilibrium, forward dynamics computed.

        Args:
            road_m: initial road height under each wheel (4,), m (default 0). A non-zero
                start height leaves the bus out of equilibrium by that much.
        """
        d = mujoco.MjData(self.model)
        self.reset_data(d, road_m)
        return d

    def reset_data(self, data: mujoco.MjData, road_m: ArrayLike | None = None) -> None:
        """Reset ``data`` to rest at the static equilibrium and run ``mj_forward``."""
        mujoco.mj_resetData(self.model, data)
        data.ctrl[:] = self.nominal_ctrl()
        if self.lag is not None:
            data.act[self.index.lag_act] = self.lag.rest
        if road_m is not None:
            data.act[self.index.tyre_act] = np.asarray(road_m, float)
        mujoco.mj_forward(self.model, data)
