"""The bus's position along its route from its odometry and its GNSS-like fix.

A bus's GNSS-like position is metres off and its error wanders: a first-order Gauss-Markov
process (std ``gnss_std_m``, correlation time ``gnss_time_constant_s``): at 10 m/s it moves
by ~0.5 m over one 15 m stretch of road, and at a stop's creep speed it moves faster than
the bus. Its odometry (the integrated wheel speed) is smooth to the millimetre from step to
step but off by a scale error (tyre radius, load, wear: 0.1-1 %). Where each road feature
lies relative to the next is the odometry's to tell; where the whole run lies on the route,
the fix's.

:func:`odometry_m` integrates the speed; :func:`fuse_position` fits the odometry's offset
and scale to the fix by generalised least squares under the fix's Gauss-Markov error (the
fix decimated to ``step_s`` and prewhitened with its AR(1) coefficient ``a = exp(-step /
tau)``: ``z_k - a z_{k-1}`` is white), so the fused position is smooth (as the odometry)
and as near the route as the whole run's fix allows (its error an affine function of the
distance, ~1 m for a 100 s run, less the longer the run). Where the reported position is
itself dead-reckoned between anchors (a bus's localisation re-anchored at its stops,
drifting by a scale error times the distance since), that drift is one more regressor
(``anchors``). A route map's alignment
(:mod:`busuq.envs.route_map`) corrects what is left.

Pure numpy; numbers in, numbers out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.utils.validation import check_number

__all__ = ["FusedPosition", "fuse_position", "odometry_m"]


def odometry_m(speed_mps: ArrayLike, dt_s: float) -> NDArray[np.float64]:
    """The distance driven since the first sample, ``(T,)`` m (trapezoid of the speed).

    Example:
        >>> odometry_m([1.0, 1.0, 3.0], 0.5).tolist()
        [0.0, 0.5, 1.5]
    """
    dt = check_number("dt_s", dt_s, "s", 1e-5, 10.0)
    v = np.asarray(speed_mps, float)
    if v.ndim != 1 or v.size < 2:
        raise ValueError(f"speed_mps must be a (T,) array with T >= 2, got shape {v.shape}")
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"speed_mps must be finite and >= 0 m/s (min {np.nanmin(v)!r})")
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])


@dataclass(frozen=True)
class FusedPosition:
    """The fused position along a run.

    Attributes:
        position_m: ``(T,)`` ``offset_m + (1 + scale) * odometry``, m.
        offset_m: where the odometry's zero lies on the route, m.
        scale: the odometry's fitted scale correction (dimensionless).
        offset_std_m, scale_std: their standard errors under the fix's error model.
    """

    position_m: NDArray[np.float64]
    offset_m: float
    scale: float
    offset_std_m: float
    scale_std: float


def fuse_position(reported_m: ArrayLike, odometry: ArrayLike, dt_s: float, *,
                  gnss_std_m: float = 1.5, gnss_time_constant_s: float = 30.0,
                  step_s: float = 1.0, scale_prior_std: float = 0.01,
                  anchors: ArrayLike | None = None,
                  anchor_drift_std: float = 0.002) -> FusedPosition:
    """The odometry placed on the route by the fix (module docstring).

    Args:
        reported_m: ``(T,)`` the GNSS-like position at each sample, m.
        odometry: ``(T,)`` the odometry (:func:`odometry_m`), m; non-decreasing.
        dt_s: the samples' period, s.
        gnss_std_m, gnss_time_constant_s: the fix's Gauss-Markov error (its receiver's
            figures: std, m, and correlation time, s).
        step_s: the fix is used every ``step_s`` (decimated: its error is correlated far
            longer), s.
        scale_prior_std: the prior std of the odometry's scale error (keeps a short run's
            scale near 1), dimensionless.
        anchors: the sample indices where the reported position's own dead reckoning
            restarts (a bus's localisation knows where it is at its stops: its error
            there is the fix's alone, then it drifts by a scale error times the distance
            since), or None: the reported error is the Gauss-Markov process alone. With
            anchors, that drift's scale is fitted too (one more regressor, the odometry
            since the last anchor).
        anchor_drift_std: the prior std of that drift's scale, dimensionless.

    Returns:
        :class:`FusedPosition`.
    """
    z = np.asarray(reported_m, float)
    s = np.asarray(odometry, float)
    dt = check_number("dt_s", dt_s, "s", 1e-5, 10.0)
    sigma = check_number("gnss_std_m", gnss_std_m, "m", 0.0, 100.0, lo_open=True)
    tau = check_number("gnss_time_constant_s", gnss_time_constant_s, "s", 0.0, 1e5,
                       lo_open=True)
    check_number("step_s", step_s, "s", dt, 1e4)
    sp = check_number("scale_prior_std", scale_prior_std, "", 0.0, 1.0, lo_open=True)
    if z.ndim != 1 or s.shape != z.shape or z.size < 2:
        raise ValueError(f"reported_m and odometry must be (T,) arrays of one size >= 2, got "
                         f"{z.shape} and {s.shape}")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(s))):
        raise ValueError("reported_m and odometry must be finite")
    if np.any(np.diff(s) < 0):
        raise ValueError("odometry must not decrease (it counts the distance driven)")
    stride = max(1, int(round(step_s / dt)))
    k = np.arange(0, z.size, stride)
    a = math.exp(-stride * dt / tau)
    # z - s = c + beta s + n, n Gauss-Markov: prewhitened rows (the first one as it is, the
    # others z_k - a z_{k-1}), each with the innovation's std
    y = z[k] - s[k]
    cols = [np.ones(k.size), s[k]]
    if anchors is not None:
        idx = np.unique(np.r_[0, np.asarray(anchors, int)])
        if idx.min() < 0 or idx.max() >= z.size:
            raise ValueError(f"anchors must be sample indices in [0, {z.size - 1}], got "
                             f"{idx.min()}..{idx.max()}")
        check_number("anchor_drift_std", anchor_drift_std, "", 0.0, 1.0, lo_open=True)
        last = idx[np.searchsorted(idx, np.arange(z.size), side="right") - 1]
        cols.append((s - s[last])[k])
    X = np.stack(cols, axis=1)
    yw = np.r_[y[0], y[1:] - a * y[:-1]]
    Xw = np.vstack([X[:1], X[1:] - a * X[:-1]])
    w = np.r_[1.0, np.full(k.size - 1, 1.0 / math.sqrt(1.0 - a * a))] / sigma
    A = Xw * w[:, None]
    b = yw * w
    # the scales' priors as more rows
    prior = np.zeros((X.shape[1] - 1, X.shape[1]))
    prior[0, 1] = 1.0 / sp
    if X.shape[1] == 3:
        prior[1, 2] = 1.0 / anchor_drift_std
    A = np.vstack([A, prior])
    b = np.r_[b, np.zeros(prior.shape[0])]
    info = A.T @ A
    c, beta = np.linalg.solve(info, A.T @ b)[:2]
    cov = np.linalg.inv(info)
    return FusedPosition(position_m=c + (1.0 + beta) * s, offset_m=float(c),
                         scale=float(beta), offset_std_m=float(math.sqrt(cov[0, 0])),
                         scale_std=float(math.sqrt(cov[1, 1])))
