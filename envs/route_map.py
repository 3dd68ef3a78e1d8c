"""A route's road map, fused from many runs of many buses, with its uncertainty and changes.

Every run of a route gives, from the bus's own sensors (:mod:`busuq.estimation.road_profile`),
an estimate of the road under each wheel with its uncertainty, at the positions the bus's
localisation reported (GNSS-like, 1-3 m off and correlated over time). :class:`RouteMap`
fuses such runs:

1. **Shape.** The road's slow level is not observable from a suspension (the body follows
   it); a run's profile and the map hold the road's *shape*: each track minus its moving
   average over ``detrend_m`` (20 m: wavelengths up to ~20 m, 1.3-0.15 Hz at 3-15 m/s,
   pass; the map of what matters for comfort, 0.5-20 Hz at a bus's speeds).
2. **Resampling.** The run's samples go onto the map's cells (``dx_m``, 0.1 m), linear
   between consecutive samples, with their variances.
3. **Alignment** (terrain-based localisation). A run's positions are smooth along it (its
   odometry placed on the route by its GNSS-like fix,
   :func:`busuq.estimation.localisation.fuse_position`): what is left of their error is
   an offset and a scale error, drifting slowly. Over windows of ``window_m`` (hop half
   of it) the run's front-track shape is matched against the map's by normalised
   cross-correlation over shifts up to ``max_shift_m`` (sub-cell by a parabola through the
   peak; each window's standard error from its peak's height and sharpness); a Kalman
   filter and RTS smoother over the window centres (the correction and its slope as the
   state, the slope a random walk, false peaks dropped by their residuals) gives the
   run's position correction ``e(x)`` (its position minus the map's frame) at every
   sample, and the run is re-binned at ``x - e(x)``. The map's frame is the first run's;
   the mean of all runs' corrections estimates that frame's own error
   (:meth:`RouteMap.frame_error_m`: the runs' fixes average out), so a bus's position on
   the road is ``x - e(x) - f(x)``.
4. **Fusion.** Each cell: the precision-weighted mean of the map and the run, variances
   ``1 / (1 / v_map + 1 / v_run)`` (independent runs: the error falls as ``1 / sqrt(runs)``).
5. **Changes.** Where the run disagrees with the map beyond their uncertainties (over
   windows of ``change_window_m``, at the best local shift within ``change_slack_m``: the
   mean of ``(y - m)^2 / (v_y + v_m)``, ``v_y`` with ``change_relative_std`` of the
   map's relief nearby beyond ``change_relief_floor_m`` added (its departure from its
   5 m moving average, under the wheel or the other axle's: the estimate's error grows
   over a speed bump or a sharp edge),
   scaled by what these residuals typically are over ``change_scale_window_m`` around
   the place (a road estimate worse than its std says raises them over a whole stretch;
   a change stands out of its surroundings), above ``change_threshold``; not within
   ``detrend_m / 2`` of the run's data's ends), the road has changed (a new pothole, a
   repaired patch): those cells take the run's values and variances instead of being
   averaged with the old road, and remember the run (``changed_run``); the next runs
   fuse there again.

Stored as a ``.npz`` file (:meth:`RouteMap.save`, :func:`load_route_map`; documented in
docs/route.md): ``header`` (JSON: ``kind "busuq.route_map"``, ``version 2``, ``dx_m``,
``length_m``, ``tracks``, ``runs``, the settings), ``mean_m`` and ``var_m2`` (float32,
``(4, cells)``: NaN where no run has passed), ``count`` (uint16, runs per cell),
``changed_run`` (int32, the run that last replaced a cell, -1: never) and
``frame_offsets_m`` (float64 ``(runs, windows)``: each run's position correction at the
window centres). A 10 km route at 0.1 m is 2.4 MB before compression.

Pure numpy; from busuq only the validators and the atomic writer (it sits in the env's layer
because the env's map preview reads it; the road estimate it fuses comes from
:mod:`busuq.estimation.road_profile`, through the application layer, :mod:`busuq.route`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.utils.atomic import write_npz
from busuq.utils.validation import check_count, check_number

__all__ = ["MAP_FORMAT", "TRACKS", "RouteMap", "RunProfile", "load_route_map"]

#: The file format of a route map (the header's ``kind`` and ``version``).
MAP_FORMAT = {"kind": "busuq.route_map", "version": 2}
#: The map's tracks, in order: the front wheels' lines, then the rear wheels'.
TRACKS = ("front_left", "front_right", "rear_left", "rear_right")


@dataclass(frozen=True)
class RunProfile:
    """One run's road estimate along its reported positions.

    Attributes:
        position_m: ``(T,)`` the front axle's position along the route at each step as the
            bus knows it, increasing and smooth (its odometry placed on the route by its
            GNSS-like fix: :func:`busuq.estimation.localisation.fuse_position`), m.
        road_m: ``(4, T)`` the estimated road under FL, FR, RL, RR at each step, m.
        std_m: ``(4, T)`` its standard deviation, m.
        wheelbase_m: the rear wheels are this far behind the front axle, m.
        label: what the run was (bus, run seed), for the history.
    """

    position_m: NDArray[np.float64]
    road_m: NDArray[np.float64]
    std_m: NDArray[np.float64]
    wheelbase_m: float
    label: str = ""

    def __post_init__(self) -> None:
        x = np.asarray(self.position_m, float)
        q = np.asarray(self.road_m, float)
        s = np.asarray(self.std_m, float)
        if x.ndim != 1 or q.shape != (4, x.size) or s.shape != q.shape:
            raise ValueError(f"a run profile needs position_m (T,), road_m and std_m (4, T); "
                             f"got {x.shape}, {q.shape}, {s.shape}")
        for name, a in (("position_m", x), ("road_m", q), ("std_m", s)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} holds non-finite values")
        if np.any(s <= 0):
            raise ValueError("std_m must be > 0 m")
        check_number("wheelbase_m", self.wheelbase_m, "m", 0.0, 30.0)

    def track_positions(self, correction_m: NDArray | None = None) -> NDArray[np.float64]:
        """``(4, T)`` where each wheel was, on the map's frame: the front wheels at the
        (corrected) position, the rear ones a wheelbase behind."""
        x = np.asarray(self.position_m, float)
        if correction_m is not None:
            x = x - correction_m
        return np.stack([x, x, x - self.wheelbase_m, x - self.wheelbase_m])


@dataclass
class RouteMap:
    """The fused map of a route's road (module docstring).

    Args:
        length_m: the route's length, m.
        dx_m: the cells' size, m.
        detrend_m: the moving average removed from every track (the shape's longest
            wavelengths), m; 0: none (a map of the heights themselves, e.g. of a surveyed
            road).
        window_m: the alignment windows' length, m.
        max_shift_m: the largest position correction the alignment searches, m.
        change_window_m, change_threshold: the change detection's window, m, and threshold
            (the window's mean scaled squared residual).
        change_slack_m: the local shift the change test allows (what is left of the
            alignment's error), m.
        change_scale_window_m: the stretch over which the residuals' typical size is
            taken (module docstring, step 5), m.
        change_relative_std, change_relief_floor_m, change_relief_window_m,
            change_axle_floor_m: the change test adds this share of the map's largest
            departure from its 5 m moving average to the run's std: within
            ``change_window_m`` of the wheel beyond ``change_relief_floor_m`` (m), and
            within ``change_relief_window_m`` (m) under the other axle's wheel on its side
            beyond ``change_axle_floor_m`` (m) (a road estimate's error grows with the
            road's relief: 2-5 mm over a 66 mm speed bump or a 25 mm edge of a class D
            road, and 3 mm under the front wheel for 6 m after the rear one crossed a
            63 mm bump; measured on the runs of route seeds 8, 12 and 14 as built).
        correction_slope_std: the prior std of a run's correction's slope (an odometry's
            scale error) and how far it may change over ``correction_bend_m`` (m).
        window_noise_scale, window_noise_floor_m: a window's shift's standard error is
            ``scale * dx * sqrt(2 (1 - rho) / curvature) + floor`` (``rho`` the peak's
            correlation, ``curvature`` its second difference per cell^2; calibrated:
            the shifts' errors on runs of route seed 5).
    """

    length_m: float
    dx_m: float = 0.1
    detrend_m: float = 20.0
    window_m: float = 15.0
    max_shift_m: float = 7.0
    change_window_m: float = 1.0
    change_threshold: float = 25.0
    change_slack_m: float = 0.5
    change_scale_window_m: float = 30.0
    change_relative_std: float = 0.15
    change_relief_floor_m: float = 0.005
    change_relief_window_m: float = 8.0
    change_axle_floor_m: float = 0.02
    correction_slope_std: float = 0.01
    correction_bend_m: float = 300.0
    window_noise_scale: float = 0.15
    window_noise_floor_m: float = 0.003
    mean_m: NDArray = field(default=None, repr=False)
    var_m2: NDArray = field(default=None, repr=False)
    count: NDArray = field(default=None, repr=False)
    changed_run: NDArray = field(default=None, repr=False)
    frame_offsets_m: NDArray = field(default=None, repr=False)
    runs: int = 0
    history: list = field(default_factory=list)

    def __post_init__(self) -> None:
        check_number("length_m", self.length_m, "m", 10.0, 1e6)
        check_number("dx_m", self.dx_m, "m", 0.01, 1.0)
        if self.detrend_m != 0.0:
            check_number("detrend_m", self.detrend_m, "m", 1.0, 1000.0)
        check_number("window_m", self.window_m, "m", 5.0, 2000.0)
        check_number("max_shift_m", self.max_shift_m, "m", 0.0, self.window_m / 2)
        check_number("change_window_m", self.change_window_m, "m", self.dx_m, 100.0)
        check_number("change_threshold", self.change_threshold, "", 1.0, 1e6)
        check_number("change_slack_m", self.change_slack_m, "m", 0.0, 10.0)
        check_number("change_scale_window_m", self.change_scale_window_m, "m",
                     10 * self.change_window_m, 1000.0)
        check_number("change_relative_std", self.change_relative_std, "", 0.0, 1.0)
        check_number("change_relief_floor_m", self.change_relief_floor_m, "m", 0.0, 1.0)
        check_number("change_relief_window_m", self.change_relief_window_m, "m", 0.0, 100.0)
        check_number("change_axle_floor_m", self.change_axle_floor_m, "m", 0.0, 1.0)
        check_number("correction_slope_std", self.correction_slope_std, "", 0.0, 0.2,
                     lo_open=True)
        check_number("correction_bend_m", self.correction_bend_m, "m", 1.0, 1e6)
        check_number("window_noise_scale", self.window_noise_scale, "", 0.0, 100.0,
                     lo_open=True)
        check_number("window_noise_floor_m", self.window_noise_floor_m, "m", 0.0, 1.0,
                     lo_open=True)
        n = self.cells
        if self.mean_m is None:
            self.mean_m = np.full((4, n), np.nan, np.float32)
            self.var_m2 = np.full((4, n), np.nan, np.float32)
            self.count = np.zeros((4, n), np.uint16)
            self.changed_run = np.full((4, n), -1, np.int32)
            self.frame_offsets_m = np.zeros((0, self.windows.size))
        for name, dtype in (("mean_m", np.float32), ("var_m2", np.float32),
                            ("count", np.uint16), ("changed_run", np.int32)):
            a = getattr(self, name)
            if a.shape != (4, n) or a.dtype != dtype:
                raise ValueError(f"{name}: expected a {np.dtype(dtype)} (4, {n}) array, got "
                                 f"{a.dtype} {a.shape}")

    # ------------------------------------------------------------------ geometry
    @property
    def cells(self) -> int:
        return int(np.ceil(self.length_m / self.dx_m)) + 1

    @property
    def x_m(self) -> NDArray[np.float64]:
        """The cells' centres along the route, m."""
        return np.arange(self.cells) * self.dx_m

    @property
    def windows(self) -> NDArray[np.float64]:
        """The alignment windows' centres, m."""
        hop = self.window_m / 2
        return np.arange(hop, max(self.length_m - hop, hop) + 1e-9, hop)

    # ------------------------------------------------------------------ one run
    def _bin(self, positions: NDArray, values: NDArray, std: NDArray
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The samples' shape on the cells: ``(mean (4, n), var (4, n))``, linear between
        consecutive samples (a bus covers 0.03-0.15 m per 10 ms step), NaN outside what
        the run covered."""
        n = self.cells
        mean = np.full((4, n), np.nan)
        var = np.full((4, n), np.nan)
        x = self.x_m
        for r in range(4):
            p = positions[r]
            if np.any(np.diff(p) <= 0):
                raise ValueError("a run's positions must increase (the bus drives forward)")
            on = (x >= p[0]) & (x <= p[-1])
            mean[r, on] = np.interp(x[on], p, values[r])
            var[r, on] = np.interp(x[on], p, std[r] ** 2)
        return self.shape(mean), var

    def shape(self, z: NDArray) -> NDArray[np.float64]:
        """The shape the map keeps of tracks ``z (4, cells)`` on its cells: each track
        minus its moving average over ``detrend_m`` (NaN where no data; ``detrend_m`` 0:
        the heights themselves)."""
        if self.detrend_m == 0.0:
            return np.asarray(z, float).copy()
        half = max(1, int(round(self.detrend_m / self.dx_m / 2)))
        out = np.full(z.shape, np.nan)
        for r in range(z.shape[0]):
            ok = np.isfinite(z[r])
            v = np.where(ok, z[r], 0.0)
            c = np.concatenate([[0.0], np.cumsum(v)])
            cn = np.concatenate([[0.0], np.cumsum(ok.astype(float))])
            i = np.arange(z.shape[1])
            lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, z.shape[1])
            cnt = cn[hi] - cn[lo]
            avg = np.where(cnt > 0, (c[hi] - c[lo]) / np.maximum(cnt, 1), np.nan)
            out[r] = np.where(ok, z[r] - avg, np.nan)
        return out

    def window_shifts(self, run: RunProfile) -> dict[str, NDArray[np.float64]]:
        """Each alignment window's match of the run against the map.

        Over windows of ``window_m`` (hop half of it) the run's front-track shape at its
        positions is matched against the map's by normalised cross-correlation over shifts
        up to ``max_shift_m`` (sub-cell by a parabola through the peak). Returns arrays
        over :attr:`windows`: ``shift_m`` (the correction the window's best match says:
        the run's position minus the map's, m), ``score`` (the peak's correlation, 0 where
        the window has no data), ``std_m`` (the shift's standard error from the peak's
        correlation and sharpness, m; inf where unusable).
        """
        centres = self.windows
        shifts = np.zeros(centres.size)
        scores = np.zeros(centres.size)
        std = np.full(centres.size, np.inf)
        if self.runs == 0:
            return {"shift_m": shifts, "score": scores, "std_m": std}
        q = np.asarray(run.road_m, float)
        s = np.asarray(run.std_m, float)
        shape, _ = self._bin(run.track_positions(), q, s)
        front_run = np.nan_to_num(shape[:2])
        front_map = np.nan_to_num(self.mean_m[:2].astype(float))
        cw = int(round(self.window_m / self.dx_m))
        ms = int(round(self.max_shift_m / self.dx_m))
        lags = np.arange(-ms, ms + 1)
        for w_i, c in enumerate(centres):
            i0 = int(round((c - self.window_m / 2) / self.dx_m))
            if i0 - ms < 0 or i0 + cw + ms > self.cells:
                continue
            a = front_run[:, i0:i0 + cw]
            if not np.any(a):
                continue
            # the map's windows at every lag at once: (lags, 2, cw)
            idx = i0 + lags[:, None] + np.arange(cw)[None, :]
            b = front_map[:, idx].transpose(1, 0, 2)
            den = np.sqrt((a * a).sum() * (b * b).sum(axis=(1, 2)))
            sc = np.where(den > 0, (a[None] * b).sum(axis=(1, 2)) / np.where(den > 0, den, 1.0),
                          0.0)
            j = int(np.argmax(sc))
            frac, curv = 0.0, 0.0
            if 0 < j < 2 * ms:  # a parabola through the peak and its neighbours
                y0, y1, y2 = sc[j - 1], sc[j], sc[j + 1]
                d = y0 - 2 * y1 + y2
                if d < 0:
                    frac, curv = 0.5 * (y0 - y2) / d, -d
            # the run's features sit (j - ms) cells ahead of the map's: it reported them
            # that much too far back, so its positions are that much too small
            shifts[w_i] = -(j - ms + frac) * self.dx_m
            scores[w_i] = max(sc[j], 0.0)
            if curv > 0 and 0 < sc[j] < 1:
                # the peak's width in cells where its correlation falls by its own
                # shortfall from 1 (a sharp, high peak: a small error)
                std[w_i] = self.window_noise_scale * self.dx_m * math.sqrt(
                    2.0 * (1.0 - sc[j]) / curv) + self.window_noise_floor_m
        return {"shift_m": shifts, "score": scores, "std_m": std}

    def align(self, run: RunProfile) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The run's position correction ``e`` at each step and at the window centres.

        The windows' shifts (:meth:`window_shifts`) are measurements of a correction that
        varies smoothly along the route (the run's positions are odometry placed by the
        fix: off by an offset and a scale error that drift slowly): a Kalman filter and
        Rauch-Tung-Striebel smoother over the window centres with the correction and its
        slope as the state (the slope a random walk: it may change by
        ``correction_slope_std`` over ``correction_bend_m``) and each window's standard
        error as its measurement noise; windows with a poor peak (correlation below 0.3) or
        a residual beyond 4 standard deviations of the smoothed correction (a false peak)
        are dropped and the smoother run again. Returns ``(e (T,), e_windows
        (windows,))``, m; zeros while the map is empty.
        """
        x = np.asarray(run.position_m, float)
        centres = self.windows
        if self.runs == 0:
            return np.zeros(x.size), np.zeros(centres.size)
        w = self.window_shifts(run)
        z, r = w["shift_m"], w["std_m"] ** 2
        use = (w["score"] > 0.3) & np.isfinite(r)
        if not use.any():
            return np.zeros(x.size), np.zeros(centres.size)
        for _ in range(4):
            e_w, var_w = _smooth_offsets(centres, z, np.where(use, r, np.inf),
                                         slope_std=self.correction_slope_std,
                                         bend_m=self.correction_bend_m,
                                         offset_std_m=self.max_shift_m / 2)
            bad = use & ((z - e_w) ** 2 > 16.0 * (r + var_w))
            if not bad.any():
                break
            # the worst ones first: one false peak pulls its neighbours' residuals too
            worst = np.flatnonzero(bad)[np.argsort(-((z - e_w) ** 2 / (r + var_w))[bad])]
            use[worst[:max(1, worst.size // 2)]] = False
        return np.interp(x, centres, e_w), e_w

    def update(self, run: RunProfile) -> dict[str, Any]:
        """Fuse one run into the map; returns what happened (correction, changes).

        The first run defines the map (and its frame); later ones are aligned, checked
        for changes and fused.
        """
        check_number("run wheelbase_m", run.wheelbase_m, "m", 0.0, 30.0)
        e, e_w = self.align(run)
        y, vy = self._bin(run.track_positions(e), np.asarray(run.road_m, float),
                          np.asarray(run.std_m, float))
        m = self.mean_m.astype(float)
        v = self.var_m2.astype(float)
        both = np.isfinite(y) & np.isfinite(m)
        changed = np.zeros(m.shape, dtype=bool)
        if both.any():
            cw = max(1, int(round(self.change_window_m / self.dx_m)))
            # the estimate's error that grows with the road's relief (the bus's nonlinear
            # response to a speed bump, a sharp edge): a share of the map's largest
            # departure from its 5 m moving average nearby, under this wheel or under the
            # other axle's on its side (the body carries its response across)
            dev = np.abs(np.nan_to_num(m) - _moving_average(np.nan_to_num(m),
                                                            int(round(2.5 / self.dx_m))))
            own = _running_max(dev, cw)
            wide = _running_max(dev, max(cw, int(round(self.change_relief_window_m
                                                       / self.dx_m))))
            k = int(round(run.wheelbase_m / self.dx_m))
            other = np.zeros_like(own)  # the other axle's wheel: L behind or ahead
            other[:2, k:] = wide[2:, :own.shape[1] - k]
            other[2:, :own.shape[1] - k] = wide[:2, k:]
            excess = np.maximum(np.maximum(own - self.change_relief_floor_m, 0.0),
                                np.maximum(other - self.change_axle_floor_m, 0.0))
            vy = vy + (self.change_relative_std * excess) ** 2
            z2 = np.where(both, (y - m) ** 2 / (vy + v), np.nan)
            scale = self._residual_scale(z2)
            slack = int(round(self.change_slack_m / self.dx_m))
            kernel = np.ones(cw) / cw
            for r in range(4):
                # the window's mean scaled squared residual at the local shift (within the
                # slack: what is left of the alignment's error) that explains it best: a
                # feature the map has a little off is no change, one it lacks is
                best = np.full(self.cells, np.inf)
                for lag in range(-slack, slack + 1):
                    ms = np.roll(m[r], -lag)
                    vs = np.roll(v[r], -lag)
                    ok = np.isfinite(y[r]) & np.isfinite(ms)
                    zr = np.where(ok, (y[r] - ms) ** 2 / (vy[r] + vs), 0.0) / scale[r]
                    cnt = np.convolve(ok.astype(float), kernel, "same")
                    mean_z2 = np.where(cnt > 0.5, np.convolve(zr, kernel, "same")
                                       / np.maximum(cnt, 1e-12), np.inf)
                    best = np.minimum(best, mean_z2)
                hot = np.isfinite(best) & (best > self.change_threshold)
                # a hot window marks its cells (dilated by the window)
                changed[r] = np.convolve(hot.astype(float), np.ones(cw), "same") > 0
            changed &= both & ~self._near_ends(y)
        fresh = np.isfinite(y) & ~np.isfinite(m)
        fuse = both & ~changed
        new_m, new_v = m.copy(), v.copy()
        new_m[fresh | changed] = y[fresh | changed]
        new_v[fresh | changed] = vy[fresh | changed]
        pw = 1.0 / v[fuse] + 1.0 / vy[fuse]
        new_m[fuse] = (m[fuse] / v[fuse] + y[fuse] / vy[fuse]) / pw
        new_v[fuse] = 1.0 / pw
        self.mean_m = new_m.astype(np.float32)
        self.var_m2 = new_v.astype(np.float32)
        cnt = self.count.astype(np.int64)
        cnt[fuse] += 1
        cnt[fresh | changed] = 1
        self.count = np.minimum(cnt, np.iinfo(np.uint16).max).astype(np.uint16)
        self.changed_run[changed] = self.runs
        self.frame_offsets_m = np.vstack([self.frame_offsets_m, e_w[None]])
        self.runs += 1
        spans = _spans(changed.any(axis=0), self.dx_m)
        self.history.append({"run": self.runs - 1, "label": run.label,
                             "correction_rms_m": float(np.sqrt(np.mean(e**2))),
                             "changed_m": spans})
        return {"correction_m": e, "position_m": np.asarray(run.position_m, float) - e,
                "changed_m": spans}

    def _near_ends(self, y: NDArray) -> NDArray[np.bool_]:
        """``(4, cells)``: the cells within ``detrend_m / 2`` of where the run's data on the
        track begins or ends (its shape there depends on where its data ends: the moving
        average is one-sided), which the change test leaves out."""
        out = np.zeros(y.shape, dtype=bool)
        half = int(round(self.detrend_m / self.dx_m / 2))
        for r in range(y.shape[0]):
            idx = np.flatnonzero(np.isfinite(y[r]))
            if idx.size and half:
                out[r, :idx[0] + half] = True
                out[r, idx[-1] - half + 1:] = True
        return out

    def _residual_scale(self, z2: NDArray) -> NDArray[np.float64]:
        """``(4, cells)``: what the scaled squared residuals ``z2`` of a run against the map
        typically are around each cell: their median over ``change_scale_window_m``
        centred there (at least the whole track's), over the median of a chi-square of one
        degree (0.455). Where the run's estimate is worse than its std says (the road
        estimate at a stop's creep speed: a few mm, not its stated tenths) the residuals are
        large over the whole slow stretch, and a change is one that stands out of its
        surroundings.
        """
        out = np.ones(z2.shape)
        half = max(1, int(round(self.change_scale_window_m / self.dx_m / 2)))
        hop = max(1, int(round(1.0 / self.dx_m)))  # the median every metre, then linear
        n = z2.shape[1]
        for r in range(z2.shape[0]):
            ok = np.isfinite(z2[r])
            if not ok.any():
                continue
            whole = float(np.median(z2[r, ok]))
            centres = np.arange(0, n, hop)
            padded = np.pad(z2[r], half, constant_values=np.nan)
            win = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)[centres]
            have = np.isfinite(win).sum(axis=1) > half // 2
            med = np.full(centres.size, whole)
            if have.any():
                med[have] = np.nanmedian(win[have], axis=1)
            out[r] = np.maximum(np.interp(np.arange(n), centres, med), whole) / 0.455
        return np.maximum(out, 1e-12)

    def frame_error_m(self, x_m: ArrayLike) -> NDArray[np.float64]:
        """The map's frame error at ``x_m`` (the first run's GNSS error, as every later
        run's correction averages it out): minus the mean correction, m."""
        if self.runs == 0:
            return np.zeros(np.shape(x_m))
        f_w = -self.frame_offsets_m.mean(axis=0)
        return np.interp(np.asarray(x_m, float), self.windows, f_w)

    def localise(self, run: RunProfile) -> NDArray[np.float64]:
        """Where the run's front axle was on the road: reported minus its correction minus
        the map frame's error, ``(T,)`` m (the map must not hold the run)."""
        e, _ = self.align(run)
        x = np.asarray(run.position_m, float) - e
        return x - self.frame_error_m(x)

    def lookup(self, x_m: ArrayLike, track: int) -> tuple[NDArray, NDArray]:
        """The map's shape and std of track ``track`` at ``x_m`` (linear between cells;
        NaN where no run has passed)."""
        check_count("track", track, 0, 3)
        x = np.asarray(x_m, float)
        m = self.mean_m[track].astype(float)
        s = np.sqrt(self.var_m2[track].astype(float))
        return (np.interp(x, self.x_m, m, left=np.nan, right=np.nan),
                np.interp(x, self.x_m, s, left=np.nan, right=np.nan))

    # ------------------------------------------------------------------ file
    def header(self) -> dict[str, Any]:
        return {**MAP_FORMAT, "length_m": self.length_m, "dx_m": self.dx_m,
                "detrend_m": self.detrend_m, "window_m": self.window_m,
                "max_shift_m": self.max_shift_m, "change_window_m": self.change_window_m,
                "change_threshold": self.change_threshold,
                "change_slack_m": self.change_slack_m,
                "change_scale_window_m": self.change_scale_window_m,
                "change_relative_std": self.change_relative_std,
                "change_relief_floor_m": self.change_relief_floor_m,
                "change_relief_window_m": self.change_relief_window_m,
                "change_axle_floor_m": self.change_axle_floor_m,
                "correction_slope_std": self.correction_slope_std,
                "correction_bend_m": self.correction_bend_m,
                "window_noise_scale": self.window_noise_scale,
                "window_noise_floor_m": self.window_noise_floor_m, "tracks": list(TRACKS),
                "runs": self.runs, "history": self.history}

    def save(self, path: str | Path) -> Path:
        """Write the map (atomically) as ``.npz``; returns the path."""
        return write_npz(path, header=np.array(json.dumps(self.header(), allow_nan=False)),
                         mean_m=self.mean_m, var_m2=self.var_m2, count=self.count,
                         changed_run=self.changed_run, frame_offsets_m=self.frame_offsets_m)


def load_route_map(path: str | Path) -> RouteMap:
    """Read a map written by :meth:`RouteMap.save` (errors name the file and the field)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"route map {str(p)!r}: no such file")
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"route map {str(p)!r}: not a .npz file ({exc})") from None
    for name in ("header", "mean_m", "var_m2", "count", "changed_run", "frame_offsets_m"):
        if name not in arrays:
            raise ValueError(f"route map {str(p)!r}: missing field {name!r}")
    try:
        head = json.loads(str(arrays["header"]))
    except json.JSONDecodeError as exc:
        raise ValueError(f"route map {str(p)!r}: header is not JSON ({exc})") from None
    if head.get("kind") == MAP_FORMAT["kind"] and head.get("version") == 1:
        raise ValueError(f"route map {str(p)!r}: format version 1 (its runs were aligned by "
                         "15 m windows on their reported positions, its frame the first "
                         "run's GNSS error); this version reads version "
                         f"{MAP_FORMAT['version']}: build the map again from its run logs "
                         "(busuq.route.build_map)")
    if head.get("kind") != MAP_FORMAT["kind"] or head.get("version") != MAP_FORMAT["version"]:
        raise ValueError(f"route map {str(p)!r}: header kind/version "
                         f"{head.get('kind')!r}/{head.get('version')!r} is not "
                         f"{MAP_FORMAT['kind']!r}/{MAP_FORMAT['version']}")
    try:
        kw = {k: head[k] for k in _HEADER_SETTINGS + ("runs", "history")}
    except KeyError as exc:
        raise ValueError(f"route map {str(p)!r}: header lacks {exc}") from None
    try:
        return RouteMap(**kw, mean_m=arrays["mean_m"], var_m2=arrays["var_m2"],
                        count=arrays["count"], changed_run=arrays["changed_run"],
                        frame_offsets_m=arrays["frame_offsets_m"])
    except ValueError as exc:
        raise ValueError(f"route map {str(p)!r}: {exc}") from None


#: The settings a map's header holds (:class:`RouteMap`'s arguments).
_HEADER_SETTINGS = ("length_m", "dx_m", "detrend_m", "window_m", "max_shift_m",
                    "change_window_m", "change_threshold", "change_slack_m",
                    "change_scale_window_m", "change_relative_std", "change_relief_floor_m",
                    "change_relief_window_m", "change_axle_floor_m",
                    "correction_slope_std",
                    "correction_bend_m", "window_noise_scale", "window_noise_floor_m")


def _moving_average(a: NDArray, half: int) -> NDArray[np.float64]:
    """``(rows, n)``: each row's mean over ``half`` cells either side (zeros beyond)."""
    c = np.concatenate([np.zeros((a.shape[0], 1)), np.cumsum(a, axis=1)], axis=1)
    i = np.arange(a.shape[1])
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, a.shape[1])
    return (c[:, hi] - c[:, lo]) / (hi - lo)


def _running_max(a: NDArray, width: int) -> NDArray[np.float64]:
    """``(rows, n)``: each row's maximum over ``width`` cells either side."""
    padded = np.pad(a, ((0, 0), (width, width)), constant_values=0.0)
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * width + 1, axis=1).max(axis=2)


def _spans(mask: NDArray[np.bool_], dx: float) -> list[list[float]]:
    """``[[start_m, end_m], ...]`` of the runs of True in ``mask``."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [[round(float(a * dx), 3), round(float((b - 1) * dx), 3)]
            for a, b in zip(starts, ends, strict=True)]


def _smooth_offsets(s_m: NDArray, z_m: NDArray, r_m2: NDArray, *, slope_std: float,
                    bend_m: float, offset_std_m: float
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kalman filter and RTS smoother of a correction ``e(s)`` measured at ``s_m``.

    State ``[e, e']`` with ``e'`` a random walk (intensity ``slope_std^2 / bend_m`` per m:
    the slope moves by ``slope_std`` over ``bend_m``), prior ``e ~ N(0, offset_std_m^2)``,
    ``e' ~ N(0, slope_std^2)``; measurements ``z = e + N(0, r)`` (``r = inf``: none there).
    Returns the smoothed ``e`` and its variance at ``s_m`` (sorted ascending).
    """
    n = s_m.size
    q = slope_std**2 / bend_m
    xf = np.zeros((n, 2))
    Pf = np.zeros((n, 2, 2))
    xp = np.zeros((n, 2))
    Pp = np.zeros((n, 2, 2))
    x = np.zeros(2)
    P = np.diag([offset_std_m**2, slope_std**2])
    F = np.eye(2)
    for k in range(n):
        if k:
            d = s_m[k] - s_m[k - 1]
            F = np.array([[1.0, d], [0.0, 1.0]])
            x = F @ x
            P = F @ P @ F.T + q * np.array([[d**3 / 3, d**2 / 2], [d**2 / 2, d]])
        xp[k], Pp[k] = x, P
        if np.isfinite(r_m2[k]):
            S = P[0, 0] + r_m2[k]
            K = P[:, 0] / S
            x = x + K * (z_m[k] - x[0])
            P = P - np.outer(K, P[0])
        xf[k], Pf[k] = x, P
    xs, Ps = xf.copy(), Pf.copy()
    for k in range(n - 2, -1, -1):
        d = s_m[k + 1] - s_m[k]
        F = np.array([[1.0, d], [0.0, 1.0]])
        C = Pf[k] @ F.T @ np.linalg.inv(Pp[k + 1])
        xs[k] = xf[k] + C @ (xs[k + 1] - xp[k + 1])
        Ps[k] = Pf[k] + C @ (Ps[k + 1] - Pp[k + 1]) @ C.T
    return xs[:, 0], Ps[:, 0, 0]
