"""The MPC controllers: the LQR where no constraint is active, the constrained optimum
(checked against an independent solver), the stroke bound, the fallback."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize, nnls

from busuq.controllers import LQR, ActiveMPC, PreviewLQR, SemiActiveMPC
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.vector_env import BusAirSuspensionVectorEnv

FULL = {"action_mode": "active", "observe_full_state": True}


def _observations(env, steps, seed):
    """Observations of an LQR-driven episode (a realistic spread of states and roads)."""
    lqr = LQR(env)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        out.append(obs.astype(np.float64))
        obs, *_ = env.step(lqr.predict(obs)[0])
    return out


@pytest.mark.parametrize("horizon", [3, 40])
def test_mpc_without_active_constraints_is_the_lqr_it_is_built_on(horizon):
    """Forces far below a (large) actuator limit, deflections far from the stroke: the
    receding-horizon optimum is the LQR's force, for a short and a long horizon (the
    terminal cost is the LQR's value function)."""
    env = BusAirSuspensionVectorEnv(3, **FULL, max_active_force_n=20_000.0,
                                    episode_duration_s=1.0)
    w = {"q_tyre": 0.5, "r_force": 0.002 * 4.0**2}  # the 5 kN design's force weight
    lqr = LQR(env, **w)
    mpc = ActiveMPC(env, horizon=horizon, **w)
    for o in _observations(env, 80, [21, 22, 23])[5:]:
        ref = lqr.forces(o)
        np.testing.assert_allclose(mpc.forces(o), ref, rtol=1e-6,
                                   atol=1e-7 * np.abs(ref).max())
    assert mpc.qp_rows == 0 and mpc.fallback_steps == 0


def test_as_built_mpc_without_active_constraints_is_the_as_built_lqr(with_realism):
    """Designed for the lag and the delay (the actuator's states in the model), the MPC
    without an active constraint is the as-built LQR, at any tracked actuator state."""
    env = BusAirSuspensionVectorEnv(3, **FULL, max_active_force_n=20_000.0,
                                    episode_duration_s=1.0)
    built = with_realism(env, actuator_time_constant_s=0.02, actuator_delay_steps=1)
    w = {"q_tyre": 0.5, "r_force": 0.002 * 4.0**2}
    lqr = LQR(built, **w)
    mpc = ActiveMPC(built, horizon=10, **w)
    assert lqr.tracker.n_states == mpc.tracker.n_states == 8
    rng = np.random.default_rng(7)
    for o in _observations(env, 60, [21, 22, 23])[5:]:
        st = rng.normal(0, 300.0, (3, 8))
        lqr.tracker.state, mpc.tracker.state = st.copy(), st.copy()
        ref = lqr.forces(o)
        np.testing.assert_allclose(mpc.forces(o), ref, rtol=1e-6,
                                   atol=1e-7 * np.abs(ref).max())
    assert mpc.qp_rows == 0 and mpc.fallback_steps == 0


def test_mpc_solves_the_constrained_program():
    """With a small actuator the force bounds are active; OSQP's solution is the optimum of
    the program (an independent bound-constrained solver agrees), and the applied forces
    stay within the limit."""
    env = BusAirSuspensionVectorEnv(2, **FULL, max_active_force_n=600.0,
                                    episode_duration_s=1.0)
    mpc = ActiveMPC(env, horizon=10, eps=1e-7, max_iter=20000)
    obs = _observations(env, 60, [31, 32])
    active, apart = 0, 0
    for o in obs[10::15]:
        pb = mpc.problem(o)
        f = mpc.forces(o)
        assert np.all(np.abs(f) <= 600.0 * (1 + 1e-6))
        for i, d in enumerate(pb["designs"]):
            if np.all(np.abs(pb["v"][i]) <= 1.0):
                continue
            active += 1
            # the unconstrained plan's first forces clipped to the limit (the clipped LQR
            # force): not the constrained optimum, which re-plans around the bounds
            clipped = 600.0 * np.clip(pb["v"][i][:4], -1.0, 1.0)
            apart += int(np.abs(f[i] - clipped).max() > 5.0)
            res = minimize(lambda v, d=d, q=pb["q"][i]: 0.5 * v @ d.Pq @ v + q @ v,
                           np.clip(pb["v"][i], -1, 1), jac=lambda v, d=d, q=pb["q"][i]:
                           d.Pq @ v + q, bounds=[(-1.0, 1.0)] * pb["v"].shape[1],
                           method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12,
                                                      "maxiter": 10000})
            np.testing.assert_allclose(f[i], 600.0 * res.x[:4], atol=1.0)
    assert active > 0
    assert apart > 0  # somewhere the bounds change the whole plan, not only its clip


