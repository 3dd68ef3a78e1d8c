"""Constructor arguments of ``BusAirSuspension-v0``: :class:`EnvSettings` and :class:`MassSource`.

Both envs (the single :class:`~busuq.envs.bus_env.BusAirSuspensionEnv` and the native
:class:`~busuq.envs.vector_env.BusAirSuspensionVectorEnv`) validate their keyword arguments
here, once, into a frozen :class:`EnvSettings`; the meaning of every argument is in the
single env's class docstring (the specification).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.envs.params import MASS_RANGE_KG, BusParams, with_overrides
from busuq.envs.roads import ISO8608_GD_N0_M3
from busuq.utils.validation import check_choice, check_count, check_number, check_pair

__all__ = ["ACTION_MODES", "PREVIEW_MODES", "REALISM_PROFILES", "REALISMS", "ROAD_MODES",
           "EnvSettings",
           "MassSource", "preview_distances_m", "preview_positions_now_m"]

#: Action modes of the env.
ACTION_MODES: tuple[str, ...] = ("semi_active", "active")
#: Road preview modes of the env (``preview``): none, a forward road sensor, the road the
#: front wheels have crossed (wheelbase preview), or the fleet's map of a route (``"map"``).
PREVIEW_MODES: tuple[str, ...] = ("none", "lookahead", "wheelbase", "map")
#: The map preview's height and std where the map has no data (no run has passed there), m.
MAP_UNKNOWN_STD_M = 0.05

#: The roads the env drives (``road``): a random ISO 8608 road per episode, or a route.
ROAD_MODES: tuple[str, ...] = ("iso8608", "route")

#: The realism profiles (``realism``): the ideal bus and the bus as built.
REALISMS: tuple[str, ...] = ("ideal", "as_built")

#: The values each realism profile gives the arguments left at None; a pair ``(semi-active,
#: active)`` where the value depends on the action mode. Sources of the ``as_built`` values
#: (docs/env.md, "The bus as built"): semi-active dampers (CDC valves, MR) follow a command in
#: 10-20 ms (Hrovat et al., ASME J. Dyn. Sys. 115(3), 1993); an active actuator has a
#: bandwidth (20 ms) and a computation / CAN delay (one 10 ms control period); automotive
#: MEMS body accelerometers 0.03 m/s^2 RMS and wheel accelerometers 0.1 m/s^2 as installed;
#: height sensors 0.5 mm; the production preview camera (Mercedes Road Surface Scan: a
#: stereo camera) 4.5-15 m ahead, 3 mm, 50 ms. No bias and no force-rate limit are part of
#: either profile (each is an argument of its own).
REALISM_PROFILES: dict[str, dict[str, Any]] = {
    "ideal": {
        "actuator_time_constant_s": (0.0, 0.0),
        "actuator_delay_steps": (0, 0),
        "max_force_rate_n_per_s": None,
        "accel_noise_std_mps2": 0.0,
        "wheel_accel_noise_std_mps2": 0.0,
        "deflection_noise_std_m": 0.0,
        "accel_bias_std_mps2": 0.0,
        "wheel_accel_bias_std_mps2": 0.0,
        "deflection_bias_std_m": 0.0,
        "velocity_leak_time_constant_s": 0.0,
        "preview_range_m": (0.0, 6.0),
        "preview_noise_std_m": 0.0,
        "preview_bias_std_m": 0.0,
        "preview_latency_s": 0.0,
    },
    "as_built": {
        "actuator_time_constant_s": (0.015, 0.020),
        "actuator_delay_steps": (0, 1),
        "max_force_rate_n_per_s": None,
        "accel_noise_std_mps2": 0.03,
        "wheel_accel_noise_std_mps2": 0.1,
        "deflection_noise_std_m": 0.0005,
        "accel_bias_std_mps2": 0.0,
        "wheel_accel_bias_std_mps2": 0.0,
        "deflection_bias_std_m": 0.0,
        "velocity_leak_time_constant_s": 1.0,
        "preview_range_m": (4.5, 15.0),
        "preview_noise_std_m": 0.003,
        "preview_bias_std_m": 0.0,
        "preview_latency_s": 0.05,
    },
}

#: The arguments a realism profile sets (None: the profile's value).
REALISM_FIELDS: tuple[str, ...] = tuple(REALISM_PROFILES["ideal"])


class MassSource:
    """Where each episode's sprung mass comes from: a distribution or a fixed mass.

    Args:
        mass_dist: ``"real"`` (the measured fleet distribution), ``"ass1"``, ``"ass2"``, a
            path to a ``busuq.distribution`` JSON file, a :class:`busuq.uq.Distribution`,
            or a fixed mass in kg (a number in [5,000, 40,000], used as given).
        mass_range_kg: ``(lo, hi)`` in kg: a distribution is truncated to it (the env passes
            the bus's physical range, empty to fully laden; default the model's range).

    A :class:`busuq.uq.Distribution` is truncated (:func:`busuq.uq.restrict`, one uniform
    per draw); any other object with a ``ppf`` is redrawn until it falls in the range.
    ``outside_probability`` is the probability the distribution put outside the range.
    """

    def __init__(self, mass_dist: Any,
                 mass_range_kg: tuple[float, float] = MASS_RANGE_KG) -> None:
        lo, hi = MASS_RANGE_KG
        self.fixed_kg: float | None = None
        self.dist = None
        self.mass_range_kg = (float(mass_range_kg[0]), float(mass_range_kg[1]))
        self.outside_probability = 0.0
        if isinstance(mass_dist, bool):
            raise ValueError(f"mass_dist={mass_dist!r} is neither a distribution nor a mass")
        if isinstance(mass_dist, (int, float, np.integer, np.floating)):
            self.fixed_kg = check_number("mass_dist", mass_dist, "kg", lo, hi)
            self.name = f"{self.fixed_kg:g} kg"
            return
        if isinstance(mass_dist, str) or hasattr(mass_dist, "__fspath__"):
            if isinstance(mass_dist, str) and not mass_dist.strip():
                raise ValueError("mass_dist='' is empty; allowed: 'real', 'ass1', 'ass2', a "
                                 "distribution file, or a mass in kg")
            from busuq.uq import load_distribution

            self.dist = load_distribution(mass_dist)
            self.name = str(mass_dist)
        elif hasattr(mass_dist, "ppf") and hasattr(mass_dist, "mean"):
            self.dist = mass_dist
            self.name = type(mass_dist).__name__
        else:
            raise ValueError(f"mass_dist={mass_dist!r} is neither a distribution nor a mass "
                             "in kg; allowed: 'real', 'ass1', 'ass2', a file, a number")
        # An empty or degenerate distribution: its probability mass must lie in the range.
        probe = np.asarray(self.dist.ppf(np.array([0.001, 0.5, 0.999])), dtype=float)
        if not np.all(np.isfinite(probe)) or probe[1] < lo or probe[1] > hi:
            raise ValueError(f"mass_dist={self.name!r}: its median {probe[1]!r} kg is outside "
                             f"the allowed range [{lo:g}, {hi:g}] kg (empty distribution?)")
        from busuq.uq import Distribution, restrict

        if isinstance(self.dist, Distribution):
            self.dist, self.outside_probability = restrict(
                self.dist, *self.mass_range_kg, f"mass_dist={self.name!r}")

    def draw(self, rng: np.random.Generator) -> float:
        """One mass in kg, from ``rng`` (one uniform per attempt, mapped by the ppf)."""
        if self.fixed_kg is not None:
            return self.fixed_kg
        lo, hi = self.mass_range_kg
        for _ in range(1000):
            m = float(np.asarray(self.dist.ppf(rng.random())).reshape(()))
            if lo <= m <= hi:
                return m
        raise ValueError(f"mass_dist={self.name!r}: 1000 draws all fell outside "
                         f"[{lo:g}, {hi:g}] kg")


@dataclass(frozen=True)
class EnvSettings:
    """Validated constructor arguments shared by the single and the vector env."""

    mass_dist: Any = "real"
    mass_range_kg: tuple[float, float] | None = None
    action_mode: str = "semi_active"
    control_period_s: float = 0.01
    timestep_s: float = 0.002
    episode_duration_s: float = 10.0
    road_classes: tuple[str, ...] = ("A", "B", "C")
    speed_range_mps: tuple[float, float] = (8.0, 20.0)
    bump_probability: float = 0.0
    bump_height_range_m: tuple[float, float] = (0.02, 0.06)
    damping_range_n_s_per_m: tuple[float, float] = (1_000.0, 30_000.0)
    max_active_force_n: float = 5_000.0
    comfort_weight: float = 1.0
    road_holding_weight: float = 1.0
    travel_weight: float = 0.1
    energy_weight: float = 0.01
    termination_penalty: float = 100.0
    stroke_limit_m: float = 0.10
    observe_full_state: bool = False
    observe_mass: bool = False
    mass_noise_std_kg: float = 0.0
    preview: str = "none"
    preview_distance_m: float | None = None
    preview_points: int = 10
    preview_noise_std_m: float | None = None
    realism: str = "ideal"
    actuator_time_constant_s: float | None = None
    actuator_delay_steps: int | None = None
    max_force_rate_n_per_s: float | None = None
    accel_noise_std_mps2: float | None = None
    wheel_accel_noise_std_mps2: float | None = None
    deflection_noise_std_m: float | None = None
    accel_bias_std_mps2: float | None = None
    wheel_accel_bias_std_mps2: float | None = None
    deflection_bias_std_m: float | None = None
    velocity_leak_time_constant_s: float | None = None
    preview_range_m: tuple[float, float] | None = None
    preview_bias_std_m: float | None = None
    preview_latency_s: float | None = None
    rear_track_offset_m: float | None = None
    road: str = "iso8608"
    route: Any = None
    run: int | None = None
    route_map: Any = None
    map_localisation_std_m: float = 0.3
    map_localisation_time_constant_s: float = 10.0
    params: BusParams | None = None

    def __post_init__(self) -> None:
        # The arguments left at None take their realism profile's value (and the preview
        # window its far end from preview_distance_m), so that a settings object always
        # holds numbers; which were given is kept for the checks of validate().
        given = frozenset(k for k in (*REALISM_FIELDS, "preview_distance_m",
                                      "rear_track_offset_m")
                          if getattr(self, k) is not None)
        object.__setattr__(self, "_given", given)
        profile = REALISM_PROFILES.get(self.realism)
        if profile is None:  # validate() names it
            return
        semi = 0 if self.action_mode == "semi_active" else 1
        for name, value in profile.items():
            if getattr(self, name) is None:
                if isinstance(value, tuple) and name != "preview_range_m":
                    value = value[semi]
                if self.preview == "map" and name in ("preview_noise_std_m",
                                                      "preview_bias_std_m"):
                    value = 0.0  # the camera's errors: the map has its own
                if self.preview == "map" and name == "preview_range_m":
                    value = (0.0, value[1])  # the map has no window
                object.__setattr__(self, name, value)
        if "preview_range_m" not in given and self.preview_distance_m is not None:
            object.__setattr__(self, "preview_range_m",
                               (self.preview_range_m[0], self.preview_distance_m))
        if isinstance(self.preview_range_m, list):
            object.__setattr__(self, "preview_range_m", tuple(self.preview_range_m))
        if self.preview_distance_m is None and isinstance(self.preview_range_m, tuple) \
                and len(self.preview_range_m) == 2:
            object.__setattr__(self, "preview_distance_m", self.preview_range_m[1])
        if self.rear_track_offset_m is None:
            p = self.params or BusParams()
            object.__setattr__(self, "rear_track_offset_m", round(abs(
                p.front.track_width_m - p.rear.track_width_m) / 2.0, 12))

    @classmethod
    def from_kwargs(cls, **kw: Any) -> EnvSettings:
        """Settings from the env's keyword arguments, validated (ValueError names the
        argument)."""
        unknown = set(kw) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown argument(s) {sorted(unknown)} of BusAirSuspension-v0")
        s = cls(**kw)
        s.validate()
        return s

    def validate(self) -> None:
        """Raise ValueError naming the first argument outside its documented range."""
        check_choice("realism", self.realism, REALISMS)
        check_choice("action_mode", self.action_mode, ACTION_MODES)
        check_number("control_period_s", self.control_period_s, "s", 1e-3, 0.1)
        ts = check_number("timestep_s", self.timestep_s, "s", 1e-4, 0.005)
        ratio = self.control_period_s / ts
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"control_period_s={self.control_period_s!r} s must be a whole "
                             f"multiple of timestep_s={ts!r} s")
        check_number("episode_duration_s", self.episode_duration_s, "s",
                     self.control_period_s, 600.0 if self.road != "route" else 7200.0)
        if (not isinstance(self.road_classes, Sequence) or isinstance(self.road_classes, str)
                or not self.road_classes
                or any(c not in ISO8608_GD_N0_M3 for c in self.road_classes)):
            raise ValueError(f"road_classes={self.road_classes!r} must be a non-empty list of "
                             f"ISO 8608 classes from {list(ISO8608_GD_N0_M3)}")
        check_pair("speed_range_mps", self.speed_range_mps, "m/s", 1.0, 40.0)
        check_number("bump_probability", self.bump_probability, "", 0.0, 1.0)
        check_pair("bump_height_range_m", self.bump_height_range_m, "m", 0.0, 0.2)
        check_pair("damping_range_n_s_per_m", self.damping_range_n_s_per_m, "N s/m", 0.0, 1e6,
                   strict=True)
        check_number("max_active_force_n", self.max_active_force_n, "N", 0.0, 1e6, lo_open=True)
        for name in ("comfort_weight", "road_holding_weight", "travel_weight", "energy_weight",
                     "termination_penalty"):
            check_number(name, getattr(self, name), "", 0.0, 1e9)
        check_number("stroke_limit_m", self.stroke_limit_m, "m", 0.0, 0.3, lo_open=True)
        check_number("mass_noise_std_kg", self.mass_noise_std_kg, "kg", 0.0, 20_000.0)
        check_choice("preview", self.preview, PREVIEW_MODES)
        if "preview_range_m" in self._given:  # (preview_distance_m is its far end)
            check_pair("preview_range_m", self.preview_range_m, "m", 0.0, 50.0, strict=True)
        check_number("preview_distance_m", self.preview_distance_m, "m", 0.0, 50.0,
                     lo_open=True)
        check_count("preview_points", self.preview_points, 1, 100)
        check_number("preview_noise_std_m", self.preview_noise_std_m, "m", 0.0, 0.1)
        self._validate_realism()
        self._validate_road()
        MassSource(self.mass_dist, self.mass_range())  # names a bad mass_dist / range

    def _validate_road(self) -> None:
        """``road``, ``route``, ``run`` and what a route replaces (ValueError names it)."""
        check_choice("road", self.road, ROAD_MODES)
        check_number("map_localisation_std_m", self.map_localisation_std_m, "m", 0.0, 20.0)
        check_number("map_localisation_time_constant_s", self.map_localisation_time_constant_s,
                     "s", 0.0, 1e4, lo_open=True)
        if (self.preview == "map") != (self.route_map is not None):
            raise ValueError("preview='map' and route_map= go together: the map preview reads "
                             f"a route map (got preview={self.preview!r}, "
                             f"route_map={self.route_map!r})")
        if self.road != "route":
            for name in ("route", "run", "route_map"):
                if getattr(self, name) is not None:
                    raise ValueError(f"{name}={getattr(self, name)!r} needs road='route' "
                                     f"(got road={self.road!r})")
            return
        if self.route is None:
            raise ValueError("road='route' needs route=: a route file or a seed")
        if self.run is not None:
            check_count("run", self.run, 0, 2**63 - 1)
        defaults = EnvSettings.__dataclass_fields__
        for name in ("road_classes", "speed_range_mps", "bump_probability"):
            if tuple(np.atleast_1d(getattr(self, name))) != tuple(
                    np.atleast_1d(defaults[name].default)):
                raise ValueError(f"{name}={getattr(self, name)!r}: a route has its own road, "
                                 "speeds and bumps (road='route')")
        route = self.load_route()
        p = self.bus_params()
        if abs(route.wheelbase_m - p.wheelbase_m) > 1e-9:
            raise ValueError(f"route: its wheelbase_m={route.wheelbase_m!r} m is not the bus's "
                             f"{p.wheelbase_m!r} m")
        if self.route_map is not None:
            m = self.load_route_map()
            if abs(m.length_m - route.length_m) > 1e-6:
                raise ValueError(f"route_map: a map of a {m.length_m:g} m route, not of this "
                                 f"{route.length_m:g} m one")
        if "rear_track_offset_m" in self._given and \
                self.rear_track_offset_m != route.rear_track_offset_m:
            raise ValueError(f"rear_track_offset_m={self.rear_track_offset_m!r} m differs from "
                             f"the route's {route.rear_track_offset_m!r} m (the route's surface "
                             "has its rear tracks)")

    def load_route_map(self) -> Any:
        """The :class:`busuq.envs.route_map.RouteMap` of ``route_map`` (loaded once)."""
        from busuq.envs.route_map import RouteMap, load_route_map

        cache = self.__dict__.setdefault("_route_cache", {})
        if "map" not in cache:
            m = self.route_map
            cache["map"] = m if isinstance(m, RouteMap) else load_route_map(m)
        return cache["map"]

    def load_route(self) -> Any:
        """The :class:`busuq.envs.routes.Route` of ``route`` (loaded once per settings)."""
        from busuq.envs.routes import load_route

        cache = self.__dict__.setdefault("_route_cache", {})
        if "route" not in cache:
            cache["route"] = load_route(self.route)
        return cache["route"]

    def _validate_realism(self) -> None:
        """The realism profile's arguments (ValueError names the first bad one)."""
        given = self._given
        check_number("actuator_time_constant_s", self.actuator_time_constant_s, "s", 0.0, 0.5)
        check_count("actuator_delay_steps", self.actuator_delay_steps, 0, 20)
        if self.max_force_rate_n_per_s is not None:
            if self.action_mode != "active":
                raise ValueError(f"max_force_rate_n_per_s={self.max_force_rate_n_per_s!r} "
                                 "N/s limits the active force: it needs "
                                 "action_mode='active'")
            check_number("max_force_rate_n_per_s", self.max_force_rate_n_per_s, "N/s", 0.0,
                         1e9, lo_open=True)
        for name, unit, hi in (("accel_noise_std_mps2", "m/s^2", 5.0),
                               ("accel_bias_std_mps2", "m/s^2", 5.0),
                               ("wheel_accel_noise_std_mps2", "m/s^2", 50.0),
                               ("wheel_accel_bias_std_mps2", "m/s^2", 50.0),
                               ("deflection_noise_std_m", "m", 0.01),
                               ("deflection_bias_std_m", "m", 0.01),
                               ("preview_bias_std_m", "m", 0.1)):
            check_number(name, getattr(self, name), unit, 0.0, hi)
        check_number("velocity_leak_time_constant_s", self.velocity_leak_time_constant_s, "s",
                     0.0, 1000.0)
        check_number("rear_track_offset_m", self.rear_track_offset_m, "m", 0.0, 1.0)
        lookahead = self.preview == "lookahead"
        if self.preview == "map":
            for name in ("preview_noise_std_m", "preview_bias_std_m"):
                if name in given and getattr(self, name) != 0.0:
                    raise ValueError(f"{name}={getattr(self, name)!r} m describes the "
                                     "camera's errors; the map preview has the map's own "
                                     "(preview='map')")
        for name in ("preview_range_m", "preview_latency_s"):
            if name in given and not lookahead:
                raise ValueError(f"{name}={getattr(self, name)!r} describes the look-ahead "
                                 f"camera: it needs preview='lookahead' (got "
                                 f"preview={self.preview!r})")
        near, far = check_pair("preview_range_m", self.preview_range_m, "m", 0.0, 50.0,
                               strict=True)
        if "preview_range_m" in given and "preview_distance_m" in given \
                and far != self.preview_distance_m:
            raise ValueError(f"preview_distance_m={self.preview_distance_m!r} m and "
                             f"preview_range_m={self.preview_range_m!r} m disagree on the far "
                             "end of the window; give one of them")
        check_number("preview_latency_s", self.preview_latency_s, "s", 0.0, 0.5)

    def mass_range(self) -> tuple[float, float]:
        """The range episodes draw masses in: ``mass_range_kg`` or the bus's physical one."""
        from busuq.envs.mass_range import physical_mass_range

        return physical_mass_range(self.mass_range_kg, self.params)

    @property
    def frame_skip(self) -> int:
        """Physics substeps per control step."""
        return int(round(self.control_period_s / self.timestep_s))

    @property
    def horizon(self) -> int:
        """Control steps per episode (truncation)."""
        return int(round(self.episode_duration_s / self.control_period_s))

    def bus_params(self) -> BusParams:
        """The bus parameters (``params``, default Table 1) with this env's timestep."""
        p = self.params or BusParams()
        return with_overrides(p, {"sim.timestep_s": self.timestep_s})

    @property
    def preview_latency_applied_s(self) -> float:
        """The preview's latency as the env applies it: ``preview_latency_s`` with the
        look-ahead camera, 0 otherwise (the wheelbase preview reports the road the front
        wheels crossed, already past)."""
        return self.preview_latency_s if self.preview == "lookahead" else 0.0

    def to_kwargs(self) -> dict[str, Any]:
        """JSON-able constructor keywords (``params`` and non-name mass sources excluded).

        Every realism argument is given with its resolved value, so the keywords rebuild
        these settings exactly whatever profile they name (the look-ahead camera's window
        and latency only with ``preview="lookahead"``, where they apply).
        """
        camera = () if self.preview == "lookahead" else ("preview_range_m", "preview_latency_s")
        out = {k: getattr(self, k) for k in self.__dataclass_fields__
               if k != "params" and k not in camera}
        if self.road == "route" and not isinstance(self.route, (str, int)):
            out["route"] = self.load_route().to_dict()
        if self.route_map is not None and not isinstance(self.route_map, str):
            out["route_map"] = str(self.route_map) if hasattr(self.route_map, "__fspath__") \
                else None
        for k, v in out.items():
            if isinstance(v, tuple):
                out[k] = list(v)
        if not isinstance(self.mass_dist, (str, int, float)):
            out["mass_dist"] = str(self.mass_dist)
        return out


