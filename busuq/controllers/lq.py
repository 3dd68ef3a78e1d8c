"""Linear-quadratic controllers: LQR, preview LQR, their clipped semi-active versions, LQG.

All are designed on the discrete linear model of :mod:`busuq.controllers.linear` at the
design mass of :mod:`busuq.controllers.scheduling` (``design_mass``; the default
``"robust"`` is stable with a margin on every mass of the env's range), for the bus of
:mod:`busuq.controllers.realism` (``design_realism``: ideal, or as built with the actuator's
lag and delay, the sensors' noise and the preview camera), with the cost of
:class:`~busuq.controllers.linear.LQWeights`, and act every control period:

- :class:`LQR` (``lqr``, active): ``u = -K x - G_0 r``, full state and the road under the
  wheels (privileged), forces clipped to ``+-F_max``.
- :class:`PreviewLQR` (``preview_lqr``, active): ``u = -K x - sum_n G_n r_{k+n}`` with the
  previewed road (:class:`~busuq.controllers.preview.RoadPreview`); ``preview="none"`` is
  :class:`LQR`, the same code and numbers.
- :class:`ClippedLQR` (``clipped_lqr``) and :class:`ClippedPreviewLQR`
  (``clipped_preview_lqr``), semi-active, the clipped-optimal law (Tseng & Hedrick 1994,
  *Semi-active control laws - optimal and sub-optimal*, Vehicle System Dynamics 23; Butsuen
  1989): the LQ force ``u`` is designed on the bus with dampers at ``c_ref`` (the softest,
  ``c_min``, by default), the damper must give ``F* = u - c_ref d'``, and it does where that
  is dissipative: ``c = clip(-F* / d', c_min, c_max)`` if ``F* d' < 0``, else ``c_min``.
  The action only selects a coefficient in the damping range, so the damper force
  ``-c d'`` never adds energy, by construction.
- :class:`LQG` (``lqg``, active): the LQR's gains on the estimate of a steady-state Kalman
  filter of the sensors (:func:`~busuq.controllers.linear.kalman_filter`); no privileged
  input with ``design_mass`` ``"robust"``, ``"nominal"`` or ``"estimate"``.

With the actuator modelled (``design_realism="as_built"`` on an env with a lag or a
delay), the design model's state holds the actuator's states, which each controller tracks
from the commands it sent (:class:`~busuq.controllers.linear.ActuatorTracker`; the
semi-active laws track the coefficients and feed back the force beyond ``c_ref`` they give
at the measured extension rate).

Privileged inputs: ``lqr``, ``preview_lqr``, ``clipped_lqr`` and ``clipped_preview_lqr``
feed back the full state and the road under the wheels (``observe_full_state=True``);
``lqg`` reads only the 20 sensors; ``design_mass="true"`` is the exact mass (privileged).
"""

from __future__ import annotations

import inspect
from abc import abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.controllers.base import (
    Controller,
    coefficient_action,
    episode_starts,
    realisable_ratio,
    sensor_columns,
)
from busuq.controllers.linear import (
    ROAD_LEAK_RAD_PER_S,
    ActuatorTracker,
    DiscreteModel,
    LQDesign,
    LQWeights,
    discrete_model,
    kalman_filter,
    lqg_closed_loop,
    spectral_radius,
    state_feedback_closed_loop,
)
from busuq.controllers.preview import CameraRoadPreview, RoadPreview, preview_requirements
from busuq.controllers.realism import DESIGN_REALISMS, design_bus
from busuq.controllers.scheduling import (
    NOMINAL_MASS_KG,
    ROBUST_TIME_CONSTANT_S,
    MassSchedule,
    fleet_masses,
    mass_requirements,
    robust_design_mass,
)
from busuq.utils.validation import check_choice, check_number

__all__ = ["LQG", "LQR", "ClippedLQR", "ClippedPreviewLQR", "ModelBasedController",
           "PreviewLQR", "clipped_coefficients", "full_state"]

#: The full-state observation entries, in the model's state order ``[q (7), q' (7)]``.
_STATE = ("body_qpos", "wheel_qpos_m", "body_qvel", "wheel_qvel_mps")


_BLAS: list[Any] = []


def _blas_controller() -> Any:
    """The process's :class:`threadpoolctl.ThreadpoolController` (made once)."""
    if not _BLAS:
        from threadpoolctl import ThreadpoolController

        _BLAS.append(ThreadpoolController())
    return _BLAS[0]


def full_state(obs: NDArray[np.float64], slices: dict[str, slice]) -> NDArray[np.float64]:
    """``(n, 14)`` model state ``[q, q']`` from a full-state observation."""
    return np.concatenate([obs[:, slices[k]] for k in _STATE], axis=1)


