"""Rerun recordings of simulated runs and environment episodes (rerun-sdk 0.41).

Everything here logs into an explicit :class:`rerun.RecordingStream` passed in by the caller
(library code never touches the global recording). The helpers that write a file
(:func:`record_runs`, :class:`RecordEpisodes` given a path) write the ``.rrd`` to a temporary
file in the target folder and rename it into place, so a failure leaves no partial file.

Layout of a recording of a batch :class:`~busuq.envs.simulate.SimResult`
(``runs/<NNNN>_m<mass>kg`` is one run, e.g. ``runs/0003_m15234kg``)::

    runs/0003_m15234kg                    static Transform3D (lane offset) + AnyValues (mass_kg,
                                          run_index, full-rate peaks)
    runs/0003_m15234kg/bus/body           Transform3D over time (heave, roll, pitch);
                                          static Boxes3D (the body shell, coloured by mass)
    runs/0003_m15234kg/bus/wheels         Cylinders3D over time (4 wheels at z_t)
    runs/0003_m15234kg/bus/springs        LineStrips3D over time (4 coils, mount to hub)
    runs/0003_m15234kg/road               Transform3D over time (the road moves at -v); static
                                          LineStrips3D: the road profile under each wheel
    runs/0003_m15234kg/series/cg_accel_mps2              Scalars over time
    runs/0003_m15234kg/series/<quantity>/<corner>        Scalars over time, quantities
        deflection_m, wheel_load_n, spring_height_m, spring_pressure_pa; corners fl fr rl rr

One timeline, :data:`TIMELINE` (a duration timeline in simulated seconds). Bulk data goes
through ``send_columns``; geometry and styles are logged ``static=True``.

Decimation: the physics grid (1 kHz by default) is subsampled for display to every ``k``-th
sample, ``k = round(1 / (dt * display_rate_hz))`` (default :data:`DEFAULT_DISPLAY_RATE_HZ`
= 100 Hz, i.e. ``k = 10`` at 1 ms). Nothing is dropped silently: the rate, ``k`` and the
physics step are stored in the recording property named after the prefix (``runs``), and
each run's peaks over the full-rate data (max |CG acceleration|, max |deflection|, max |wheel
load|, min spring height, max pressure) are stored as static values on the run's entity.
``display_rate_hz=None`` records every physics sample.
"""

from __future__ import annotations

import json
import math
import os
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray
from rerun.components import LineStrip3DBatch

from busuq.envs import names as N
from busuq.envs.mjcf import corner_geometry
from busuq.envs.params import BusParams
from busuq.envs.roads import PAPER_SPEED_MPS
from busuq.utils.atomic import PendingFile
from busuq.utils.validation import check_count, check_number

__all__ = [
    "APPLICATION_ID",
    "DEFAULT_DISPLAY_RATE_HZ",
    "DEFAULT_SPEED_MPS",
    "EPISODE_PREFIX",
    "RUN_PREFIX",
    "SERIES_QUANTITIES",
    "TIMELINE",
    "RecordEpisodes",
    "RunsLayout",
    "decimation_step",
    "log_runs",
    "mass_colors",
    "close_file_stream",
    "open_file_stream",
    "record_runs",
    "record_sets",
    "run_entity",
    "runs_blueprint",
    "send_series",
    "time_columns",
]

#: Application id of every busuq recording (the viewer groups blueprints by it).
APPLICATION_ID = "busuq"
#: The one timeline: simulated time, a rerun duration timeline (shown in seconds).
TIMELINE = "sim_time"
#: Default display rate of the recorded series, Hz (the physics runs at 1 kHz).
DEFAULT_DISPLAY_RATE_HZ = 100.0
#: Speed used to lay out a time-domain road in space when the road gives none, m/s: the
#: paper's (:data:`busuq.envs.roads.PAPER_SPEED_MPS`).
DEFAULT_SPEED_MPS = PAPER_SPEED_MPS
#: Entity prefixes of batch runs and of environment episodes.
RUN_PREFIX = "runs"
EPISODE_PREFIX = "episodes"
#: Time-series quantities: channel -> (panel title, unit, per corner).
SERIES_QUANTITIES: dict[str, tuple[str, str, bool]] = {
    "cg_accel_mps2": ("CG acceleration", "m/s^2", False),
    "deflection_m": ("suspension deflection", "m", True),
    "wheel_load_n": ("dynamic wheel load", "N", True),
    "spring_height_m": ("air-spring height", "m", True),
    "spring_pressure_pa": ("air-spring pressure", "Pa", True),
}
_MOTION_CHANNELS = ("heave_m", "roll_rad", "pitch_rad", "wheel_z_m", "road_m")
_REQUIRED = tuple(SERIES_QUANTITIES) + _MOTION_CHANNELS
_COIL_POINTS = 8
_COIL_HALF_WIDTH_M = 0.09
_MOUNT_ABOVE_HUB_M = 0.35  # the MJCF mount sites sit 0.35 m above the hubs at rest
_WHEEL_WIDTH_M = 0.3


