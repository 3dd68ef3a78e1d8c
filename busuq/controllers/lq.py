"""Linear-quadratic controllers: LQR, preview LQR, their clipped semi-active versions, LQG.

All are designed on the discrete linear model of :mod:`busuq.controllers.linear` at the
design mass of :mod:`busuq.controllers.scheduling` (``design_mass``), with the cost of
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
  filter of the 20 sensors (:func:`~busuq.controllers.linear.kalman_filter`); no privileged
  input with ``design_mass="nominal"`` or ``"estimate"``.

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

from busuq.controllers.base import Controller, realisable_ratio
from busuq.controllers.linear import LQDesign, LQWeights, discrete_model, kalman_filter
from busuq.controllers.preview import RoadPreview, preview_requirements
from busuq.controllers.scheduling import NOMINAL_MASS_KG, MassSchedule, mass_requirements
from busuq.utils.validation import check_number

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
    """Base of the model-based controllers: options, design mass, per-row state.

    Subclasses set ``action_mode``, ``observes_full_state`` and ``has_preview``; their
    constructor's keywords are their options. :meth:`env_requirements` returns the env
    keywords the options need; an unknown option is an error naming the allowed ones.

    A row's state (a filter, the remembered road) is reset where an episode starts: where
    ``predict`` gets ``episode_start`` True, and where the 20 sensors are all exactly 0
    (the observation of a reset: the bus at rest in its equilibrium, which no step of a
    moving bus gives). Call ``predict`` once per env step.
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
        base = {**cls.DEFAULT_WEIGHTS["none"], **cls.DEFAULT_WEIGHTS.get(mode, {})}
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
                ``design_mass``, ``preview``, ``preview_distance_m``, ``preview_points``.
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
        if cls.has_preview:
            req.update(preview_requirements(opt["preview"], opt["preview_distance_m"],
                                            opt["preview_points"]))
        return req

    def __init__(self, env: Any, *, design_mass: str, mass_kg: float) -> None:
        super().__init__(env)
        s = self.settings
        if self.observes_full_state and not s.observe_full_state:
            raise ValueError(f"{type(self).__name__} needs observe_full_state=True (it feeds "
                             "back the full state and the road under the wheels)")
        check_number("mass_kg", mass_kg, "kg", 5_000.0, 40_000.0)
        self.params = s.bus_params()
        self.dt = float(s.control_period_s)
        self.fmax = float(s.max_active_force_n)
        self.schedule = MassSchedule(design_mass, s, self.slices, mass_kg, self._build)
        self._rows = -1
        sensors = [self.slices[k] for k in ("corner_accel_mps2", "deflection_m",
                                            "deflection_rate_mps", "wheel_accel_mps2",
                                            "corner_velocity_mps")]
        self._sensors = np.r_[tuple(np.arange(sl.start, sl.stop) for sl in sensors)]

    @abstractmethod
    def _build(self, mass_kg: float) -> Any:
        """The design at ``mass_kg`` (cached by :attr:`schedule`)."""

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], None]:
        """As :meth:`Controller.predict`, with the matrix products on one BLAS thread.

        The products are small (a batch of buses times a few hundred gains); on a shared
        machine OpenBLAS's own threads made one of them a hundred times slower than on
        one thread (``(16, 744) @ (744, 80)``: 31 ms against 0.1 ms, under a load
        average of about 6), so the step runs inside ``threadpoolctl``'s limit (about
        40 us per call).
        """
        with _blas_controller().limit(limits=1, user_api="blas"):
            return super().predict(observation, state, episode_start, deterministic)

    def begin_step(self, obs: NDArray, episode_start: NDArray | None) -> None:
        n = obs.shape[0]
        starts = np.all(obs[:, self._sensors] == 0.0, axis=1)
        if episode_start is not None:
            starts = starts | episode_start
        if n != self._rows:
            self._rows = n
            starts = np.ones(n, dtype=bool)
        if starts.any():
            self.reset_rows(starts)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        """Reset the state of ``rows`` ``(n,)`` (a new episode); nothing if memoryless."""