def clipped_coefficients(force_n: NDArray, rate_mps: NDArray, c_min: float,
                         c_max: float) -> NDArray[np.float64]:
    """The damper coefficients that realise ``force_n`` where it is dissipative.

    ``c = clip(-F / d', c_min, c_max)`` where ``F d' < 0``, else ``c_min`` (the force along
    the extension ``F``, the extension rate ``d'``; the damper gives ``-c d'``).
    """
    return np.clip(realisable_ratio(-np.asarray(force_n), np.asarray(rate_mps)), c_min, c_max)


class ModelBasedController(Controller):
    """Base of the model-based controllers: options, design mass and realism, per-row state.

    Subclasses set ``action_mode``, ``observes_full_state`` and ``has_preview``; their
    constructor's keywords are their options. :meth:`env_requirements` returns the env
    keywords the options need; an unknown option is an error naming the allowed ones.

    A row's state (a filter, the remembered road, the tracked actuator) is reset where an
    episode starts: where ``predict`` gets ``episode_start`` True, and where the 20 sensors
    are all exactly 0 (the observation of a reset of a bus without sensor noise: the bus at
    rest in its equilibrium, which no step of a moving bus gives). Call ``predict`` once per
    env step.

    Attributes:
        design_realism: ``"ideal"`` or ``"as_built"`` (resolved; :func:`design_bus`).
        bus: what the design models (:class:`~busuq.controllers.realism.DesignBus`).
        design_mass_kg: the mass of the shared design (``"robust"``, ``"nominal"``), else
            None.
    """

    action_mode = "active"
    observes_full_state = True
    has_preview = False
    #: default cost weights by preview mode (``"none"`` for every mode not listed); a
    #: weight given as None takes its default
    DEFAULT_WEIGHTS: dict[str, dict[str, float]] = {
        "none": {"q_defl": 0.3, "q_tyre": 1.0, "r_force": 0.002, "q_roll": 0.1,
                 "q_pitch": 0.1}}

    @classmethod
    def _weights(cls, mode: str, **given: float | None) -> LQWeights:
        # the map preview has the look-ahead's layout and range: its weights too
        key = "lookahead" if mode == "map" else mode
        base = {**cls.DEFAULT_WEIGHTS["none"], **cls.DEFAULT_WEIGHTS.get(key, {})}
        return LQWeights(**{k: base[k] if v is None else v for k, v in given.items()})

    @classmethod
    def option_names(cls) -> tuple[str, ...]:
        """The keyword options of the constructor."""
        sig = inspect.signature(cls.__init__)
        return tuple(p for p in sig.parameters if p not in ("self", "env"))

    @classmethod
    def env_requirements(cls, **options: Any) -> dict[str, Any]:
        """The env keywords for these options: the action mode, the full state (where the
        controller feeds it back), the mass observation of ``design_mass`` and the preview.

        Raises:
            ValueError: an option this controller does not have, or a bad value of
                ``design_mass``, ``design_realism``, ``preview``, ``preview_distance_m``,
                ``preview_points``.
        """
        allowed = cls.option_names()
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise ValueError(f"{cls.__name__} has no option(s) {unknown}; its options are "
                             f"{list(allowed)}")
        sig = inspect.signature(cls.__init__).parameters
        opt = {k: options.get(k, sig[k].default) for k in allowed}
        req: dict[str, Any] = {"action_mode": cls.action_mode}
        if cls.observes_full_state:
            req["observe_full_state"] = True
        req.update(mass_requirements(opt["design_mass"]))
        if opt["design_realism"] is not None:
            check_choice("design_realism", opt["design_realism"], DESIGN_REALISMS)
        if cls.has_preview:
            req.update(preview_requirements(opt["preview"], opt["preview_distance_m"],
                                            opt["preview_points"]))
        return req

    def __init__(self, env: Any, *, design_mass: str, mass_kg: float,
                 design_realism: str | None) -> None:
        super().__init__(env)
        s = self.settings
        if self.observes_full_state and not s.observe_full_state:
            raise ValueError(f"{type(self).__name__} needs observe_full_state=True (it feeds "
                             "back the full state and the road under the wheels)")
        check_number("mass_kg", mass_kg, "kg", 5_000.0, 40_000.0)
        mass_requirements(design_mass)  # names a bad design_mass before any design
        self.design_realism, self.bus = design_bus(s, design_realism)
        self.params = s.bus_params()
        self.dt = float(s.control_period_s)
        self.fmax = float(s.max_active_force_n)
        from busuq.envs.episode import rest_command

        self.tracker = ActuatorTracker(self.bus.actuator_time_constant_s,
                                       self.bus.actuator_delay_steps, self.dt,
                                       rest=rest_command(s))
        self._plants: dict[float, DiscreteModel] = {}
        self._prepare(env)
        fixed = float(mass_kg)
        if design_mass == "robust":
            fixed = robust_design_mass(
                lambda m: self.fleet_spectral_radius(self._stability_design(m)),
                s.mass_range(), mass_kg, float(np.exp(-self.dt / ROBUST_TIME_CONSTANT_S)))
        self.schedule = MassSchedule(design_mass, s, self.slices, fixed, self._build)
        self.design_mass_kg = fixed if self.schedule.shared else None
        self._rows = -1
        self._sensors = sensor_columns(self.slices)

    def _prepare(self, env: Any) -> None:
        """Set-up a subclass needs before its first design (nothing by default)."""

    def _damping(self) -> NDArray | None:
        """The dampers of the design model (None: the bus's own)."""
        return None

    def design_model(self, mass_kg: float) -> DiscreteModel:
        """The design model at ``mass_kg``: the plant with the dampers of :meth:`_damping`
        and the actuator's lag and delay the design knows (:attr:`bus`)."""
        return discrete_model(self.params, mass_kg, self.dt, self._damping(),
                              actuator_time_constant_s=self.bus.actuator_time_constant_s,
                              actuator_delay_steps=self.bus.actuator_delay_steps)

    def plant(self, mass_kg: float) -> DiscreteModel:
        """The design model at ``mass_kg`` as a plant the designs are checked on (cached)."""
        m = float(mass_kg)
        if m not in self._plants:
            self._plants[m] = self.design_model(m)
        return self._plants[m]

    @abstractmethod
    def _build(self, mass_kg: float) -> Any:
        """The design at ``mass_kg`` (cached by :attr:`schedule`)."""

    def _stability_design(self, mass_kg: float) -> Any:
        """The design at ``mass_kg`` as far as :meth:`closed_loop` needs it."""
        return self._build(mass_kg)

    @abstractmethod
    def closed_loop(self, design: Any, plant: DiscreteModel) -> NDArray[np.float64]:
        """The linear closed loop's matrix of ``design`` on ``plant`` (no limit active)."""

    def fleet_spectral_radius(self, design: Any = None,
                              masses_kg: NDArray | None = None) -> float:
        """The largest spectral radius of ``design``'s closed loop (default the shared
        design) over ``masses_kg`` (default the grid of the env's mass range,
        :func:`~busuq.controllers.scheduling.fleet_masses`)."""
        d = self.schedule.fixed if design is None else design
        if d is None:
            raise ValueError("a scheduled controller has no shared design; pass design=")
        ms = fleet_masses(self.settings.mass_range()) if masses_kg is None else masses_kg
        return max(spectral_radius(self.closed_loop(d, self.plant(m))) for m in ms)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], None]:
        """As :meth:`Controller.predict`, with the matrix products on one BLAS thread, and
        the actuator's tracked states advanced by the actions returned.

        The products are small (a batch of buses times a few hundred gains); on a shared
        machine OpenBLAS's own threads made one of them a hundred times slower than on
        one thread (``(16, 744) @ (744, 80)``: 31 ms against 0.1 ms, under a load
        average of about 6), so the step runs inside ``threadpoolctl``'s limit (about
        40 us per call).
        """
        with _blas_controller().limit(limits=1, user_api="blas"):
            a, st = super().predict(observation, state, episode_start, deterministic)
            if self.tracker.n_states:
                self.tracker.advance(self.commands(np.atleast_2d(a).astype(np.float64)))
        return a, st

    def commands(self, actions: NDArray[np.float64]) -> NDArray[np.float64]:
        """The actuator's commands ``(n, 4)`` of normalised actions, as the env maps them
        (the force ``a F_max``, N; the coefficient ``c_min + (a + 1) (c_max - c_min) / 2``,
        N s/m)."""
        if self.action_mode == "semi_active":
            return self.c_min + 0.5 * (actions + 1.0) * (self.c_max - self.c_min)
        return actions * self.fmax

    def begin_step(self, obs: NDArray, episode_start: NDArray | None) -> None:
        n = obs.shape[0]
        starts = episode_starts(obs, self._sensors, episode_start)
        if n != self._rows:
            self._rows = n
            starts = np.ones(n, dtype=bool)
        if starts.any():
            self.tracker.reset_rows(starts)
            self.reset_rows(starts)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        """Reset the state of ``rows`` ``(n,)`` (a new episode); nothing if memoryless."""

    def actuator_states(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n, n_actuator_states)`` the design model's actuator states, from the tracked
        commands: the forces (active), or the forces beyond ``c_ref`` the tracked
        coefficients give at the measured extension rate (semi-active)."""
        if self.tracker.state.shape[0] != obs.shape[0]:
            self.tracker.reset_rows(np.ones(obs.shape[0], dtype=bool))
        st = self.tracker.state
        if self.action_mode != "semi_active" or not st.shape[1]:
            return st
        rate = np.tile(self.extension_rate(obs), st.shape[1] // 4)
        return -(st - self.reference_damping_n_s_per_m) * rate

    def extension_rate(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n, 4)`` the suspensions' extension rates the semi-active laws realise their
        forces with: the observed deflection rate; as built with leaky-integrated
        velocities, the full state's ``J q'`` (exact; the observed rate is a leaky
        integral of the accelerometers)."""
        if self.bus.velocity_leak_time_constant_s is not None and self.observes_full_state:
            qd = np.concatenate([obs[:, self.slices[k]] for k in _STATE[2:]], axis=1)
            return qd @ self._jacobian.T
        return obs[:, self.slices["deflection_rate_mps"]]

    def realisation_rate(self, obs: NDArray[np.float64],
                         forces: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n, 4)`` the extension rate a semi-active law turns its force into a coefficient
        with: the measured one (:meth:`extension_rate`) for an instant damper; designed
        with the damper's lag or delay, the rate the design model predicts for the control
        instant the command has reached (``d + 1`` periods ahead: the coefficient is then
        mostly applied), with the command and the road ahead (its preview, or the
        random-walk prediction) in the model. On tuning seeds 100-163 of the as-built bus
        the predicted rate gave the clipped LQR -27.8 % W_k against -25.3 % with the
        measured one (the rate two periods ahead -25.4 %)."""
        if not self.tracker.n_states:
            return self.extension_rate(obs)
        z, road = self._step
        designs = ([self.schedule.fixed] * obs.shape[0] if self.schedule.shared
                   else self.schedule.row_designs)
        a = float(np.exp(-ROAD_LEAK_RAD_PER_S * self.dt))
        out = np.empty((obs.shape[0], 4))
        for i, d in enumerate(designs):
            m = getattr(d, "model", None) or d.lq.model
            zi, r0 = z[i], road[i, 0]
            for j in range(self.tracker.delay + 1):
                r1 = road[i, j + 1] if j + 1 < road.shape[1] else a * r0
                zi = m.A @ zi + m.E0 @ r0 + m.E1 @ r1 + (m.B @ forces[i] if j == 0 else 0.0)
                r0 = r1
            out[i] = m.jacobian @ zi[7:14]
        return out

    @property
    def _jacobian(self) -> NDArray[np.float64]:
        return self.plant(NOMINAL_MASS_KG).jacobian


class LQR(ModelBasedController):
    """Discrete-time LQR (active): ``u = -K x - G_0 r``, forces clipped to ``+-F_max``.

    Designed on :func:`~busuq.controllers.linear.discrete_model` (the control period's ZOH,
    the road linear in between) with the cost of :mod:`busuq.controllers.linear` and the
    road as a leaking random walk; the same design as :class:`PreviewLQR` without preview.
    State ``x = [q, q']`` and ``r`` the road under the wheels from the full-state
    observation (privileged); as built, ``x`` also holds the tracked actuator's states.

    Args:
        env: the env (``action_mode="active"``, ``observe_full_state=True``).
        mass_kg: the nominal design mass, kg (``design_mass="nominal"``; the heaviest
            considered for ``"robust"``).
        q_defl, q_tyre, r_force, q_roll, q_pitch: cost weights
            (:class:`~busuq.controllers.linear.LQWeights`; defaults: docs/env.md).
        design_mass: ``"robust"`` (default), ``"nominal"``, ``"true"`` or ``"estimate"``
            (:mod:`busuq.controllers.scheduling`).
        design_realism: ``"ideal"``, ``"as_built"`` or None (the env's bus;
            :mod:`busuq.controllers.realism`).

    Attributes:
        closed_loop_eigenvalues: of the shared design's ``A - B K`` at its design mass
            (discrete: inside the unit circle), for ``design_mass`` ``"robust"`` or
            ``"nominal"``.
    """

    action_mode = "active"

    def __init__(self, env: Any, mass_kg: float = NOMINAL_MASS_KG,
                 q_defl: float | None = None, q_tyre: float | None = None,
                 r_force: float | None = None, q_roll: float | None = None,
                 q_pitch: float | None = None, *, design_mass: str = "robust",
                 design_realism: str | None = None) -> None:
        self.weights = self._weights(self._preview_options()["mode"], q_defl=q_defl,
                                     q_tyre=q_tyre, r_force=r_force, q_roll=q_roll,
                                     q_pitch=q_pitch)
        self.mass_kg = float(mass_kg)
        self._n_gain = -1
        self._flat_gain: tuple[int, NDArray | None] = (-1, None)
        super().__init__(env, design_mass=design_mass, mass_kg=mass_kg,
                         design_realism=design_realism)
        if self.schedule.shared:
            self.design = self.schedule.fixed
            self.gain = self.design.K
            self.closed_loop_eigenvalues = self.design.closed_loop_eigenvalues

    def _preview_options(self) -> dict[str, Any]:
        return {"mode": "none"}

    def _prepare(self, env: Any) -> None:
        from busuq.controllers.base import env_settings

        u = env_settings(env)
        a = float(np.exp(-ROAD_LEAK_RAD_PER_S * u.settings.control_period_s))
        kw = self._preview_options()
        if kw["mode"] == "lookahead" and self.bus.camera:
            self.preview: RoadPreview = CameraRoadPreview(
                u, a, noise_std_m=self.bus.preview_noise_std_m,
                latency_s=self.bus.preview_latency_s,
                preview_distance_m=kw.get("preview_distance_m"),
                preview_points=kw.get("preview_points"))
        else:
            self.preview = RoadPreview(u, kw.pop("mode"), a, **kw)

    def _build(self, mass_kg: float) -> LQDesign:
        return LQDesign(self.design_model(mass_kg), self.weights, self.settings.stroke_limit_m,
                        self.fmax)

    def closed_loop(self, design: Any, plant: DiscreteModel) -> NDArray[np.float64]:
        return state_feedback_closed_loop(plant, design.K)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        self.preview.reset_rows(rows)

    def design_state(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n, n_states)`` the design model's state: ``[q, q']`` of the full state, then
        the tracked actuator's states (:meth:`actuator_states`)."""
        x = full_state(obs, self.slices)
        if not self.tracker.n_states:
            return x
        return np.concatenate([x, self.actuator_states(obs)], axis=1)

    def forces(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n, 4)`` the LQ forces ``u`` along the extensions, N (before any limit)."""
        changed = self.schedule.update(obs)
        x = self.design_state(obs)
        road = self.preview.samples(obs)  # (n, N + 1, 4)
        self._step = (x, road)  # the realisation's prediction reads them
        n_ahead = road.shape[1] - 1
        if self.schedule.shared:
            d = self.schedule.fixed
            if self._flat_gain[0] != n_ahead:  # (N + 1, force, channel) -> ((N + 1) 4, 4)
                G = d.road_gains(n_ahead)
                self._flat_gain = (n_ahead, np.ascontiguousarray(
                    np.transpose(G, (0, 2, 1)).reshape(-1, 4)))
            return -(x @ d.K.T) - road.reshape(road.shape[0], -1) @ self._flat_gain[1]
        if n_ahead != self._n_gain or changed.any():
            self._stack_gains(n_ahead, np.ones_like(changed) if n_ahead != self._n_gain
                              else changed)
        return -np.einsum("ruj,rj->ru", self._K, x) - np.einsum("rnc,rnuc->ru", road, self._G)

    def _stack_gains(self, n_ahead: int, rows: NDArray[np.bool_]) -> None:
        n = rows.shape[0]
        nx = 14 + self.tracker.n_states
        if self._n_gain != n_ahead or getattr(self, "_K", np.zeros(0)).shape[0] != n:
            self._K = np.zeros((n, 4, nx))
            self._G = np.zeros((n, n_ahead + 1, 4, 4))
            rows = np.ones(n, dtype=bool)
        for i in np.flatnonzero(rows):
            d = self.schedule.row_designs[i]
            self._K[i] = d.K
            self._G[i] = d.road_gains(n_ahead)
        self._n_gain = n_ahead

    def actions(self, obs: NDArray) -> NDArray:
        return np.clip(self.forces(obs) / self.fmax, -1.0, 1.0)


class PreviewLQR(LQR):
    """Optimal preview control (active): ``u = -K x - sum_n G_n r_{k+n}``.

    The closed-form preview gains of :class:`~busuq.controllers.linear.LQDesign` on the
    road ahead of each wheel (:class:`~busuq.controllers.preview.RoadPreview`: the front
    wheels ``D / v`` and the rear ``(L + D) / v`` ahead in ``lookahead`` mode, the rear
    wheels ``L / v`` in ``wheelbase`` mode; as built with a camera, the road the camera
    measured, :class:`~busuq.controllers.preview.CameraRoadPreview`); the road beyond
    follows the random-walk model. With ``preview="none"`` it is :class:`LQR` (same gains,
    same code).

    Args:
        env: the env (active, full state, the env's ``preview`` equal to ``preview``).
        preview: ``"lookahead"`` (default), ``"wheelbase"``, ``"map"`` (a route's map
            preview: as ``lookahead``, the map trusted as far as its std allows,
            :mod:`busuq.controllers.preview`) or ``"none"``.
        preview_distance_m, preview_points: the env's preview settings this controller asks
            for (:meth:`env_requirements`; None: the env's own, 6 m and 10 points on the
            ideal bus); the env's must match.
        Others: as :class:`LQR`; a weight left None takes the default of the preview mode
            (``q_tyre`` 0.3 with ``lookahead``; 0.5 and ``q_roll = q_pitch = 0.03`` with
            ``wheelbase``; :class:`LQR`'s otherwise: :attr:`DEFAULT_WEIGHTS`).
    """

    has_preview = True
    #: tuned on seeds 100-163 (docs/env.md): with the road ahead known, the tyre-load weight
    #: buys comfort at the LQR's wheel load
    DEFAULT_WEIGHTS = {**LQR.DEFAULT_WEIGHTS, "lookahead": {"q_tyre": 0.3},
                       "wheelbase": {"q_tyre": 0.5, "q_roll": 0.03, "q_pitch": 0.03}}

    def __init__(self, env: Any, mass_kg: float = NOMINAL_MASS_KG,
                 q_defl: float | None = None, q_tyre: float | None = None,
                 r_force: float | None = None, q_roll: float | None = None,
                 q_pitch: float | None = None, *, design_mass: str = "robust",
                 design_realism: str | None = None,
                 preview: str = "lookahead", preview_distance_m: float | None = None,
                 preview_points: int | None = None) -> None:
        self._preview_kw = {"mode": preview, "preview_distance_m": preview_distance_m,
                            "preview_points": preview_points}
        super().__init__(env, mass_kg, q_defl, q_tyre, r_force, q_roll, q_pitch,
                         design_mass=design_mass, design_realism=design_realism)

    def _preview_options(self) -> dict[str, Any]:
        return dict(self._preview_kw)


class _Clipped:
    """The clipped-optimal semi-active realisation of an LQ force (mixin before an LQR)."""

    action_mode = "semi_active"

    def _init_clipped(self, reference_damping_n_s_per_m: float | None) -> None:
        c = self.c_min if reference_damping_n_s_per_m is None else reference_damping_n_s_per_m
        self.reference_damping_n_s_per_m = check_number(
            "reference_damping_n_s_per_m", c, "N s/m", self.c_min, self.c_max)

    def _damping(self) -> NDArray:
        return np.full(4, self.reference_damping_n_s_per_m)

    def coefficients(self, obs: NDArray) -> NDArray:
        """``(n, 4)`` damper coefficients, N s/m: the clipped-optimal law (at the rate of
        :meth:`realisation_rate`)."""
        u = self.forces(obs)
        rate = self.realisation_rate(obs, u)
        desired = u - self.reference_damping_n_s_per_m * rate
        return clipped_coefficients(desired, rate, self.c_min, self.c_max)

    def actions(self, obs: NDArray) -> NDArray:
        return coefficient_action(self.coefficients(obs), self.c_min, self.c_max)


#: the clipped laws' default weights (seeds 100-163, docs/env.md): a larger force weight
#: asks for forces the damper can give
_CLIPPED_WEIGHTS = {
    "none": {**LQR.DEFAULT_WEIGHTS["none"], "r_force": 0.05},
    "lookahead": {"r_force": 0.1, "q_tyre": 0.1, "q_roll": 0.03, "q_pitch": 0.03},
    "wheelbase": {"r_force": 0.1, "q_tyre": 0.1, "q_roll": 0.03, "q_pitch": 0.03},
}


class ClippedLQR(_Clipped, LQR):
    """Clipped-optimal LQR (semi-active): the LQR force where the damper can give it.

    The LQR (as :class:`LQR`, full state, privileged) is designed on the bus with all four
    dampers at ``reference_damping_n_s_per_m``; the damper is asked for
    ``F* = u - c_ref d'`` and sets ``c = clip(-F* / d', c_min, c_max)`` where
    ``F* d' < 0``, else ``c_min`` (:func:`clipped_coefficients`). Designed as built, the
    LQ force is the lag's input of a damper force beyond ``c_ref`` that follows it through
    the damper's lag (the model's actuator state: the tracked coefficient's force).

    Args:
        env: the env (``semi_active``, ``observe_full_state=True``).
        reference_damping_n_s_per_m: ``c_ref``, N s/m, in the damping range (default
            ``c_min``).
        Others: as :class:`LQR` (defaults tuned for this law: docs/env.md).
    """

    DEFAULT_WEIGHTS = _CLIPPED_WEIGHTS

    def __init__(self, env: Any, mass_kg: float = NOMINAL_MASS_KG,
                 q_defl: float | None = None, q_tyre: float | None = None,
                 r_force: float | None = None, q_roll: float | None = None,
                 q_pitch: float | None = None, *, design_mass: str = "robust",
                 design_realism: str | None = None,
                 reference_damping_n_s_per_m: float | None = None) -> None:
        Controller.__init__(self, env)
        self._init_clipped(reference_damping_n_s_per_m)
        LQR.__init__(self, env, mass_kg, q_defl, q_tyre, r_force, q_roll, q_pitch,
                     design_mass=design_mass, design_realism=design_realism)


class ClippedPreviewLQR(_Clipped, PreviewLQR):
    """Clipped-optimal preview LQR (semi-active): :class:`PreviewLQR`'s force realised as in
    :class:`ClippedLQR`.

    Args:
        env: the env (``semi_active``, full state, the preview of ``preview``).
        Others: as :class:`PreviewLQR` and :class:`ClippedLQR`.
    """

    DEFAULT_WEIGHTS = _CLIPPED_WEIGHTS

    def __init__(self, env: Any, mass_kg: float = NOMINAL_MASS_KG,
                 q_defl: float | None = None, q_tyre: float | None = None,
                 r_force: float | None = None, q_roll: float | None = None,
                 q_pitch: float | None = None, *, design_mass: str = "robust",
                 design_realism: str | None = None,
                 preview: str = "lookahead", preview_distance_m: float | None = None,
                 preview_points: int | None = None,
                 reference_damping_n_s_per_m: float | None = None) -> None:
        Controller.__init__(self, env)
        self._init_clipped(reference_damping_n_s_per_m)
        PreviewLQR.__init__(self, env, mass_kg, q_defl, q_tyre, r_force, q_roll, q_pitch,
                            design_mass=design_mass, design_realism=design_realism,
                            preview=preview, preview_distance_m=preview_distance_m,
                            preview_points=preview_points)


class _LQGDesign:
    """The LQR design and the Kalman filter at one mass."""

    def __init__(self, lq: LQDesign, kf: Any) -> None:
        self.lq = lq
        self.kf = kf
        self.K = lq.K
        self.G0 = lq.road_gains(0)[0]  # (force, channel)
        nz = kf.T.shape[1]
        # u = -Kz z_post - Ks s: the gains on the filter's coordinates and on the actuator
        Kxi = np.zeros((4, 25))
        Kxi[:, :14] = lq.K[:, :14]
        Kxi[:, 14:18] = self.G0
        self.Kz = Kxi @ kf.T  # (4, nz)
        self.Ks = lq.K[:, 14:]
        self.nz = nz


class LQG(ModelBasedController):
    """LQG (active): the LQR on the state estimate of a Kalman filter of the sensors.

    The filter (:func:`~busuq.controllers.linear.kalman_filter`) estimates
    ``xi = [q, q', r, q'_prev]`` modulo the rigid shift of bus and road (which no sensor
    sees) from the body accelerations at the mounts, deflections, deflection rates, wheel
    accelerations and body velocities at the mounts (the accelerations modelled as the env
    measures them: the velocity change over the period), with the road under the wheels as
    the random-walk disturbance state; the control is the :class:`LQR`'s
    ``u = -K x_hat - G_0 r_hat`` (same design and weights) on the estimate relative to the
    road's plane, clipped to ``+-F_max``, and the filter predicts with the force applied.
    Observes no privileged input (with ``design_mass`` ``"robust"``, ``"nominal"`` or
    ``"estimate"``).

    Designed as built (:mod:`busuq.controllers.realism`): the design model holds the
    actuator's lag and delay (tracked from the commands, known inputs of the filter), each
    sensor's noise std is ``hypot(the env's noise, the ideal filter's)``, and with leaky
    corner velocities (``velocity_leak_time_constant_s``) the filter uses the 12 sensors
    without the deflection rates and corner velocities: these are then leaky integrals of
    the accelerometers' readings, which the filter has already, so they add no information
    (and their noise is not white).

    Args:
        env: the env (``action_mode="active"``).
        road_rate_std_mps: std of the road's vertical velocity in the filter's road model,
            m/s (the random walk's increments per period are ``dt`` times it).
        accel_noise_std_mps2: std of the model error as white generalised accelerations
            (the nonlinear springs, a wrong design mass), m/s^2 (or rad/s^2).
        sensor_noise_scale: measurement noise std of each sensor, as a fraction of a
            typical magnitude (0.1 m/s^2, 1 mm, 0.01 m/s, 1 m/s^2, 0.01 m/s for the five
            groups).
        Others: as :class:`LQR`.
    """

    observes_full_state = False
    #: typical magnitudes of the five sensor groups (the sensor noise's scale)
    SENSOR_SCALE = (0.1, 1e-3, 0.01, 1.0, 0.01)
    #: the sensor channels without the leaky-integrated ones (corner accelerations,
    #: deflections, wheel accelerations)
    UNINTEGRATED_CHANNELS = np.r_[0:8, 12:16]

    def __init__(self, env: Any, mass_kg: float = NOMINAL_MASS_KG,
                 q_defl: float | None = None, q_tyre: float | None = None,
                 r_force: float | None = None, q_roll: float | None = None,
                 q_pitch: float | None = None, *, design_mass: str = "robust",
                 design_realism: str | None = None,
                 road_rate_std_mps: float = 0.05, accel_noise_std_mps2: float = 0.5,
                 sensor_noise_scale: float = 0.01) -> None:
        inf = float("inf")
        self.weights = self._weights("none", q_defl=q_defl, q_tyre=q_tyre, r_force=r_force,
                                     q_roll=q_roll, q_pitch=q_pitch)
        self.road_rate_std_mps = check_number("road_rate_std_mps", road_rate_std_mps, "m/s",
                                              0.0, inf, lo_open=True, hi_open=True)
        self.accel_noise_std_mps2 = check_number("accel_noise_std_mps2", accel_noise_std_mps2,
                                                 "m/s^2", 0.0, inf, hi_open=True)
        self.sensor_noise_scale = check_number("sensor_noise_scale", sensor_noise_scale, "",
                                               0.0, inf, lo_open=True, hi_open=True)
        self.mass_kg = float(mass_kg)
        self._z = np.zeros((0, 0))
        self.posterior: NDArray | None = None
        super().__init__(env, design_mass=design_mass, mass_kg=mass_kg,
                         design_realism=design_realism)

    def _prepare(self, env: Any) -> None:
        from busuq.envs.mjcf import corner_geometry

        xs, ys = corner_geometry(self.params)
        self.corner_jacobian = np.stack([np.ones(4), ys, xs], axis=1)
        b = self.bus
        self.channels = (np.arange(20) if b.velocity_leak_time_constant_s is None
                         else self.UNINTEGRATED_CHANNELS)
        floor = np.repeat(np.asarray(self.SENSOR_SCALE) * self.sensor_noise_scale, 4)
        noise = np.repeat([b.accel_noise_std_mps2, b.deflection_noise_std_m, 0.0,
                           b.wheel_accel_noise_std_mps2, 0.0], 4)
        #: the filter's sensor noise std per channel used
        self.sensor_std = np.hypot(noise, floor)[self.channels]

    def _build(self, mass_kg: float) -> _LQGDesign:
        model = self.design_model(mass_kg)
        lq = LQDesign(model, self.weights, self.settings.stroke_limit_m, self.fmax)
        kf = kalman_filter(model, self.corner_jacobian,
                           road_rate_std_mps=self.road_rate_std_mps,
                           accel_noise_std_mps2=self.accel_noise_std_mps2,
                           sensor_std=self.sensor_std, channels=self.channels)
        return _LQGDesign(lq, kf)

    def closed_loop(self, design: Any, plant: DiscreteModel) -> NDArray[np.float64]:
        return lqg_closed_loop(plant, design.kf, design.K, design.G0, self.corner_jacobian)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        nz = 22
        if self._z.shape != (rows.shape[0], nz):
            self._z = np.zeros((rows.shape[0], nz))
        else:
            self._z[rows] = 0.0

    def estimate(self) -> NDArray[np.float64]:
        """``(n, 25)`` the filter's prediction for the next step ``[q, q', r, q'_prev]``
        (relative to the road's plane)."""
        if self.schedule.shared:
            return self._z @ self.schedule.fixed.kf.T.T
        return np.stack([d.kf.T @ z for d, z in zip(self.schedule.row_designs, self._z,
                                                      strict=True)])

    def actions(self, obs: NDArray) -> NDArray:
        self.schedule.update(obs)
        y = obs[:, self._sensors[self.channels]]
        prior = self._z
        s = self.actuator_states(obs)
        if self.schedule.shared:
            d = self.schedule.fixed
            kf = d.kf
            post = prior + (y - prior @ kf.Cy.T) @ kf.L.T
            u = -(post @ d.Kz.T) - s @ d.Ks.T
            f = np.clip(u, -self.fmax, self.fmax)
            self._z = post @ kf.F.T + np.concatenate([s, f], axis=1) @ kf.Bf.T
            self.posterior = post @ kf.T.T
        else:
            post = np.empty_like(prior)
            f = np.empty((obs.shape[0], 4))
            nxt = np.empty_like(prior)
            xi = np.empty((obs.shape[0], 25))
            for i, d in enumerate(self.schedule.row_designs):
                kf = d.kf
                post[i] = prior[i] + kf.L @ (y[i] - kf.Cy @ prior[i])
                u = -(d.Kz @ post[i]) - d.Ks @ s[i]
                f[i] = np.clip(u, -self.fmax, self.fmax)
                nxt[i] = kf.F @ post[i] + kf.Bf @ np.r_[s[i], f[i]]
                xi[i] = kf.T @ post[i]
            self._z = nxt
            self.posterior = xi
        return f / self.fmax