# --------------------------------------------------------------------------- small helpers
def run_entity(index: int, mass_kg: float, prefix: str = RUN_PREFIX) -> str:
    """Entity path of run ``index`` with sprung mass ``mass_kg``: ``runs/0003_m15234kg``."""
    return f"{prefix}/{int(index):04d}_m{round(float(mass_kg)):d}kg"


def decimation_step(timestep_s: float, display_rate_hz: float | None) -> int:
    """Subsampling step ``k`` that brings a grid of step ``timestep_s`` to ``display_rate_hz``.

    ``k = max(1, round(1 / (timestep_s * display_rate_hz)))``; ``None`` gives 1 (no decimation).

    Raises:
        ValueError: a non-positive or non-finite rate or timestep.
    """
    check_number("timestep_s", timestep_s, "s", 0.0, math.inf, lo_open=True)
    if display_rate_hz is None:
        return 1
    check_number("display_rate_hz", display_rate_hz, "Hz", 0.0, math.inf, lo_open=True)
    return max(1, int(round(1.0 / (timestep_s * display_rate_hz))))


def mass_colors(masses_kg: ArrayLike, mass_range_kg: tuple[float, float] | None = None,
                cmap: str = "viridis") -> NDArray[np.uint8]:
    """RGB colours of masses on one matplotlib colour scale.

    Args:
        masses_kg: ``(n,)`` masses, kg.
        mass_range_kg: (low, high) ends of the scale, kg (default: min and max of the masses;
            a single mass maps to the middle of the scale).
        cmap: a matplotlib colormap name.

    Returns:
        ``(n, 3)`` uint8 colours.
    """
    from matplotlib import colormaps

    m = np.atleast_1d(np.asarray(masses_kg, float))
    lo, hi = (float(m.min()), float(m.max())) if mass_range_kg is None else map(float,
                                                                             mass_range_kg)
    if not (math.isfinite(lo) and math.isfinite(hi) and hi >= lo):
        raise ValueError(f"mass_range_kg=({lo!r}, {hi!r}) kg must be finite with high >= low")
    u = np.full(m.shape, 0.5) if hi == lo else np.clip((m - lo) / (hi - lo), 0.0, 1.0)
    rgba = colormaps[cmap](u)
    return np.round(np.asarray(rgba)[:, :3] * 255).astype(np.uint8)


