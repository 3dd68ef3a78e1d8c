"""The route map: fusion, alignment, change detection, the file.

Runs are the route's true road under each wheel plus a smooth estimation error (2 Hz
low-passed noise of a given std, as a road estimate's error is) at positions off by a
known offset; the truth is the route itself (:mod:`busuq.envs.routes`).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from busuq.envs.route_map import RouteMap, RunProfile, load_route_map
from busuq.envs.routes import RouteFeature, RouteRun, make_route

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
