"""Route memory, end to end: buses drive a route, record their sensors, the depot maps the road.

- :func:`simulate_runs`: buses of the fleet (their masses from the fleet distribution) drive
  a route (``BusAirSuspension-v0`` with ``road="route"``, as built by default), one
  :class:`RunLog` per run: what the bus itself records (its sensors' readings, its
  commands, its speed, its reported position, its mass estimate), plus the truth for
  checking (true position and mass) kept apart.
- :func:`run_profile`: a run's road under each wheel from its log
  (:func:`busuq.estimation.road_profile.estimate_road` with the bus's corner constants at
  its mass estimate; the applied damping from its commands through the documented lag).
- :func:`build_map` / :func:`update_map`: the route map
  (:class:`busuq.envs.route_map.RouteMap`) from runs.

A run log is a ``.npz`` file (:meth:`RunLog.save`): ``header`` (JSON: ``kind
"busuq.route_run"``, ``version 1``, the route's name and length, the run's seed, dt, the
bus's mass estimate, its wheelbase, the action mode, the env settings that define the
sensors) and the arrays of :data:`RUN_LOG_ARRAYS`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.utils.atomic import write_npz
from busuq.utils.validation import check_count, check_number

__all__ = ["MAP_PREVIEW", "ROUTE_ENTITY", "RUN_LOG_ARRAYS", "RUN_LOG_FORMAT", "RunLog",
           "build_map", "example_change", "load_run_log", "map_error", "read_run_logs",
           "record_route_run", "route_duration_s", "run_profile", "simulate_runs",
           "stop_indices", "update_map"]

RUN_LOG_FORMAT = {"kind": "busuq.route_run", "version": 1}
#: The arrays of a run log: what the bus records every control step (corners FL, FR, RL, RR)
RUN_LOG_ARRAYS = ("speed_mps", "position_reported_m", "body_accel_mps2", "deflection_m",
                  "deflection_rate_mps", "wheel_accel_mps2", "command")
#: ... and the truth, for checking only (never read by the road estimate or the map)
TRUTH_ARRAYS = ("position_m",)
#: The road estimate's error beyond its own std at low speed: ``SLOW_ERROR_M / (1 + (v /
#: SLOW_ERROR_SPEED_MPS)^2)`` (the road's shape below 20 m wavelengths lies below the
#: body's resonance there, where the suspension's sensors barely see it; measured on the
#: as-built buses' runs of route seed 5, passive: 4.7 mm RMS below 1 m/s, 4.6 mm at
#: 1-2 m/s, 2.9 mm at 2-4 m/s, 1.5 mm at 4-8 m/s, 0.5-0.75 mm above, against a stated
#: 0.3-0.6 mm).
SLOW_ERROR_M = 5e-3
SLOW_ERROR_SPEED_MPS = 3.0
#: ... and on a rough road: ``ROUGH_ERROR_SHARE / (1 + (v / ROUGH_ERROR_SPEED_MPS)^1.5)``
#: of the road's local roughness (the RMS of its shape over 10 m,
#: :func:`busuq.estimation.road_profile.local_roughness_m`; the estimate's random walk
#: assumes one roughness, a class C road's). Measured on the runs of route seeds 5, 8 and 12
#: (passive, as built): the error on stretches of 10-20 mm roughness is 6.2 mm RMS below
#: 2 m/s, 5.1 mm at 2-4 m/s, 3.3 mm at 4-7 m/s, 1.4 mm at 7-10 m/s and 0.9 mm above, on
#: stretches below 3 mm 1.6, 1.3, 1.2, 0.5 and 0.4 mm.
ROUGH_ERROR_SHARE = 0.45
ROUGH_ERROR_SPEED_MPS = 4.0


@dataclass
class RunLog:
    """One run's record (module docstring); arrays ``(T,)`` or ``(4, T)``.

    ``command`` is what reached each actuator every step (after the delay: damping
    coefficients, N s/m, or active forces, N); the applied value follows it through the lag
    of ``settings``.
    """

    header: dict[str, Any]
    arrays: dict[str, NDArray[np.float64]]
    truth: dict[str, Any] = field(default_factory=dict)

    def save(self, path: str | Path) -> Path:
        return write_npz(path, header=np.array(json.dumps(
            {**RUN_LOG_FORMAT, **self.header, "truth": {
                k: v for k, v in self.truth.items() if not isinstance(v, np.ndarray)}},
            allow_nan=False)), **self.arrays,
            **{f"truth_{k}": v for k, v in self.truth.items() if isinstance(v, np.ndarray)})


def load_run_log(path: str | Path) -> RunLog:
    """Read a run log (errors name the file and the field)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"run log {str(p)!r}: no such file")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        head = json.loads(str(data.pop("header")))
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"run log {str(p)!r}: not a busuq run log ({exc})") from None
    if head.get("kind") != RUN_LOG_FORMAT["kind"] or head.get("version") != \
            RUN_LOG_FORMAT["version"]:
        raise ValueError(f"run log {str(p)!r}: kind/version {head.get('kind')!r}/"
                         f"{head.get('version')!r} is not {RUN_LOG_FORMAT['kind']!r}/1")
    missing = [k for k in RUN_LOG_ARRAYS if k not in data]
    if missing:
        raise ValueError(f"run log {str(p)!r}: missing array(s) {missing}")
    truth = dict(head.pop("truth", {}))
    truth.update({k[6:]: v for k, v in data.items() if k.startswith("truth_")})
    return RunLog(header=head, arrays={k: data[k] for k in RUN_LOG_ARRAYS}, truth=truth)


