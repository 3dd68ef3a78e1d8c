"""The route map: fusion, alignment, change detection, the file.

Runs are the route's true road under each wheel plus a smooth estimation error (2 Hz
low-passed noise of a given std, as a road estimate's error is) at positions off by a
known offset, or at the positions the run's own localisation gives (its odometry with a
scale error, placed by its GNSS-like fix); the truth is the route itself
(:mod:`busuq.envs.routes`).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from busuq.envs.route_map import RouteMap, RunProfile, load_route_map
from busuq.envs.routes import RouteFeature, RouteRun, make_route
from busuq.estimation.localisation import fuse_position, odometry_m

ROUTE = make_route(4, length_m=2000.0)


def _run(seed: int, offset_m: float, noise_m: float = 1.5e-3, route=ROUTE) -> RunProfile:
    run = RouteRun(route, seed, gnss_std_m=0.0, odometry_scale_std=0.0)
    q = route.wheel_heights(run.x_m).T
    rng = np.random.default_rng(seed + 99)
    b, a = signal.butter(2, 2.0, fs=100.0)
    e = signal.lfilter(b, a, rng.standard_normal(q.shape), axis=1)
    e *= noise_m / e.std()
    return RunProfile(run.x_m + offset_m, q + e + 0.02, np.full(q.shape, noise_m),
                      route.wheelbase_m, f"run {seed}")


def _located_run(seed: int, route=ROUTE, noise_m: float = 1.5e-3,
                 slow_noise_m: float = 5e-3) -> tuple[RunProfile, RouteRun]:
    """A run at the positions its own localisation gives: the run's GNSS-like error (1.5 m /
    30 s Gauss-Markov and the odometry's drift since the last stop) and an odometry 0.5 %
    off, fused; its road estimate worse where the bus is slow (``slow_noise_m / (1 + (v /
    2.5 m/s)^2)`` more in its std, as the estimates from the bus's sensors were measured:
    4.7 mm below 1 m/s, 3 mm at 2-4 m/s, 1.5 mm at 4-8 m/s) and its error there half as
    large again as its std says."""
    run = RouteRun(route, seed)
    rng = np.random.default_rng(seed + 7)
    odo = odometry_m(run.v_mps, run.dt_s) * (1.0 + 0.005 * rng.choice([-1.0, 1.0]))
    x = fuse_position(run.x_reported_m, odo, run.dt_s).position_m
    q = route.wheel_heights(run.x_m).T
    b, a = signal.butter(2, 2.0, fs=100.0)
    e = signal.lfilter(b, a, rng.standard_normal(q.shape), axis=1)
    e *= noise_m / e.std()
    slow_std = slow_noise_m / (1.0 + (run.v_mps / 2.5) ** 2)
    slow = signal.lfilter(b, a, rng.standard_normal(q.shape), axis=1)
    slow *= 1.5 * slow_std / slow.std()
    std = np.sqrt(noise_m**2 + slow_std**2) * np.ones(q.shape)
    return RunProfile(x, q + e + slow, std, route.wheelbase_m, f"run {seed}"), run


def _truth(m: RouteMap) -> np.ndarray:
    x = np.arange(0.0, ROUTE.length_m, 0.02)
    t = RunProfile(x, ROUTE.wheel_heights(x).T, np.full((4, x.size), 1e-5), ROUTE.wheelbase_m)
    shape, _ = m._bin(t.track_positions(), np.asarray(t.road_m), np.asarray(t.std_m))
    return shape


def _error(m: RouteMap, truth: np.ndarray) -> float:
    ok = np.isfinite(truth) & np.isfinite(m.mean_m) & (m.x_m > 60) & (m.x_m < m.length_m - 60)
    return float(np.sqrt(np.mean((m.mean_m - truth)[ok] ** 2)))


def test_the_map_of_many_runs_beats_any_one_and_alignment_recovers_the_offsets():
    m = RouteMap(ROUTE.length_m)
    truth = _truth(m)
    rng = np.random.default_rng(0)
    errors, one_run = [], []
    for r in range(16):
        off = 0.0 if r == 0 else float(rng.uniform(-3, 3))
        run = _run(200 + r, off)
        if r:
            e, _ = m.align(run)
            np.testing.assert_allclose(np.median(e), off, atol=0.02)  # the offset, found
        alone = RouteMap(ROUTE.length_m)
        alone.update(_run(200 + r, 0.0))
        one_run.append(_error(alone, truth))
        out = m.update(run)
        assert out["changed_m"] == []  # no false change on an unchanged road
        errors.append(_error(m, truth))
    # each run alone: about its noise; the map: below every one of them, falling about as
    # 1 / sqrt(runs) (the runs' errors are independent)
    assert min(one_run) > errors[-1] * 2.5
    assert errors[-1] / errors[0] == pytest.approx(1 / 4, abs=0.1)
    assert errors[3] / errors[0] == pytest.approx(1 / 2, abs=0.12)
    assert np.all(np.diff(errors) < 1e-4)  # it never gets worse
    np.testing.assert_array_equal(m.count[:, 800:900], 16)


def test_a_change_of_the_road_is_found_where_it_was_made_and_nowhere_else():
    m = RouteMap(ROUTE.length_m)
    for r in range(6):
        m.update(_run(400 + r, 0.3 * r, noise_m=5e-4))
    patch = next(f for f in ROUTE.features if f.kind == "patch" and f.side == "left")
    changed = ROUTE.with_features(
        add=[RouteFeature("pothole", 1234.0, 0.5, -0.03, "right")], remove=[patch])
    out = m.update(_run(500, -1.0, noise_m=5e-4, route=changed))
    spans = out["changed_m"]
    assert spans, "no change found"

    def near(a, b, pad=1.5):
        return any(s - pad <= b and e + pad >= a for s, e in spans)

    assert near(1234.0, 1234.5)  # the new pothole
    assert near(patch.position_m, patch.position_m + patch.length_m)  # the repaired patch
    for s, e in spans:  # and nothing else
        assert (1232.0 <= s and e <= 1236.5) or (
            patch.position_m - 1.5 <= s and e <= patch.position_m + patch.length_m + 1.5), (s, e)
    # the changed cells hold the new road (one run's), not an average with the old
    i = int(round(1234.25 / m.dx_m))
    assert m.changed_run[1, i] == 6 and m.count[1, i] == 1
    assert m.mean_m[1, i] < -0.01
    # and the next run fuses there again
    m.update(_run(501, 0.5, noise_m=5e-4, route=changed))
    assert m.count[1, i] == 2


def test_map_file_round_trip_and_bad_files(tmp_path):
    m = RouteMap(ROUTE.length_m)
    m.update(_run(7, 0.0))
    m.update(_run(8, 1.2))
    path = m.save(tmp_path / "map.npz")
    again = load_route_map(path)
    for name in ("mean_m", "var_m2", "count", "changed_run", "frame_offsets_m"):
        np.testing.assert_array_equal(getattr(again, name), getattr(m, name))
    assert again.runs == 2 and again.header() == m.header()
    assert path.stat().st_size < 1_000_000  # 2 km: well under a MB
    (tmp_path / "bad.npz").write_bytes(b"not a map")
    with pytest.raises(ValueError, match="bad.npz"):
        load_route_map(tmp_path / "bad.npz")
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_route_map(tmp_path / "none.npz")
    with pytest.raises(ValueError, match="road_m and std_m"):
        RunProfile(np.zeros(3), np.zeros((4, 2)), np.ones((4, 2)), 8.85)
    with pytest.raises(ValueError, match="std_m must be > 0"):
        RunProfile(np.zeros(2), np.zeros((4, 2)), np.zeros((4, 2)), 8.85)
    with pytest.raises(ValueError, match="max_shift_m"):
        RouteMap(100.0, window_m=10.0, max_shift_m=6.0)
    with pytest.raises(ValueError, match="correction_bend_m=0.0 m"):
        RouteMap(100.0, correction_bend_m=0.0)
    # a map of the earlier format: refused, saying what to do
    import json

    old = dict(np.load(path))
    head = json.loads(str(old["header"]))
    old["header"] = np.array(json.dumps({**head, "version": 1}))
    np.savez(tmp_path / "v1.npz", **old)
    with pytest.raises(ValueError, match="format version 1.*build the map again"):
        load_route_map(tmp_path / "v1.npz")


def test_alignment_recovers_a_smoothly_varying_offset():
    m = RouteMap(ROUTE.length_m)
    m.update(_run(600, 0.0))
    run = _run(601, 0.0)
    x = np.asarray(run.track_positions()[0])
    # the run's positions off by an offset, a scale error and a slow wave: 0.2-2.9 m
    offset = 1.5 + 0.001 * (x - 1000.0) + 0.8 * np.sin(2 * np.pi * x / 700.0)
    moved = RunProfile(x + offset, run.road_m, run.std_m, run.wheelbase_m)
    e, _ = m.align(moved)
    inside = (x > 30.0) & (x < ROUTE.length_m - 30.0)
    err = (e - offset)[inside]
    assert np.sqrt(np.mean(err**2)) < 0.02 and np.abs(err).max() < 0.06
    assert np.ptp(e[inside]) > 2.0  # (the correction varies along the run by metres)


def test_no_false_change_under_the_runs_real_localisation_and_a_real_change_is_found():
    route = make_route(9, length_m=1000.0)
    m = RouteMap(route.length_m)
    runs = []
    for r in range(8):
        prof, run = _located_run(700 + r, route, noise_m=5e-4)
        out = m.update(prof)
        assert out["changed_m"] == [], (r, out["changed_m"])  # no false change
        runs.append((prof, run))
        if r == 0:
            frame = (run.x_m, out["position_m"])
        else:  # aligned to the map's frame within centimetres
            err = out["position_m"] - np.interp(run.x_m, *frame)
            assert np.sqrt(np.mean(err**2)) < 0.05, r
    # the position on the road: the map's frame is estimated from the runs' fixes, each
    # ~1.1 m off over a 1 km run (a 120 s average of the 30 s Gauss-Markov error), so
    # ~0.4 m after 8 runs (benchmarks/route_alignment.py measures it after 15)
    for prof, run in runs:
        assert np.sqrt(np.mean((m.localise(prof) - run.x_m) ** 2)) < 0.6
    # a real change, mid-route and 40 m after a stop (the bus at 9 m/s: a 6 mm patch is
    # near the detection limit closer to the stop, where the estimate is worse), is found
    # there and nowhere else
    stop = route.stops_m[1]
    add = [RouteFeature("pothole", 507.3, 0.5, -0.03, "right"),
           RouteFeature("patch", stop + 40.0, 2.0, 0.006, "left")]
    prof, _ = _located_run(800, route.with_features(add=add), noise_m=5e-4)
    spans = m.update(prof)["changed_m"]
    for f in add:
        assert any(s - 1.5 <= f.position_m + f.length_m and e + 1.5 >= f.position_m
                   for s, e in spans), (f, spans)
    for s, e in spans:  # (a span: the change's cells, dilated by the window and the slack)
        assert any(f.position_m - 2.0 <= s and e <= f.position_m + f.length_m + 2.0
                   for f in add), (s, e)
