"""The road estimator against the true profile on a noise-free linear bus.

The bus is the 7-DOF linear model (:mod:`busuq.envs.linear`) driven by a route's road, its
response integrated independently (scipy's first-order-hold discretisation at 1 ms); the
readings are what the env's sensors report (the accelerometers' means over the 10 ms
period, the height sensors and the rates at the instants).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from busuq.envs.airspring import static_state
from busuq.envs.linear import system_matrices
from busuq.envs.mjcf import corner_geometry
from busuq.envs.params import BusParams
from busuq.envs.routes import RouteRun, make_route
from busuq.estimation.road_profile import CornerModel, estimate_road, road_walk_intensity


def _linear_bus_on_a_route(step: int, mass_kg: float = 15_000.0, seed: int = 5):
    p = BusParams()
    M, C, K, B = (np.asarray(a).squeeze() for a in system_matrices(p, mass_kg)[:4])
    route = make_route(seed, length_m=500.0)
    run = RouteRun(route, 1, dt_s=0.001)
    q = run.wheel_heights()
    Mi = np.linalg.inv(M)
    A = np.zeros((14, 14))
    A[:7, 7:] = np.eye(7)
    A[7:, :7] = -Mi @ K
    A[7:, 7:] = -Mi @ C
    Bq = np.zeros((14, 4))
    Bq[7:] = Mi @ B
    sysd = signal.cont2discrete((A, Bq, np.eye(14), np.zeros((14, 4))), 0.001, method="foh")
    _, x, _ = signal.dlsim(sysd[:4] + (0.001,), q)
    xs, ys = corner_geometry(p)
    J = np.stack([np.ones(4), ys, xs], 1)
    pos, vel = x[:, :7], x[:, 7:]
    d = pos[:, :3] @ J.T - pos[:, 3:]
    rate = vel[:, :3] @ J.T - vel[:, 3:]
    v_s, v_t = vel[:, :3] @ J.T, vel[:, 3:]
    k = np.arange(0, len(run.t_s), step)
    dt = step * 1e-3

    def mean_accel(v):
        out = np.zeros((k.size, 4))
        out[1:] = (v[k[1:]] - v[k[:-1]]) / dt
        return out

    c = np.array([p.front.damper.damping_n_s_per_m] * 2 + [p.rear.damper.damping_n_s_per_m] * 2)
    ks = np.asarray(static_state(p, mass_kg).stiffness_n_per_m).ravel()
    corners = [CornerModel(m, kt, float(s)) for m, kt, s in zip(
        [p.front.unsprung_mass_kg] * 2 + [p.rear.unsprung_mass_kg] * 2,
        [p.front.tyre.stiffness_n_per_m] * 2 + [p.rear.tyre.stiffness_n_per_m] * 2, ks,
        strict=True)]
    readings = {"body_accel_mps2": mean_accel(v_s).T, "deflection_m": d[k].T,
                "wheel_accel_mps2": mean_accel(v_t).T, "wheel_force_n": (c * rate)[k].T,
                "speed_mps": run.v_mps[k]}
    return corners, readings, q[k].T, dt


def _band(x, dt):
    b, a = signal.butter(2, [0.5, 20.0], btype="band", fs=1.0 / dt)
    return signal.filtfilt(b, a, x, axis=-1)


@pytest.mark.parametrize("step", [10, 2])
def test_road_estimate_converges_to_the_true_profile_on_a_noise_free_linear_bus(step):
    corners, readings, truth, dt = _linear_bus_on_a_route(step)
    est = estimate_road(corners, dt_s=dt, accel_noise_std_mps2=1e-3,
                        deflection_noise_std_m=1e-5, wheel_accel_noise_std_mps2=1e-3,
                        force_noise_std_n=1.0, **readings)
    err = _band(est.road_m - truth, dt)
    ref = _band(truth, dt)
    rel = np.sqrt((err**2).mean(axis=1)) / np.sqrt((ref**2).mean(axis=1))
    # within 2 % in the band at the env's 10 ms, and ever closer as the step shrinks
    assert rel.max() < (0.02 if step == 10 else 0.001)
    assert np.all(est.std_m > 0) and est.road_m.shape == truth.shape


def test_noisy_readings_give_the_stated_uncertainty():
    """With the as-built sensors' noise the estimate's band error is a few mm and the
    smoother's std covers it."""
    corners, readings, truth, dt = _linear_bus_on_a_route(10)
    rng = np.random.default_rng(0)
    noisy = dict(readings)
    noisy["body_accel_mps2"] = readings["body_accel_mps2"] + 0.03 * rng.standard_normal(
        truth.shape)
    noisy["deflection_m"] = readings["deflection_m"] + 5e-4 * rng.standard_normal(truth.shape)
    noisy["wheel_accel_mps2"] = readings["wheel_accel_mps2"] + 0.1 * rng.standard_normal(
        truth.shape)
    est = estimate_road(corners, dt_s=dt, accel_noise_std_mps2=0.03,
                        deflection_noise_std_m=5e-4, wheel_accel_noise_std_mps2=0.1, **noisy)
    err = _band(est.road_m - truth, dt)
    rms = np.sqrt((err**2).mean())
    assert rms < 3e-3
    # the smoother's std is not overconfident in the band (it also holds the slow level it
    # cannot see, which the band leaves out)
    assert np.mean(np.abs(err) < 2 * est.std_m) > 0.95
    assert est.std_m.mean() < 10 * rms


def test_estimator_refuses_bad_readings_by_name():
    corners, readings, truth, dt = _linear_bus_on_a_route(10)
    kw = {"dt_s": dt, "accel_noise_std_mps2": 0.03, "deflection_noise_std_m": 5e-4,
          "wheel_accel_noise_std_mps2": 0.1}
    bad = dict(readings, deflection_m=readings["deflection_m"][:, :-1])
    with pytest.raises(ValueError, match="deflection_m has shape"):
        estimate_road(corners, **kw, **bad)
    nan = dict(readings, wheel_accel_mps2=readings["wheel_accel_mps2"].copy())
    nan["wheel_accel_mps2"][1, 3] = np.nan
    with pytest.raises(ValueError, match="wheel_accel_mps2 holds non-finite"):
        estimate_road(corners, **kw, **nan)
    with pytest.raises(ValueError, match="corners: 3 models for 4 corners"):
        estimate_road(corners[:3], **kw, **readings)
    with pytest.raises(ValueError, match="road_class='Z'"):
        road_walk_intensity("Z", 10.0)
    with pytest.raises(ValueError, match="unsprung_mass_kg=0.0 kg"):
        CornerModel(0.0, 1e6, 1e5)
