"""City-bus routes: one road driven many times, a speed profile per run, the bus's own position.

A city fleet drives the same few routes dozens of times a day. A :class:`Route` is one such
road, fixed once generated:

- **the road surface**: its four wheel tracks' profiles over its length (the left and right
  front tracks, and the rear tracks ``rear_track_offset_m`` inboard, correlated with them as
  in :class:`busuq.envs.roads.Iso8608Road`), built from ISO 8608 segments of different
  classes: one random-phase profile of class A over the whole route, scaled by
  ``2^(class index)`` (each class has four times the PSD of the one before) with
  raised-cosine transitions of ``transition_m`` between segments;
- **discrete features** on top (:class:`RouteFeature`): sunken manhole covers and raised or
  sunken patches on one side, potholes on one side, speed bumps across both;
- **bus stops** (the runs' speed profiles stop there).

Seeded: the same parameters and seed give the same route bit for bit. A route is stored as
a small JSON file (``"kind": "busuq.route"``, its parameters and its features; the profile
is regenerated on load, exactly), so a depot server holds routes as specifications.
:meth:`Route.with_features` gives the same road with features added or removed (a new
pothole, a repaired patch): the road changes there and nowhere else.

A :class:`RouteRun` is one traversal of a route (its own seed): the speed profile from stop
to stop (accelerating at ``accel_mps2`` to the leg's cruise speed, drawn per run from
``cruise_speed_range_mps`` (6-15 m/s by default, a city bus), braking at ``brake_mps2``
into the next stop, to ``bump_speed_mps`` over a speed bump and to ``rough_speed_mps`` on
a class D or worse segment; the dwell is skipped and the bus rolls through a stop at
``creep_speed_mps``), its true position ``x(t)``, and the position its own localisation
reports, ``x(t) + g(t) + o(t)``: a GNSS-like error ``g`` (a first-order Gauss-Markov
process, ``gnss_std_m`` about 1-3 m, correlated over ``gnss_time_constant_s``) plus the
odometry's drift ``o`` (a scale error ``odometry_scale_std`` times the distance since the
last stop, where the bus knows where it is).

Pure numpy; from busuq only the roads, the validators and the text / atomic helpers.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.envs.roads import ISO8608_GD_N0_M3, Iso8608Road
from busuq.utils.atomic import write_text
from busuq.utils.textio import read_json
from busuq.utils.validation import check_choice, check_count, check_number, check_pair

__all__ = ["FEATURE_KINDS", "ROUTE_FORMAT", "Route", "RouteFeature", "RouteRun", "load_route",
           "make_route"]

#: The file format of a route (``"kind"`` and ``"version"`` of its JSON).
ROUTE_FORMAT = {"kind": "busuq.route", "version": 1}
#: Feature kinds: the sides they lie on and their shapes (see :class:`RouteFeature`).
FEATURE_KINDS = ("manhole", "patch", "pothole", "speed_bump")
_SIDES = ("left", "right", "both")
_CLASSES = ("A", "B", "C", "D", "E")


@dataclass(frozen=True)
class RouteFeature:
    """A discrete feature of the road surface.

    Attributes:
        kind: ``"manhole"`` (a flat sunken or raised cover with 5 cm ramps), ``"patch"``
            (a flat raised or sunken area with 0.2 m ramps), ``"pothole"`` (a (1 - cos)
            dip) or ``"speed_bump"`` (a (1 - cos) hump across both sides).
        position_m: where it starts along the route, m.
        length_m: its length along the route, m.
        height_m: its height (negative: sunken), m.
        side: ``"left"``, ``"right"`` or ``"both"``: the wheel tracks it lies under (a
            feature on one side lies under that side's front and rear tracks).
    """

    kind: str
    position_m: float
    length_m: float
    height_m: float
    side: str

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, FEATURE_KINDS)
        check_number("position_m", self.position_m, "m", 0.0, 1e6)
        check_number("length_m", self.length_m, "m", 0.05, 50.0)
        check_number("height_m", self.height_m, "m", -0.2, 0.2)
        check_choice("side", self.side, _SIDES)

    def profile(self, x_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """The feature's height at distances ``x_m`` (0 off it), m."""
        u = (np.asarray(x_m, float) - self.position_m) / self.length_m  # 0..1 on it
        out = np.zeros_like(u)
        on = (u >= 0.0) & (u <= 1.0)
        if self.kind in ("pothole", "speed_bump"):
            out[on] = 0.5 * (1.0 - np.cos(2.0 * np.pi * u[on]))
        else:  # flat with linear ramps
            ramp = (0.05 if self.kind == "manhole" else 0.2) / self.length_m
            ramp = min(ramp, 0.5)
            out[on] = np.minimum(1.0, np.minimum(u[on], 1.0 - u[on]) / ramp)
        return self.height_m * out


@dataclass(frozen=True)
class Route:
    """One bus route: its road surface (four wheel tracks), features and stops.

    Build one with :func:`make_route` (generated from a seed) or :func:`load_route` (a
    file); the attributes are its specification.

    Attributes:
        seed: the seed of the random profile and of the generated layout.
        length_m: the route's length, m.
        segments: ``((start_m, class), ...)``: the ISO 8608 class from each start on.
        features: the discrete features (:class:`RouteFeature`).
        stops_m: the bus stops' positions (the first at 0, the last at ``length_m``).
        wheelbase_m: the bus's wheelbase (the rear tracks lag by it), m.
        rear_track_offset_m: the rear tracks' lateral offset from the front ones, m.
        transition_m: length of the raised-cosine blend between segments' classes, m.
        dx_m: the profile's grid step, m.
        name: a label.
    """

    seed: int
    length_m: float
    segments: tuple[tuple[float, str], ...]
    features: tuple[RouteFeature, ...] = ()
    stops_m: tuple[float, ...] = ()
    wheelbase_m: float = 8.85
    rear_track_offset_m: float = 0.1075
    transition_m: float = 10.0
    dx_m: float = 0.04
    name: str = ""
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_count("seed", self.seed, 0, 2**63 - 1)
        length = check_number("length_m", self.length_m, "m", 100.0, 50_000.0)
        if not self.segments or float(self.segments[0][0]) != 0.0:
            raise ValueError("segments must start at 0 m: ((0, class), (start_m, class), ...)")
        starts = [check_number(f"segments[{i}][0]", s, "m", 0.0, length)
                  for i, (s, _) in enumerate(self.segments)]
        if np.any(np.diff(starts) <= 0):
            raise ValueError(f"segments' starts {starts} must increase")
        for i, (_, c) in enumerate(self.segments):
            check_choice(f"segments[{i}][1]", c, _CLASSES)
        for f in self.features:
            if not isinstance(f, RouteFeature):
                raise ValueError(f"features must be RouteFeature objects, got {f!r}")
            if f.position_m + f.length_m > length:
                raise ValueError(f"feature {f} runs past the route's end {length:g} m")
        stops = [check_number(f"stops_m[{i}]", s, "m", 0.0, length)
                 for i, s in enumerate(self.stops_m)]
        if len(stops) < 2 or stops[0] != 0.0 or stops[-1] != length or np.any(
                np.diff(stops) < 20.0):
            raise ValueError(f"stops_m={stops!r} must start at 0, end at length_m={length:g} "
                             "and lie at least 20 m apart")
        check_number("wheelbase_m", self.wheelbase_m, "m", 0.0, 30.0, lo_open=True)
        check_number("rear_track_offset_m", self.rear_track_offset_m, "m", 0.0, 1.0)
        check_number("transition_m", self.transition_m, "m", 0.0, 100.0)
        check_number("dx_m", self.dx_m, "m", 0.005, 0.044)

    # ------------------------------------------------------------------ the surface
    def _surface(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(x (m,), z (4, m))``: the four tracks (FL, FR, RL, RR lines) on the grid."""
        if "z" in self._cache:
            return self._cache["x"], self._cache["z"]
        margin = 50.0  # the profile is periodic: keep its wrap off the route
        road = Iso8608Road("A", speed_mps=10.0, wheelbase_m=self.wheelbase_m,
                           length_m=max(self.length_m + self.wheelbase_m + margin, 1000.0),
                           dx_m=self.dx_m, rear_track_offset_m=self.rear_track_offset_m,
                           ramp_length_m=20.0, seed=self.seed)
        x = np.arange(0.0, self.length_m + self.dx_m / 2, self.dx_m)
        front = road.profile(x)  # (m, 2)
        # the rear tracks at the same places along the road
        rear = road.rear_profile(x)
        scale = self.class_scale(x)
        z = np.stack([front[:, 0], front[:, 1], rear[:, 0], rear[:, 1]]) * scale
        for f in self.features:
            h = f.profile(x)
            rows = {"left": (0, 2), "right": (1, 3), "both": (0, 1, 2, 3)}[f.side]
            for r in rows:
                z[r] += h
        x.flags.writeable = False
        z.flags.writeable = False
        self._cache.update(x=x, z=z)
        return x, z

    def class_scale(self, x_m: ArrayLike) -> NDArray[np.float64]:
        """The amplitude scale of the class-A profile at ``x_m``: ``2^(class index)`` of each
        segment, blended over ``transition_m`` (raised cosine) at the segments' starts."""
        x = np.asarray(x_m, float)
        starts = np.array([s for s, _ in self.segments], float)
        levels = np.array([math.sqrt(ISO8608_GD_N0_M3[c] / ISO8608_GD_N0_M3["A"])
                           for _, c in self.segments])
        out = np.full(x.shape, levels[0])
        half = self.transition_m / 2.0
        for s, lo, hi in zip(starts[1:], levels[:-1], levels[1:], strict=True):
            if half > 0:
                u = np.clip((x - (s - half)) / self.transition_m, 0.0, 1.0)
                w = 0.5 * (1.0 - np.cos(np.pi * u))
            else:
                w = (x >= s).astype(float)
            out = out + (hi - lo) * w
        return out

    def profile(self, x_m: ArrayLike, tracks: str = "front") -> NDArray[np.float64]:
        """Heights of the ``"front"`` (FL, FR) or ``"rear"`` (RL, RR) tracks at ``x_m``.

        ``x`` along the route (clamped to its ends: the road is flat before its start);
        linear between grid points. Returns ``x_m.shape + (2,)`` (left, right), m.
        """
        check_choice("tracks", tracks, ("front", "rear"))
        x_grid, z = self._surface()
        x = np.clip(np.asarray(x_m, float), 0.0, self.length_m)
        rows = (0, 1) if tracks == "front" else (2, 3)
        flat = x.ravel()
        out = np.stack([np.interp(flat, x_grid, z[r]) for r in rows], axis=-1)
        return out.reshape(x.shape + (2,))

    def wheel_heights(self, x_front_m: ArrayLike) -> NDArray[np.float64]:
        """The road under FL, FR, RL, RR with the front axle at ``x_front_m``, ``(..., 4)``."""
        x = np.asarray(x_front_m, float)
        f = self.profile(x, "front")
        r = self.profile(x - self.wheelbase_m, "rear")
        return np.concatenate([f, r], axis=-1)

    # ------------------------------------------------------------------ changes, files
    def with_features(self, add: Sequence[RouteFeature] = (),
                      remove: Sequence[RouteFeature] = ()) -> Route:
        """The same route with features added and / or removed (the road changed there)."""
        missing = [f for f in remove if f not in self.features]
        if missing:
            raise ValueError(f"remove: {missing} are not features of this route")
        kept = tuple(f for f in self.features if f not in remove)
        return replace(self, features=kept + tuple(add), _cache={})

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if k != "_cache"}
        d["segments"] = [[float(s), c] for s, c in self.segments]
        d["features"] = [asdict(f) for f in self.features]
        d["stops_m"] = [float(s) for s in self.stops_m]
        return {**ROUTE_FORMAT, **d}

    def save(self, path: str | Path) -> Path:
        """Write the route's JSON specification (atomically); returns the path."""
        return write_text(path, json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n")

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "route") -> Route:
        if not isinstance(d, dict) or d.get("kind") != ROUTE_FORMAT["kind"]:
            raise ValueError(f"{source}: not a busuq route (its 'kind' must be "
                             f"{ROUTE_FORMAT['kind']!r})")
        if d.get("version") != ROUTE_FORMAT["version"]:
            raise ValueError(f"{source}: route format version {d.get('version')!r} is not "
                             f"{ROUTE_FORMAT['version']}")
        known = set(cls.__dataclass_fields__) - {"_cache"}
        body = {k: v for k, v in d.items() if k not in ROUTE_FORMAT}
        unknown = set(body) - known
        if unknown:
            raise ValueError(f"{source}: unknown field(s) {sorted(unknown)}; allowed: "
                             f"{sorted(known)}")
        try:
            feats = tuple(RouteFeature(**f) for f in body.get("features", ()))
            return cls(**{**body, "segments": tuple((float(s), c) for s, c in body["segments"]),
                          "features": feats, "stops_m": tuple(body.get("stops_m", ()))})
        except (TypeError, KeyError) as exc:
            raise ValueError(f"{source}: {exc}") from None


def load_route(route: Any) -> Route:
    """A route from a :class:`Route`, a file (its JSON), or a seed (:func:`make_route`)."""
    if isinstance(route, Route):
        return route
    if isinstance(route, bool):
        raise ValueError(f"route={route!r} is neither a route file nor a seed")
    if isinstance(route, (int, np.integer)):
        return make_route(int(route))
    if isinstance(route, (str, Path)):
        path = Path(route)
        if not path.is_file():
            raise FileNotFoundError(f"route={str(route)!r}: no such route file")
        return Route.from_dict(read_json(path), str(path))
    raise ValueError(f"route={route!r} is neither a route file nor a seed")


def make_route(seed: int, *, length_m: float = 5_000.0,
               segment_length_range_m: tuple[float, float] = (150.0, 600.0),
               class_probabilities: dict[str, float] | None = None,
               features_per_km: dict[str, float] | None = None,
               stop_spacing_range_m: tuple[float, float] = (300.0, 600.0),
               wheelbase_m: float = 8.85, rear_track_offset_m: float = 0.1075,
               dx_m: float = 0.04, name: str = "") -> Route:
    """Generate a route from a seed (the layout and the profile both from it).

    Args:
        seed: integer seed (>= 0).
        length_m: the route's length, m.
        segment_length_range_m: segments' lengths, uniform in this range, m.
        class_probabilities: ISO 8608 class -> probability of a segment (default A 0.3,
            B 0.45, C 0.2, D 0.05: city streets).
        features_per_km: kind -> mean count per km (Poisson; default manholes 6, patches
            3, potholes 1, speed bumps 0.8).
        stop_spacing_range_m: distances between stops, uniform in this range, m.
        wheelbase_m, rear_track_offset_m, dx_m, name: see :class:`Route`.

    Example:
        >>> r = make_route(3, length_m=1_000.0)
        >>> r.stops_m[0], r.stops_m[-1], r == make_route(3, length_m=1_000.0)
        (0.0, 1000.0, True)
    """
    s = check_count("seed", seed, 0, 2**63 - 1)
    length = check_number("length_m", length_m, "m", 100.0, 50_000.0)
    lo, hi = check_pair("segment_length_range_m", segment_length_range_m, "m", 20.0, 50_000.0)
    slo, shi = check_pair("stop_spacing_range_m", stop_spacing_range_m, "m", 20.0, 50_000.0)
    probs = class_probabilities or {"A": 0.3, "B": 0.45, "C": 0.2, "D": 0.05}
    for c in probs:
        check_choice("class_probabilities key", c, _CLASSES)
    p = np.array([check_number(f"class_probabilities[{c!r}]", v, "", 0.0, 1.0)
                  for c, v in probs.items()])
    if not p.sum() > 0:
        raise ValueError("class_probabilities must not all be 0")
    rates = features_per_km or {"manhole": 6.0, "patch": 3.0, "pothole": 1.0,
                                "speed_bump": 0.8}
    for k, v in rates.items():
        check_choice("features_per_km key", k, FEATURE_KINDS)
        check_number(f"features_per_km[{k!r}]", v, "1/km", 0.0, 100.0)
    g = np.random.default_rng(np.random.SeedSequence(s, spawn_key=(7,)))  # the layout
    classes = list(probs)
    segments, x = [], 0.0
    while x < length:
        segments.append((round(x, 3), classes[int(g.choice(len(classes), p=p / p.sum()))]))
        x += g.uniform(lo, hi)
    stops, x = [0.0], 0.0
    while True:
        x += g.uniform(slo, shi)
        if x > length - slo / 2:
            break
        stops.append(round(x, 3))
    stops.append(float(length))
    feats = []
    for kind in FEATURE_KINDS:
        count = int(g.poisson(rates.get(kind, 0.0) * length / 1000.0))
        for _ in range(count):
            if kind == "manhole":
                f_len, f_h, side = 0.7, -g.uniform(0.005, 0.02), ("left", "right")[g.integers(2)]
            elif kind == "patch":
                f_len = g.uniform(1.0, 4.0)
                f_h = g.choice([-1.0, 1.0]) * g.uniform(0.003, 0.008)
                side = ("left", "right")[g.integers(2)]
            elif kind == "pothole":
                f_len, f_h, side = g.uniform(0.3, 0.6), -g.uniform(0.02, 0.04), \
                    ("left", "right")[g.integers(2)]
            else:
                f_len, f_h, side = 3.7, g.uniform(0.05, 0.07), "both"
            pos = g.uniform(30.0, length - f_len - 1.0)
            feats.append(RouteFeature(kind, round(pos, 3), round(float(f_len), 3),
                                      round(float(f_h), 4), side))
    feats.sort(key=lambda f: f.position_m)
    return Route(seed=s, length_m=length, segments=tuple(segments), features=tuple(feats),
                 stops_m=tuple(stops), wheelbase_m=wheelbase_m,
                 rear_track_offset_m=rear_track_offset_m, dx_m=dx_m, name=name)


@dataclass(frozen=True)
class RouteRun:
    """One traversal of a route: speed profile, true position, reported position.

    Args:
        route: the route.
        seed: the run's seed (its cruise speeds, its localisation errors).
        dt_s: the time step of the run's tables, s.
        cruise_speed_range_mps: each leg's cruise speed is uniform in this range, m/s.
        accel_mps2, brake_mps2: acceleration and braking, m/s^2.
        creep_speed_mps: the speed the bus rolls through a stop at (no dwell), m/s.
        bump_speed_mps: the speed the bus crosses a speed bump at, m/s (it brakes to it
            before the bump and holds it until the rear axle is over; ``None``: it does not
            slow). Default 4 m/s (about 15 km/h: speed humps are built for 15-30 km/h, a
            bus driver takes them at the lower end; at the 6-15 m/s cruise of a leg the
            66-70 mm humps of a generated route hit the bump stops: route seed 16's runs at
            8.7-9.5 m/s end 12 m past its 67 mm hump).
        rough_speed_mps: the highest speed on a poor road (ISO 8608 class D and worse),
            m/s (braked to before the segment, held until the rear axle is off it;
            ``None``: no limit). Default 7 m/s (25 km/h: a driver slows on a poor road; at
            9 m/s a laden bus (19 t) on route seed 16's class D stretch reaches its bump
            stops).
        gnss_std_m, gnss_time_constant_s: the GNSS-like error's std and correlation time.
        odometry_scale_std: std of the odometry's scale error (a fraction).
        start_m: where along the route the run starts (at a stop before it), m.

    Attributes (tables on the grid ``t_k = k dt``, until the bus reaches the end):
        t_s, x_m (true front-axle position), v_mps, x_reported_m.
    """

    route: Route
    seed: int
    dt_s: float = 0.01
    cruise_speed_range_mps: tuple[float, float] = (6.0, 15.0)
    accel_mps2: float = 1.0
    brake_mps2: float = 1.3
    creep_speed_mps: float = 0.5
    bump_speed_mps: float | None = 4.0
    rough_speed_mps: float | None = 7.0
    gnss_std_m: float = 1.5
    gnss_time_constant_s: float = 30.0
    odometry_scale_std: float = 0.002
    tables: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_count("seed", self.seed, 0, 2**63 - 1)
        check_number("dt_s", self.dt_s, "s", 1e-4, 1.0)
        lo, hi = check_pair("cruise_speed_range_mps", self.cruise_speed_range_mps, "m/s", 1.0,
                            40.0)
        check_number("accel_mps2", self.accel_mps2, "m/s^2", 0.0, 5.0, lo_open=True)
        check_number("brake_mps2", self.brake_mps2, "m/s^2", 0.0, 8.0, lo_open=True)
        check_number("creep_speed_mps", self.creep_speed_mps, "m/s", 0.0, lo, lo_open=True)
        for name in ("bump_speed_mps", "rough_speed_mps"):
            if getattr(self, name) is not None:
                check_number(name, getattr(self, name), "m/s", self.creep_speed_mps, 40.0)
        check_number("gnss_std_m", self.gnss_std_m, "m", 0.0, 50.0)
        check_number("gnss_time_constant_s", self.gnss_time_constant_s, "s", 0.0, 1e4,
                     lo_open=True)
        check_number("odometry_scale_std", self.odometry_scale_std, "", 0.0, 0.1)
        self._build()

    def _build(self) -> None:
        r = self.route
        g = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(11, r.seed)))
        stops = np.array(r.stops_m)
        lo, hi = self.cruise_speed_range_mps
        cruise = g.uniform(lo, hi, stops.size - 1)
        # the speed along the route: v(x) = min(cruise, from the last stop, to the next)
        dx = min(0.05, r.dx_m)
        xs = np.arange(0.0, r.length_m + dx / 2, dx)
        leg = np.clip(np.searchsorted(stops, xs, side="right") - 1, 0, stops.size - 2)
        since = xs - stops[leg]
        until = stops[leg + 1] - xs
        v = np.minimum.reduce([cruise[leg], np.sqrt(2 * self.accel_mps2 * since),
                               np.sqrt(2 * self.brake_mps2 * np.maximum(until, 0.0))])
        for start, end, cap in self._slow_zones():  # braked to the zone's speed, held
            to = np.maximum(start - xs, 0.0)  # braking before it
            past = np.maximum(xs - end, 0.0)  # accelerating after it
            v = np.minimum(v, np.sqrt(cap**2 + 2 * self.brake_mps2 * to
                                      + 2 * self.accel_mps2 * past))
        v = np.maximum(v, self.creep_speed_mps)
        # time along the route (trapezoid of dx / v), then x(t) on the run's grid
        t_of_x = np.concatenate([[0.0], np.cumsum(dx * 2.0 / (v[1:] + v[:-1]))])
        n = int(np.floor(t_of_x[-1] / self.dt_s)) + 1
        t = np.arange(n) * self.dt_s
        x = np.interp(t, t_of_x, xs)
        speed = np.interp(x, xs, v)
        # the reported position: GNSS-like Gauss-Markov error + odometry drift since a stop
        a = math.exp(-self.dt_s / self.gnss_time_constant_s)
        w = g.standard_normal(n)
        gn = np.empty(n)
        gn[0] = self.gnss_std_m * w[0]
        b = self.gnss_std_m * math.sqrt(1.0 - a * a)
        for k in range(1, n):
            gn[k] = a * gn[k - 1] + b * w[k]
        scale = self.odometry_scale_std * g.standard_normal()
        last_stop = stops[np.clip(np.searchsorted(stops, x, side="right") - 1, 0, None)]
        reported = x + gn + scale * (x - last_stop)
        for name, arr in (("t_s", t), ("x_m", x), ("v_mps", speed), ("x_reported_m", reported),
                          ("gnss_error_m", gn)):
            arr.flags.writeable = False
            self.tables[name] = arr
        self.tables["odometry_scale"] = scale

    def _slow_zones(self) -> list[tuple[float, float, float]]:
        """``(start, end, speed)`` of the stretches the bus slows for (the front axle's
        positions, to the rear axle's leaving them), m and m/s."""
        r = self.route
        out = []
        if self.bump_speed_mps is not None:
            out += [(f.position_m, f.position_m + f.length_m + r.wheelbase_m,
                     self.bump_speed_mps) for f in r.features if f.kind == "speed_bump"]
        if self.rough_speed_mps is not None:
            ends = [float(s) for s, _ in r.segments[1:]] + [r.length_m]
            out += [(float(s), e + r.wheelbase_m, self.rough_speed_mps)
                    for (s, c), e in zip(r.segments, ends, strict=True)
                    if _CLASSES.index(c) >= _CLASSES.index("D")]
        return out

    @staticmethod
    def longest_duration_s(route: Route, dt_s: float = 0.01) -> float:
        """The longest any run of ``route`` takes with the default speeds: every leg at the
        lowest cruise speed, s."""
        lo = RouteRun.__dataclass_fields__["cruise_speed_range_mps"].default[0]
        return RouteRun(route, 0, dt_s=dt_s, cruise_speed_range_mps=(lo, lo)).duration_s

    @property
    def duration_s(self) -> float:
        """Time the run takes to the route's end, s."""
        return float(self.tables["t_s"][-1])

    @property
    def steps(self) -> int:
        return int(self.tables["t_s"].size - 1)

    def __getattr__(self, name: str) -> Any:
        tables = self.__dict__.get("tables", {})
        if name in tables:
            return tables[name]
        raise AttributeError(name)

    def wheel_heights(self) -> NDArray[np.float64]:
        """The road under FL, FR, RL, RR at every step, ``(steps + 1, 4)``, m."""
        return self.route.wheel_heights(self.x_m)
