"""Every model-based controller's default design is stable on every mass of the fleet.

The linear closed loops (:mod:`busuq.controllers.linear`) of each registered model-based
controller's default design, on plants built here at masses over 12.2-20 t; the LQG's
closed-loop matrix against the controller itself run on the linear plant; the nominal
design's growing mode on the lightest buses, and why.
"""

from __future__ import annotations

import numpy as np
import pytest

from busuq.controllers import CONTROLLERS
from busuq.controllers.linear import discrete_model, lqg_closed_loop, sensor_map
from busuq.controllers.lq import LQG, LQR, ModelBasedController
from busuq.controllers.scheduling import ROBUST_TIME_CONSTANT_S, robust_design_mass
from busuq.envs.airspring import static_state
from busuq.envs.bus_env import BusAirSuspensionEnv
from busuq.envs.linear import system_matrices
from busuq.envs.params import BusParams

PARAMS = BusParams()
DT = 0.01
#: the fleet's masses, empty to fully laden (the env's physical range), and between them
FLEET = np.linspace(12_200.0, 20_000.0, 41)
#: every mode decays with a time constant of at most 5 s
MARGIN = float(np.exp(-DT / ROBUST_TIME_CONSTANT_S))

MODEL_BASED = {n: c for n, c in CONTROLLERS.items() if issubclass(c, ModelBasedController)}


def _radius(M):
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _lqg_loop(ctrl, design, mass_kg):
    plant = discrete_model(PARAMS, mass_kg, DT,
                           actuator_time_constant_s=ctrl.bus.actuator_time_constant_s,
                           actuator_delay_steps=ctrl.bus.actuator_delay_steps)
    return lqg_closed_loop(plant, design.kf, design.K, design.G0, ctrl.corner_jacobian)


def _loop(ctrl, mass_kg):
    """The closed loop of ``ctrl``'s shared design on a plant at ``mass_kg`` built here."""
    d = ctrl.schedule.fixed
    if isinstance(ctrl, LQG):
        return _lqg_loop(ctrl, d, mass_kg)
    plant = discrete_model(PARAMS, mass_kg, DT, ctrl._damping())
    return plant.A - plant.B @ d.K


def test_every_registered_model_based_controller_is_covered():
    assert set(MODEL_BASED) == {"lqr", "clipped_lqr", "lqg", "preview_lqr",
                                "clipped_preview_lqr", "mpc_active", "mpc_semi_active"}


@pytest.mark.parametrize("name", sorted(MODEL_BASED))
def test_default_design_is_stable_with_margin_on_every_mass_of_the_fleet(name):
    cls = MODEL_BASED[name]
    ctrl = cls(BusAirSuspensionEnv(**cls.env_requirements()))
    assert ctrl.schedule.design_mass == "robust" and ctrl.design_mass_kg is not None
    radii = np.array([_radius(_loop(ctrl, m)) for m in FLEET])
    assert radii.max() <= MARGIN, (name, FLEET[np.argmax(radii)], radii.max())
    # the controller's own check agrees with the plants built here
    assert ctrl.fleet_spectral_radius() == pytest.approx(radii.max(), abs=2e-5)


@pytest.mark.parametrize("name", ["lqr", "preview_lqr", "lqg", "mpc_active"])
def test_the_nominal_design_grows_on_the_lightest_buses(name):
    """At the nominal mass the active LQ designs have a growing mode at 12.2 t (a real
    eigenvalue: the body drifts), none at the nominal mass."""
    cls = MODEL_BASED[name]
    ctrl = cls(BusAirSuspensionEnv(**cls.env_requirements()), design_mass="nominal")
    ev = np.linalg.eigvals(_loop(ctrl, 12_200.0))
    top = ev[np.argmax(np.abs(ev))]
    assert abs(top) > 1.005 and abs(top.imag) < 1e-9
    assert _radius(_loop(ctrl, 15_742.0)) < 1.0
    # the robust design is lighter than the nominal and stable where the nominal grows
    robust = cls(BusAirSuspensionEnv(**cls.env_requirements()))
    assert 13_000.0 < robust.design_mass_kg < 15_742.0
    assert _radius(_loop(robust, 12_200.0)) <= MARGIN


