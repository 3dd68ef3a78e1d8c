"""The bus's position from its odometry placed by its GNSS-like fix, and a road's local
roughness."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from busuq.envs.routes import RouteRun, make_route
from busuq.estimation import localisation, road_profile
from busuq.estimation.localisation import fuse_position, odometry_m
from busuq.estimation.road_profile import local_roughness_m
from busuq.route import stop_indices

ROUTE = make_route(3, length_m=2000.0)


@pytest.mark.parametrize("odometry_error, anchored", [(0.0, False), (0.01, False),
                                                      (-0.005, True)])
def test_the_fused_position_is_smooth_and_near_the_route(odometry_error, anchored):
    errs, scales = [], []
    for seed in range(6):
        run = RouteRun(ROUTE, seed)
        odo = odometry_m(run.v_mps, run.dt_s) * (1.0 + odometry_error)
        # anchored: the reported position's own dead reckoning restarts at the stops
        stops = stop_indices(run.v_mps) if anchored else None
        if anchored:
            np.testing.assert_allclose(run.x_m[stops], ROUTE.stops_m, atol=0.2)
        f = fuse_position(run.x_reported_m, odo, run.dt_s, anchors=stops)
        err = f.position_m - run.x_m
        # smooth: its error changes by the odometry's scale error per step, not by the
        # fix's wandering (the reported position jumps by decimetres at the stops)
        assert np.abs(np.diff(err)).max() < 1e-3
        assert np.abs(np.diff(run.x_reported_m - run.x_m)).max() > 0.05
        errs.append(np.sqrt(np.mean(err**2)))
        scales.append((f.scale - (1.0 / (1.0 + odometry_error) - 1.0)) / f.scale_std)
    # the whole run's fix averaged: ~1 m over a 2 km run (the 30 s Gauss-Markov error and
    # the odometry drift since the last stop that the reported position holds)
    assert np.mean(errs) < 1.5
    # the odometry's scale error recovered within its standard errors (the reported
    # position's own drift since each stop makes them a little optimistic)
    assert np.sqrt(np.mean(np.square(scales))) < 3.0


def test_bad_inputs_are_refused_by_name():
    x = np.arange(10.0)
    with pytest.raises(ValueError, match="odometry must not decrease"):
        fuse_position(x, x[::-1], 0.01)
    with pytest.raises(ValueError, match="gnss_std_m=0.0 m"):
        fuse_position(x, x, 0.01, gnss_std_m=0.0)
    with pytest.raises(ValueError, match="same size|one size"):
        fuse_position(x, x[:5], 0.01)
    with pytest.raises(ValueError, match="anchors must be sample indices"):
        fuse_position(x, x, 0.01, anchors=[20])
    with pytest.raises(ValueError, match="speed_mps must be finite and >= 0"):
        odometry_m([1.0, -1.0], 0.01)
    with pytest.raises(ValueError, match="increasing"):
        local_roughness_m(x[::-1], x)


def test_local_roughness_is_the_rms_of_the_shape_nearby():
    x = np.arange(0.0, 200.0, 0.05)
    q = np.where(x < 100.0, 0.002, 0.02) * np.sin(2 * np.pi * x / 1.5) + 0.01 * x  # + a hill
    r = local_roughness_m(x, q)
    # (away from the ends and the change: the 20 m moving average reaches 10 m, the RMS 5 m)
    np.testing.assert_allclose(r[(x > 25) & (x < 85)], 0.002 / np.sqrt(2), rtol=0.05)
    np.testing.assert_allclose(r[(x > 115) & (x < 175)], 0.02 / np.sqrt(2), rtol=0.05)
    assert r[(x > 115) & (x < 175)].min() > 5 * r[(x > 25) & (x < 85)].max()
    assert doctest.testmod(localisation).failed == 0
    assert doctest.testmod(road_profile).failed == 0
