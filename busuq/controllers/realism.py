"""What a model-based controller's design knows of the bus: ideal, or as built.

The env's realism settings (``env.unwrapped.settings``, :class:`busuq.envs.settings.EnvSettings`:
the actuator's lag and delay, the sensors' noise, the leaky corner velocities, the preview
camera's window, noise and latency) describe the bus a controller runs on. Its design
(``design_realism``) may know them or not:

- ``"ideal"``: today's designs: the actuator applies each command at once, the sensors are
  exact (the Kalman filter's sensor noise is a small fraction of each signal's scale), the
  preview is the true road at its points;
- ``"as_built"``: the design reads the env's settings (:func:`design_bus`): the lag and the
  delay are states of the design model, tracked from the controller's own commands
  (:class:`busuq.controllers.linear.ActuatorTracker`), the Kalman filter weighs each sensor
  by its noise and leaves out the leaky-integrated velocities, and the preview is a noisy,
  late measurement of the road, remembered along the road
  (:class:`busuq.controllers.preview.CameraRoadPreview`);
- None (the default): the bus it runs on, i.e. ``"as_built"``, which on an env without any
  imperfection is ``"ideal"`` exactly (the same arrays, the same numbers).

Biases (``*_bias_std_m*``) and the active force's rate limit (``max_force_rate_n_per_s``)
are not modelled by any design (neither profile has them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from busuq.utils.validation import check_choice

__all__ = ["DESIGN_REALISMS", "DesignBus", "design_bus"]

#: The ``design_realism`` options of the model-based controllers (None: the env's bus).
DESIGN_REALISMS: tuple[str, ...] = ("ideal", "as_built")


@dataclass(frozen=True)
class DesignBus:
    """The imperfections a design models (all zero / None: the ideal bus).

    Attributes:
        actuator_time_constant_s: the lag of the applied damping / force, s.
        actuator_delay_steps: control periods between a command and the lag.
        accel_noise_std_mps2, wheel_accel_noise_std_mps2, deflection_noise_std_m: the
            sensors' white noise (body-corner and wheel accelerometers, height sensors).
        velocity_leak_time_constant_s: the corner velocities and deflection rates are a
            leaky integral of the accelerometers with this time constant, s (None: exact).
        preview_range_m: the camera's window ``(near, far)``, m (None: the env's points
            are the true road).
        preview_noise_std_m: the camera's white height noise, m.
        preview_latency_s: the camera's latency, s.
    """

    actuator_time_constant_s: float = 0.0
    actuator_delay_steps: int = 0
    accel_noise_std_mps2: float = 0.0
    wheel_accel_noise_std_mps2: float = 0.0
    deflection_noise_std_m: float = 0.0
    velocity_leak_time_constant_s: float | None = None
    preview_range_m: tuple[float, float] | None = field(default=None)
    preview_noise_std_m: float = 0.0
    preview_latency_s: float = 0.0

    @property
    def is_ideal(self) -> bool:
        """True if nothing is modelled (the ideal design)."""
        return self == DesignBus()

    @property
    def camera(self) -> bool:
        """True if the preview is modelled as a camera (noise, latency or a near limit)."""
        return self.preview_range_m is not None


def design_bus(settings: Any, design_realism: str | None) -> tuple[str, DesignBus]:
    """The resolved ``design_realism`` and what the design models of the env's bus.

    Args:
        settings: the env's :class:`~busuq.envs.settings.EnvSettings` (settings without the
            realism arguments are the ideal bus).
        design_realism: ``"ideal"``, ``"as_built"`` or None (the env's bus: ``"as_built"``,
            reported as ``"ideal"`` where the env has no imperfection).

    Raises:
        ValueError: a ``design_realism`` not in :data:`DESIGN_REALISMS`.
    """
    if design_realism is not None:
        check_choice("design_realism", design_realism, DESIGN_REALISMS)
    if design_realism == "ideal":
        return "ideal", DesignBus()

    def get(name: str, default: Any) -> Any:
        v = getattr(settings, name, default)
        return default if v is None else v

    leak = get("velocity_leak_time_constant_s", 0.0)
    near_far = get("preview_range_m", None)
    noise = float(get("preview_noise_std_m", 0.0))
    latency = float(get("preview_latency_s", 0.0))
    camera = (getattr(settings, "preview", "none") == "lookahead" and near_far is not None
              and (float(near_far[0]) > 0.0 or noise > 0.0 or latency > 0.0))
    bus = DesignBus(
        actuator_time_constant_s=float(get("actuator_time_constant_s", 0.0)),
        actuator_delay_steps=int(get("actuator_delay_steps", 0)),
        accel_noise_std_mps2=float(get("accel_noise_std_mps2", 0.0)),
        wheel_accel_noise_std_mps2=float(get("wheel_accel_noise_std_mps2", 0.0)),
        deflection_noise_std_m=float(get("deflection_noise_std_m", 0.0)),
        velocity_leak_time_constant_s=float(leak) if leak > 0 else None,
        preview_range_m=(float(near_far[0]), float(near_far[1])) if camera else None,
        preview_noise_std_m=noise if camera else 0.0,
        preview_latency_s=latency if camera else 0.0)
    if design_realism is None and bus.is_ideal:
        return "ideal", bus
    return "as_built", bus