def test_why_the_nominal_lqr_grows_below_13470_kg():
    """The LQR's deflection feedback is a negative heave stiffness; the air springs' static
    stiffness scales with the load, so on a light bus the spring no longer outweighs it."""
    ctrl = LQR(BusAirSuspensionEnv(**LQR.env_requirements()), design_mass="nominal")
    K = ctrl.schedule.fixed.K
    radii = {}
    heave = {}
    for m in (12_200.0, 13_400.0, 13_550.0, 15_742.0, 20_000.0):
        plant = discrete_model(PARAMS, m, DT)
        radii[m] = _radius(plant.A - plant.B @ K)
        _, _, Ks, _ = system_matrices(PARAMS, m)
        Keff = Ks[0] + plant.jacobian.T @ K[:, :7]  # u = -K x along the extensions
        # the body's static heave stiffness with the wheels in equilibrium
        S = Keff[:3, :3] - Keff[:3, 3:] @ np.linalg.solve(Keff[3:, 3:], Keff[3:, :3])
        heave[m] = S[0, 0]
    assert radii[12_200.0] > 1.01 and radii[13_400.0] > 1.0 > radii[13_550.0]
    assert heave[12_200.0] < 0.0 < heave[13_550.0] < heave[15_742.0] < heave[20_000.0]
    # the feedback is the same on every corner, about -179 kN/m; the light bus's springs
    # are softer than that, the nominal bus's stiffer
    kd = K[:, 0]
    np.testing.assert_allclose(kd, kd[0], rtol=1e-6)
    assert -185e3 < kd[0] < -170e3
    k = {m: static_state(PARAMS, m).stiffness_n_per_m[0] for m in (12_200.0, 15_742.0)}
    assert k[12_200.0] < -kd[0] < k[15_742.0]


def test_lqg_closed_loop_matrix_is_the_controller_on_the_linear_plant():
    """The controller itself, fed the sensors of the linear plant (here 12.2 t, its
    design the robust one, and the nominal one which grows), follows ``M^k`` of
    :func:`lqg_closed_loop`."""
    env = BusAirSuspensionEnv(**LQG.env_requirements())
    dim = env.observation_space.shape[0]
    for design_mass in ("robust", "nominal"):
        ctrl = LQG(env, design_mass=design_mass)
        d = ctrl.schedule.fixed
        plant = discrete_model(PARAMS, 12_200.0, DT)
        M = _lqg_loop(ctrl, d, 12_200.0)
        Cy = sensor_map(plant, ctrl.corner_jacobian)
        rng = np.random.default_rng(5)
        x = np.r_[rng.normal(0, 1e-5, 7), rng.normal(0, 5e-5, 7)]  # no force limit
        qd_prev = x[7:].copy()
        loop = loop0 = np.r_[x, qd_prev, np.zeros(22)]
        first = True
        worst = 0.0
        for _ in range(300):
            y = Cy @ np.r_[x, np.zeros(4), qd_prev]
            obs = np.zeros(dim)
            obs[ctrl._sensors] = y
            a, _ = ctrl.predict(obs, episode_start=np.array([first]))
            first = False
            u = a.astype(np.float64) * ctrl.fmax
            qd_prev = x[7:].copy()
            x = plant.A @ x + plant.B @ u
            loop = M @ loop
            scale = np.abs(loop[:14]).max()
            worst = max(worst, np.abs(loop[:14] - x).max() / scale)
        assert worst < 1e-4, (design_mass, worst)
        if design_mass == "nominal":
            assert np.abs(x[:7]).max() > 10 * np.abs(loop0[:7]).max()  # it grows
        else:
            assert np.abs(x).max() < 0.5 * np.abs(loop0).max()


def test_robust_design_mass_is_the_heaviest_stable_one():
    threshold = 14_123.0

    def radius(m):
        return 0.99 if m <= threshold else 1.02

    assert robust_design_mass(radius, (12_200.0, 20_000.0), 15_742.0, 0.998) == 14_120.0
    assert robust_design_mass(lambda m: 0.9, (12_200.0, 20_000.0), 15_742.0, 0.998) == 15_742.0
    with pytest.raises(ValueError, match="no design mass in \\[12200, 15742\\] kg"):
        robust_design_mass(lambda m: 1.01, (12_200.0, 20_000.0), 15_742.0, 0.998)
