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

__all__ = ["RUN_LOG_ARRAYS", "RUN_LOG_FORMAT", "RunLog", "build_map", "example_change",
           "load_run_log",
           "read_run_logs", "run_profile", "simulate_runs", "stop_indices", "update_map"]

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
    # long enough for the slowest run of the route
    from busuq.envs.routes import RouteRun

    kw.setdefault("episode_duration_s", float(np.ceil(RouteRun.longest_duration_s(r)) + 1.0))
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
    kw = {k: v for k, v in h["env_kwargs"].items() if k not in ("route", "road", "run")}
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
