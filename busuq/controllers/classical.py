"""The classical suspension laws: passive, skyhook, groundhook, hybrid and SH-ADD.

- :class:`Passive`: the bus's own dampers (semi-active: each corner's
  ``damping_n_s_per_m`` of the env's bus parameters, 11,085 N s/m in Table 1), or zero
  force (active).
- :class:`Skyhook`: ``F = -c_sky v_body`` where realisable: ``c = c_sky v_b / d'`` if
  ``v_b d' > 0`` else ``c_min`` (continuous skyhook, Karnopp 1974).
- :class:`Groundhook`: ``F_wheel = -c_gnd v_wheel``: ``c = -c_gnd v_w / d'`` if
  ``v_w d' < 0`` else ``c_min``.
- :class:`Hybrid`: ``c = alpha c_skyhook + (1 - alpha) c_groundhook``.
- :class:`SkyhookADD`: modal mixed skyhook / acceleration-driven damper (after Savaresi &
  Spelta 2007): skyhook where the body motion is slow, ``F = -k_add a_body`` where it is
  fast, on the body motion with its roll and pitch parts down-weighted.

They read only the 20 sensors (no privileged input).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.controllers.base import SemiActiveController, env_settings, realisable_ratio
from busuq.utils.validation import check_number

__all__ = ["Groundhook", "Hybrid", "Passive", "Skyhook", "SkyhookADD"]


class Passive(SemiActiveController):
    """The passive suspension: the bus's own dampers (semi-active), zero force (active).

    Args:
        env: the env (either action mode).
        damping_n_s_per_m: one coefficient for all four dampers, N s/m, within the env's
            ``damping_range_n_s_per_m``; default: the bus's own dampers, the
            ``damping_n_s_per_m`` of each axle in the env's ``params`` (11,085 N s/m in
            Table 1; :attr:`BusModel.passive_damping_n_s_per_m
            <busuq.envs.model.BusModel.passive_damping_n_s_per_m>`).
    """

    action_mode = "any"

    def __init__(self, env: Any, damping_n_s_per_m: float | None = None) -> None:
        super().__init__(env)
        lo, hi = self.c_min, self.c_max
        if damping_n_s_per_m is None:
            c = np.asarray(env_settings(env).bus.passive_damping_n_s_per_m, float)
            if self.settings.action_mode == "semi_active" and not np.all((c >= lo) & (c <= hi)):
                raise ValueError(f"the bus's dampers {c.tolist()} N s/m are outside the env's "
                                 f"damping_range_n_s_per_m [{lo:g}, {hi:g}] N s/m; pass "
                                 "damping_n_s_per_m")
        else:
            c = np.full(4, check_number("damping_n_s_per_m", damping_n_s_per_m, "N s/m", lo, hi))
        #: ``(4,)`` damper coefficients FL, FR, RL, RR, N s/m (semi-active)
        self.damping_n_s_per_m = c

    def coefficients(self, obs: NDArray) -> NDArray:
        return np.broadcast_to(self.damping_n_s_per_m, (obs.shape[0], 4))

    def actions(self, obs: NDArray) -> NDArray:
        if self.settings.action_mode == "active":
            return np.zeros((obs.shape[0], 4))
        return super().actions(obs)



class Skyhook(SemiActiveController):
    """Continuous skyhook: ``c = c_sky v_b / d'`` when ``v_b d' > 0``, else ``c_min``.

    Args:
        env: the env.
        c_sky_n_s_per_m: skyhook gain, N s/m (default 60,000: the best W_k RMS of the
            sweep 40k/60k/100k/200k on tuning seeds 100-131 of the default env, see
            docs/env.md).
    """

    def __init__(self, env: Any, c_sky_n_s_per_m: float = 60_000.0) -> None:
        super().__init__(env)
        self.c_sky = check_number("c_sky_n_s_per_m", c_sky_n_s_per_m, "N s/m", 0.0,
                                  float("inf"), hi_open=True)

    def coefficients(self, obs: NDArray) -> NDArray:
        vb = self._v(obs, "corner_velocity_mps")
        rate = self._v(obs, "deflection_rate_mps")
        return np.maximum(self.c_sky * realisable_ratio(vb, rate), self.c_min)


class Groundhook(SemiActiveController):
    """Groundhook: ``c = -c_gnd v_w / d'`` when ``v_w d' < 0``, else ``c_min``."""

    def __init__(self, env: Any, c_gnd_n_s_per_m: float = 20_000.0) -> None:
        super().__init__(env)
        self.c_gnd = check_number("c_gnd_n_s_per_m", c_gnd_n_s_per_m, "N s/m", 0.0,
                                  float("inf"), hi_open=True)

    def coefficients(self, obs: NDArray) -> NDArray:
        vb = self._v(obs, "corner_velocity_mps")
        rate = self._v(obs, "deflection_rate_mps")
        vw = vb - rate
        return np.maximum(self.c_gnd * realisable_ratio(-vw, rate), self.c_min)


class Hybrid(SemiActiveController):
    """Hybrid skyhook-groundhook: ``c = alpha c_sky-term + (1 - alpha) c_gnd-term``.

    Defaults (alpha 0.9, 60,000 / 20,000 N s/m) from the same sweep as :class:`Skyhook`
    (alpha 0.5 / 0.8 / 0.9).
    """

    def __init__(self, env: Any, alpha: float = 0.9, c_sky_n_s_per_m: float = 60_000.0,
                 c_gnd_n_s_per_m: float = 20_000.0) -> None:
        super().__init__(env)
        self.alpha = check_number("alpha", alpha, "", 0.0, 1.0)
        self.sky = Skyhook(env, c_sky_n_s_per_m)
        self.gnd = Groundhook(env, c_gnd_n_s_per_m)

    def coefficients(self, obs: NDArray) -> NDArray:
        return (self.alpha * self.sky.coefficients(obs)
                + (1.0 - self.alpha) * self.gnd.coefficients(obs))


class SkyhookADD(SemiActiveController):
    """Modal mixed skyhook / acceleration-driven damper (SH-ADD), continuous version.

    The body velocities ``v`` and accelerations ``a`` at the four mounts are split into the
    body's heave, roll and pitch (least squares through the mount geometry,
    ``m = J^+ v``) and recombined with the roll and pitch parts scaled by
    ``roll_pitch_weight`` (``v_b = J diag(1, w, w) J^+ v``, likewise ``a_b``): the
    comfort metric is the CG's vertical acceleration, so the dampers are not spent on roll
    and pitch more than that. Per corner, with the extension rate ``d'``: where
    ``a_b^2 <= alpha^2 v_b^2`` (motion below the crossover frequency ``alpha``) the skyhook
    law ``c = c_sky v_b / d'`` (if ``v_b d' > 0``), else the acceleration-driven law
    ``c = k_add a_b / d'`` (if ``a_b d' > 0``); ``c_min`` otherwise. The skyhook part damps
    the body resonance, the ADD part (a virtual mass ``k_add`` opposing the body
    acceleration) the 4-8 Hz band that W_k weighs most. ``roll_pitch_weight = 1`` is the
    per-corner law; the on-off SH-ADD of Savaresi & Spelta (2007, *Mixed sky-hook and ADD:
    approaching the filtering limits of a semi-active suspension*, J. Dyn. Syst. Meas.
    Control 129) is the limit of large gains.

    Args:
        env: the env (``semi_active``).
        alpha_rad_per_s: crossover frequency, rad/s.
        c_sky_n_s_per_m: skyhook gain, N s/m.
        k_add_kg: ADD gain (a mass), kg.
        roll_pitch_weight: weight ``w`` in [0, 1] of the roll and pitch motion in the
            control law (1: per-corner).

    The defaults are the best W_k RMS with a wheel load within +5 % of passive in a sweep
    on tuning seeds 100-355 (see docs/env.md); they leave roll and pitch less damped than
    passive (the table there gives the roll and pitch rates).
    """

    def __init__(self, env: Any, alpha_rad_per_s: float = 2.0 * np.pi * 1.5,
                 c_sky_n_s_per_m: float = 200_000.0, k_add_kg: float = 14_000.0,
                 roll_pitch_weight: float = 0.3) -> None:
        super().__init__(env)
        inf = float("inf")
        self.alpha = check_number("alpha_rad_per_s", alpha_rad_per_s, "rad/s", 0.0, inf,
                                  lo_open=True)
        self.c_sky = check_number("c_sky_n_s_per_m", c_sky_n_s_per_m, "N s/m", 0.0, inf,
                                  lo_open=True)
        self.k_add = check_number("k_add_kg", k_add_kg, "kg", 0.0, inf, lo_open=True)
        self.roll_pitch_weight = check_number("roll_pitch_weight", roll_pitch_weight, "",
                                              0.0, 1.0)
        jac = np.asarray(env_settings(env).bus.corner_jacobian, float)  # (4, 3)
        w = np.diag([1.0, self.roll_pitch_weight, self.roll_pitch_weight])
        #: (4, 4) map from the mount motions to the weighted ones (row vectors: x @ P^T)
        self.projection = jac @ w @ np.linalg.pinv(jac)

    def coefficients(self, obs: NDArray) -> NDArray:
        pt = self.projection.T
        ab = self._v(obs, "corner_accel_mps2") @ pt
        vb = self._v(obs, "corner_velocity_mps") @ pt
        rate = self._v(obs, "deflection_rate_mps")
        slow = ab * ab <= (self.alpha * self.alpha) * (vb * vb)
        c = np.where(slow, self.c_sky * realisable_ratio(vb, rate),
                     self.k_add * realisable_ratio(ab, rate))
        return np.maximum(c, self.c_min)