def read_run_logs(folder: str | Path) -> list[RunLog]:
    """Every ``*.npz`` run log in ``folder``, by name."""
    d = Path(folder)
    if not d.is_dir():
        raise FileNotFoundError(f"runs folder {str(d)!r}: no such folder")
    files = sorted(d.glob("*.npz"))
    if not files:
        raise ValueError(f"runs folder {str(d)!r} holds no run logs (*.npz)")
    return [load_run_log(f) for f in files]


def route_duration_s(route: Any) -> float:
    """An env episode long enough for the slowest run of ``route`` (whole seconds, one to
    spare), s."""
    from busuq.envs.routes import RouteRun, load_route

    return float(np.ceil(RouteRun.longest_duration_s(load_route(route))) + 1.0)


def simulate_runs(route: Any, runs: int, *, seed: int = 0, policy: str = "passive",
                  env_kwargs: dict[str, Any] | None = None,
                  route_change: Any = None) -> Iterator[RunLog]:
    """Buses of the fleet drive ``route``, ``runs`` times; one :class:`RunLog` each.

    Run ``i`` is the env reset with seed ``seed + i``: its bus's mass from the fleet
    distribution, its run of the route (speeds, localisation errors), its sensors' noise.
    ``policy`` is a controller name (``busuq.controllers``) the bus drives with.

    Args:
        route: a route file, a seed or a :class:`busuq.envs.routes.Route`.
        runs: number of runs (>= 1).
        seed: the first run's seed.
        policy: the controller (default ``"passive"``).
        env_kwargs: more env keywords (default ``realism="as_built"``,
            ``observe_mass=True`` with the mass estimator's 190 kg error).
        route_change: a route the buses drive instead (the same road changed), or None.
    """
    import busuq.envs  # noqa: F401
    from busuq.controllers import make_controller
    from busuq.controllers.scheduling import ESTIMATED_MASS_NOISE_STD_KG
    from busuq.envs.bus_env import BusAirSuspensionEnv
    from busuq.envs.routes import load_route

    check_count("runs", runs, 1, 100_000)
    r = load_route(route_change if route_change is not None else route)
    kw = {"realism": "as_built", "observe_mass": True,
          "mass_noise_std_kg": ESTIMATED_MASS_NOISE_STD_KG, **(env_kwargs or {})}
    kw.setdefault("episode_duration_s", route_duration_s(r))
    env = BusAirSuspensionEnv(road="route", route=r, **kw)
    ctl = make_controller(policy, env)
    lay = env.obs_slices
    s = env.settings
    for i in range(runs):
        obs, info = env.reset(seed=seed + i)
        core = env.core
        ctl.reset() if hasattr(ctl, "reset") else None
        rows = {k: [] for k in RUN_LOG_ARRAYS}
        truth_x = []
        done, start = False, True
        ix = env.bus.index
        cols = ix.damper if s.action_mode == "semi_active" else ix.active
        while True:
            rows["speed_mps"].append(info["speed_mps"])
            rows["position_reported_m"].append(info["position_reported_m"])
            truth_x.append(info["position_m"])
            for name, key in (("body_accel_mps2", "corner_accel_mps2"),
                              ("deflection_m", "deflection_m"),
                              ("deflection_rate_mps", "deflection_rate_mps"),
                              ("wheel_accel_mps2", "wheel_accel_mps2")):
                rows[name].append(np.asarray(obs[lay[key]], float))
            if done:
                rows["command"].append(rows["command"][-1])
                break
            action, _ = ctl.predict(obs, episode_start=np.array([start]))
            start = False
            obs, _, term, trunc, info = env.step(np.asarray(action, np.float32))
            rows["command"].append(env.data.ctrl[cols].copy())
            if term:
                raise ValueError(f"run {i}: the episode terminated (a bump stop or a wheel "
                                 "off the road) before the route's end")
            done = trunc
        arrays = {k: np.asarray(v, float) for k, v in rows.items()}
        for k in ("body_accel_mps2", "deflection_m", "deflection_rate_mps", "wheel_accel_mps2",
                  "command"):
            arrays[k] = arrays[k].T  # (4, T)
        mass_estimate = float(obs[lay["mass_estimate_kg"]][0]) if "mass_estimate_kg" in lay \
            else float(core.mass_kg[0])
        header = {"route": r.name or f"route seed {r.seed}", "length_m": r.length_m,
                  "run_seed": int(seed + i), "dt_s": env.dt,
                  "mass_estimate_kg": mass_estimate, "wheelbase_m": r.wheelbase_m,
                  "policy": policy, "env_kwargs": s.to_kwargs() | {"route": None}}
        truth = {"mass_kg": float(core.mass_kg[0]), "position_m": np.asarray(truth_x)}
        yield RunLog(header=header, arrays=arrays, truth=truth)