class LQR(ModelBasedController):
    """Discrete-time LQR (active): ``u = -K x - G_0 r``, forces clipped to ``+-F_max``.

    Designed on :func:`~busuq.controllers.linear.discrete_model` (the control period's ZOH,
    the road linear in between) with the cost of :mod:`busuq.controllers.linear` and the
    road as a leaking random walk; the same design as :class:`PreviewLQR` without preview.
    State ``x = [q, q']`` and ``r`` the road under the wheels from the full-state
    observation (privileged).

    Args:
        env: the env (``action_mode="active"``, ``observe_full_state=True``).
        mass_kg: the nominal design mass, kg (``design_mass="nominal"``).
        q_defl, q_tyre, r_force, q_roll, q_pitch: cost weights
            (:class:`~busuq.controllers.linear.LQWeights`; defaults: docs/env.md).
        design_mass: ``"nominal"``, ``"true"`` or ``"estimate"``
            (:mod:`busuq.controllers.scheduling`).

    Attributes:
        closed_loop_eigenvalues: of the nominal design's ``A - B K`` (discrete: inside the
            unit circle), for ``design_mass="nominal"``.
    """

    action_mode = "active"

    def __init__(self, env: Any, mass_kg: float = NOMINAL_MASS_KG,
                 q_defl: float | None = None, q_tyre: float | None = None,
                 r_force: float | None = None, q_roll: float | None = None,
                 q_pitch: float | None = None, *, design_mass: str = "nominal") -> None:
        self._init_preview(env)
        self.weights = self._weights(self.preview.mode, q_defl=q_defl, q_tyre=q_tyre,
                                     r_force=r_force, q_roll=q_roll, q_pitch=q_pitch)
        super().__init__(env, design_mass=design_mass, mass_kg=mass_kg)
        self.mass_kg = float(mass_kg)
        self._n_gain = -1
        self._flat_gain: tuple[int, NDArray | None] = (-1, None)
        if self.schedule.shared:
            self.design = self.schedule.nominal
            self.gain = self.design.K
            self.closed_loop_eigenvalues = self.design.closed_loop_eigenvalues

    def _init_preview(self, env: Any, mode: str = "none", **kw: Any) -> None:
        from busuq.controllers.base import env_settings
        from busuq.controllers.linear import ROAD_LEAK_RAD_PER_S

        u = env_settings(env)
        a = float(np.exp(-ROAD_LEAK_RAD_PER_S * u.settings.control_period_s))
        self.preview = RoadPreview(u, mode, a, **kw)

    def _damping(self) -> NDArray | None:
        return None  # the bus's own dampers (in parallel with the actuators)

    def _build(self, mass_kg: float) -> LQDesign:
        model = discrete_model(self.params, mass_kg, self.dt, self._damping())
        return LQDesign(model, self.weights, self.settings.stroke_limit_m, self.fmax)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        self.preview.reset_rows(rows)

    def forces(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n, 4)`` the LQ forces ``u`` along the extensions, N (before any limit)."""
        changed = self.schedule.update(obs)
        x = full_state(obs, self.slices)
        road = self.preview.samples(obs)  # (n, N + 1, 4)
        n_ahead = road.shape[1] - 1
        if self.schedule.shared:
            d = self.schedule.nominal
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
        if self._n_gain != n_ahead or getattr(self, "_K", np.zeros(0)).shape[0] != n:
            self._K = np.zeros((n, 4, 14))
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
    wheels ``L / v`` in ``wheelbase`` mode); the road beyond follows the random-walk model.
    With ``preview="none"`` it is :class:`LQR` (same gains, same code).

    Args:
        env: the env (active, full state, the env's ``preview`` equal to ``preview``).
        preview: ``"lookahead"`` (default), ``"wheelbase"`` or ``"none"``.
        preview_distance_m, preview_points: the env's preview settings this controller asks
            for (:meth:`env_requirements`; default 6 m and 10 points as the env's defaults);
            the env's must match.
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
                 q_pitch: float | None = None, *, design_mass: str = "nominal",
                 preview: str = "lookahead", preview_distance_m: float | None = 6.0,
                 preview_points: int | None = 10) -> None:
        self._preview_kw = {"mode": preview, "preview_distance_m": preview_distance_m,
                            "preview_points": preview_points}
        super().__init__(env, mass_kg, q_defl, q_tyre, r_force, q_roll, q_pitch,
                         design_mass=design_mass)

    def _init_preview(self, env: Any, mode: str = "none", **kw: Any) -> None:
        super()._init_preview(env, **self._preview_kw)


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
        """``(n, 4)`` damper coefficients, N s/m: the clipped-optimal law."""
        rate = obs[:, self.slices["deflection_rate_mps"]]
        desired = self.forces(obs) - self.reference_damping_n_s_per_m * rate
        return clipped_coefficients(desired, rate, self.c_min, self.c_max)

    def actions(self, obs: NDArray) -> NDArray:
        c = self.coefficients(obs)
        return np.clip(2.0 * (c - self.c_min) / (self.c_max - self.c_min) - 1.0, -1.0, 1.0)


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
    ``F* d' < 0``, else ``c_min`` (:func:`clipped_coefficients`).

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
                 q_pitch: float | None = None, *, design_mass: str = "nominal",
                 reference_damping_n_s_per_m: float | None = None) -> None:
        Controller.__init__(self, env)
        self._init_clipped(reference_damping_n_s_per_m)
        LQR.__init__(self, env, mass_kg, q_defl, q_tyre, r_force, q_roll, q_pitch,
                     design_mass=design_mass)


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
                 q_pitch: float | None = None, *, design_mass: str = "nominal",
                 preview: str = "lookahead", preview_distance_m: float | None = 6.0,
                 preview_points: int | None = 10,
                 reference_damping_n_s_per_m: float | None = None) -> None:
        Controller.__init__(self, env)
        self._init_clipped(reference_damping_n_s_per_m)
        PreviewLQR.__init__(self, env, mass_kg, q_defl, q_tyre, r_force, q_roll, q_pitch,
                            design_mass=design_mass, preview=preview,
                            preview_distance_m=preview_distance_m,
                            preview_points=preview_points)


class _LQGDesign:
    """The LQR design and the Kalman filter at one mass."""

    def __init__(self, lq: LQDesign, kf: Any) -> None:
        self.lq = lq
        self.kf = kf
        self.K = lq.K
        self.G0 = lq.road_gains(0)[0]  # (force, channel)


class LQG(ModelBasedController):
    """LQG (active): the LQR on the state estimate of a Kalman filter of the 20 sensors.

    The filter (:func:`~busuq.controllers.linear.kalman_filter`) estimates
    ``xi = [q, q', r, q'_prev]`` from the body accelerations at the mounts, deflections,
    deflection rates, wheel accelerations and body velocities at the mounts (the
    accelerations modelled as the env measures them: the velocity change over the period),
    with the road under the wheels as the random-walk disturbance state; the control is the
    :class:`LQR`'s ``u = -K x_hat - G_0 r_hat`` (same design and weights), clipped to
    ``+-F_max``, and the filter predicts with the force applied. Observes no privileged
    input (with ``design_mass`` ``"nominal"`` or ``"estimate"``). The rigid shift of body,
    wheels and road together is not observable from these sensors; it decays with the road
    model's leak (1 rad/s) and does not enter the cost.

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

    def __init__(self, env: Any, mass_kg: float = NOMINAL_MASS_KG,
                 q_defl: float | None = None, q_tyre: float | None = None,
                 r_force: float | None = None, q_roll: float | None = None,
                 q_pitch: float | None = None, *, design_mass: str = "nominal",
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
        self._xi = np.zeros((0, 25))
        super().__init__(env, design_mass=design_mass, mass_kg=mass_kg)

    def _build(self, mass_kg: float) -> _LQGDesign:
        from busuq.envs.mjcf import corner_geometry

        model = discrete_model(self.params, mass_kg, self.dt)
        lq = LQDesign(model, self.weights, self.settings.stroke_limit_m, self.fmax)
        std = np.repeat(np.asarray(self.SENSOR_SCALE) * self.sensor_noise_scale, 4)
        xs, ys = corner_geometry(self.params)
        kf = kalman_filter(model, np.stack([np.ones(4), ys, xs], axis=1),
                           road_rate_std_mps=self.road_rate_std_mps,
                           accel_noise_std_mps2=self.accel_noise_std_mps2, sensor_std=std)
        return _LQGDesign(lq, kf)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        if self._xi.shape[0] != rows.shape[0]:
            self._xi = np.zeros((rows.shape[0], 25))
        else:
            self._xi[rows] = 0.0

    def estimate(self) -> NDArray[np.float64]:
        """``(n, 25)`` the filter's prediction for the next step ``[q, q', r, q'_prev]``."""
        return self._xi.copy()

    def actions(self, obs: NDArray) -> NDArray:
        self.schedule.update(obs)
        y = obs[:, self._sensors]
        prior = self._xi
        if self.schedule.shared:
            d = self.schedule.nominal
            kf = d.kf
            post = prior + (y - prior @ kf.Cy.T) @ kf.L.T
            u = -(post[:, :14] @ d.K.T) - post[:, 14:18] @ d.G0.T
            f = np.clip(u, -self.fmax, self.fmax)
            self._xi = post @ kf.F.T + f @ kf.Bf.T
        else:
            post = np.empty_like(prior)
            f = np.empty((obs.shape[0], 4))
            nxt = np.empty_like(prior)
            for i, d in enumerate(self.schedule.row_designs):
                kf = d.kf
                post[i] = prior[i] + kf.L @ (y[i] - kf.Cy @ prior[i])
                u = -(d.K @ post[i, :14]) - d.G0 @ post[i, 14:18]
                f[i] = np.clip(u, -self.fmax, self.fmax)
                nxt[i] = kf.F @ post[i] + kf.Bf @ f[i]
            self._xi = nxt
        self.posterior = post
        return f / self.fmax
