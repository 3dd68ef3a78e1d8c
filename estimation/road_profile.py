"""The road under each wheel, estimated from the bus's own sensors (a Kalman smoother).

A bus's suspension sensors tell how the road under its wheels was: the wheel's vertical
equation ties the road height ``q`` to the tyre's deflection, which the height sensor and
the two accelerometers measure. Per corner this module runs a linear Kalman filter and a
Rauch-Tung-Striebel smoother on the corner's vertical dynamics with the road as a state::

    x = [z_s, v_s, z_t, v_t, q]        (body corner and wheel heights and velocities, road)
    z_s' = v_s,   v_s' = a_s           (a_s: the corner accelerometer's reading, an input)
    z_t' = v_t,   m_u v_t' = k_t (q - z_t) + k_s (z_s - z_t) + F_w
    q' = w_q                           (the road: a random walk in time at the bus's speed)

with ``F_w`` the known suspension force on the wheel beyond the spring (the damper's
``c d'`` with the applied coefficient and the measured deflection rate, minus an active
force), and the measurements the height sensor ``d = z_s - z_t`` and the wheel
accelerometer. The accelerometers read, as the env's do, the mean acceleration over the
last step: the body's is then exactly the input that moves ``v_s`` over that step, and the
wheel's is ``(v_t,k - v_t,k-1) / dt`` (the previous ``v_t`` is carried as a sixth state).
The road between two steps is linear (its change over a step moves the wheel as a ramp).
The road's random walk has the intensity of an ISO 8608 road
of class ``road_class`` (its displacement PSD ``G_d(n0) (n0 / n)^2`` is a Wiener process in
distance: ``dq/dx`` white with two-sided PSD ``2 pi^2 G_d(n0) n0^2``, and ``q' = v dq/dx``),
the body's position is only known through its accelerometer (its slow drift is held by a
weak pseudo-measurement ``z_s ~ N(0, body_level_std_m^2)``): the estimate is good in the
band that matters for comfort (0.5-20 Hz at a bus's speeds), not for hills.

The estimator is generic in the bus (numbers in, numbers out; it imports nothing of
busuq's env): :class:`CornerModel` holds the corner's constants, :func:`estimate_road`
takes the readings. Everything is batched over any leading shape (corners, buses, runs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from busuq.utils.validation import check_number

__all__ = ["ISO8608_GD_N0_M3", "CornerModel", "RoadEstimate", "estimate_road",
           "local_roughness_m", "road_walk_intensity"]

#: ISO 8608 displacement PSD G_d(n0) by class (geometric mean of the class), m^3; n0 = 0.1
#: cycles/m (the same table as the env's roads; the estimator does not import the env).
ISO8608_GD_N0_M3: dict[str, float] = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6,
                                      "E": 4096e-6}
_N0_CPM = 0.1
_NX = 5  # z_s, v_s, z_t, v_t, q (and the filter carries v_t one step ago)


def road_walk_intensity(road_class: str, speed_mps: ArrayLike) -> NDArray[np.float64]:
    """Two-sided intensity of ``q'`` (m^2/s) for an ISO 8608 class at a speed.

    ``2 pi^2 G_d(n0) n0^2 v``: the road's height is a Wiener process in distance with the
    class's ``n^-2`` displacement PSD, driven at speed ``v``.

    Example:
        >>> float(road_walk_intensity("C", 10.0)).__round__(7)
        0.0005053
    """
    if road_class not in ISO8608_GD_N0_M3:
        raise ValueError(f"road_class={road_class!r} is not one of {list(ISO8608_GD_N0_M3)}")
    v = np.asarray(speed_mps, float)
    return 2.0 * math.pi**2 * ISO8608_GD_N0_M3[road_class] * _N0_CPM**2 * np.abs(v)


@dataclass(frozen=True)
class CornerModel:
    """The constants of one suspension corner's vertical dynamics.

    Attributes:
        unsprung_mass_kg: m_u, the wheel's mass.
        tyre_stiffness_n_per_m: k_t.
        spring_stiffness_n_per_m: k_s, the air spring's linear stiffness at the bus's mass
            (it depends on the load: pass the one at the mass estimate).
    """

    unsprung_mass_kg: float
    tyre_stiffness_n_per_m: float
    spring_stiffness_n_per_m: float

    def __post_init__(self) -> None:
        check_number("unsprung_mass_kg", self.unsprung_mass_kg, "kg", 1.0, 5_000.0)
        check_number("tyre_stiffness_n_per_m", self.tyre_stiffness_n_per_m, "N/m", 1e3, 1e8)
        check_number("spring_stiffness_n_per_m", self.spring_stiffness_n_per_m, "N/m", 1e2,
                     1e8)

    def continuous(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """``(A, B, H, D)``: ``x' = A x + B u``, ``y = H x + D u``; ``u = [a_s, F_w]``,
        ``y = [d, a_t]``."""
        mu, kt, ks = self.unsprung_mass_kg, self.tyre_stiffness_n_per_m, \
            self.spring_stiffness_n_per_m
        A = np.zeros((_NX, _NX))
        A[0, 1] = 1.0
        A[2, 3] = 1.0
        A[3, 0] = ks / mu
        A[3, 2] = -(kt + ks) / mu
        A[3, 4] = kt / mu
        B = np.zeros((_NX, 2))
        B[1, 0] = 1.0
        B[3, 1] = 1.0 / mu
        H = np.array([[1.0, 0.0, -1.0, 0.0, 0.0], A[3]])
        D = np.array([[0.0, 0.0], [0.0, 1.0 / mu]])
        return A, B, H, D


@dataclass(frozen=True)
class RoadEstimate:
    """The smoothed road under each corner at each step.

    Attributes:
        road_m: ``(..., T)`` the road height estimates, m.
        std_m: ``(..., T)`` the smoother's standard deviation of the road's shape (of ``q``
            relative to the body corner's level: the slow level both share is not
            observable and drifts), m.
        filtered_m: ``(..., T)`` the causal (filter) estimates, m.
    """

    road_m: NDArray[np.float64]
    std_m: NDArray[np.float64]
    filtered_m: NDArray[np.float64]


def estimate_road(corners: list[CornerModel] | CornerModel, *, dt_s: float,
                  body_accel_mps2: ArrayLike, deflection_m: ArrayLike,
                  wheel_accel_mps2: ArrayLike, wheel_force_n: ArrayLike,
                  speed_mps: ArrayLike, accel_noise_std_mps2: float,
                  deflection_noise_std_m: float, wheel_accel_noise_std_mps2: float,
                  force_noise_std_n: float = 200.0, road_class: str = "C",
                  body_level_std_m: float = 0.05) -> RoadEstimate:
    """Estimate the road under each corner from its readings (module docstring).

    Every reading is an array ``(..., T)`` over the same leading shape (e.g. ``(4, T)`` for
    the four corners, or ``(runs, 4, T)``), sampled every ``dt_s``; ``corners`` is one
    :class:`CornerModel` per leading index of the last leading axis (or one for all).

    Args:
        corners: the corners' constants: a model, or a list of the size of the readings'
            last leading axis.
        dt_s: the sampling step, s.
        body_accel_mps2: the body corner accelerometers' readings.
        deflection_m: the height sensors' readings (from the static height).
        wheel_accel_mps2: the wheel accelerometers' readings.
        wheel_force_n: the suspension force on the wheel beyond the spring's: the damper's
            ``c d'`` (applied coefficient times the measured rate) minus the active force, N.
        speed_mps: the bus's speed, ``(T,)`` or the readings' shape.
        accel_noise_std_mps2, deflection_noise_std_m, wheel_accel_noise_std_mps2: the
            sensors' noise stds (> 0: the filter needs a noise floor; pass the sensors'
            datasheet values or a small floor for exact readings).
        force_noise_std_n: the uncertainty of ``wheel_force_n`` (the damper's force from a
            noisy rate, the spring's nonlinearity), N.
        road_class: the ISO 8608 class whose roughness the road's random walk assumes.
        body_level_std_m: std of the weak pseudo-measurement ``z_s = 0``, m.

    Returns:
        :class:`RoadEstimate`.
    """
    dt = check_number("dt_s", dt_s, "s", 1e-4, 1.0)
    for name, v, lo in (("accel_noise_std_mps2", accel_noise_std_mps2, 1e-6),
                        ("deflection_noise_std_m", deflection_noise_std_m, 1e-7),
                        ("wheel_accel_noise_std_mps2", wheel_accel_noise_std_mps2, 1e-6),
                        ("force_noise_std_n", force_noise_std_n, 1e-3),
                        ("body_level_std_m", body_level_std_m, 1e-4)):
        check_number(name, v, "", lo, 1e6)
    a_s = np.asarray(body_accel_mps2, float)
    shape = a_s.shape
    if len(shape) < 2:
        raise ValueError("the readings must have a corner axis: shape (..., corners, T)")
    readings = {"deflection_m": deflection_m, "wheel_accel_mps2": wheel_accel_mps2,
                "wheel_force_n": wheel_force_n}
    arrays = {}
    for name, v in readings.items():
        arr = np.asarray(v, float)
        if arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}; body_accel_mps2 has {shape}")
        arrays[name] = arr
    for name, arr in (("body_accel_mps2", a_s), *arrays.items()):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} holds non-finite readings")
    speed = np.broadcast_to(np.asarray(speed_mps, float), shape)
    n_corner, T = shape[-2], shape[-1]
    models = [corners] * n_corner if isinstance(corners, CornerModel) else list(corners)
    if len(models) != n_corner:
        raise ValueError(f"corners: {len(models)} models for {n_corner} corners")
    batch = int(np.prod(shape[:-1]))
    # the discrete model of each corner (zero-order hold of the inputs over the step), with
    # v_t one step ago as a sixth state; readings: d, the wheel's mean acceleration over the
    # step (v_t - v_t,prev) / dt, and the level pseudo-measurement z_s = 0
    # the road between two steps is linear (a first-order hold: the tyres roll over it), so
    # its walk over the step enters the wheel's states too (G, the noise's direction)
    nx = _NX + 1
    phis, gams, hs, ds, gs = [], [], [], [], []
    for m in models:
        A, B, _, _ = m.continuous()
        a4, bq, bu = A[:4, :4], A[:4, 4:5], B[:4]
        aug = np.zeros((7 + 1, 7 + 1))  # [x4, q, u (2), q rate]
        aug[:4, :4] = a4 * dt
        aug[:4, 4:5] = bq * dt
        aug[:4, 5:7] = bu * dt
        aug[4, 7] = 1.0  # q's change over the step, spread linearly (FOH)
        e = linalg.expm(aug)
        phi = np.zeros((nx, nx))
        phi[:4, :4] = e[:4, :4]
        phi[:4, 4] = e[:4, 4]  # the road at the step's start
        phi[4, 4] = 1.0
        phi[_NX, 3] = 1.0
        gam = np.zeros((nx, 2))
        gam[:4] = e[:4, 5:7]
        g = np.zeros(nx)
        g[:4] = e[:4, 7]  # how the road's change over the step moves the wheel
        g[4] = 1.0
        phis.append(phi)
        gams.append(gam)
        gs.append(g)
        hs.append(np.array([[1.0, 0.0, -1.0, 0.0, 0.0, 0.0],
                            [0.0, 0.0, 0.0, 1.0 / dt, 0.0, -1.0 / dt],
                            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]))
        ds.append(np.zeros((3, 2)))
    reps = batch // n_corner

    def per_row(x: list[NDArray]) -> NDArray:
        return np.tile(np.stack(x), (reps,) + (1,) * x[0].ndim)

    Phi, Gam, Hm, Dm = per_row(phis), per_row(gams), per_row(hs), per_row(ds)
    GG = np.einsum("bi,bj->bij", per_row(gs), per_row(gs))  # the walk's covariance shape
    # the inputs of the step ending at k: the body's mean acceleration over it (its reading
    # at k), the wheel force's mean over it (trapezoid of its values at k - 1 and k)
    fw = arrays["wheel_force_n"].reshape(batch, T)
    fw_mean = np.concatenate([fw[:, :1], 0.5 * (fw[:, 1:] + fw[:, :-1])], axis=1)
    u = np.stack([a_s.reshape(batch, T), fw_mean], axis=-1)
    y = np.stack([arrays["deflection_m"].reshape(batch, T),
                  arrays["wheel_accel_mps2"].reshape(batch, T), np.zeros((batch, T))], axis=-1)
    v = speed.reshape(batch, T)
    # the readings' noise: the wheel accelerometer's includes the force's uncertainty
    mu_row = np.tile(np.array([m.unsprung_mass_kg for m in models]), reps)
    R = np.zeros((batch, 3, 3))
    R[:, 0, 0] = deflection_noise_std_m**2
    R[:, 1, 1] = wheel_accel_noise_std_mps2**2
    R[:, 2, 2] = body_level_std_m**2
    # process noise per step: the accelerometer's noise integrates into v_s (and z_s), the
    # force's into v_t, the road walks
    q_v = (accel_noise_std_mps2 * dt) ** 2
    q_f = (force_noise_std_n / mu_row * dt) ** 2
    walk = road_walk_intensity(road_class, v) * dt  # (batch, T)
    x = np.zeros((batch, nx))
    P = np.zeros((batch, nx, nx))
    # at the start: at rest near the static height, the road's level unknown to a cm
    P[:] = np.diag([0.01**2, 0.01**2, 0.01**2, 0.01**2, 0.01**2, 0.01**2])
    xf = np.empty((T, batch, nx))
    Pf = np.empty((T, batch, nx, nx))
    xp_all = np.empty((T, batch, nx))
    Pp_all = np.empty((T, batch, nx, nx))
    eye = np.eye(nx)
    for k in range(T):
        if k:  # predict over the step ending at k, with its inputs
            x = np.einsum("bij,bj->bi", Phi, x) + np.einsum("bij,bj->bi", Gam, u[:, k])
            P = Phi @ P @ Phi.transpose(0, 2, 1)
            P[:, 1, 1] += q_v
            P[:, 0, 0] += q_v * dt * dt / 3.0
            P[:, 3, 3] += q_f
            P += GG * walk[:, k, None, None]
            P[:, 5, 5] += 1e-12  # (keeps the predicted covariance invertible)
        xp_all[k], Pp_all[k] = x, P
        # update with the step's readings
        innov = y[:, k] - np.einsum("bij,bj->bi", Hm, x) - np.einsum("bij,bj->bi", Dm, u[:, k])
        S = Hm @ P @ Hm.transpose(0, 2, 1) + R
        K = np.linalg.solve(S, Hm @ P).transpose(0, 2, 1)  # P H^T S^-1 (S symmetric)
        x = x + np.einsum("bij,bj->bi", K, innov)
        IKH = eye - K @ Hm
        P = IKH @ P @ IKH.transpose(0, 2, 1) + K @ R @ K.transpose(0, 2, 1)  # Joseph form
        xf[k], Pf[k] = x, P
    # Rauch-Tung-Striebel: back from the last step
    xs = np.empty_like(xf)
    Ps = np.empty_like(Pf)
    xs[-1], Ps[-1] = xf[-1], Pf[-1]
    for k in range(T - 2, -1, -1):
        C = np.linalg.solve(Pp_all[k + 1], Phi @ Pf[k]).transpose(0, 2, 1)  # Pf Phi^T Pp^-1
        xs[k] = xf[k] + np.einsum("bij,bj->bi", C, xs[k + 1] - xp_all[k + 1])
        Ps[k] = Pf[k] + C @ (Ps[k + 1] - Pp_all[k + 1]) @ C.transpose(0, 2, 1)
    road = xs[:, :, 4].T.reshape(shape)
    # the uncertainty of the road's shape: of q relative to the body corner's level, whose
    # slow drift (unobservable but for the weak level pseudo-measurement) both share
    var = Ps[:, :, 4, 4] + Ps[:, :, 0, 0] - 2.0 * Ps[:, :, 0, 4]
    std = np.sqrt(np.maximum(var, 0.0)).T.reshape(shape)
    filt = xf[:, :, 4].T.reshape(shape)
    return RoadEstimate(road_m=road, std_m=std, filtered_m=filt)


def local_roughness_m(position_m: ArrayLike, road_m: ArrayLike, *, detrend_m: float = 20.0,
                      window_m: float = 10.0, dx_m: float = 0.1) -> NDArray[np.float64]:
    """The RMS of a road's shape around each sample: ``(..., T)`` m.

    ``road_m (..., T)`` sampled at ``position_m (T,)`` (increasing), resampled every
    ``dx_m``; its shape (minus its moving average over ``detrend_m``), squared, averaged
    over ``window_m`` centred on each sample. A road estimate's error grows with it (the
    random walk assumes one roughness; a rougher road moves faster than it allows).

    Example:
        >>> x = np.linspace(0.0, 100.0, 2001)
        >>> r = local_roughness_m(x, 0.01 * np.sin(2 * np.pi * x / 2.0))
        >>> round(float(r[1000]), 4)
        0.007
    """
    x = np.asarray(position_m, float)
    q = np.asarray(road_m, float)
    check_number("detrend_m", detrend_m, "m", 0.1, 1e4)
    check_number("window_m", window_m, "m", 0.1, 1e4)
    check_number("dx_m", dx_m, "m", 1e-3, 10.0)
    if x.ndim != 1 or q.shape[-1] != x.size or x.size < 2 or np.any(np.diff(x) <= 0):
        raise ValueError(f"position_m must be an increasing (T,) array and road_m (..., T); "
                         f"got {x.shape} and {q.shape}")
    grid = np.arange(x[0], x[-1] + dx_m / 2, dx_m)
    flat = q.reshape(-1, x.size)
    out = np.empty(flat.shape)

    def moving_mean(a: NDArray, half: int) -> NDArray:
        c = np.concatenate([[0.0], np.cumsum(a)])
        i = np.arange(a.size)
        lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, a.size)
        return (c[hi] - c[lo]) / (hi - lo)

    h_trend = max(1, int(round(detrend_m / dx_m / 2)))
    h_win = max(1, int(round(window_m / dx_m / 2)))
    for r in range(flat.shape[0]):
        g = np.interp(grid, x, flat[r])
        shape = g - moving_mean(g, h_trend)
        out[r] = np.interp(x, grid, np.sqrt(moving_mean(shape**2, h_win)))
    return out.reshape(q.shape)
