"""The preview controllers on a route's map preview (``preview="map"``), and their sequence
capped by time at a route's creep speed."""

from __future__ import annotations

import numpy as np
import pytest

from busuq.controllers import make_controller
from busuq.controllers.linear import ROAD_LEAK_RAD_PER_S
from busuq.controllers.preview import MAP_TRUST_STD_M, PREVIEW_HORIZON_S, RoadPreview
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.route_map import RouteMap, RunProfile
from busuq.envs.routes import make_route

ROUTE = make_route(3, length_m=600.0)
KW = {"road": "route", "route": ROUTE, "episode_duration_s": 60.0, "preview_points": 5,
      "preview_distance_m": 6.0}


def _map(std_m: float = 1e-4, noise_m: float = 0.0) -> RouteMap:
    """The route's true road (not detrended) as a map, its std ``std_m``; ``noise_m``: its
    heights that far off (a bad map)."""
    x = np.arange(0.0, ROUTE.length_m, 0.02)
    q = ROUTE.wheel_heights(x).T
    q = q + noise_m * np.random.default_rng(5).standard_normal(q.shape)
    m = RouteMap(ROUTE.length_m, detrend_m=0.0, dx_m=0.02)
    m.update(RunProfile(x, q, np.full((4, x.size), std_m), ROUTE.wheelbase_m))
    return m


def _actions(name: str, preview: str, route_map=None, steps: int = 300, **options):
    cls_mode = {"preview_lqr": "active", "mpc_semi_active": "semi_active"}
    mode = cls_mode.get(name, "semi_active")
    extra = {"route_map": route_map, "map_localisation_std_m": 0.0} if preview == "map" else {}
    env = BusAirSuspensionEnv(preview=preview, action_mode=mode, observe_full_state=True,
                              **extra, **KW)
    ctl = make_controller(name, env, preview=preview, **options)
    obs, _ = env.reset(seed=1, options={"run": 2})
    out, start = [], True
    for _ in range(steps):
        a, _ = ctl.predict(obs, episode_start=np.array([start]))
        start = False
        out.append(np.asarray(a, float))
        obs, *_ = env.step(np.asarray(a, np.float32))
    return np.array(out), ctl


@pytest.mark.parametrize("name, options", [
    ("preview_lqr", {}),
    ("clipped_preview_lqr", {}),
    ("mpc_semi_active", {"horizon": 3}),
])
def test_a_perfect_map_gives_the_actions_of_the_look_ahead_preview(name, options):
    perfect = _map()
    on_map, ctl = _actions(name, "map", perfect, **options)
    on_camera, _ = _actions(name, "lookahead", **options)
    assert ctl.preview.mode == "map"
    # (the map holds float32 heights, 1e-9 m off the road; the clipped law divides by the
    # extension rate, which turns that into 1e-5 of an action at most)
    np.testing.assert_allclose(on_map, on_camera, atol=1e-4)
    # and the preview is used: without it the law acts otherwise
    blind, _ = _actions(name, "none", **options)
    assert np.abs(on_map - blind).max() > 0.01


def test_a_bad_map_is_trusted_as_its_std_allows():
    # heights 5 cm off everywhere, std 1 m: the map's weight (0.01 / 1)^2 = 1e-4, so the
    # preview LQR acts as on a map with no data (height 0, std 1 m): the road now's
    # prediction, within the map's weight times its error (the active law: the clipped one
    # switches on the sign of a force, which no tolerance bounds)
    bad, _ = _actions("preview_lqr", "map", _map(std_m=1.0, noise_m=0.05))
    blank_map = _map(std_m=1.0)
    blank_map.mean_m[:] = 0.0
    blank, _ = _actions("preview_lqr", "map", blank_map)
    good, _ = _actions("preview_lqr", "map", _map())
    # (measured: 9e-5 against 0.03 of a force's range)
    assert np.abs(bad - blank).max() < 1e-3
    assert np.abs(good - blank).max() > 1e-2  # the good map's preview does change them
    # the blend itself, on the sequence: a point at the trusted std is taken as it is, one
    # at twice it weighs a quarter
    env = BusAirSuspensionEnv(preview="map", route_map=_map(), map_localisation_std_m=0.0,
                              action_mode="active", observe_full_state=True, **KW)
    a = float(np.exp(-ROAD_LEAK_RAD_PER_S * env.settings.control_period_s))
    rp = RoadPreview(env, "map", a)
    obs, _ = env.reset(seed=1, options={"run": 2})
    obs = np.asarray(obs, float)[None]
    lay = env.obs_slices
    for factor, weight in ((1.0, 1.0), (2.0, 0.25)):
        o = obs.copy()
        o[:, lay["preview_std_left_m"]] = factor * MAP_TRUST_STD_M
        left, _ = rp._trusted(o, o[:, lay["road_m"]], o[:, lay["speed_mps"]][:, 0] * rp.dt,
                              o[:, lay["preview_left_m"]], o[:, lay["preview_right_m"]])
        pred = o[:, lay["road_m"]][:, :1] * a ** (rp.x / (o[:, lay["speed_mps"]] * rp.dt))
        np.testing.assert_allclose(left, weight * o[:, lay["preview_left_m"]]
                                   + (1 - weight) * pred, rtol=1e-12)