def _ns(t_s: NDArray[np.float64]) -> NDArray[np.timedelta64]:
    """Seconds -> exact integer nanoseconds (no truncation of 0.29 s to 289999999 ns)."""
    return np.round(np.asarray(t_s, float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def time_columns(t_s: NDArray[np.float64]) -> list[rr.TimeColumn]:
    """The :data:`TIMELINE` index of ``send_columns`` at the times ``t_s`` (s)."""
    return [rr.TimeColumn(TIMELINE, duration=_ns(t_s))]


def _body_rotation(roll: NDArray, pitch: NDArray) -> tuple[NDArray, NDArray]:
    """Quaternions (xyzw) and matrices of R = R_x(roll) R_-y(pitch), the MJCF joint chain.

    Returns:
        ``(T, 4)`` quaternions and ``(T, 3, 3)`` rotation matrices.
    """
    a, c1 = np.sin(roll / 2), np.cos(roll / 2)
    b, c2 = np.sin(pitch / 2), np.cos(pitch / 2)
    quat = np.stack([a * c2, -c1 * b, -a * b, c1 * c2], axis=-1)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    z, o = np.zeros_like(roll), np.ones_like(roll)
    rx = np.stack([np.stack([o, z, z], -1), np.stack([z, cr, -sr], -1),
                   np.stack([z, sr, cr], -1)], -2)
    ry = np.stack([np.stack([cp, z, -sp], -1), np.stack([z, o, z], -1),
                   np.stack([sp, z, cp], -1)], -2)
    return quat, rx @ ry


@dataclass(frozen=True)
class _Geometry:
    """Drawing geometry of the bus (from :class:`BusParams`), m."""

    xs: NDArray[np.float64]
    ys: NDArray[np.float64]
    wheel_radius_m: NDArray[np.float64]
    cg_height_m: float
    body_half_m: NDArray[np.float64]
    body_center_m: NDArray[np.float64]
    wheelbase_m: float

    @classmethod
    def of(cls, params: BusParams) -> _Geometry:
        xs, ys = corner_geometry(params)
        r = np.array([params.front.tyre.rolling_radius_m] * 2
                     + [params.rear.tyre.rolling_radius_m] * 2)
        b = params.body
        return cls(xs=xs, ys=ys, wheel_radius_m=r, cg_height_m=b.cg_height_m,
                   body_half_m=np.array([b.length_m, b.width_m, b.height_m]) / 2,
                   body_center_m=np.array([0.0, 0.0, b.height_m / 2 - 0.4]),
                   wheelbase_m=params.wheelbase_m)

    @property
    def mounts_body(self) -> NDArray[np.float64]:
        """(4, 3) suspension mounts in the body frame (origin at the CG)."""
        z = self.wheel_radius_m + _MOUNT_ABOVE_HUB_M - self.cg_height_m
        return np.stack([self.xs, self.ys, z], axis=1)


def _strips_array(points: NDArray) -> pa.Array:
    """``(S, P, 3)`` points -> the arrow array of S line strips of P points (no Python loop)."""
    s, p = points.shape[:2]
    flat = pa.array(np.ascontiguousarray(points, np.float32).reshape(-1))
    dtype = LineStrip3DBatch._ARROW_DATATYPE
    inner = pa.FixedSizeListArray.from_arrays(flat, type=dtype.value_type)
    offsets = pa.array(np.arange(0, (s + 1) * p, p, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, inner, type=dtype)


def _coils(bottom: NDArray, top: NDArray) -> NDArray[np.float64]:
    """Zig-zag spring strips from ``bottom`` to ``top`` (both ``(..., 3)``): ``(..., P, 3)``."""
    s = np.linspace(0.0, 1.0, _COIL_POINTS)
    pts = bottom[..., None, :] + s[:, None] * (top - bottom)[..., None, :]
    zig = np.zeros(_COIL_POINTS)
    zig[1:-1] = np.where(np.arange(1, _COIL_POINTS - 1) % 2 == 1, 1.0, -1.0)
    pts[..., 0] += _COIL_HALF_WIDTH_M * zig
    return pts


def _road_speed(road_desc: dict[str, Any] | None, wheelbase_m: float,
                speed_mps: float | None) -> float:
    """Speed that lays a road out in space: explicit, the road's own, wheelbase / delay, or
    :data:`DEFAULT_SPEED_MPS`."""
    if speed_mps is not None:
        return check_number("speed_mps", speed_mps, "m/s", 0.0, math.inf, lo_open=True)
    d = road_desc or {}
    if isinstance(d.get("speed_mps"), (int, float)) and d["speed_mps"] > 0:
        return float(d["speed_mps"])
    tau = d.get("rear_delay_s")
    if isinstance(tau, (int, float)) and tau > 0:
        return wheelbase_m / float(tau)
    return DEFAULT_SPEED_MPS


# --------------------------------------------------------------------------- bus logging
_WHEEL_AXIS = rr.RotationAxisAngle(axis=[1.0, 0.0, 0.0], angle=rr.Angle(rad=math.pi / 2))
_ROAD_COLOR = np.array([120, 120, 120], np.uint8)
_WHEEL_COLOR = np.array([40, 40, 40], np.uint8)


def _log_bus_static(rec: rr.RecordingStream, root: str, geo: _Geometry, color: NDArray,
                    label: str, lane_offset_m: float, values: dict[str, Any]) -> None:
    """Static part of one bus: lane offset and run values, body box, styles, wheels."""
    rec.log(root, rr.Transform3D(translation=[0.0, lane_offset_m, 0.0]), rr.AnyValues(**values),
            static=True)
    rec.log(f"{root}/bus/body",
            rr.Boxes3D(half_sizes=[geo.body_half_m], centers=[geo.body_center_m],
                       colors=[[*color, 150]], labels=[label],
                       fill_mode="TransparentFillMajorWireframe"),
            static=True)
    rec.log(f"{root}/bus/springs", rr.LineStrips3D.from_fields(colors=[color], radii=[0.02]),
            static=True)
    rec.log(f"{root}/bus/wheels",
            rr.Cylinders3D.from_fields(lengths=[_WHEEL_WIDTH_M] * 4, radii=geo.wheel_radius_m,
                                       rotation_axis_angles=[_WHEEL_AXIS] * 4,
                                       colors=[_WHEEL_COLOR] * 4),
            static=True)


def _spring_ends(geo: _Geometry, heave: NDArray, roll: NDArray, pitch: NDArray,
                 wheel_z: NDArray, motion_scale: float = 1.0
                 ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Displayed CG position, body quaternion, hubs and mounts.

    Args:
        heave, roll, pitch: ``(T,)`` body coordinates (m, rad).
        wheel_z: ``(T, 4)`` wheel heights, m.

    Returns:
        ``cg (T, 3)``, ``quat (T, 4)`` (xyzw), ``hubs (T, 4, 3)``, ``mounts (T, 4, 3)`` in the
        run's frame, m.
    """
    s = motion_scale
    quat, rot = _body_rotation(s * np.asarray(roll), s * np.asarray(pitch))
    cg = np.zeros((heave.shape[0], 3))
    cg[:, 2] = geo.cg_height_m + s * heave
    hubs = np.empty((heave.shape[0], 4, 3))
    hubs[..., 0], hubs[..., 1] = geo.xs, geo.ys
    hubs[..., 2] = geo.wheel_radius_m + s * wheel_z
    mounts = np.einsum("tij,kj->tki", rot, geo.mounts_body) + cg[:, None, :]
    return cg, quat, hubs, mounts


def _send_bus_motion(rec: rr.RecordingStream, root: str, geo: _Geometry,
                     times: list[rr.TimeColumn], t_s: NDArray, heave: NDArray, roll: NDArray,
                     pitch: NDArray, wheel_z: NDArray, road: NDArray, speed_mps: float,
                     motion_scale: float, travel_m: NDArray | None = None) -> None:
    """Send the moving 3D bus of one run: ``(T,)`` body coordinates, ``(T, 4)`` wheels/road.

    The road is laid out by the bus's travel ``travel_m`` ``(T,)`` (m since the start: a
    route's speed changes), else by ``speed_mps`` times the time."""
    n = t_s.size
    cg, quat, hubs, mounts = _spring_ends(geo, heave, roll, pitch, wheel_z, motion_scale)
    four = np.full(n, 4)
    rec.send_columns(f"{root}/bus/body", indexes=times,
                     columns=rr.Transform3D.columns(translation=cg, quaternion=quat))
    rec.send_columns(f"{root}/bus/wheels", indexes=times,
                     columns=rr.Cylinders3D.columns(centers=hubs.reshape(-1, 3)).partition(four))
    strips = _coils(hubs, mounts).reshape(n * 4, _COIL_POINTS, 3)
    rec.send_columns(f"{root}/bus/springs", indexes=times,
                     columns=rr.LineStrips3D.columns(strips=_strips_array(strips))
                     .partition(four))
    # the road: one static strip per wheel, x = x_i + v t' (what lies ahead arrives later),
    # moved by -v t over time (the bus drives towards +x), so the point under wheel i at
    # time t is its height q_i(t); the rear strip then lies on the front one in space
    travel = speed_mps * t_s if travel_m is None else np.asarray(travel_m, float)
    shift = np.zeros((n, 3))
    shift[:, 0] = -travel
    pts = np.empty((4, n, 3))
    pts[..., 0] = geo.xs[:, None] + travel
    pts[..., 1] = geo.ys[:, None]
    pts[..., 2] = motion_scale * road.T
    rec.log(f"{root}/road", rr.LineStrips3D(_strips_array(pts), colors=[_ROAD_COLOR],
                                            radii=[0.015]), static=True)
    rec.send_columns(f"{root}/road", indexes=times,
                     columns=rr.Transform3D.columns(translation=shift))


def send_series(rec: rr.RecordingStream, path: str, times: list[rr.TimeColumn],
                 values: NDArray, colors: Sequence[Any], names: Sequence[str]) -> None:
    """Send ``(T,)`` or ``(T, m)`` values as ``m`` scalar series of one entity."""
    v = np.asarray(values, float)
    width = 1 if v.ndim == 1 else v.shape[1]
    rec.log(path, rr.SeriesLines(colors=list(colors), names=list(names),
                                 widths=[1.0] * width), static=True)
    col = rr.Scalars.columns(scalars=np.ascontiguousarray(v).reshape(-1))
    if width > 1:
        col = col.partition(np.full(v.shape[0], width))
    rec.send_columns(path, indexes=times, columns=col)


def _send_run_series(rec: rr.RecordingStream, root: str, times: list[rr.TimeColumn],
                     ch: dict[str, NDArray], color: NDArray, label: str) -> None:
    for name in SERIES_QUANTITIES:
        v = ch[name]
        if v.ndim == 1:
            send_series(rec, f"{root}/series/{name}", times, v, [color], [label])
        else:
            send_series(rec, f"{root}/series/{name}", times, v, [color] * 4,
                         [f"{label} {c.upper()}" for c in N.CORNERS])


# --------------------------------------------------------------------------- batch runs
@dataclass(frozen=True)
class RunsLayout:
    """What :func:`log_runs` wrote (entity paths, rates, colour scale)."""

    entities: tuple[str, ...]
    """run root entity paths, in run order."""
    decimation_step: int
    """k: every k-th physics sample was recorded."""
    display_rate_hz: float
    """1 / (k dt), Hz."""
    timestep_s: float
    """physics step dt, s."""
    n_samples: int
    """recorded rows per series and per run."""
    mass_range_kg: tuple[float, float]
    """ends of the colour scale, kg."""
    speed_mps: float
    """speed the road is laid out with in 3D, m/s."""


def log_runs(rec: rr.RecordingStream, result: Any, *, params: BusParams | None = None,
             display_rate_hz: float | None = DEFAULT_DISPLAY_RATE_HZ,
             prefix: str = RUN_PREFIX, mass_range_kg: tuple[float, float] | None = None,
             cmap: str = "viridis", lane_spacing_m: float = 3.5,
             speed_mps: float | None = None, motion_scale: float = 1.0,
             first_index: int = 0, first_lane: int = 0) -> RunsLayout:
    """Log a batch :class:`~busuq.envs.simulate.SimResult` into ``rec``, one subtree per run.

    Args:
        rec: the recording stream to log into (its sink is the caller's business).
        result: the batch result; needs the channels of :data:`SERIES_QUANTITIES` and
            ``heave_m, roll_rad, pitch_rad, wheel_z_m, road_m`` (``simulate``'s default).
        params: bus parameters for the drawing (default: Table 1).
        display_rate_hz: recorded rate, Hz (default 100); ``None`` records every sample.
        prefix: first entity path segment (default ``"runs"``).
        mass_range_kg: ends of the colour scale, kg (default: the masses' min and max).
        cmap: matplotlib colormap of the mass scale.
        lane_spacing_m: lateral distance between the runs' buses in 3D, m (0 overlays them).
        speed_mps: speed laying the road out in space, m/s (default: the road's own speed,
            else wheelbase / rear delay, else :data:`DEFAULT_SPEED_MPS`).
        motion_scale: factor on every displayed displacement (1 = true scale); the series
            are never scaled.
        first_index: index of the first run in the entity names.
        first_lane: lane of the first run in 3D (to put several sets side by side).

    Returns:
        :class:`RunsLayout`.

    Raises:
        ValueError: missing channels, bad rate, scale or spacing.
    """
    missing = [c for c in _REQUIRED if c not in result.channels]
    if missing:
        raise ValueError(f"result lacks channel(s) {missing} needed for a recording")
    check_number("lane_spacing_m", lane_spacing_m, "m", 0.0, math.inf, hi_open=True)
    check_number("motion_scale", motion_scale, "", 0.0, math.inf, hi_open=True)
    params = params or BusParams()
    geo = _Geometry.of(params)
    dt = result.dt_s
    k = decimation_step(dt, display_rate_hz)
    idx = slice(0, None, k)  # a view: every k-th physics sample
    t = result.time_s[idx]
    masses = np.asarray(result.mass_kg, float)
    scale = (float(masses.min()), float(masses.max())) if mass_range_kg is None else (
        float(mass_range_kg[0]), float(mass_range_kg[1]))
    colors = mass_colors(masses, scale, cmap)
    road_desc = result.meta.get("road") if isinstance(result.meta, dict) else None
    v = _road_speed(road_desc, geo.wheelbase_m, speed_mps)
    ch = result.channels
    times = time_columns(t)
    rec.log("/", rr.ViewCoordinates.FLU, static=True)  # x forward, y left, z up
    roots = []
    for i, m in enumerate(masses):
        root = run_entity(first_index + i, m, prefix)
        roots.append(root)
        label = f"{first_index + i:04d} {m:.0f} kg"
        values = {
            "mass_kg": float(m), "run_index": first_index + i,
            "peak_abs_cg_accel_mps2": float(np.max(np.abs(ch["cg_accel_mps2"][i]))),
            "peak_abs_deflection_m": float(np.max(np.abs(ch["deflection_m"][i]))),
            "peak_abs_wheel_load_n": float(np.max(np.abs(ch["wheel_load_n"][i]))),
            "min_spring_height_m": float(np.min(ch["spring_height_m"][i])),
            "max_spring_pressure_pa": float(np.max(ch["spring_pressure_pa"][i])),
        }
        _log_bus_static(rec, root, geo, colors[i], label, lane_spacing_m * (first_lane + i),
                        values)
        _send_bus_motion(rec, root, geo, times, t, ch["heave_m"][i, idx],
                         ch["roll_rad"][i, idx], ch["pitch_rad"][i, idx],
                         ch["wheel_z_m"][i, idx], ch["road_m"][i, idx], v, motion_scale)
        _send_run_series(rec, root, times, {q: ch[q][i, idx] for q in SERIES_QUANTITIES},
                         colors[i], label)
    layout = RunsLayout(entities=tuple(roots), decimation_step=k, display_rate_hz=1.0 / (k * dt),
                        timestep_s=dt, n_samples=int(t.size), mass_range_kg=scale,
                        speed_mps=v)
    rec.send_property(prefix, rr.AnyValues(
        n_runs=int(masses.size), timestep_s=dt, decimation_step=k,
        display_rate_hz=layout.display_rate_hz, n_samples=layout.n_samples,
        duration_s=float(result.time_s[-1]), colormap=cmap, mass_scale_low_kg=scale[0],
        mass_scale_high_kg=scale[1], road_speed_mps=v, motion_scale=float(motion_scale),
        lane_spacing_m=float(lane_spacing_m),
        road=json.dumps(road_desc, default=str, sort_keys=True)))
    return layout


def runs_blueprint(entities: Sequence[str], *, quantities: Sequence[str] | None = None,
                   extra: Sequence[str] = (), name: str = "busuq runs") -> rrb.Blueprint:
    """The default layout: the 3D view beside time-series panels grouped by quantity.

    Each quantity gets one panel showing all runs overlaid in their mass colours (for the
    per-corner quantities the four corners of a run share its colour and are told apart by
    their names, e.g. ``0003 15234 kg FL``). The CG acceleration is on top; the per-corner
    quantities are tabs below it.

    Args:
        entities: the runs' (or episodes') root entity paths.
        quantities: keys of :data:`SERIES_QUANTITIES` (default: all).
        extra: further series (sub-paths below each root, e.g. ``"obs"``, ``"reward/**"``)
            that get one tab each.
        name: title of the 3D view.
    """
    qs = list(SERIES_QUANTITIES) if quantities is None else list(quantities)
    for q in qs:
        if q not in SERIES_QUANTITIES:
            raise ValueError(f"quantity {q!r} is unknown; known: {', '.join(SERIES_QUANTITIES)}")
    roots = ["/" + e.strip("/") for e in entities]

    def view(title: str, suffix: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=title, origin="/",
                                  contents=[f"+ {r}/{suffix}" for r in roots])

    top, tabs = [], []
    for q in qs:
        title, unit, per_corner = SERIES_QUANTITIES[q]
        (tabs if per_corner else top).append(view(f"{title} ({unit})", f"series/{q}"))
    tabs += [view(x.rstrip("/*"), x) for x in extra]
    right: list[Any] = [*top]
    if tabs:
        right.append(rrb.Tabs(*tabs, name="quantities"))
    spatial = rrb.Spatial3DView(
        name=name, origin="/",
        contents=[*(f"+ {r}/**" for r in roots),
                  *(f"- {r}/{x}" for r in roots for x in ("series/**", "obs", "action",
                                                          "reward/**"))])
    shares = [1.0] * len(top) + ([2.0] if tabs else [])
    return rrb.Blueprint(
        rrb.Horizontal(spatial, rrb.Vertical(*right, row_shares=shares), column_shares=[1, 1]),
        collapse_panels=False)


# --------------------------------------------------------------------------- files
def _pending(path: Path) -> PendingFile:
    """A :class:`~busuq.utils.atomic.PendingFile` next to ``path``; ValueError if ``path`` is a
    folder or its folder is missing (errors about the folder name ``path``)."""
    if path.is_dir():
        raise ValueError(f"path {str(path)!r} is a directory, expected an .rrd file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"path {str(path)!r}: folder {str(parent)!r} does not exist")
    return PendingFile(path, suffix=".tmp")


def open_file_stream(path: str | os.PathLike, blueprint: rrb.Blueprint | None = None,
                     *, recording_name: str | None = None
                     ) -> tuple[rr.RecordingStream, PendingFile]:
    """A new :class:`rerun.RecordingStream` saving to a temporary file next to ``path``.

    Log into the stream, then call :func:`close_file_stream` (or use :func:`record_runs` /
    :class:`RecordEpisodes`, which do) to close it and rename the file into place.

    Returns:
        ``(stream, pending file)`` (:class:`busuq.utils.atomic.PendingFile`; ``.tmp`` is where
        the stream writes).

    Raises:
        ValueError: ``path`` is a directory or its folder is missing.
        OSError: the folder is not writable (names ``path``).
    """
    pending = _pending(Path(path))
    try:
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        rec.save(pending.tmp, default_blueprint=blueprint)
        if recording_name:
            rec.send_recording_name(recording_name)
    except BaseException:
        pending.discard()
        raise
    return rec, pending


def close_file_stream(rec: rr.RecordingStream, pending: PendingFile, ok: bool) -> None:
    """Flush and close the file sink; rename the file into place if ``ok``, else delete it.

    Args:
        rec, pending: what :func:`open_file_stream` returned.
        ok: True to keep the recording, False to discard it (after an error).
    """
    try:
        rec.flush()
        rr.disconnect(recording=rec)
        if ok:
            if pending.tmp.stat().st_size == 0:
                raise ValueError(f"rerun wrote nothing to {str(pending.path)!r}")
            pending.commit()
    finally:
        pending.discard()


def record_runs(result: Any, path: str | os.PathLike, *, blueprint: bool = True,
                recording_name: str | None = None, **log_kwargs: Any) -> Path:
    """Write a batch result as one ``.rrd`` recording (atomically) and return its path.

    This is the function other commands call (``busuq evaluate --rrd``, ``busuq uq run
    --rrd``). The file is written to a temporary file in the same folder and renamed; on any
    error nothing is left behind (an existing file at ``path`` is left untouched).

    Args:
        result: a :class:`~busuq.envs.simulate.SimResult` (see :func:`log_runs`).
        path: target ``.rrd`` file; its folder must exist and be writable.
        blueprint: store the default layout of :func:`runs_blueprint` in the file.
        recording_name: name shown by the viewer (default: the file name).
        **log_kwargs: passed to :func:`log_runs` (``params``, ``display_rate_hz``, ...).

    Raises:
        ValueError: unwritable path, missing channels, bad options.
    """
    prefix = log_kwargs.pop("prefix", RUN_PREFIX)
    return record_sets({prefix: result}, path, blueprint=blueprint,
                       recording_name=recording_name, **log_kwargs)


def record_sets(results: Mapping[str, Any], path: str | os.PathLike, *,
                blueprint: bool = True, recording_name: str | None = None,
                **log_kwargs: Any) -> Path:
    """Write several batch results side by side in one ``.rrd`` (atomically).

    Each set gets its own prefix (the mapping's key, e.g. ``"passive"``, ``"skyhook"`` or
    ``"mc"``, ``"pce"``), the lanes continue from one set to the next, and all sets share
    one mass colour scale (the min..max over all sets unless ``mass_range_kg`` is given), so
    the panels overlay comparable curves.

    Args:
        results: prefix -> :class:`~busuq.envs.simulate.SimResult`.
        path, blueprint, recording_name: as in :func:`record_runs`.
        **log_kwargs: passed to :func:`log_runs` (not ``prefix`` nor ``first_lane``).

    Raises:
        ValueError: no results, a bad prefix, unwritable path, missing channels.
    """
    path = Path(path)
    if not results:
        raise ValueError("results is empty: nothing to record")
    for key in ("prefix", "first_lane"):
        if key in log_kwargs:
            raise ValueError(f"{key} is set per set by record_sets")
    # validate what can be validated before any file exists
    entities: list[str] = []
    for prefix, result in results.items():
        if not prefix or "/" in prefix.strip("/") or prefix != prefix.strip():
            raise ValueError(f"prefix {prefix!r} must be one non-empty entity path segment")
        missing = [c for c in _REQUIRED if c not in result.channels]
        if missing:
            raise ValueError(f"result {prefix!r} lacks channel(s) {missing} needed for a "
                             "recording")
        first = int(log_kwargs.get("first_index", 0))
        entities += [run_entity(first + i, m, prefix) for i, m in enumerate(result.mass_kg)]
    if log_kwargs.get("mass_range_kg") is None:
        allm = np.concatenate([np.asarray(r.mass_kg, float) for r in results.values()])
        log_kwargs["mass_range_kg"] = (float(allm.min()), float(allm.max()))
    bp = runs_blueprint(entities) if blueprint else None
    rec, pending = open_file_stream(path, bp, recording_name=recording_name or path.name)
    ok = False
    try:
        lane = 0
        for prefix, result in results.items():
            log_runs(rec, result, prefix=prefix, first_lane=lane, **log_kwargs)
            lane += result.n
        ok = True
    finally:
        close_file_stream(rec, pending, ok)
    return path


# --------------------------------------------------------------------------- gymnasium
class RecordEpisodes(gym.Wrapper):
    """Record episodes of a bus environment (e.g. ``BusAirSuspension-v0``) to rerun.

    Per step it records the observation vector, the action vector, every ``info["reward_*"]``
    term and the reward, and the 3D bus state read from ``env.unwrapped.bus`` (a
    :class:`~busuq.envs.model.BusModel`) and ``env.unwrapped.data`` (its ``MjData``):
    heave, roll, pitch, wheel heights and road heights, plus the spring deflection, wheel load
    and spring height / pressure of :data:`SERIES_QUANTITIES`. Each episode is one subtree
    ``episodes/<NNNN>_m<mass>kg`` (the mass is ``info["mass_kg"]`` of ``reset``, else
    ``bus.mass_kg``) with the same 3D layout as :func:`log_runs`, plus ``obs``, ``action``,
    ``reward/total`` and ``reward/<term>`` series. The road is laid out in 3D with
    ``speed_mps``, else by the bus's travel where the env reports ``info["position_m"]`` (a
    route, whose speed changes), else with the episode's ``info["speed_mps"]``, else
    :data:`DEFAULT_SPEED_MPS`.
    The timeline is ``data.time`` in simulated seconds (one row per env step; not
    decimated). Data is buffered during an episode and sent with ``send_columns`` when the
    episode ends (terminated or truncated), at the next ``reset`` or at :meth:`close`.

    Args:
        env: the environment.
        path_or_stream: an ``.rrd`` path (written atomically at :meth:`close`) or a
            :class:`rerun.RecordingStream` owned by the caller.
        prefix: entity prefix (default ``"episodes"``); use distinct prefixes to put
            several policies into one stream side by side.
        label: text added to the episode labels (e.g. the policy name).
        mass_range_kg: ends of the colour scale, kg (default: the allowed range
            5,000-40,000 kg, so that every episode has a colour at once).
        cmap: matplotlib colormap of the mass scale.
        lane_spacing_m, speed_mps, motion_scale: as in :func:`log_runs`.
        max_episodes: stop recording after this many episodes (None: all).
        blueprint: store a default layout in the file (path mode only).

    Raises:
        ValueError: the env exposes no ``bus``/``data``, or the path is not writable.
    """

    def __init__(self, env: gym.Env, path_or_stream: str | os.PathLike | rr.RecordingStream,
                 *, prefix: str = EPISODE_PREFIX, label: str = "",
                 mass_range_kg: tuple[float, float] | None = None, cmap: str = "viridis",
                 lane_spacing_m: float = 3.5, speed_mps: float | None = None,
                 motion_scale: float = 1.0, max_episodes: int | None = None,
                 blueprint: bool = True) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not (hasattr(base, "bus") and hasattr(base, "data")):
            raise ValueError(f"env {type(base).__name__} exposes no .bus/.data (BusModel, "
                             "MjData) to record")
        if max_episodes is not None:
            check_count("max_episodes", max_episodes)
        from busuq.envs.params import MASS_RANGE_KG

        self._prefix, self._label, self._cmap = prefix, label, cmap
        self._mass_range = tuple(mass_range_kg or MASS_RANGE_KG)
        self._lane, self._speed, self._scale = lane_spacing_m, speed_mps, motion_scale
        self._max = max_episodes
        self._bp = blueprint
        self._geo = _Geometry.of(base.bus.params)
        self._path: Path | None = None
        self._pending: PendingFile | None = None
        if isinstance(path_or_stream, rr.RecordingStream):
            self._rec = path_or_stream
        else:
            self._path = Path(path_or_stream)
            # the blueprint lists entities, which are not known yet: a generic one, sent at
            # close, covers every recorded episode
            self._rec, self._pending = open_file_stream(self._path,
                                                        recording_name=self._path.name)
        self.episode_count = 0
        """episodes recorded so far (finished and sent)."""
        self.entities: list[str] = []
        """root entity paths of the recorded episodes."""
        self._buf: dict[str, list] | None = None
        self._closed = False

    # ---------------------------------------------------------------- buffering
    def _snapshot(self) -> dict[str, Any]:
        from busuq.envs.simulate import channel_values

        base = self.env.unwrapped
        bus, d = base.bus, base.data
        qpos, qvel, qacc, act = (np.array(d.qpos), np.array(d.qvel), np.array(d.qacc),
                                 np.array(d.act))
        st = bus.static_state()
        snap = {"time_s": float(d.time)}
        for name in (*_MOTION_CHANNELS, *SERIES_QUANTITIES):
            snap[name] = np.asarray(channel_values(bus, name, qpos, qvel, qacc, act, st))
        return snap

    def _start(self, obs: Any, info: dict[str, Any]) -> None:
        self._flush_episode()
        if self._max is not None and self.episode_count >= self._max:
            self._buf = None
            return
        base = self.env.unwrapped
        mass = float(info.get("mass_kg", base.bus.mass_kg))
        speed = self._speed if self._speed is not None else info.get("speed_mps")
        self._buf = {"mass_kg": mass, "speed_mps": speed, "rows": [self._snapshot()],
                     "obs": [np.asarray(obs, float).ravel()], "action": [], "reward": [],
                     "terms": [], "position_m": [info.get("position_m")]}

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._start(obs, info)
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._buf is not None:
            b = self._buf
            b["rows"].append(self._snapshot())
            b["obs"].append(np.asarray(obs, float).ravel())
            b["action"].append(np.asarray(action, float).ravel())
            b["reward"].append(float(reward))
            b["terms"].append({k[len("reward_"):]: float(v) for k, v in info.items()
                               if k.startswith("reward_")})
            b["position_m"].append(info.get("position_m"))
            if terminated or truncated:
                self._flush_episode()
        return obs, reward, terminated, truncated, info

    # ---------------------------------------------------------------- sending
    def _flush_episode(self) -> None:
        b, self._buf = self._buf, None
        if b is None or not b["action"]:
            return
        rec, geo = self._rec, self._geo
        i = self.episode_count
        root = run_entity(i, b["mass_kg"], self._prefix)
        label = f"{i:04d} {b['mass_kg']:.0f} kg" + (f" {self._label}" if self._label else "")
        color = mass_colors([b["mass_kg"]], self._mass_range, self._cmap)[0]
        rows = b["rows"]
        t = np.array([r["time_s"] for r in rows])
        if i == 0:
            rec.log("/", rr.ViewCoordinates.FLU, static=True)
        ch = {name: np.stack([r[name] for r in rows]) for name in rows[0] if name != "time_s"}
        values = {"mass_kg": b["mass_kg"], "episode_index": i,
                  "episode_return": float(np.sum(b["reward"])),
                  "episode_steps": len(b["action"]), "label": self._label}
        _log_bus_static(rec, root, geo, color, label, self._lane * i, values)
        v = _road_speed(None, geo.wheelbase_m, b["speed_mps"])
        pos = b["position_m"]  # on a route: the road laid out by the bus's travel
        travel = (None if self._speed is not None or any(x is None for x in pos)
                  else np.asarray(pos, float) - float(pos[0]))
        times, times_steps = time_columns(t), time_columns(t[1:])
        _send_bus_motion(rec, root, geo, times, t, ch["heave_m"], ch["roll_rad"],
                         ch["pitch_rad"], ch["wheel_z_m"], ch["road_m"], v, self._scale,
                         travel)
        _send_run_series(rec, root, times, ch, color, label)
        # observations (at reset and after every step), actions and rewards (after each step)
        obs = np.stack(b["obs"])
        send_series(rec, f"{root}/obs", times, obs, [color] * obs.shape[1],
                     [f"{label} obs[{j}]" for j in range(obs.shape[1])])
        act = np.stack(b["action"])
        send_series(rec, f"{root}/action", times_steps, act, [color] * act.shape[1],
                     [f"{label} action[{j}]" for j in range(act.shape[1])])
        send_series(rec, f"{root}/reward/total", times_steps, np.asarray(b["reward"]),
                     [color], [f"{label} reward"])
        terms = sorted({k for row in b["terms"] for k in row})
        for term in terms:
            vals = np.array([row.get(term, np.nan) for row in b["terms"]])
            send_series(rec, f"{root}/reward/{term}", times_steps, vals, [color],
                         [f"{label} reward_{term}"])
        self.entities.append(root)
        self.episode_count += 1

    def discard(self) -> None:
        """Abandon the recording (after an error): path mode deletes the temporary file and
        leaves any existing file at the path untouched; then the env is closed."""
        if not self._closed:
            self._closed = True
            if self._pending is not None:
                close_file_stream(self._rec, self._pending, ok=False)
        super().close()

    def close(self) -> None:
        """Send the current episode, close the file (path mode: renamed into place; on an
        error the temporary file is deleted) and the env."""
        if not self._closed:
            self._closed = True
            ok = False
            try:
                self._flush_episode()
                if self._path is not None and self._bp and self.entities:
                    self._rec.send_blueprint(runs_blueprint(
                        self.entities, extra=("obs", "action", "reward/**"),
                        name="busuq episodes"))
                ok = True
            finally:
                if self._pending is not None:
                    close_file_stream(self._rec, self._pending, ok=ok)
        super().close()
