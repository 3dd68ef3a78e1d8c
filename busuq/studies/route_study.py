"""The route memory's study: how much of a preview camera's comfort a fleet's map gives a bus.

:func:`route_study` (``busuq evaluate --study route``) lets a fleet build the map of one
route and measures, run by run, what the map is worth to a bus without a camera:

1. **The fleet maps the route.** Buses of the fleet (their masses from the real
   distribution, as built, the mass estimate's 190 kg error; ``fleet_policy``, default
   passive) drive the route ``runs`` times (:func:`busuq.route.simulate_runs`); each run's
   road comes from its own sensors and its position from its own odometry and GNSS-like fix
   (:func:`busuq.route.run_profile`), and is fused into the map in turn
   (:class:`busuq.envs.route_map.RouteMap`). The map after run ``k`` is kept
   (``maps/map_KKK.npz``).
2. **The next buses ride on it.** ``eval_runs`` other buses (fresh masses, speeds,
   localisation errors and sensor noise: the same buses for every row, so every comparison
   is paired) drive the route as built with, per action mode (:data:`ROUTE_MODES`):

   - ``baseline``: the mode's classical law without preview (SH-ADD, semi-active; the LQG
     designed as built, active), the reference every gain is stated over;
   - ``no_preview``: the preview law without preview (the clipped LQR / the LQR), which
     isolates what the preview itself is worth;
   - ``camera``: the preview law on the as-built camera (``preview="lookahead"``, 4.5-15 m,
     3 mm, 50 ms; :data:`CAMERA`);
   - ``map``: the preview law on the map after ``k`` runs (``preview="map"``, 15 m ahead
     at 0.25 m: :data:`MAP_PREVIEW`), for each ``k`` of ``curve_runs``;
   - ``passive``: the reference every W_k change is taken against.

   The preview laws are designed for the bus as built and read the full state (the
   privileged :class:`~busuq.controllers.lq.ClippedPreviewLQR` and
   :class:`~busuq.controllers.lq.PreviewLQR`): the same law on the camera and on the map,
   so the map's share of the camera's gain is the previews' difference alone.
3. **The road changes.** After the ``runs`` runs the road changes
   (:func:`busuq.route.example_change`: a 30 mm pothole mid-route, a 6 mm patch 15 m after
   a stop, a manhole cover removed); ``change_runs`` more fleet runs on the changed road are
   fused in turn, and after each (and before the first: the stale map) the evaluation
   buses ride the changed road on the map. The stretch of each change (from 5 m before it
   to 10 m past the rear axle's crossing) is also scored on its own.
4. **The map against the truth**: after each map state, :func:`busuq.route.map_error` (the
   map's road where a bus reads it against the true road, RMS, and the std the map states
   there).

Comfort is the W_k RMS of each run (ISO 2631-1, as the env weights it), over the whole run
and over the steps in each speed band of :data:`SPEED_BANDS` (``slow`` 3-8 m/s, ``fast``
8-20 m/s); a row's change is ``mean(row) / mean(passive) - 1`` over the evaluation runs and
a gain is a difference of changes in points (positive: better), each with its paired BCa
bootstrap interval over the evaluation runs (one generator per statistic, seeded from
``bootstrap_seed`` and the statistic's name). ``map_gain_fraction`` is the map's gain over
the baseline after the last run divided by the camera's; ``map_gain_fraction_same_law`` the
same over the preview law without preview (what the preview alone buys).

Every rollout is cached in ``out/rollouts/`` (strict JSON, written atomically) with the run
logs (``out/runs/``) and the maps (``out/maps/``): a killed study resumes where it stopped;
a study with other settings or from other code (the sha256 of every busuq source, as the
benchmark's run cache) in the same folder is refused (``resume=False`` starts it
again). Outputs: ``route_study.json``, ``route_study.md`` and ``learning_curve.png``,
written together at the end.
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
import sys
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.route import MAP_PREVIEW as _ROUTE_MAP_PREVIEW
from busuq.utils.atomic import jsonable, write_files, write_json
from busuq.utils.validation import check_count, check_number

__all__ = ["CAMERA", "DEFAULT_CURVE_RUNS", "MAP_PREVIEW", "ROUTE_FILES", "ROUTE_MODES",
           "SPEED_BANDS", "RouteRows", "check_arguments", "route_study", "write_report"]

#: The output files, written together at the end.
ROUTE_FILES = ("route_study.json", "route_study.md", "learning_curve.png")
#: The speed bands of the comfort figures, m/s (3-8 m/s, where a city bus spends much of
#: its time and the learned camera policies of the ideal bus do not run, and 8-20 m/s).
SPEED_BANDS: dict[str, tuple[float, float]] = {"slow": (3.0, 8.0), "fast": (8.0, 20.0)}
#: The as-built camera of the ``camera`` rows (the profile's window, noise and latency).
CAMERA: dict[str, Any] = {"preview": "lookahead", "preview_points": 10}
#: The map preview of the ``map`` rows (:data:`busuq.route.MAP_PREVIEW`).
MAP_PREVIEW: dict[str, Any] = _ROUTE_MAP_PREVIEW
#: The map states of the learning curve (those up to ``runs``, and ``runs`` itself).
DEFAULT_CURVE_RUNS = (1, 2, 3, 5, 10, 15, 20)
#: The stretch scored around each change: from this far before it, m ...
STRETCH_BEFORE_M = 5.0
#: ... to this far past the rear axle's crossing of its end, m.
STRETCH_AFTER_M = 10.0
#: Reset seeds: the fleet's map-building runs, the evaluation buses, the runs on the changed
#: road (``base + 10,000 seed + i``; no busuq recipe or weight was tuned on any of them).
_SEED_BASES = {"build": 3_000_000, "eval": 4_000_000, "change": 5_000_000}


@dataclass(frozen=True)
class RouteRows:
    """The controllers of one action mode's rows (module docstring)."""

    baseline: str
    no_preview: str
    preview_law: str


