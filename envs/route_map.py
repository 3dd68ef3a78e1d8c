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
3. **Alignment** (terrain-based localisation). Over windows of ``window_m`` (hop half of
   it) the run's front-track shape is matched against the map's by normalised
   cross-correlation over shifts up to ``max_shift_m`` (sub-cell by a parabola through the
   peak); the shifts, weighted by their peaks' correlation, are interpolated along the
   route into the run's position correction ``e(x)`` (the reported position minus the
   map's frame), and the run is re-binned at ``x - e(x)``. The map's frame is the first
   run's; the mean of all runs' corrections estimates that frame's own error
   (:meth:`RouteMap.frame_error_m`: the GNSS errors average out), so a bus's position on
   the road is ``x_reported - e(x) - f(x)``.
4. **Fusion.** Each cell: the precision-weighted mean of the map and the run, variances
   ``1 / (1 / v_map + 1 / v_run)`` (independent runs: the error falls as ``1 / sqrt(runs)``).
5. **Changes.** Where the run disagrees with the map beyond their uncertainties (over
   windows of ``change_window_m``: the mean of ``(y - m)^2 / (v_y + v_m)``, scaled by the
   run's own median so that a misestimated noise level does not raise alarms everywhere,
   above ``change_threshold``), the road has changed (a new pothole, a repaired patch):
   those cells take the run's values and variances instead of being averaged with the old
   road, and remember the run (``changed_run``); the next runs fuse there again.

