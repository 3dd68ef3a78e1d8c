"""Full-state controllers that read the as-built bus's state instead of estimating it.

On the bus as built a full-state controller (``observe_full_state=True``) designed as built
(:mod:`busuq.controllers.realism`) tracks the actuator's lag and delay from the commands
*it* sent (:class:`~busuq.controllers.linear.ActuatorTracker`) and measures the road ahead
with the noisy, late camera (:class:`~busuq.controllers.preview.CameraRoadPreview`): what a
deployable design can do. A DAgger teacher cannot: the student's actions drive the
actuators on the buses it drives, so the teacher's own commands say nothing of their
state, and a teacher should label with the best information there is. The env's full state
of the bus as built holds both (:func:`busuq.envs.episode_reference.full_state_extras`):
``actuator_applied`` (the applied coefficients / forces), ``actuator_pending`` (the
commands in the delay's FIFO, the next one first) and ``preview_true_left_m`` /
``preview_true_right_m`` (the true road at the preview points now).

:func:`reading_true_state` makes a model-based full-state controller class read them:

- the design model's actuator states (``[u_a (with a lag), u_{k-d}, ..., u_{k-1}]``) are the
  observed applied values and pending commands (the ones the student sent), converted as
  the tracked ones are (semi-active: the force beyond ``c_ref`` the coefficient gives at the
  extension rate);
- the road ahead is the true road at the preview points, remembered along the road as the
  camera's measurements are (:class:`~busuq.controllers.preview.CameraRoadPreview` with no
  noise and no latency), so the near field the window does not show is the road the points
  crossed before.

An entry the env does not have (the ideal bus has none) leaves that part as it was: on an
env without imperfections the class acts exactly as the class it derives from.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.controllers.lq import LQR, ModelBasedController
from busuq.controllers.preview import CameraRoadPreview

__all__ = ["TrueRoadPreview", "reading_true_state"]

#: The full-state extras read (:func:`busuq.envs.episode_reference.full_state_extras`).
_TRUE_PREVIEW = ("preview_true_left_m", "preview_true_right_m")


class TrueRoadPreview(CameraRoadPreview):
    """:class:`CameraRoadPreview` fed with the true road at the preview points now
    (``preview_true_left_m`` / ``preview_true_right_m``): no noise, no latency.

    Args:
        env: the unwrapped env (``preview="lookahead"``, with the true preview entries).
        road_leak: ``a`` of the random-walk model beyond the known future.
    """

    def __init__(self, env: Any, road_leak: float) -> None:
        super().__init__(env, road_leak, noise_std_m=0.0, latency_s=0.0)
        missing = [k for k in _TRUE_PREVIEW if k not in self.slices]
        if missing:
            raise ValueError(f"TrueRoadPreview needs the env's true preview entries {missing} "
                             "(observe_full_state=True on a preview with noise or latency)")
        self.slices = {**self.slices, "preview_left_m": self.slices["preview_true_left_m"],
                       "preview_right_m": self.slices["preview_true_right_m"]}


def reading_true_state(cls: type[ModelBasedController]) -> type[ModelBasedController]:
    """A subclass of the full-state model-based controller ``cls`` that reads the actuator's
    state and the road ahead from the full-state extras (module docstring).

    Raises:
        ValueError: ``cls`` is not a full-state model-based controller.
    """
    if not (isinstance(cls, type) and issubclass(cls, ModelBasedController)
            and cls.observes_full_state):
        raise ValueError(f"reading_true_state: {cls!r} is not a full-state model-based "
                         "controller")

    class ReadsTrueState(cls):  # type: ignore[misc, valid-type]
        __doc__ = (f"{cls.__name__} reading the actuator's state and the road ahead from the "
                   "as-built bus's full state (busuq.controllers.privileged).")

        def _prepare(self, env: Any) -> None:
            super()._prepare(env)
            preview = getattr(self, "preview", None)
            if (isinstance(self, LQR) and preview is not None and preview.mode == "lookahead"
                    and all(k in self.slices for k in _TRUE_PREVIEW)):
                from busuq.controllers.base import env_settings

                self.preview = TrueRoadPreview(env_settings(env), preview.a)

        def actuator_states(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
            n_states = self.tracker.n_states
            if not n_states:
                return np.zeros((obs.shape[0], 0))
            parts = []
            if self.tracker.tau > 0:
                if "actuator_applied" not in self.slices:
                    raise ValueError("the design models an actuator lag; the env's full "
                                     "state has no actuator_applied")
                parts.append(obs[:, self.slices["actuator_applied"]])
            if self.tracker.delay:
                if "actuator_pending" not in self.slices:
                    raise ValueError("the design models an actuator delay; the env's full "
                                     "state has no actuator_pending")
                parts.append(obs[:, self.slices["actuator_pending"]])
            st = np.concatenate(parts, axis=1).astype(np.float64)
            if st.shape[1] != n_states:
                raise ValueError(f"the env's actuator entries have {st.shape[1]} values; the "
                                 f"design models {n_states} (its lag and delay differ from "
                                 "the env's)")
            if self.action_mode != "semi_active":
                return st
            rate = np.tile(self.extension_rate(obs), n_states // 4)
            return -(st - self.reference_damping_n_s_per_m) * rate

    ReadsTrueState.__name__ = f"{cls.__name__}ReadsTrueState"
    ReadsTrueState.__qualname__ = ReadsTrueState.__name__
    return ReadsTrueState