def run_profile(log: RunLog, params: Any = None) -> Any:
    """The road under each wheel along the run (a
    :class:`busuq.envs.route_map.RunProfile`), from its log alone.

    The road: :func:`busuq.estimation.road_profile.estimate_road`, its std with the error
    it makes at low speed (:data:`SLOW_ERROR_M`) and on a rough road
    (:data:`ROUGH_ERROR_SHARE`) added; the positions: the odometry (the
    logged speed integrated) placed on the route by the logged GNSS-like fix
    (:func:`busuq.estimation.localisation.fuse_position`), its own dead reckoning
    re-anchored at the run's stops (:func:`stop_indices`).
    """
    from busuq.envs.airspring import static_state
    from busuq.envs.params import BusParams
    from busuq.envs.route_map import RunProfile
    from busuq.envs.settings import EnvSettings
    from busuq.estimation.localisation import fuse_position, odometry_m
    from busuq.estimation.road_profile import CornerModel, estimate_road, local_roughness_m

    h, a = log.header, log.arrays
    p = params or BusParams()
    # the sensors' settings (a route's run may last past the random road's 600 s limit)
    kw = {k: v for k, v in h["env_kwargs"].items()
          if k not in ("route", "road", "run", "episode_duration_s")}
    s = EnvSettings.from_kwargs(**kw)
    dt = float(h["dt_s"])
    mass = check_number("mass_estimate_kg", h["mass_estimate_kg"], "kg", 5_000.0, 40_000.0)
    ks = np.asarray(static_state(p, mass).stiffness_n_per_m, float).ravel()
    mu = [p.front.unsprung_mass_kg] * 2 + [p.rear.unsprung_mass_kg] * 2
    kt = [p.front.tyre.stiffness_n_per_m] * 2 + [p.rear.tyre.stiffness_n_per_m] * 2
    corners = [CornerModel(mu[i], kt[i], float(ks[i])) for i in range(4)]
    # the applied actuator values: the commands through the lag, as the env's actuator
    cmd = a["command"]
    applied = cmd.copy()
    tau = s.actuator_time_constant_s
    if tau > 0:
        lam = np.exp(-dt / tau)
        from busuq.envs.episode import rest_command
        u = rest_command(s)
        for k in range(cmd.shape[1]):
            u = cmd[:, k] + (u - cmd[:, k]) * lam
            applied[:, k] = u
    rate = a["deflection_rate_mps"]
    if s.action_mode == "semi_active":
        force = applied * rate  # the damper's c d' on the wheel
    else:
        c = np.array([p.front.damper.damping_n_s_per_m] * 2
                     + [p.rear.damper.damping_n_s_per_m] * 2)[:, None]
        force = c * rate - applied
    floor = 1e-4
    est = estimate_road(
        corners, dt_s=dt, body_accel_mps2=a["body_accel_mps2"], deflection_m=a["deflection_m"],
        wheel_accel_mps2=a["wheel_accel_mps2"], wheel_force_n=force, speed_mps=a["speed_mps"],
        accel_noise_std_mps2=max(s.accel_noise_std_mps2, floor),
        deflection_noise_std_m=max(s.deflection_noise_std_m, 1e-6),
        wheel_accel_noise_std_mps2=max(s.wheel_accel_noise_std_mps2, floor))
    # where the bus was: its odometry (smooth), placed on the route by its GNSS-like fix
    fused = fuse_position(np.asarray(a["position_reported_m"], float),
                          odometry_m(a["speed_mps"], dt), dt,
                          anchors=stop_indices(a["speed_mps"]))
    v = np.asarray(a["speed_mps"], float)
    slow = SLOW_ERROR_M / (1.0 + (v / SLOW_ERROR_SPEED_MPS) ** 2)
    share = ROUGH_ERROR_SHARE / (1.0 + (v / ROUGH_ERROR_SPEED_MPS) ** 1.5)
    rough = share[None, :] * local_roughness_m(fused.position_m, est.road_m)
    std = np.sqrt(est.std_m**2 + slow[None, :] ** 2 + rough**2)
    return RunProfile(fused.position_m, est.road_m, std, float(h["wheelbase_m"]),
                      f"run {h['run_seed']}")