Stored as a ``.npz`` file (:meth:`RouteMap.save`, :func:`load_route_map`; documented in
docs/route.md): ``header`` (JSON: ``kind "busuq.route_map"``, ``version 1``, ``dx_m``,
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

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.utils.atomic import atomic_path
from busuq.utils.validation import check_count, check_number

__all__ = ["MAP_FORMAT", "TRACKS", "RouteMap", "RunProfile", "load_route_map"]

#: The file format of a route map (the header's ``kind`` and ``version``).
MAP_FORMAT = {"kind": "busuq.route_map", "version": 1}
#: The map's tracks, in order: the front wheels' lines, then the rear wheels'.
TRACKS = ("front_left", "front_right", "rear_left", "rear_right")


@dataclass(frozen=True)
class RunProfile:
    """One run's road estimate along its reported positions.

    Attributes:
        position_m: ``(T,)`` the reported position of the front axle at each step, m.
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
        change_window_m, change_threshold: the change detection's window and threshold
            (the window's mean scaled squared residual).
    """

    length_m: float
    dx_m: float = 0.1
    detrend_m: float = 20.0
    window_m: float = 15.0
    max_shift_m: float = 7.0
    change_window_m: float = 1.0
    change_threshold: float = 25.0
    change_slack_m: float = 0.5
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
        return self._detrend(mean), var

    def _detrend(self, z: NDArray) -> NDArray[np.float64]:
        """Each track minus its moving average over ``detrend_m`` (NaN where no data; 0:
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

    def align(self, run: RunProfile) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The run's position correction ``e`` at each step and at the window centres.

        Returns ``(e (T,), e_windows (windows,))``, m; zeros while the map is empty.
        """
        x = np.asarray(run.position_m, float)
        if self.runs == 0:
            return np.zeros(x.size), np.zeros(self.windows.size)
        q = np.asarray(run.road_m, float)
        s = np.asarray(run.std_m, float)
        shape, _ = self._bin(run.track_positions(), q, s)
        front_run = np.nan_to_num(shape[:2])
        front_map = np.nan_to_num(self.mean_m[:2].astype(float))
        cw = int(round(self.window_m / self.dx_m))
        ms = int(round(self.max_shift_m / self.dx_m))
        centres = self.windows
        shifts = np.zeros(centres.size)
        weights = np.zeros(centres.size)
        for w_i, c in enumerate(centres):
            i0 = int(round((c - self.window_m / 2) / self.dx_m))
            if i0 - ms < 0 or i0 + cw + ms > self.cells:
                continue
            a = front_run[:, i0:i0 + cw]
            if not np.any(a):
                continue
            scores = np.empty(2 * ms + 1)
            for j, lag in enumerate(range(-ms, ms + 1)):
                b = front_map[:, i0 + lag:i0 + lag + cw]
                den = np.sqrt((a * a).sum() * (b * b).sum())
                scores[j] = (a * b).sum() / den if den > 0 else 0.0
            j = int(np.argmax(scores))
            frac = 0.0
            if 0 < j < 2 * ms:  # a parabola through the peak and its neighbours
                y0, y1, y2 = scores[j - 1], scores[j], scores[j + 1]
                d = y0 - 2 * y1 + y2
                frac = 0.5 * (y0 - y2) / d if d < 0 else 0.0
            # the run's features sit (j - ms) cells ahead of the map's: it reported them
            # that much too far back, so its positions are that much too small
            shifts[w_i] = -(j - ms + frac) * self.dx_m
            weights[w_i] = max(scores[j], 0.0)
        good = weights > 0.3
        # a window's shift far from its neighbours' median is a false peak (the position
        # error is smooth along the route): dropped
        if good.sum() >= 3:
            idx = np.flatnonzero(good)
            med = np.array([np.median(shifts[idx[max(0, i - 2):i + 3]])
                            for i in range(idx.size)])
            good[idx[np.abs(shifts[idx] - med) > 1.0]] = False
        if not good.any():
            return np.zeros(x.size), np.zeros(centres.size)
        e_w = np.interp(centres, centres[good], shifts[good])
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
            z2 = np.where(both, (y - m) ** 2 / (vy + v), np.nan)
            scale = np.nanmedian(z2) / 0.455 if np.any(np.isfinite(z2)) else 1.0
            cw = max(1, int(round(self.change_window_m / self.dx_m)))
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
                    zr = np.where(ok, (y[r] - ms) ** 2 / (vy[r] + vs), 0.0) / max(scale, 1e-12)
                    cnt = np.convolve(ok.astype(float), kernel, "same")
                    mean_z2 = np.where(cnt > 0.5, np.convolve(zr, kernel, "same")
                                       / np.maximum(cnt, 1e-12), np.inf)
                    best = np.minimum(best, mean_z2)
                hot = np.isfinite(best) & (best > self.change_threshold)
                # a hot window marks its cells (dilated by the window)
                changed[r] = np.convolve(hot.astype(float), np.ones(cw), "same") > 0
            changed &= both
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
        return {"correction_m": e, "changed_m": spans}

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
                "change_slack_m": self.change_slack_m, "tracks": list(TRACKS),
                "runs": self.runs, "history": self.history}

    def save(self, path: str | Path) -> Path:
        """Write the map (atomically) as ``.npz``; returns the path."""
        buf = io.BytesIO()
        np.savez_compressed(buf, header=np.array(json.dumps(self.header(), allow_nan=False)),
                            mean_m=self.mean_m, var_m2=self.var_m2, count=self.count,
                            changed_run=self.changed_run,
                            frame_offsets_m=self.frame_offsets_m)
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(buf.getvalue())
        return Path(path)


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
    if head.get("kind") != MAP_FORMAT["kind"] or head.get("version") != MAP_FORMAT["version"]:
        raise ValueError(f"route map {str(p)!r}: header kind/version "
                         f"{head.get('kind')!r}/{head.get('version')!r} is not "
                         f"{MAP_FORMAT['kind']!r}/{MAP_FORMAT['version']}")
    try:
        kw = {k: head[k] for k in ("length_m", "dx_m", "detrend_m", "window_m", "max_shift_m",
                                   "change_window_m", "change_threshold", "change_slack_m",
                                   "runs", "history")}
    except KeyError as exc:
        raise ValueError(f"route map {str(p)!r}: header lacks {exc}") from None
    try:
        return RouteMap(**kw, mean_m=arrays["mean_m"], var_m2=arrays["var_m2"],
                        count=arrays["count"], changed_run=arrays["changed_run"],
                        frame_offsets_m=arrays["frame_offsets_m"])
    except ValueError as exc:
        raise ValueError(f"route map {str(p)!r}: {exc}") from None


def _spans(mask: NDArray[np.bool_], dx: float) -> list[list[float]]:
    """``[[start_m, end_m], ...]`` of the runs of True in ``mask``."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [[round(float(a * dx), 3), round(float((b - 1) * dx), 3)]
            for a, b in zip(starts, ends, strict=True)]