def test_the_sequence_is_capped_by_time_at_the_creep_speed():
    env = BusAirSuspensionEnv(preview="lookahead", action_mode="active",
                              observe_full_state=True, **KW)
    a = float(np.exp(-ROAD_LEAK_RAD_PER_S * env.settings.control_period_s))
    rp = RoadPreview(env, "lookahead", a)
    dt = env.settings.control_period_s
    cap = int(round(PREVIEW_HORIZON_S / dt))
    # (L + D) / v at the route's 0.5 m/s creep would be 2,970 steps
    assert rp.n_steps == cap < (ROUTE.wheelbase_m + 6.0) / (0.5 * dt)
    obs, _ = env.reset(seed=1, options={"run": 2})
    o = np.asarray(obs, float)[None]
    assert o[0, env.obs_slices["speed_mps"]][0] < 1.0  # it starts at a stop
    seq = rp.samples(o)
    assert seq.shape == (1, cap + 1, 4)
    # the rear wheels' road meets the front wheels' crossed road, and the sequence ends in
    # the known road (the random-walk tail starts after it)
    assert np.all(np.isfinite(seq))
    # a shorter cap: the sequence is that long, the known part the same
    short = RoadPreview(env, "lookahead", a, preview_horizon_s=1.0)
    s2 = short.samples(o)
    assert s2.shape == (1, int(round(1.0 / dt)) + 1, 4)
    np.testing.assert_allclose(s2[0], seq[0, :s2.shape[1]], atol=1e-12)
    # at cruise the cap does not bind: the known future as ever
    fast = BusAirSuspensionEnv(preview="lookahead", speed_range_mps=(3.0, 20.0),
                               action_mode="active", observe_full_state=True,
                               preview_points=5, preview_distance_m=6.0)
    assert RoadPreview(fast, "lookahead", a).n_steps == int(
        np.floor((fast.settings.bus_params().wheelbase_m + 6.0) / (3.0 * dt) + 1e-9))
    with pytest.raises(ValueError, match="preview_horizon_s=0.0 s"):
        RoadPreview(env, "lookahead", a, preview_horizon_s=0.0)
    with pytest.raises(ValueError, match="map_trust_std_m=-1.0 m"):
        RoadPreview(env, "lookahead", a, map_trust_std_m=-1.0)


def test_the_camera_memory_keeps_the_road_where_it_was_seen_on_a_route():
    """Three buses of one batch brake and accelerate at their own times along a route: a
    noise-free camera's remembered road ahead of the front wheels and under the rear ones
    is the true road (its cells placed by each bus's own travel; before, one cell per step
    at the speed now misplaced it by 1.5-3.3 mm RMS, and a bus slowing below the batch's
    slowest speed so far wiped every bus's memory)."""
    from busuq.controllers.preview import CameraRoadPreview
    from busuq.envs.routes import RouteRun
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    venv = BusAirSuspensionVectorEnv(
        3, road="route", route=ROUTE, preview="lookahead", preview_range_m=(4.5, 15.0),
        preview_points=10, observe_full_state=True,
        episode_duration_s=float(np.ceil(RouteRun.longest_duration_s(ROUTE)) + 1.0))
    cam = CameraRoadPreview(venv, 0.995, noise_std_m=0.0, latency_s=0.0)
    obs, info = venv.reset(seed=[1, 2, 3])
    front, rear, speeds = [], [], []
    for k in range(3000):
        cam.reset_rows(np.full(3, k == 0))
        seq = cam.samples(np.asarray(obs, float))
        if k > 500:  # the camera has seen the road 10 m ahead
            for i in range(3):
                x, v = info["position_m"][i], info["speed_mps"][i]
                d = np.arange(seq.shape[1]) * v * venv.dt
                ok = (d > 0.5) & (d < 10.0)
                front.append(seq[i, ok, 0] - ROUTE.profile(x + d[ok], "front")[:, 0])
                rear.append(seq[i, ok, 2] - ROUTE.profile(x - ROUTE.wheelbase_m + d[ok],
                                                          "front")[:, 0])
                speeds.append(v)
        obs, _, term, trunc, info = venv.step(np.zeros((3, 4), np.float32))
        assert not (term | trunc).any()
    assert np.ptp(speeds) > 5.0  # they did brake and accelerate
    road = np.std(ROUTE.profile(np.linspace(0.0, ROUTE.length_m, 5000), "front"))
    for err in (np.concatenate(front), np.concatenate(rear)):
        assert np.sqrt(np.mean(err**2)) < 3e-4 < 0.05 * road