def _kkt_residual(Pq, q, v, rows, lo, hi, tol):
    """Relative residual of the KKT stationarity ``Pq v + q + sum lambda_i a_i = 0`` with
    ``lambda >= 0`` over the constraints ``lo <= rows v <= hi`` active at ``v`` (NNLS)."""
    g = Pq @ v + q
    y = rows @ v
    normals = [rows[k] for k in np.flatnonzero(y >= hi - tol)]
    normals += [-rows[k] for k in np.flatnonzero(y <= lo + tol)]
    if not normals:
        return np.linalg.norm(g) / np.linalg.norm(q)
    lam, res = nnls(np.array(normals).T, -g)
    return res / np.linalg.norm(q)


def test_mpc_keeps_the_predicted_deflections_within_the_bound():
    """Where the unconstrained plan would exceed a (tight) deflection bound, the applied
    plan keeps it and is the optimum of the program: its KKT conditions hold (non-negative
    multipliers of the active bounds, found independently by NNLS)."""
    env = BusAirSuspensionVectorEnv(2, **FULL, episode_duration_s=1.0)
    lim = 8e-3
    mpc = ActiveMPC(env, horizon=10, deflection_limit_m=lim, eps=1e-7, max_iter=20000)
    seen = 0
    for o in _observations(env, 100, [41, 42])[20::4]:
        pb = mpc.problem(o)
        if np.abs(pb["deflection"]).max() <= lim:
            continue
        mpc.forces(o)
        for i, d in enumerate(pb["designs"]):
            if np.abs(pb["deflection"][i]).max() <= lim or mpc.fell_back[i]:
                continue  # (fell back: the bound cannot be kept, e.g. already exceeded)
            v, free = mpc.plan[i], pb["free"][i]
            assert np.abs(free + d.Du @ v).max() <= lim * (1 + 1e-4)
            assert np.abs(v).max() <= 1 + 1e-5
            rows = np.vstack([np.eye(v.size), d.Du / lim])
            lo = np.r_[-np.ones(v.size), -1 - free / lim]
            hi = np.r_[np.ones(v.size), 1 - free / lim]
            assert _kkt_residual(d.Pq, pb["q"][i], v, rows, lo, hi, 1e-4) < 1e-3
            seen += 1
    assert seen > 0


def test_mpc_falls_back_to_the_lq_law_where_infeasible():
    env = BusAirSuspensionVectorEnv(2, **FULL, max_active_force_n=50.0,
                                    episode_duration_s=1.0)
    mpc = ActiveMPC(env, horizon=5, deflection_limit_m=1e-5, max_iter=4000)
    lqr = LQR(env)
    for o in _observations(env, 40, [51, 52])[30:]:
        np.testing.assert_allclose(mpc.actions(o), lqr.actions(o), rtol=1e-9, atol=1e-12)
    assert mpc.fallback_steps > 0


def test_mpc_options_and_requirements():
    assert ActiveMPC.env_requirements() == {"action_mode": "active", "observe_full_state": True}
    req = SemiActiveMPC.env_requirements(preview="wheelbase", preview_points=20,
                                         design_mass="estimate")
    assert req["action_mode"] == "semi_active" and req["preview"] == "wheelbase"
    assert req["preview_points"] == 20 and "preview_distance_m" not in req
    env = BusAirSuspensionEnv(**FULL)
    with pytest.raises(ValueError, match="horizon=0 is outside"):
        ActiveMPC(env, horizon=0)
    with pytest.raises(ValueError, match="deflection_limit_m=0.2 m is outside"):
        ActiveMPC(env, deflection_limit_m=0.2)
    with pytest.raises(ValueError, match="eps=0.0 +is outside"):
        ActiveMPC(env, eps=0.0)
    with pytest.raises(ValueError, match="needs action_mode='semi_active'"):
        SemiActiveMPC(env)
    # the MPC is a preview LQR (same options, same design)
    assert set(PreviewLQR.option_names()) < set(ActiveMPC.option_names())