def preview_distances_m(settings: EnvSettings) -> NDArray[np.float64]:
    """The preview positions ``x_j`` of the observation's road preview, ``(P,)``, m.

    Signed distances along the road relative to the front axle (positive ahead),
    increasing, ``P = preview_points``:

    - ``"lookahead"`` (a forward road sensor, the camera): ``x_j = a + j (b - a) / P``,
      ``j = 1..P``, ``(a, b) = preview_range_m`` (ideal: ``(0, preview_distance_m)``, so
      ``x_j = j D / P``);
    - ``"wheelbase"`` (the road the front wheels have crossed): ``x_j = -L + j L / P``,
      ``j = 1..P``, ``L = l_f + l_r`` the bus's wheelbase (``x_P = 0``: under the front
      wheels now);
    - ``"none"``: empty, ``(0,)``.

    The preview value at ``x_j`` at control step ``k`` is the road height the front wheel
    of its track meets at ``t_k + x_j / v`` as the camera saw it ``preview_latency_s``
    earlier: with a latency ``tau`` the value is the road ``x_j - v tau`` ahead of the front
    axle now (:func:`preview_positions_now_m`).

    Example:
        >>> s = EnvSettings.from_kwargs(preview="lookahead", preview_distance_m=4.0,
        ...                             preview_points=4)
        >>> preview_distances_m(s).tolist()
        [1.0, 2.0, 3.0, 4.0]
        >>> preview_distances_m(EnvSettings()).shape
        (0,)
    """
    p = settings.preview_points
    j = np.arange(1, p + 1, dtype=np.float64)
    if settings.preview in ("lookahead", "map"):
        near, far = settings.preview_range_m
        return near + j * (far - near) / p
    if settings.preview == "wheelbase":
        wb = settings.bus_params().wheelbase_m
        return wb * (j - p) / p  # = -L + j L / P, exactly 0 at j = P
    return np.zeros(0)


def preview_positions_now_m(settings: EnvSettings, speed_mps: float) -> NDArray[np.float64]:
    """Where the preview's points lie relative to the front axle now, ``(P,)``, m.

    ``x_j - v tau``: the look-ahead camera's points :func:`preview_distances_m` moved back
    by the bus's travel over the latency ``tau = preview_latency_s`` (0 for the wheelbase
    preview), at speed ``v``.

    Example:
        >>> s = EnvSettings.from_kwargs(preview="lookahead", preview_range_m=(4.5, 15.0),
        ...                             preview_points=3, preview_latency_s=0.05)
        >>> preview_positions_now_m(s, 10.0).tolist()
        [7.5, 11.0, 14.5]
    """
    v = check_number("speed_mps", speed_mps, "m/s", 0.0, 100.0)
    return preview_distances_m(settings) - v * settings.preview_latency_applied_s