#: The rows of each action mode.
ROUTE_MODES: dict[str, RouteRows] = {
    "semi_active": RouteRows("sh_add", "clipped_lqr", "clipped_preview_lqr"),
    "active": RouteRows("lqg", "lqr", "preview_lqr"),
}


def check_arguments(*, route: Any = 16, length_m: float = 1000.0, runs: int = 20,
                    eval_runs: int = 8, change_runs: int = 5,
                    curve_runs: Sequence[int] | None = None, seed: int = 0,
                    modes: Sequence[str] = tuple(ROUTE_MODES), fleet_policy: str = "passive",
                    n_resamples: int = 10_000) -> tuple[Any, list[int]]:
    """Check :func:`route_study`'s arguments (a ValueError naming the first bad one);
    returns the route and the learning curve's map states."""
    from busuq.controllers import CONTROLLERS
    from busuq.envs.routes import load_route, make_route

    check_count("runs", runs, 1, 1000)
    check_count("eval_runs", eval_runs, 2, 1000)
    check_count("change_runs", change_runs, 0, 100)
    check_count("seed", seed, 0, 10_000)
    check_count("n_resamples", n_resamples, 100)
    bad = [m for m in modes if m not in ROUTE_MODES]
    if bad or not modes or len(set(modes)) != len(modes):
        raise ValueError(f"modes={list(modes)!r}: one or more of {sorted(ROUTE_MODES)}, "
                         "each once")
    if fleet_policy not in CONTROLLERS:
        raise ValueError(f"fleet_policy={fleet_policy!r} is not one of the controllers "
                         f"{sorted(CONTROLLERS)}")
    for k in curve_runs or ():
        check_count("curve_runs entry", k, 1, runs)
    if isinstance(route, (int, np.integer)) and not isinstance(route, bool):
        check_number("length_m", length_m, "m", 100.0, 100_000.0)
        r = make_route(int(route), length_m=float(length_m))
    else:  # a route file or a Route has its own length
        r = load_route(route)
    curve = sorted({k for k in (DEFAULT_CURVE_RUNS if curve_runs is None else curve_runs)
                    if k <= runs} | {runs})
    return r, curve


def _env_kwargs(route: Any, mode: str, preview: dict[str, Any] | None,
                full_state: bool) -> dict[str, Any]:
    from busuq.route import route_duration_s

    kw: dict[str, Any] = {"road": "route", "route": route, "realism": "as_built",
                          "action_mode": mode, "episode_duration_s": route_duration_s(route)}
    if full_state:
        kw["observe_full_state"] = True
    if preview:
        kw.update(preview)
    return kw


