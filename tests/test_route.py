"""Routes, runs, the env on a route, and the road each run's sensors give (route memory)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import signal

from busuq.cli import main
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.routes import Route, RouteFeature, RouteRun, load_route, make_route
from busuq.route import load_run_log, run_profile, simulate_runs

ROUTE = make_route(3, length_m=600.0, name="test route")


def test_a_route_is_reproducible_by_seed_and_round_trips_through_its_file(tmp_path):
    again = make_route(3, length_m=600.0, name="test route")
    assert again == ROUTE
    x = np.linspace(-5.0, 605.0, 5001)
    np.testing.assert_array_equal(again.wheel_heights(x), ROUTE.wheel_heights(x))
    other = make_route(4, length_m=600.0)
    assert np.abs(other.wheel_heights(x) - ROUTE.wheel_heights(x)).max() > 1e-3
    path = ROUTE.save(tmp_path / "r.json")
    loaded = load_route(path)
    assert loaded == ROUTE
    np.testing.assert_array_equal(loaded.wheel_heights(x), ROUTE.wheel_heights(x))
    assert json.loads(path.read_text())["kind"] == "busuq.route"
    # its parts: stops at both ends, classes from A to D, features on the road
    assert ROUTE.stops_m[0] == 0.0 and ROUTE.stops_m[-1] == 600.0
    assert {c for _, c in ROUTE.segments} <= {"A", "B", "C", "D"}
    # a change of the road is there and nowhere else
    f = RouteFeature("pothole", 300.0, 0.5, -0.03, "left")
    changed = ROUTE.with_features(add=[f])
    diff = changed.wheel_heights(x) - ROUTE.wheel_heights(x)
    on = (x >= 300.0) & (x <= 300.5)
    assert diff[on, 0].min() < -0.02 and np.all(diff[~on, :2] == 0.0)
    rear_on = (x - ROUTE.wheelbase_m >= 300.0) & (x - ROUTE.wheelbase_m <= 300.5)
    assert diff[rear_on, 2].min() < -0.02 and np.all(diff[~rear_on, 2:] == 0.0)
    assert np.all(diff[:, [1, 3]] == 0.0)  # the right tracks: untouched
    assert changed.with_features(remove=[f]) == ROUTE


@pytest.mark.parametrize("bad, match", [
    ({"segments": ((10.0, "A"),)}, "must start at 0"),
    ({"segments": ((0.0, "Z"),)}, "segments\\[0\\]\\[1\\]='Z'"),
    ({"stops_m": (0.0, 5.0, 600.0)}, "at least 20 m apart"),
    ({"features": (RouteFeature("patch", 599.0, 3.0, 0.005, "left"),)}, "past the route"),
])
def test_a_bad_route_is_refused_by_field(bad, match):
    spec = {**ROUTE.to_dict(), **{k: v for k, v in bad.items()}}
    spec["features"] = [f if isinstance(f, dict) else f.__dict__ for f in spec["features"]]
    with pytest.raises(ValueError, match=match):
        Route.from_dict(spec)


def test_a_run_drives_from_stop_to_stop_and_reports_an_erroneous_position():
    run = RouteRun(ROUTE, 7)
    assert run.x_m[0] == 0.0 and run.x_m[-1] == pytest.approx(600.0, abs=0.01)
    assert np.all(np.diff(run.x_m) > 0)
    v = run.v_mps
    assert v.max() <= 15.0 + 1e-9 and v.min() >= 0.5 - 1e-9
    for s in ROUTE.stops_m:  # it (nearly) stops at each stop
        k = int(np.argmin(np.abs(run.x_m - s)))
        assert v[k] < 1.0
    accel = np.diff(v) / run.dt_s
    assert accel.max() < 1.0 + 1e-6 and accel.min() > -1.3 - 1e-6
    err = run.x_reported_m - run.x_m
    assert 0.3 < np.std(err) < 4.0  # GNSS-like: metres
    lag = int(10.0 / run.dt_s)  # correlated over tens of seconds
    assert np.corrcoef(err[:-lag], err[lag:])[0, 1] > 0.5
    assert RouteRun(ROUTE, 7).x_reported_m.tolist() == run.x_reported_m.tolist()


def test_a_run_crosses_a_speed_bump_at_its_bump_speed():
    bump = RouteFeature("speed_bump", 320.0, 3.7, 0.068, "both")
    route = ROUTE.with_features(add=[bump])
    fast = (14.0, 15.0)
    run = RouteRun(route, 3, cruise_speed_range_mps=fast)
    on = (run.x_m >= 320.0) & (run.x_m - route.wheelbase_m <= 323.7)  # either axle on it
    assert run.v_mps[on].max() <= 4.0 + 0.01  # within the speed table's 5 cm grid
    # braked into it at 1.3 m/s^2 from 14-15 m/s (about 80 m), not before
    assert run.v_mps[(run.x_m > 150.0) & (run.x_m < 200.0)].min() > 13.9
    accel = np.diff(run.v_mps) / run.dt_s
    assert accel.max() < 1.0 + 1e-6 and accel.min() > -1.3 - 1e-6
    free = RouteRun(route, 3, cruise_speed_range_mps=fast, bump_speed_mps=None)
    assert free.v_mps[(free.x_m >= 320.0) & (free.x_m <= 323.7)].min() > 13.9
    with pytest.raises(ValueError, match="bump_speed_mps=0.2 m/s"):
        RouteRun(route, 3, bump_speed_mps=0.2)


def test_a_run_slows_to_its_rough_speed_on_a_poor_road():
    rough = Route.from_dict({**ROUTE.to_dict(), "features": [],
                             "segments": [[0.0, "A"], [250.0, "D"], [400.0, "B"]]})
    run = RouteRun(rough, 3, cruise_speed_range_mps=(14.0, 15.0))
    on = (run.x_m >= 250.0) & (run.x_m - rough.wheelbase_m <= 400.0)
    assert run.v_mps[on].max() <= 7.0 + 0.01
    assert run.v_mps[(run.x_m > 100.0) & (run.x_m < 150.0)].min() > 13.9  # brakes later
    free = RouteRun(rough, 3, cruise_speed_range_mps=(14.0, 15.0), rough_speed_mps=None)
    assert free.v_mps[(free.x_m >= 250.0) & (free.x_m <= 400.0)].min() > 13.9


def test_the_env_drives_a_route_to_its_end():
    env = BusAirSuspensionEnv(road="route", route=ROUTE, episode_duration_s=200.0,
                              preview="lookahead", preview_points=4)
    obs, info = env.reset(seed=1, options={"run": 5})
    run = RouteRun(ROUTE, 5, dt_s=env.dt)
    core = env.core
    np.testing.assert_array_equal(core.road[0, :run.steps + 1], ROUTE.wheel_heights(run.x_m))
    assert info["road_class"] == "route" and info["position_m"] == 0.0
    lay = env.obs_slices
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(np.zeros(4, np.float32))
        steps += 1
        assert not term
        if steps in (10, 500):  # the speed observed is the run's, the preview its road
            np.testing.assert_allclose(obs[lay["speed_mps"]], run.v_mps[steps], rtol=1e-6)
            np.testing.assert_allclose(info["position_m"], run.x_m[steps])
            x = run.x_m[steps] + env.preview_distances_m
            np.testing.assert_allclose(obs[lay["preview_left_m"]], ROUTE.profile(x)[:, 0],
                                       atol=1e-7)
        if trunc:
            break
    assert steps == run.steps  # truncated at the route's end, not at the horizon
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"speed_mps": 10.0})
    with pytest.raises(ValueError, match="needs road='route'"):
        BusAirSuspensionEnv(route=ROUTE)
    with pytest.raises(ValueError, match="a route has its own road"):
        BusAirSuspensionEnv(road="route", route=ROUTE, bump_probability=0.5)
    with pytest.raises(ValueError, match="needs route="):
        BusAirSuspensionEnv(road="route")


def test_a_runs_own_sensors_give_its_road_within_a_fraction_of_a_millimetre(tmp_path):
    log = next(simulate_runs(ROUTE, 1, seed=3))
    path = log.save(tmp_path / "run.npz")
    again = load_run_log(path)
    for k, v in log.arrays.items():
        np.testing.assert_array_equal(again.arrays[k], v)
    prof = run_profile(again)
    truth = ROUTE.wheel_heights(again.truth["position_m"]).T
    b, a = signal.butter(2, [0.5, 20.0], btype="band", fs=100.0)
    err = signal.filtfilt(b, a, prof.road_m - truth, axis=1)
    ref = signal.filtfilt(b, a, truth, axis=1)
    rms = np.sqrt((err**2).mean(axis=1))
    # the as-built sensors (noise, the lag, leaky velocities) on the nonlinear bus
    assert rms.max() < 5e-4 and rms.max() < 0.25 * np.sqrt((ref**2).mean(axis=1)).min()
    assert np.median(prof.std_m) < 2e-3
    # a long route's run lasts past the random road's 600 s horizon: its log still reads
    long = type(again)(header={**again.header, "env_kwargs": {
        **again.header["env_kwargs"], "episode_duration_s": 1796.0}}, arrays=again.arrays,
        truth=again.truth)
    np.testing.assert_array_equal(run_profile(long).road_m, prof.road_m)


def test_route_commands_simulate_build_update_show(tmp_path, capsys):
    runs = tmp_path / "runs"
    assert main(["route", "simulate", "--route", "11", "--length-m", "300", "--runs", "2",
                 "--out", str(runs), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["runs"]) == 2 and (runs / "route.json").is_file()
    map_path = tmp_path / "map.npz"
    assert main(["route", "build", "--runs", str(runs), "--out", str(map_path), "--json"]) == 0
    built = json.loads(capsys.readouterr().out)
    assert built["runs"] == 2 and built["coverage"] > 0.9
    assert main(["route", "update", "--map", str(map_path), "--runs", str(runs)]) == 0
    capsys.readouterr()
    assert main(["route", "show", "--map", str(map_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["runs"] == 4
    assert main(["route", "build", "--runs", str(tmp_path / "none"), "--out",
                 str(map_path)]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert main(["route", "show", "--map", str(runs / "route.json")]) == 2


def _perfect_map(route, dx_m=0.02):
    from busuq.envs.route_map import RouteMap, RunProfile

    x = np.arange(0.0, route.length_m, 0.02)
    m = RouteMap(route.length_m, detrend_m=0.0, dx_m=dx_m)
    m.update(RunProfile(x, route.wheel_heights(x).T, np.full((4, x.size), 1e-4),
                        route.wheelbase_m))
    return m


def test_map_preview_with_a_perfect_map_and_localisation_is_the_look_ahead_preview():
    kw = {"road": "route", "route": ROUTE, "episode_duration_s": 60.0, "preview_points": 5,
          "preview_distance_m": 6.0}
    perfect = _perfect_map(ROUTE)
    env_map = BusAirSuspensionEnv(preview="map", route_map=perfect, map_localisation_std_m=0.0,
                                  **kw)
    env_cam = BusAirSuspensionEnv(preview="lookahead", **kw)
    o_map, _ = env_map.reset(seed=1, options={"run": 2})
    o_cam, _ = env_cam.reset(seed=1, options={"run": 2})
    lay, lay_cam = env_map.obs_slices, env_cam.obs_slices
    # the camera's layout, with the map's std after it
    assert list(lay)[:-2] == list(lay_cam)
    assert list(lay)[-2:] == ["preview_std_left_m", "preview_std_right_m"]
    for _ in range(400):
        for name in ("preview_left_m", "preview_right_m"):
            np.testing.assert_allclose(o_map[lay[name]], o_cam[lay_cam[name]], atol=1e-9)
        np.testing.assert_allclose(o_map[lay["preview_std_left_m"]], 1e-4, rtol=1e-6)
        np.testing.assert_array_equal(o_map[:21], o_cam[:21])
        o_map, *_ = env_map.step(np.zeros(4, np.float32))
        o_cam, *_ = env_cam.step(np.zeros(4, np.float32))
    # with a localisation error the map is read that far off; where it has no data its
    # height is 0 and its std large
    off = BusAirSuspensionEnv(preview="map", route_map=perfect, map_localisation_std_m=0.5,
                              **kw)
    off.reset(seed=1, options={"run": 2})
    err = off.core.speed_preview[0, :, 1:6] - env_map.core.speed_preview[0, :, 1:6]
    assert np.abs(err).max() > 1e-4
    half = _perfect_map(ROUTE.with_features())  # the same road, mapped only up to 300 m
    half.mean_m[:, int(300 / half.dx_m):] = np.nan
    half.var_m2[:, int(300 / half.dx_m):] = np.nan
    late = BusAirSuspensionEnv(preview="map", route_map=half, map_localisation_std_m=0.0, **kw)
    late.reset(seed=1, options={"run": 2})
    x = late.core.route_tables["position_m"][0]
    beyond = x + late.preview_distances_m[0] > 300.5
    table = late.core.speed_preview[0]
    assert np.all(table[beyond, 1] == 0.0) and np.all(table[beyond, 11] == 0.05)


@pytest.mark.parametrize("kw, match", [
    ({"preview": "map"}, "preview='map' and route_map= go together"),
    ({"preview": "lookahead", "route_map": "x.npz"}, "go together"),
    ({"preview": "map", "route_map": "MAP", "preview_noise_std_m": 0.003},
     "the map preview has the map's own"),
    ({"preview": "map", "route_map": "MAP", "map_localisation_std_m": -1.0},
     "map_localisation_std_m=-1.0 m"),
])
def test_map_preview_arguments_are_checked(kw, match, tmp_path):
    from busuq.envs.route_map import RouteMap

    RouteMap(ROUTE.length_m).save(tmp_path / "map.npz")
    if kw.get("route_map") == "MAP":
        kw = {**kw, "route_map": str(tmp_path / "map.npz")}
    with pytest.raises(ValueError, match=match):
        BusAirSuspensionEnv(road="route", route=ROUTE, **kw)
    RouteMap(999.0).save(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="a map of a 999 m route"):
        BusAirSuspensionEnv(road="route", route=ROUTE, preview="map",
                            route_map=str(tmp_path / "other.npz"))


def _rrd(path):
    """``{entity: (static chunks' record batches, timed chunks' record batches)}``."""
    from rerun.chunk import RrdReader

    out: dict = {}
    for chunk in RrdReader(path).stream().to_chunks():
        st, tm = out.setdefault(chunk.entity_path, ([], []))
        (st if chunk.is_static else tm).append(chunk.to_record_batch())
    return out


def test_a_route_run_recording_holds_the_bus_the_true_road_and_the_map(tmp_path, capsys):
    import pyarrow as pa

    from busuq.envs.recording import TIMELINE
    from busuq.envs.route_map import RouteMap, RunProfile
    from busuq.route import ROUTE_ENTITY, record_route_run

    x = np.arange(0.0, ROUTE.length_m, 0.02)  # a map of the true road (one exact run)
    m = RouteMap(ROUTE.length_m)
    m.update(RunProfile(x, ROUTE.wheel_heights(x).T, np.full((4, x.size), 2e-4),
                        ROUTE.wheelbase_m))
    out = tmp_path / "run.rrd"
    res = record_route_run(out, ROUTE, policy="clipped_preview_lqr", preview="map",
                           route_map=m, seed=4)
    assert res["steps"] > 1000 and not res["terminated"]
    ents = _rrd(out)
    assert {f"/{ROUTE_ENTITY}/profile/true", f"/{ROUTE_ENTITY}/profile/map",
            f"/{ROUTE_ENTITY}/bus"} <= set(ents)
    assert any(e.startswith("/episodes/0000_m") for e in ents)  # the bus's own subtree

    def series(name):
        ts, vs = [], []
        for rb in ents[f"/{ROUTE_ENTITY}/series/{name}"][1]:
            ts.append(rb.column(TIMELINE).cast(pa.int64()).to_numpy())
            vs.append(np.array(rb.column("Scalars:scalars").to_pylist(), float))
        order = np.argsort(np.concatenate(ts))
        return np.concatenate(vs)[order]

    pos = series("position_m")[:, 0]
    assert pos[0] == 0.0 and pos[-1] == pytest.approx(ROUTE.length_m, abs=0.05)
    true, on_map = series("true_m"), series("map_m")
    inner = (pos > 30.0) & (pos < ROUTE.length_m - 30.0)
    # the map holds the true road's shape: what it shows under the wheels is the truth's
    err = on_map[inner] - true[inner]
    assert np.sqrt(np.nanmean(err**2)) < 0.2 * np.sqrt(np.mean(true[inner] ** 2))
    assert np.all(series("map_std_m")[inner] < 1e-3)
    # the episode's 3D road lies along the bus's travel, not at one speed
    rb = next(r for e, (st, _) in ents.items() if e.endswith("/road") for r in st
              if "LineStrips3D:strips" in r.schema.names)
    strips = rb.column("LineStrips3D:strips").to_pylist()[-1]
    fl = np.array(strips[0], float)
    np.testing.assert_allclose(fl[:, 0] - fl[0, 0], pos, atol=1e-6)
    with pytest.raises(ValueError, match="needs route_map"):
        record_route_run(tmp_path / "x.rrd", ROUTE, preview="map")
    assert main(["route", "record", "--route", "3", "--length-m", "600", "--out",
                 str(tmp_path / "cli.rrd"), "--seed", "4", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["steps"] > 1000 and (tmp_path / "cli.rrd").is_file()


def test_map_error_is_zero_for_the_true_road_and_tells_a_frame_shift_apart():
    from busuq.envs.route_map import RouteMap, RunProfile
    from busuq.route import map_error

    x = np.arange(0.0, ROUTE.length_m, 0.02)
    q = ROUTE.wheel_heights(x).T
    exact = RouteMap(ROUTE.length_m)
    exact.update(RunProfile(x, q, np.full(q.shape, 2e-4), ROUTE.wheelbase_m))
    e = map_error(ROUTE, exact)
    assert e["front_rms_m"] < 2e-5 and max(e["rms_m"]) < 1e-4  # the cells' interpolation
    assert e["frame_residual_m"] == 0.0 and e["coverage"] > 0.95
    shifted = RouteMap(ROUTE.length_m)  # the run placed 0.3 m ahead of where it was
    shifted.update(RunProfile(x + 0.3, q, np.full(q.shape, 2e-4), ROUTE.wheelbase_m))
    s = map_error(ROUTE, shifted)
    assert s["frame_residual_m"] == pytest.approx(-0.3, abs=0.011)
    assert s["aligned_front_rms_m"] < 2e-5 and s["front_rms_m"] > 1e-3  # the shift's error
    assert s["median_std_m"] == pytest.approx(2e-4, rel=0.01)
