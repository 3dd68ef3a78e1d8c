"""The discrete linear model, the closed-form preview LQ design and the Kalman filter."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from busuq.controllers.linear import (
    LQDesign,
    LQWeights,
    cost_outputs,
    discrete_model,
    kalman_filter,
    rigid_shift,
    sensor_map,
)
from busuq.envs.linear import system_matrices
from busuq.envs.mjcf import corner_geometry
from busuq.envs.params import BusParams

PARAMS = BusParams()
MASS = 15_742.0
DT = 0.01


def _corner_jacobian():
    xs, ys = corner_geometry(PARAMS)
    return np.stack([np.ones(4), ys, xs], axis=1)


def test_discrete_step_is_the_exact_integration_of_a_held_force_and_a_linear_road():
    model = discrete_model(PARAMS, MASS, DT)
    M, C, K, Br = (a[0] if a.ndim == 3 else a for a in system_matrices(PARAMS, MASS))
    J = model.jacobian
    minv = np.linalg.inv(M)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x0 = rng.normal(0, [0.01] * 7 + [0.1] * 7)
        u = rng.normal(0, 2000.0, 4)
        r0, r1 = rng.normal(0, 0.01, 4), rng.normal(0, 0.01, 4)

        def rhs(t, x, u=u, r0=r0, r1=r1):
            r = r0 + (r1 - r0) * t / DT
            q, qd = x[:7], x[7:]
            return np.r_[qd, minv @ (-K @ q - C @ qd + Br @ r + J.T @ u)]

        ref = solve_ivp(rhs, (0.0, DT), x0, rtol=1e-12, atol=1e-14, method="DOP853").y[:, -1]
        got = model.A @ x0 + model.B @ u + model.E0 @ r0 + model.E1 @ r1
        np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-12)


def _augmented_design(model, weights, counts):
    """The preview LQR as one state-feedback LQR: the plant plus, per road channel, a shift
    register of its previewed samples r_k .. r_{k+N_i} (the last a leaking random walk)."""
    a = model.road_leak
    nr = sum(n + 1 for n in counts)
    T, S0, S1 = np.zeros((nr, nr)), np.zeros((4, nr)), np.zeros((4, nr))
    idx, k = [], 0
    for c, n in enumerate(counts):
        ii = list(range(k, k + n + 1))
        idx.append(ii)
        k += n + 1
        for j in range(n):
            T[ii[j], ii[j + 1]] = 1.0
        T[ii[n], ii[n]] = a
        S0[c, ii[0]] = 1.0
        if n:
            S1[c, ii[1]] = 1.0
        else:
            S1[c, ii[0]] = a
    Cz, Dz, G0, G1 = cost_outputs(model, weights, 0.1, 5000.0)
    A = np.block([[model.A, model.E0 @ S0 + model.E1 @ S1], [np.zeros((nr, 14)), T]])
    B = np.vstack([model.B, np.zeros((nr, 4))])
    Cs = np.hstack([Cz, G0 @ S0 + G1 @ S1])
    P = scipy.linalg.solve_discrete_are(A, B, Cs.T @ Cs, Dz.T @ Dz, s=Cs.T @ Dz)
    Kaug = np.linalg.solve(Dz.T @ Dz + B.T @ P @ B, B.T @ P @ A + Dz.T @ Cs)
    return Kaug, idx


@pytest.mark.parametrize("counts", [(0, 0, 0, 0), (2, 2, 5, 5), (0, 0, 7, 7)])
def test_closed_form_preview_gains_equal_the_augmented_state_lqr(counts):
    model = discrete_model(PARAMS, MASS, DT)
    weights = LQWeights(q_tyre=0.3)
    d = LQDesign(model, weights, 0.1, 5000.0)
    Kaug, idx = _augmented_design(model, weights, counts)
    scale = np.abs(d.K).max()
    np.testing.assert_allclose(Kaug[:, :14], d.K, atol=1e-7 * scale)
    for c, n in enumerate(counts):
        G = d.road_gains(n)
        for j in range(n + 1):
            np.testing.assert_allclose(Kaug[:, 14 + idx[c][j]], G[j][:, c],
                                       atol=1e-7 * np.abs(G).max())
    assert np.max(np.abs(d.closed_loop_eigenvalues)) < 1.0


def test_preview_gains_are_one_sequence_truncated_with_its_tail():
    """G_n of a long preview are those of a short one; the tail sums the rest geometrically."""
    d = LQDesign(discrete_model(PARAMS, MASS, DT), LQWeights(), 0.1, 5000.0)
    long, short = d.road_gains(400), d.road_gains(30)
    np.testing.assert_allclose(long[:30], short[:30], rtol=0, atol=0)
    a = d.a
    tail = sum(a ** m * long[30 + m] for m in range(370)) + a ** 370 * long[400]
    np.testing.assert_allclose(short[30], tail, atol=1e-9 * np.abs(short).max())
    # the gains of the far road decay with the closed loop
    assert np.abs(long[399]).max() < 1e-6 * np.abs(long[:10]).max()


def test_sensor_map_is_the_env_observation():
    """The filter's output map gives the env's 20 sensors from the state it observes."""
    from busuq.envs.bus_env import BusAirSuspensionEnv

    env = BusAirSuspensionEnv(action_mode="active", observe_full_state=True)
    obs, _ = env.reset(seed=4)
    L = env.obs_slices
    model = discrete_model(PARAMS, MASS, DT)
    Cy = sensor_map(model, _corner_jacobian())
    rng = np.random.default_rng(1)
    prev = np.zeros(7)
    for _ in range(60):
        obs, *_ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        o = obs.astype(float)
        q = np.r_[o[L["body_qpos"]], o[L["wheel_qpos_m"]]]
        qd = np.r_[o[L["body_qvel"]], o[L["wheel_qvel_mps"]]]
        xi = np.r_[q, qd, o[L["road_m"]], prev]
        np.testing.assert_allclose(Cy @ xi, o[:20], rtol=2e-5, atol=2e-5)
        prev = qd


def _simulate_filter(kf, model, est, steps, road_increment_std, rng):
    """Run the linear model and the filter side by side; the filter gets the exact sensors
    and the forces. Returns the errors ``T z - xi`` after each correction, modulo the rigid
    shift (the shift that leaves the error's road without a plane component)."""
    a = model.road_leak
    S = rigid_shift(_corner_jacobian())
    pinv = np.linalg.pinv(_corner_jacobian())
    xi = np.zeros(25)
    xi[14:18] = rng.normal(0, 0.01, 4)
    errs = []
    for _ in range(steps):
        y = sensor_map(model, _corner_jacobian())[kf.channels] @ xi
        est = est + kf.L @ (y - kf.Cy @ est)
        e = kf.T @ est - xi
        errs.append(e - S @ (pinv @ e[14:18]))
        u = rng.normal(0, 1000.0, 4)
        x, r = xi[:14], xi[14:18]
        r1 = a * r + rng.normal(0, road_increment_std, 4)
        xi = np.r_[model.A @ x + model.B @ u + model.E0 @ r + model.E1 @ r1, r1, x[7:]]
        est = kf.F @ est + kf.Bf @ u
    return np.array(errs), xi


def test_rigid_shift_changes_no_sensor_and_no_force():
    model = discrete_model(PARAMS, MASS, DT)
    S = rigid_shift(_corner_jacobian())
    np.testing.assert_allclose(sensor_map(model, _corner_jacobian()) @ S, 0.0, atol=1e-12)
    J = model.jacobian
    np.testing.assert_allclose(J @ S[:7], 0.0, atol=1e-15)  # no deflection
    np.testing.assert_allclose(S[3:7] - S[14:18], 0.0)  # no tyre deflection


def test_kalman_filter_converges_on_the_linear_model():
    """From a wrong initial estimate, on the linear model driven by random forces, the
    estimate converges modulo the rigid shift of body, wheels and road (which no sensor
    sees): every mode of the filter's error decays (no slow mode of the absolute level), the
    error loses a factor 1,000 within a second and all of it within 8 s. With a random road
    the filter tracks the deflections and their rates closely."""
    model = discrete_model(PARAMS, MASS, DT)
    std = np.repeat(np.array([0.1, 1e-3, 0.01, 1.0, 0.01]) * 0.01, 4)
    kf = kalman_filter(model, _corner_jacobian(), road_rate_std_mps=0.05,
                       accel_noise_std_mps2=0.5, sensor_std=std)
    assert kf.F.shape == (22, 22) and kf.T.shape == (25, 22)
    np.testing.assert_allclose(kf.T.T @ kf.T, np.eye(22), atol=1e-12)
    assert np.max(np.abs(np.linalg.eigvals((np.eye(22) - kf.L @ kf.Cy) @ kf.F))) < 0.95
    J = model.jacobian

    def fast(e):  # deflections, deflection rates, body velocities
        return np.abs(np.c_[e[:, :7] @ J.T, e[:, 7:14] @ J.T, e[:, 7:10]]).max(axis=1)

    rng = np.random.default_rng(2)
    prior = kf.T.T @ rng.normal(0, [0.02] * 7 + [0.2] * 7 + [0.02] * 4 + [0.2] * 7)
    errs, _ = _simulate_filter(kf, model, prior, 800, 0.0, rng)
    e = fast(errs)
    assert e[100] < 1e-3 * e[0] and e[-1] < 2e-5 * e[0]
    whole = np.abs(errs).max(axis=1)
    assert whole[-1] < 1e-6 * whole[0]
    # with a random road the filter does not see: deflections within 0.1 mm, rates 1 mm/s
    errs, _ = _simulate_filter(kf, model, np.zeros(22), 1500, 0.05 * DT, rng)
    e = errs[500:]
    assert np.sqrt(np.mean((e[:, :7] @ J.T) ** 2)) < 1e-4
    assert np.sqrt(np.mean((e[:, 7:14] @ J.T) ** 2)) < 1e-3