def _stretches(route: Any, spans: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """The front axle's positions scored for each change ``(start, end)``."""
    return [(a - STRETCH_BEFORE_M, b + route.wheelbase_m + STRETCH_AFTER_M) for a, b in spans]


def _rollout(controller: str, options: dict[str, Any], env_kwargs: dict[str, Any],
             seeds: Sequence[int], stretches: Sequence[tuple[float, float]]) -> dict[str, Any]:
    """The evaluation buses on the route with ``controller``: per run, the W_k sums of
    squares and step counts over the run, each speed band and the change stretches."""
    from busuq.controllers import make_controller
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv
    from busuq.evaluation import one_torch_thread

    n = len(seeds)
    venv = BusAirSuspensionVectorEnv(n, **env_kwargs)
    ctl = make_controller(controller, venv, **options)
    keys = ("all", *SPEED_BANDS, "stretch")
    wk2 = {k: np.zeros(n) for k in keys}
    steps = {k: np.zeros(n) for k in keys}
    terminated = np.zeros(n, dtype=bool)
    with one_torch_thread():
        obs, info = venv.reset(seed=[int(s) for s in seeds])
        alive = np.ones(n, dtype=bool)
        first = np.ones(n, dtype=bool)
        ended = np.zeros(n, dtype=bool)
        while alive.any():
            act, _ = ctl.predict(obs, episode_start=first, deterministic=True)
            obs, _, term, trunc, info = venv.step(np.asarray(act, np.float32))
            w2 = np.asarray(info["wk_accel_mps2"], float) ** 2
            if not np.all(np.isfinite(w2[alive])):
                raise FloatingPointError(f"{controller}: the W_k acceleration of a run on "
                                         "the route is not finite (the simulation diverged)")
            v = np.asarray(info["speed_mps"], float)
            x = np.asarray(info["position_m"], float)
            masks = {"all": alive}
            for band, (lo, hi) in SPEED_BANDS.items():
                masks[band] = alive & (v >= lo) & (v < hi)
            on = np.zeros(n, dtype=bool)
            for a, b in stretches:
                on |= (x >= a) & (x <= b)
            masks["stretch"] = alive & on
            for k, m in masks.items():
                wk2[k] += np.where(m, w2, 0.0)
                steps[k] += m
            terminated |= alive & term
            alive &= ~(term | trunc)
            first, ended = ended, term | trunc
    return {"seeds": [int(s) for s in seeds], "terminated": terminated.tolist(),
            "wk2": {k: a.tolist() for k, a in wk2.items()},
            "steps": {k: a.astype(int).tolist() for k, a in steps.items()}}


def _rms(roll: dict[str, Any], key: str) -> NDArray[np.float64]:
    s = np.asarray(roll["steps"][key], float)
    return np.sqrt(np.asarray(roll["wk2"][key], float) / np.maximum(s, 1.0))


class _Cache:
    """The study folder's rollouts, run logs and maps, for one set of settings."""

    def __init__(self, out: Path, settings: dict[str, Any], resume: bool) -> None:
        self.out = out
        self.key = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()
        cfg = out / "study_settings.json"
        if cfg.is_file() and resume:
            old = json.loads(cfg.read_text())
            if old.get("key") != self.key:
                theirs = old.get("settings", {})
                differ = sorted(k for k in set(theirs) | set(settings)
                                if theirs.get(k) != jsonable(settings.get(k)))
                raise ValueError(f"{str(out)!r} holds a route study with other settings "
                                 f"({', '.join(differ) or 'its key'}; 'code': another "
                                 "busuq); use another folder, or --no-resume to start this "
                                 "one again")
        elif not resume:
            for sub in ("rollouts", "runs", "maps"):
                shutil.rmtree(out / sub, ignore_errors=True)
        out.mkdir(parents=True, exist_ok=True)
        write_json(cfg, {"key": self.key, "settings": settings})

    def rollout(self, name: str, compute: Any) -> dict[str, Any]:
        p = self.out / "rollouts" / f"{name}.json"
        if p.is_file():
            return json.loads(p.read_text())
        res = compute()
        p.parent.mkdir(parents=True, exist_ok=True)
        write_json(p, jsonable(res))
        return res


def _fleet_logs(cache: _Cache, route: Any, runs: int, seed0: int, policy: str,
                folder: str, changed: Any = None) -> list[Any]:
    from busuq.route import load_run_log, simulate_runs

    d = cache.out / "runs" / folder
    d.mkdir(parents=True, exist_ok=True)
    paths = [d / f"run_{seed0 + i:08d}.npz" for i in range(runs)]
    todo = [i for i, p in enumerate(paths) if not p.is_file()]
    for i in todo:  # each run from its own seed: the same log whichever were cached
        log = next(simulate_runs(route, 1, seed=seed0 + i, policy=policy,
                                 route_change=changed))
        log.save(paths[i])
    return [load_run_log(p) for p in paths]


def _maps(cache: _Cache, route: Any, logs: Sequence[Any], keep: Sequence[int]) -> dict[int, str]:
    """Fuse ``logs`` in turn; the map after ``k`` runs for each ``k`` of ``keep`` (files
    ``maps/map_KKK.npz``)."""
    from busuq.envs.route_map import RouteMap
    from busuq.route import run_profile

    d = cache.out / "maps"
    d.mkdir(parents=True, exist_ok=True)
    paths = {k: d / f"map_{k:03d}.npz" for k in keep}
    if not all(p.is_file() for p in paths.values()):
        m = RouteMap(route.length_m)
        for k, log in enumerate(logs, start=1):
            m.update(run_profile(log))
            if k in paths:
                m.save(paths[k])
    return {k: str(p) for k, p in paths.items()}


def _interval_points(iv: Any) -> dict[str, float]:
    return {k: 100.0 * v for k, v in iv.to_dict().items()}


def _rng(bootstrap_seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([bootstrap_seed,
                                                         zlib.crc32(name.encode())]))


class _Stats:
    """Changes and gains of rollouts against passive on the same runs."""

    def __init__(self, passive: dict[str, Any], n_resamples: int, bootstrap_seed: int,
                 label: str) -> None:
        self.passive = passive
        self.n = n_resamples
        self.seed = bootstrap_seed
        self.label = label

    def _pair(self, key: str, *rolls: dict[str, Any]) -> tuple[NDArray, ...]:
        ok = np.asarray(self.passive["steps"][key]) > 0
        for r in rolls:
            ok &= np.asarray(r["steps"][key]) > 0
        if ok.sum() < 2:
            raise ValueError(f"{self.label}: fewer than 2 evaluation runs have steps in "
                             f"{key!r}; drive longer routes or more runs")
        return tuple(_rms(r, key)[ok] for r in (self.passive, *rolls))

    def change(self, roll: dict[str, Any], key: str, name: str) -> dict[str, float]:
        from busuq.intervals import paired_change_interval

        ref, x = self._pair(key, roll)
        return _interval_points(paired_change_interval(
            x, ref, rng=_rng(self.seed, f"{self.label}/{key}/{name}"), n_resamples=self.n))

    def gain(self, roll: dict[str, Any], over: dict[str, Any], key: str,
             name: str) -> dict[str, float]:
        """``change(over) - change(roll)``, points (positive: ``roll`` better)."""
        from busuq.intervals import paired_gap_interval

        ref, x, base = self._pair(key, roll, over)
        return _interval_points(paired_gap_interval(
            x, ref, base, ref, rng=_rng(self.seed, f"{self.label}/{key}/{name}"),
            n_resamples=self.n))


def _fraction(num: dict[str, float], den: dict[str, float]) -> float | None:
    return None if abs(den["value"]) < 1e-9 else float(num["value"] / den["value"])


def _band_summary(st: _Stats, rows: dict[str, Any], maps: dict[int, Any],
                  key: str) -> dict[str, Any]:
    base, nop, cam = rows["baseline"], rows["no_preview"], rows["camera"]
    out: dict[str, Any] = {
        "wk_change_percent": {name: st.change(rows[name], key, name)
                              for name in ("baseline", "no_preview", "camera")},
        "camera_gain_points": st.gain(cam, base, key, "camera/baseline"),
        "camera_gain_over_no_preview_points": st.gain(cam, nop, key, "camera/no_preview"),
        "map_runs": sorted(maps),
        "map_wk_change_percent": [st.change(maps[k], key, f"map{k}") for k in sorted(maps)],
        "map_gain_points": [st.gain(maps[k], base, key, f"map{k}/baseline")
                            for k in sorted(maps)],
        "map_gain_over_no_preview_points": [st.gain(maps[k], nop, key, f"map{k}/no_preview")
                                            for k in sorted(maps)],
    }
    out["map_gain_fraction"] = _fraction(out["map_gain_points"][-1],
                                         out["camera_gain_points"])
    out["map_gain_fraction_same_law"] = _fraction(out["map_gain_over_no_preview_points"][-1],
                                                  out["camera_gain_over_no_preview_points"])
    return out


def route_study(out_dir: str | Path, *, route: Any = 16, length_m: float = 1000.0,
                runs: int = 20, eval_runs: int = 8, change_runs: int = 5,
                curve_runs: Sequence[int] | None = None, seed: int = 0,
                modes: Sequence[str] = tuple(ROUTE_MODES), fleet_policy: str = "passive",
                n_resamples: int = 10_000, bootstrap_seed: int = 0, resume: bool = True,
                progress: bool = False, command: str | None = None) -> dict[str, Any]:
    """Run the route study (module docstring) into ``out_dir``; returns its JSON object.

    Args:
        out_dir: the output folder (made; its ``rollouts/``, ``runs/``, ``maps/`` resume a
            killed study).
        route: a route seed (generated ``length_m`` long), a route file or a
            :class:`~busuq.envs.routes.Route`. The default, seed 16, was used to tune
            nothing (the map was tuned on seeds 5, 8, 12 and 14).
        length_m: the generated route's length, m (100-100,000; ignored for a file).
        runs: the fleet's runs on the unchanged road (1-1,000).
        eval_runs: the evaluation buses (2-1,000).
        change_runs: the fleet's runs on the changed road (0: no road change).
        curve_runs: the map states of the learning curve (default :data:`DEFAULT_CURVE_RUNS`
            up to ``runs``; ``runs`` is always one).
        seed: the study's seed index (every run's reset seed, module docstring).
        modes: the action modes (keys of :data:`ROUTE_MODES`).
        fleet_policy: the controller the map-building fleet drives with.
        n_resamples, bootstrap_seed: the bootstrap intervals'.
        resume: reuse the folder's rollouts, runs and maps (settings must match).
        progress: a progress line per rollout on stderr.
        command: the command line, for the report.

    Raises:
        ValueError: a bad argument (named, before any work), or the folder holds a study
            with other settings.
    """
    from busuq.route import example_change

    r, curve = check_arguments(route=route, length_m=length_m, runs=runs,
                               eval_runs=eval_runs, change_runs=change_runs,
                               curve_runs=curve_runs, seed=seed, modes=modes,
                               fleet_policy=fleet_policy, n_resamples=n_resamples)
    out = Path(out_dir)
    from busuq.studies.benchmark import _code_hash

    settings = {"code": _code_hash(), "route": r.to_dict(), "runs": runs, "eval_runs": eval_runs,
                "change_runs": change_runs, "curve_runs": curve, "seed": seed,
                "modes": list(modes), "fleet_policy": fleet_policy,
                "camera": CAMERA, "map_preview": MAP_PREVIEW, "bands": SPEED_BANDS}
    cache = _Cache(out, settings, resume)
    t0 = time.perf_counter()

    def say(text: str) -> None:
        if progress:
            print(f"[route study {time.perf_counter() - t0:6.0f} s] {text}", file=sys.stderr,
                  flush=True)

    seeds = {k: b + 10_000 * seed for k, b in _SEED_BASES.items()}
    eval_seeds = [seeds["eval"] + j for j in range(eval_runs)]
    changed, spans = example_change(r)
    say(f"the fleet drives {r.length_m:g} m {runs} times"
        + (f", then the changed road {change_runs} times" if change_runs else ""))
    logs = _fleet_logs(cache, r, runs, seeds["build"], fleet_policy, "same")
    if change_runs:
        logs += _fleet_logs(cache, r, change_runs, seeds["change"], fleet_policy, "changed",
                            changed)
    after = list(range(runs, runs + change_runs + 1)) if change_runs else []
    say("the map, run by run")
    paths = _maps(cache, r, logs, sorted(set(curve) | set(after)))
    maps_same = {k: paths[k] for k in curve}
    maps_changed = {k - runs: paths[k] for k in after}
    from busuq.route import map_error

    errors = {"same": {str(k): map_error(r, p) for k, p in maps_same.items()},
              "changed": {str(j): map_error(changed, p) for j, p in maps_changed.items()}}
    roads = {"same": (r, []), **({"changed": (changed, spans)} if change_runs else {})}
    result: dict[str, Any] = {
        "study": "route", "route": r.name or f"route seed {r.seed}", "length_m": r.length_m,
        "runs": runs, "eval_runs": eval_runs, "change_runs": change_runs,
        "eval_seeds": eval_seeds, "fleet_policy": fleet_policy, "bands": SPEED_BANDS,
        "changes": [list(s) for s in spans] if change_runs else [],
        "maps": {"same": {str(k): Path(p).name for k, p in maps_same.items()},
                 "changed": {str(k): Path(p).name for k, p in maps_changed.items()}},
        "map_error": errors,
    }
    for mode in modes:
        rows_def = ROUTE_MODES[mode]
        rolls: dict[str, dict[str, Any]] = {}
        for road, (rt, sp) in roads.items():
            stretch = _stretches(rt, sp)
            plan = {
                "passive": ("passive", {}, None, False),
                "baseline": (rows_def.baseline, {}, None, False),
                "no_preview": (rows_def.no_preview, {}, None, True),
                "camera": (rows_def.preview_law, {"preview": "lookahead"}, CAMERA, True),
            }
            maps = maps_same if road == "same" else maps_changed
            for k, path in maps.items():
                plan[f"map{k}"] = (rows_def.preview_law, {"preview": "map"},
                                   {**MAP_PREVIEW, "route_map": path}, True)
            for name, (ctl, opts, pv, full) in plan.items():
                key = f"{mode}-{road}-{name}"
                say(f"{key}: {ctl} on {eval_runs} buses")
                rolls[f"{road}/{name}"] = cache.rollout(key, functools.partial(
                    _rollout, ctl, opts, _env_kwargs(rt, mode, pv, full), eval_seeds,
                    stretch))
        result[mode] = _mode_result(mode, rows_def, rolls, maps_same, maps_changed,
                                    n_resamples, bootstrap_seed)
    result["wall_s"] = time.perf_counter() - t0
    result["command"] = command
    write_report(out, result)
    return jsonable(result)


def _mode_result(mode: str, rows_def: RouteRows, rolls: dict[str, Any],
                 maps_same: dict[int, str], maps_changed: dict[int, str], n_resamples: int,
                 bootstrap_seed: int) -> dict[str, Any]:
    same = {k.split("/", 1)[1]: v for k, v in rolls.items() if k.startswith("same/")}
    st = _Stats(same["passive"], n_resamples, bootstrap_seed, f"{mode}/same")
    maps = {k: same[f"map{k}"] for k in maps_same}
    res: dict[str, Any] = {"baseline": rows_def.baseline, "no_preview": rows_def.no_preview,
                           "preview_law": rows_def.preview_law,
                           "terminations": {k: int(sum(v["terminated"]))
                                            for k, v in same.items()}}
    res.update(_band_summary(st, same, maps, "all"))
    for band in SPEED_BANDS:
        res[band] = _band_summary(st, same, maps, band)
    if maps_changed:
        ch = {k.split("/", 1)[1]: v for k, v in rolls.items() if k.startswith("changed/")}
        sc = _Stats(ch["passive"], n_resamples, bootstrap_seed, f"{mode}/changed")
        last_same = st.change(maps[max(maps)], "all", f"map{max(maps)}")
        after = sorted(maps_changed)
        chg = [sc.change(ch[f"map{j}"], "all", f"map{j}") for j in after]
        behind = [c["value"] - last_same["value"] for c in chg]
        recovered = next((j for j, b in zip(after, behind, strict=True) if b <= 1.0), None)
        stretch_map = [sc.gain(ch[f"map{j}"], ch["no_preview"], "stretch",
                               f"stretch/map{j}/no_preview") for j in after]
        res["change"] = {
            "runs_after_change": after,
            "wk_change_percent": chg,
            "wk_change_unchanged_road_percent": last_same,
            "points_behind_unchanged_road": behind,
            "runs_to_recover": recovered,
            "stretch": {
                "wk_change_percent": {
                    "no_preview": sc.change(ch["no_preview"], "stretch", "stretch/no_preview"),
                    "camera": sc.change(ch["camera"], "stretch", "stretch/camera"),
                    "map": [sc.change(ch[f"map{j}"], "stretch", f"stretch/map{j}")
                            for j in after]},
                "map_gain_over_no_preview_points": stretch_map,
                "never_worse_than_no_preview": bool(all(g["value"] >= 0.0
                                                        for g in stretch_map)),
            },
        }
    return res


def write_report(out: str | Path, result: dict[str, Any]) -> list[str]:
    """Write ``route_study.json``, ``route_study.md`` and ``learning_curve.png`` of a
    study's result into ``out``, together (the report of a finished study again, from its
    JSON: ``write_report(out, json.load(open(out / "route_study.json")))``)."""
    out = Path(out)

    def plot(path: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig = plot_learning_curve(result, plt)
        fig.savefig(path, dpi=110)
        plt.close(fig)

    return write_files(out, {
        "route_study.json": lambda p: p.write_text(json.dumps(jsonable(result), indent=2,
                                                              allow_nan=False) + "\n"),
        "route_study.md": lambda p: p.write_text(route_markdown(result)),
        "learning_curve.png": plot,
    })


def plot_learning_curve(result: dict[str, Any], plt: Any) -> Any:
    """The map's gain over the baseline per fleet run against the camera's, per mode and
    speed band (a matplotlib figure)."""
    modes = [m for m in ROUTE_MODES if m in result]
    fig, axes = plt.subplots(1, len(modes), figsize=(6.2 * len(modes), 4.2), squeeze=False)
    for ax, mode in zip(axes[0], modes, strict=True):
        res = result[mode]
        for key, colour in (("all", "C0"), ("slow", "C1"), ("fast", "C2")):
            band = res if key == "all" else res[key]
            k = band["map_runs"]
            g = band["map_gain_points"]
            v = [x["value"] for x in g]
            ax.plot(k, v, "o-", color=colour, label=f"map, {_band_label(key)}")
            ax.fill_between(k, [x["low"] for x in g], [x["high"] for x in g], color=colour,
                            alpha=0.15)
            ax.axhline(band["camera_gain_points"]["value"], color=colour, ls="--", lw=1,
                       label=f"camera, {_band_label(key)}")
        ax.set_xlabel("fleet runs fused into the map")
        ax.set_ylabel(f"W_k gain over {res['baseline']} (points)")
        ax.set_title(f"{mode}: {res['preview_law']} on the map vs the camera")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _band_label(key: str) -> str:
    if key == "all":
        return "whole run"
    lo, hi = SPEED_BANDS[key]
    return f"{lo:g}-{hi:g} m/s"


def _iv(d: dict[str, float], unit: str = "") -> str:
    return f"{d['value']:+.1f}{unit} [{d['low']:+.1f}, {d['high']:+.1f}]"


def route_markdown(result: dict[str, Any]) -> str:
    """The study's report."""
    lines = [f"# Route study: {result['route']}, {result['length_m']:g} m", ""]
    if result.get("command"):
        lines += [f"Regenerate: `{result['command']}`", ""]
    lines += [
        f"The fleet ({result['fleet_policy']}, as built) maps the route in {result['runs']} "
        f"runs; {result['eval_runs']} other buses (reset seeds {result['eval_seeds'][0]}.."
        f"{result['eval_seeds'][-1]}, the same for every row) ride it as built. W_k change "
        "against passive on the same runs (%), gains in points over the row named "
        "(positive: better), 95 % paired BCa intervals over the evaluation runs. The "
        "preview law is the same on the camera and on the map (busuq.studies.route_study).",
        ""]
    err = result.get("map_error", {})
    if err.get("same"):
        ks = list(err["same"])
        lines += ["## The map's road against the true road", "",
                  "Where a bus reads it (the true road at each cell moved by the map's own "
                  "frame estimate, taken to the map's shape; busuq.route.map_error), RMS "
                  "over the route, mm:", "",
                  "| runs fused | " + " | ".join(ks) + " |", "|---|" + "---|" * len(ks),
                  "| front tracks (the preview's) | " + " | ".join(
                      f"{1e3 * err['same'][k]['front_rms_m']:.2f}" for k in ks) + " |",
                  "| ... in the map's own frame (its residual shift taken out) | " + " | ".join(
                      f"{1e3 * err['same'][k]['aligned_front_rms_m']:.2f}" for k in ks) + " |",
                  "| the frame's residual shift (m) | " + " | ".join(
                      f"{err['same'][k]['frame_residual_m']:+.2f}" for k in ks) + " |",
                  "| the std the map states (median) | " + " | ".join(
                      f"{1e3 * err['same'][k]['median_std_m']:.2f}" for k in ks) + " |", ""]
        if err.get("changed"):
            js = list(err["changed"])
            lines += ["After the road change (runs on the changed road fused):", "",
                      "| runs after the change | " + " | ".join(js) + " |",
                      "|---|" + "---|" * len(js),
                      "| front tracks | " + " | ".join(
                          f"{1e3 * err['changed'][j]['front_rms_m']:.2f}" for j in js) + " |",
                      ""]
    for mode in (m for m in ROUTE_MODES if m in result):
        res = result[mode]
        lines += [f"## {mode}: {res['preview_law']} (no preview: {res['no_preview']}; "
                  f"baseline {res['baseline']})", ""]
        lines += ["| band | baseline (%) | no preview (%) | camera (%) | map after the last "
                  "run (%) | camera gain over baseline | map gain over baseline | map / "
                  "camera | map / camera, same law |", "|---|---|---|---|---|---|---|---|---|"]
        for key in ("all", *SPEED_BANDS):
            b = res if key == "all" else res[key]
            w = b["wk_change_percent"]
            frac = b["map_gain_fraction"]
            same = b["map_gain_fraction_same_law"]
            lines.append(
                f"| {_band_label(key)} | {_iv(w['baseline'])} | {_iv(w['no_preview'])} | "
                f"{_iv(w['camera'])} | {_iv(b['map_wk_change_percent'][-1])} | "
                f"{_iv(b['camera_gain_points'])} | {_iv(b['map_gain_points'][-1])} | "
                f"{'-' if frac is None else f'{100 * frac:.0f} %'} | "
                f"{'-' if same is None else f'{100 * same:.0f} %'} |")
        lines += ["", "Learning curve (map gain over the baseline, points, whole run):", "",
                  "| runs fused | " + " | ".join(str(k) for k in res["map_runs"]) + " |",
                  "|---|" + "---|" * len(res["map_runs"]),
                  "| gain | " + " | ".join(f"{g['value']:+.1f}" for g in res["map_gain_points"])
                  + " |", ""]
        if "change" in res:
            c = res["change"]
            lines += ["After the road change (runs on the changed road fused; 0: the stale "
                      "map):", "",
                      "| runs after the change | " + " | ".join(
                          str(j) for j in c["runs_after_change"]) + " |",
                      "|---|" + "---|" * len(c["runs_after_change"]),
                      "| W_k change, whole run (%) | " + " | ".join(
                          f"{x['value']:+.1f}" for x in c["wk_change_percent"]) + " |",
                      "| points behind the unchanged road | " + " | ".join(
                          f"{x:+.1f}" for x in c["points_behind_unchanged_road"]) + " |",
                      "| map gain over no preview on the changed stretches (points) | "
                      + " | ".join(_iv(x) for x in c["stretch"][
                          "map_gain_over_no_preview_points"]) + " |", "",
                      f"Back within 1 point of the unchanged road after "
                      f"{c['runs_to_recover']} run(s); never worse than no preview on the "
                      f"stretches: {c['stretch']['never_worse_than_no_preview']}.", ""]
        lines += [f"Terminations: {res['terminations']}.", ""]
    lines += ["![learning curve](learning_curve.png)", ""]
    return "\n".join(lines)