def stop_indices(speed_mps: Any, creep_speed_mps: float = 0.5) -> NDArray[np.int64]:
    """The samples where a run passes its stops: the middle of each stretch at its creep
    speed (within 0.05 m/s; the bus rolls through a stop at it), ``(stops,)``."""
    v = np.asarray(speed_mps, float)
    slow = np.r_[False, v <= creep_speed_mps + 0.05, False].astype(np.int8)
    d = np.diff(slow)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return ((starts + ends - 1) // 2).astype(np.int64)


def build_map(logs: Iterable[RunLog], **map_kwargs: Any) -> Any:
    """A new route map from run logs (the first defines its frame)."""
    from busuq.envs.route_map import RouteMap

    logs = list(logs)
    if not logs:
        raise ValueError("build_map: no run logs")
    m = RouteMap(float(logs[0].header["length_m"]), **map_kwargs)
    return update_map(m, logs)


def update_map(route_map: Any, logs: Iterable[RunLog]) -> Any:
    """Fuse more runs into ``route_map`` (in order); returns it."""
    for log in logs:
        if abs(float(log.header["length_m"]) - route_map.length_m) > 1e-6:
            raise ValueError(f"run {log.header.get('run_seed')}: route length "
                             f"{log.header['length_m']} m is not the map's "
                             f"{route_map.length_m} m")
        route_map.update(run_profile(log))
    return route_map


def example_change(route: Any) -> tuple[Any, list[tuple[float, float]]]:
    """The road of ``route`` changed three ways, and the changes' spans ``(start, end)`` m:
    a 30 mm pothole (0.5 m, right) 7.3 m past mid-route, a raised 6 mm patch (2 m, left)
    15 m after the first inner stop (where the bus is slow; 100 m without one), and the
    route's first manhole cover removed (if it has one). The studies' and the alignment
    benchmark's road change."""
    from busuq.envs.routes import RouteFeature, load_route

    r = load_route(route)
    mid = round(0.5 * r.length_m + 7.3, 1)
    stop = r.stops_m[1] if len(r.stops_m) > 2 else 100.0
    add = [RouteFeature("pothole", mid, 0.5, -0.03, "right"),
           RouteFeature("patch", round(stop + 15.0, 1), 2.0, 0.006, "left")]
    gone = [f for f in r.features if f.kind == "manhole"][:1]
    spans = [(f.position_m, f.position_m + f.length_m) for f in add + gone]
    return r.with_features(add=add, remove=gone), spans


#: The map preview busuq's route tools hand a preview controller: 15 m ahead (the as-built
#: camera's far end) every 0.25 m (the map's 0.1 m cells resolve a 0.3-0.6 m pothole; 10
#: points over 15 m would not).
MAP_PREVIEW: dict[str, Any] = {"preview": "map", "preview_distance_m": 15.0,
                               "preview_points": 60}
#: The entity of a route recording's road, map and bus position (:func:`record_route_run`).
ROUTE_ENTITY = "route"


def record_route_run(path: str | Path, route: Any, *, policy: str = "passive",
                     action_mode: str = "semi_active", preview: str | None = None,
                     route_map: Any = None, realism: str = "as_built", seed: int = 0,
                     height_scale: float = 20.0) -> dict[str, Any]:
    """One run of a bus on ``route`` recorded to rerun: the bus, the true road and the map.

    The bus as :class:`busuq.envs.recording.RecordEpisodes` records an episode (the 3D bus
    over the road under its wheels, laid out by its travel; its series, observations,
    actions, rewards) under ``episodes/``; beside it, under ``route/``:

    - ``route/profile/true`` and ``route/profile/map``: the front tracks' road shape along
      the whole route (the true road minus its moving average over the map's
      ``detrend_m``, as the map keeps it; the map's mean where it has data), as static 3D
      lines, heights times ``height_scale``, the left track at y = +0.87 m and the right
      at -0.87 m, the route 10 m beside the bus;
    - ``route/bus``: a marker at the bus's front axle on that route over time;
    - ``route/series/{true_m, map_m, map_std_m}``: the shape under the front wheels (left,
      right) over time, true and from the map at the bus's position in the map's frame
      (:meth:`~busuq.envs.route_map.RouteMap.frame_error_m`), and the map's std there;
      ``route/series/position_m`` and ``speed_mps``.

    Args:
        path: the ``.rrd`` file (written atomically: nothing on an error).
        route: a route file, a seed or a :class:`~busuq.envs.routes.Route`.
        policy: a controller name (:data:`busuq.controllers.CONTROLLERS`).
        action_mode: ``"semi_active"`` or ``"active"``.
        preview: the controller's preview (``"lookahead"``: the camera; ``"map"``: needs
            ``route_map``), or None.
        route_map: a map file or :class:`~busuq.envs.route_map.RouteMap` (shown, and read
            by the map preview), or None.
        realism: the bus (``"as_built"`` or ``"ideal"``).
        seed: the episode's reset seed (its mass, run and noise).
        height_scale: the 3D profiles' vertical exaggeration (> 0).

    Returns:
        ``{"path", "steps", "mass_kg", "length_m", "wk_accel_rms_mps2", "terminated"}``.
    """
    import rerun as rr
    import rerun.blueprint as rrb
    from scipy.ndimage import uniform_filter1d

    import busuq.envs  # noqa: F401
    from busuq.controllers import CONTROLLERS, make_controller
    from busuq.envs.bus_env import BusAirSuspensionEnv
    from busuq.envs.recording import (
        RecordEpisodes,
        close_file_stream,
        open_file_stream,
        runs_blueprint,
        send_series,
        time_columns,
    )
    from busuq.envs.route_map import RouteMap, load_route_map
    from busuq.envs.routes import load_route
    from busuq.utils.validation import check_choice

    r = load_route(route)
    if policy not in CONTROLLERS:
        raise ValueError(f"policy={policy!r} is not one of the controllers "
                         f"{sorted(CONTROLLERS)}")
    check_choice("action_mode", action_mode, ("semi_active", "active"))
    if preview is not None:
        check_choice("preview", preview, ("lookahead", "map"))
    if preview == "map" and route_map is None:
        raise ValueError("preview='map' needs route_map= (a map file)")
    check_number("height_scale", height_scale, "", 0.0, 1e4, lo_open=True)
    check_count("seed", seed, 0, 2**63 - 1)
    m = None
    if route_map is not None:
        m = route_map if isinstance(route_map, RouteMap) else load_route_map(route_map)
        if abs(m.length_m - r.length_m) > 1e-6:
            raise ValueError(f"route_map: a map of a {m.length_m:g} m route, not of this "
                             f"{r.length_m:g} m one")
    kw: dict[str, Any] = {"road": "route", "route": r, "realism": realism,
                          "action_mode": action_mode,
                          "episode_duration_s": route_duration_s(r)}
    if getattr(CONTROLLERS[policy], "observes_full_state", False):
        kw["observe_full_state"] = True
    options: dict[str, Any] = {}
    if preview is not None:
        kw["preview"] = preview
        options["preview"] = preview
        if preview == "map":
            kw.update(route_map=m, **{k: v for k, v in MAP_PREVIEW.items() if k != "preview"})
        else:
            kw["preview_points"] = 10
    env = BusAirSuspensionEnv(**kw)
    ctl = make_controller(policy, env, **options)
    rec, pending = open_file_stream(path, recording_name=Path(path).name)
    ok = False
    try:
        wrapped = RecordEpisodes(env, rec, label=policy, blueprint=False)
        obs, info = wrapped.reset(seed=int(seed))
        rows: dict[str, list] = {"t": [], "x": [], "v": []}
        wk2, steps, start, term = 0.0, 0, True, False
        while True:
            rows["t"].append(float(env.data.time))
            rows["x"].append(float(info["position_m"]))
            rows["v"].append(float(info["speed_mps"]))
            act, _ = ctl.predict(obs, episode_start=np.array([start]))
            start = False
            obs, _, term, trunc, info = wrapped.step(np.asarray(act, np.float32))
            wk2 += float(info["wk_accel_mps2"]) ** 2
            steps += 1
            if term or trunc:
                break
        rows["t"].append(float(env.data.time))
        rows["x"].append(float(info["position_m"]))
        rows["v"].append(float(info["speed_mps"]))
        t = np.asarray(rows["t"])
        x = np.asarray(rows["x"])
        times = time_columns(t)
        dx = m.dx_m if m is not None else 0.1
        detrend_m = m.detrend_m if m is not None else 20.0
        grid = np.arange(0.0, r.length_m + dx / 2, dx)
        true = r.profile(grid)[:, :2].T  # (2, cells): front left, front right
        if detrend_m > 0:
            true = true - uniform_filter1d(true, int(round(detrend_m / dx)) | 1, axis=1,
                                           mode="nearest")
        root = ROUTE_ENTITY
        rec.log(root, rr.Transform3D(translation=[0.0, -10.0, 0.0]), static=True)
        ys = (0.87, -0.87)

        def strips(z: NDArray) -> list[NDArray]:
            out = []
            for side in (0, 1):
                ok_ = np.isfinite(z[side])
                out.append(np.c_[grid[ok_], np.full(ok_.sum(), ys[side]),
                                 height_scale * z[side][ok_]])
            return out

        rec.log(f"{root}/profile/true", rr.LineStrips3D(strips(true), colors=[[90, 90, 90]],
                                                         radii=[0.03]), static=True)
        series: dict[str, NDArray] = {
            "true_m": np.stack([np.interp(x, grid, true[s]) for s in (0, 1)], axis=1)}
        if m is not None:
            mean = np.stack([m.lookup(grid, s)[0] for s in (0, 1)])
            rec.log(f"{root}/profile/map", rr.LineStrips3D(
                strips(mean), colors=[[30, 120, 220]], radii=[0.03]), static=True)
            x_map = x + m.frame_error_m(x)
            series["map_m"] = np.stack([m.lookup(x_map, s)[0] for s in (0, 1)], axis=1)
            series["map_std_m"] = np.stack([m.lookup(x_map, s)[1] for s in (0, 1)], axis=1)
        rec.send_columns(f"{root}/bus", indexes=times, columns=rr.Points3D.columns(
            positions=np.c_[x, np.zeros_like(x), np.full_like(x, 0.5)]))
        rec.log(f"{root}/bus", rr.Points3D.from_fields(radii=[0.6], colors=[[220, 60, 40]]),
                static=True)
        for name, v in series.items():
            send_series(rec, f"{root}/series/{name}", times, v,  # NaN: no map data (a gap)
                         [[90, 90, 90], [150, 150, 150]] if name == "true_m" else
                         [[30, 120, 220], [120, 170, 240]], [f"{name} left", f"{name} right"])
        send_series(rec, f"{root}/series/position_m", times, x, [[220, 60, 40]],
                     ["position_m"])
        send_series(rec, f"{root}/series/speed_mps", times, np.asarray(rows["v"]),
                     [[220, 60, 40]], ["speed_mps"])
        wrapped.close()  # sends the episode (stream mode: the file stays open)
        bp = runs_blueprint(wrapped.entities, extra=("obs", "action", "reward/**"),
                            name="the bus")
        rec.send_blueprint(rrb.Blueprint(rrb.Tabs(
            bp.root_container,
            rrb.Horizontal(
                rrb.Spatial3DView(name="the route: true road (grey), map (blue), bus (red)",
                                  origin=f"/{root}", contents=["+ /route/profile/**",
                                                               "+ /route/bus"]),
                rrb.Vertical(*(rrb.TimeSeriesView(name=n, origin="/",
                                                  contents=[f"+ /{root}/series/{n}"])
                               for n in ("true_m", "map_m", "map_std_m", "speed_mps")
                               if n in series or n == "speed_mps"))),
            name="busuq route run"), collapse_panels=False))
        ok = True
    finally:
        close_file_stream(rec, pending, ok=ok)
    return {"path": str(path), "steps": steps, "mass_kg": float(env.core.mass_kg[0]),
            "length_m": r.length_m, "wk_accel_rms_mps2": float(np.sqrt(wk2 / steps)),
            "terminated": bool(term)}


def map_error(route: Any, route_map: Any, *, margin_m: float = 10.0,
              search_m: float = 1.0) -> dict[str, Any]:
    """How far a map's road is from the true road, where a bus reads it.

    A bus at true position ``x`` reads the map at ``x + frame_error_m(x)`` (the map's own
    estimate of its frame, :meth:`~busuq.envs.route_map.RouteMap.frame_error_m`, as the
    env's map preview does, without the localisation error), so map cell ``c`` is compared
    with the true road at ``c - frame_error_m(c)``, taken to the map's shape
    (:meth:`~busuq.envs.route_map.RouteMap.shape`). The map's 0.1 m cells resolve
    wavelengths down to 0.2 m and its shape those below ``detrend_m`` (20 m): at 10-15 m/s
    0.5-50 Hz (at 3 m/s 0.15-15 Hz), which holds the comfort band 0.5-20 Hz. Each track is
    compared along its own line (the rear tracks 0.1075 m inboard). The first and last
    ``margin_m`` of the route are left out (where a run's shape depends on where its data
    ends). The map's frame is the runs' GNSS-like fixes averaged (~1.1 m / sqrt(runs) on a
    1 km route): the one shift of the truth within ``search_m`` (1 cm steps) that fits the
    front tracks best is that frame's residual error, and the error at it is the map's
    height error in its own frame (the map's height and its position are two errors, each
    stated on its own).

    Returns:
        ``{"rms_m": [FL, FR, RL, RR], "front_rms_m", "frame_residual_m",
        "aligned_front_rms_m", "median_std_m", "coverage"}`` (RMS over the covered cells,
        where a bus reads the map; the frame's residual, m, and the front tracks' error at
        it; the median of the std the map states, to set against its error; ``coverage``
        the fraction of cells some run has passed).
    """
    from busuq.envs.route_map import RouteMap, load_route_map
    from busuq.envs.routes import load_route

    r = load_route(route)
    m = route_map if isinstance(route_map, RouteMap) else load_route_map(route_map)
    c = m.x_m
    x = np.clip(c - m.frame_error_m(c), 0.0, r.length_m)
    truth = m.shape(np.concatenate([r.profile(x, "front"), r.profile(x, "rear")], axis=1).T)
    inner = (c >= margin_m) & (c <= m.length_m - margin_m)
    diff = np.asarray(m.mean_m, float) - truth
    ok = np.isfinite(diff) & inner[None, :]
    rms = [float(np.sqrt(np.mean(diff[k, ok[k]] ** 2))) if ok[k].any() else None
           for k in range(4)]
    front = ok[:2]
    std = np.sqrt(np.asarray(m.var_m2, float)[ok])
    # the frame's own error: the one shift of the truth that fits the front tracks best
    best = (np.inf, 0.0)
    for d in np.round(np.arange(-search_m, search_m + 1e-9, 0.01), 2):
        t = m.shape(r.profile(np.clip(x + d, 0.0, r.length_m), "front").T)
        e = np.asarray(m.mean_m[:2], float) - t
        k = np.isfinite(e) & inner[None, :]
        if k.any() and np.mean(e[k] ** 2) < best[0]:
            best = (float(np.mean(e[k] ** 2)), float(d))
    return {"rms_m": rms,
            "front_rms_m": float(np.sqrt(np.mean(diff[:2][front] ** 2))) if front.any()
            else None,
            "frame_residual_m": best[1],
            "aligned_front_rms_m": float(np.sqrt(best[0])) if np.isfinite(best[0]) else None,
            "median_std_m": float(np.median(std)) if std.size else None,
            "coverage": float(np.isfinite(m.mean_m).mean())}
