"""Closed-form checks of the bus model: statics, stiffness, equilibrium, modes, energy."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg
from mujoco import batch as mjbatch

from busuq.assets import path as asset_path
from busuq.envs import airspring, mjcf
from busuq.envs import names as N
from busuq.envs.linear import frf, modal_analysis, system_matrices
from busuq.envs.model import BusModel, SimulationDiverged
from busuq.envs.params import BusParams, from_dict, load_preset, with_overrides
from busuq.envs.simulate import CHANNELS, simulate

MASSES = [5_000.0, 12_200.0, 15_742.0, 20_000.0, 40_000.0]


class Sine:
    def __init__(self, a: float, f: float) -> None:
        self.a, self.f = a, f

    def heights(self, t):
        q = self.a * np.sin(2 * np.pi * self.f * np.asarray(t))
        return np.repeat(q[:, None], 4, axis=1)


class Flat:
    def heights(self, t):
        return np.zeros((np.size(t), 4))


@pytest.mark.parametrize("mass_kg", MASSES)
def test_static_state_closed_form(mass_kg: float) -> None:
    s = airspring.static_state(BusParams(), mass_kg)
    f_front = 0.5 * mass_kg * 9.81 * 4.425 / 8.85
    f_rear = 0.5 * mass_kg * 9.81 * 4.425 / 8.85
    np.testing.assert_allclose(s.load_n, [f_front, f_front, f_rear, f_rear])
    pm0 = f_front / 0.042 + 101_000.0
    h = (7.75e5 * 0.042 / (f_front + 101_000.0 * 0.042)) ** (1 / 1.3) * 0.3  # Eq. 7
    np.testing.assert_allclose(s.pressure_pa, pm0)
    np.testing.assert_allclose(s.height_m, h)
    # the same gas: p V^lambda is conserved between the free and static states (Eq. 1)
    np.testing.assert_allclose(s.pressure_pa * s.height_m**1.3, 7.75e5 * 0.3**1.3)
    # static force balances the load exactly
    np.testing.assert_allclose(s.force(np.zeros(4)), s.load_n, rtol=1e-12)


@pytest.mark.parametrize("mass_kg", MASSES)
def test_linear_stiffness_matches_finite_difference(mass_kg: float) -> None:
    s = airspring.static_state(BusParams(), mass_kg)
    eps = 1e-7
    k_fd = -(s.force(np.full(4, eps)) - s.force(np.full(4, -eps))) / (2 * eps)
    np.testing.assert_allclose(s.stiffness_n_per_m, k_fd, rtol=1e-6)
    np.testing.assert_allclose(s.stiffness_n_per_m, 1.3 * s.pressure_pa * 0.042 / s.height_m)


def test_crushed_spring_force_is_an_error() -> None:
    s = airspring.static_state(BusParams(), 12_200.0)
    with pytest.raises(ValueError, match="height"):
        s.force(np.full(4, -1.0))


def test_equilibrium_after_in_place_mass_change() -> None:
    bus = BusModel()
    xml_before = bus.model.nbody, bus.model.nu
    for m in MASSES:
        bus.set_mass(m)
        d = bus.make_data()
        assert np.max(np.abs(d.qacc)) < 1e-6
        assert bus.model.body_mass[bus.index.body] == m
        np.testing.assert_allclose(bus.model.body_inertia[bus.index.body],
                                   [m * 0.81, m * 9.0, m * 9.0])
        # mj_setConst ran: derived subtree mass follows the new body mass
        assert bus.model.body_subtreemass[0] == pytest.approx(m + 4 * 435.0)
        # staying at rest for a second on a flat road
        mujoco.mj_step(bus.model, d, nstep=1000)
        assert np.max(np.abs(d.qpos)) < 1e-9
    assert (bus.model.nbody, bus.model.nu) == xml_before


def test_batch_per_simulation_masses_are_each_in_equilibrium() -> None:
    bus = BusModel()
    masses = np.array(MASSES)
    b = mjbatch.Batch(bus.model, masses.size, 1)
    for name, value in bus.mass_fields(masses).items():
        b.expand(name)[...] = value
    b.set_const()
    b.reset()
    b.ctrl[...] = bus.nominal_ctrl()
    b.forward()
    assert np.max(np.abs(b.qacc)) < 1e-6
    b.step(nstep=500)
    assert np.max(np.abs(b.qpos)) < 1e-9


def test_mass_out_of_range_is_a_clear_error() -> None:
    bus = BusModel()
    with pytest.raises(ValueError, match=r"mass_kg=4000.0 kg is outside the allowed range "
                                         r"\[5000, 40000\] kg"):
        bus.set_mass(4000.0)
    with pytest.raises(ValueError, match="masses_kg"):
        simulate([15_000.0, np.nan], Flat(), 1.0)


def test_every_element_is_named_once() -> None:
    m = BusModel().model
    for obj, count in [(mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
                       (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom), (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
                       (mujoco.mjtObj.mjOBJ_TENDON, m.ntendon),
                       (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)]:
        start = 1 if obj == mujoco.mjtObj.mjOBJ_BODY else 0  # body 0 is the world
        names = [mujoco.mj_id2name(m, obj, i) for i in range(start, count)]
        assert all(names), obj
        assert len(set(names)) == len(names), obj
    assert (m.nq, m.nv, m.nu, m.na) == (7, 7, 12, 4)


def test_shipped_mjcf_and_preset_match_the_defaults() -> None:
    assert asset_path("bus7dof.xml").read_text() == mjcf.build_xml(BusParams())
    assert load_preset("table1") == BusParams()
    assert load_preset(asset_path("presets", "table1.toml")) == BusParams()


def test_params_validation_and_overrides(tmp_path) -> None:
    p = with_overrides(BusParams(), {"front.tyre.stiffness_n_per_m": 7e5})
    assert p.front.tyre.stiffness_n_per_m == 7e5 and p.rear.tyre.stiffness_n_per_m == 650_000
    with pytest.raises(ValueError, match="unknown parameter 'front.tyre.stifness'"):
        with_overrides(BusParams(), {"front.tyre.stifness": 1.0})
    with pytest.raises(ValueError, match="unknown parameter front.damper.'c'"):
        from_dict({"front": {"damper": {"c": 1.0}}})
    with pytest.raises(ValueError, match="effective_area_m2=-1.0 m\\^2"):
        with_overrides(BusParams(), {"rear.air_spring.effective_area_m2": -1.0})
    bad = tmp_path / "bad.toml"
    bad.write_text("[body]\nsprung_mass_kg = 15000\nwheels = 6\n")
    with pytest.raises(ValueError, match="bad.toml.*unknown parameter body.'wheels'"):
        load_preset(bad)


@pytest.mark.parametrize("mass_kg", [12_200.0, 20_000.0])
def test_free_oscillation_matches_linear_solution(mass_kg: float) -> None:
    """A small initial displacement decays exactly as the linear model's exp(A t) x0."""
    p = BusParams()
    bus = BusModel(p.with_mass(mass_kg))
    d = bus.make_data()
    x0 = np.array([2e-3, 1e-3, 5e-4, 0, 0, 0, 0])
    d.qpos[:] = x0
    mujoco.mj_forward(bus.model, d)
    M, C, K, _ = system_matrices(p, mass_kg)
    minv = np.linalg.inv(M[0])
    A = np.block([[np.zeros((7, 7)), np.eye(7)], [-minv @ K[0], -minv @ C[0]]])
    dt = bus.timestep_s
    traj = []
    for _ in range(3000):
        mujoco.mj_step(bus.model, d)
        traj.append(d.qpos.copy())
    t = dt * np.arange(1, 3001)
    lin = np.stack([(scipy.linalg.expm(A * ti) @ np.r_[x0, np.zeros(7)])[:7] for ti in t[::50]])
    err = np.max(np.abs(np.array(traj)[::50] - lin), axis=0)
    assert np.all(err[:3] < 0.01 * np.abs(x0[:3]).max())


def test_energy_decays_without_input() -> None:
    """Free response: E(t) never increases and its loss equals the damper dissipation."""
    p = BusParams()
    bus = BusModel(p.with_mass(15_000.0))
    res_m = 15_000.0
    s = airspring.static_state(p, res_m)
    d = bus.make_data()
    d.qpos[:] = [0.03, 0.01, 0.005, -0.01, 0.0, 0.01, 0.0]
    mujoco.mj_forward(bus.model, d)
    M, _, _, _ = system_matrices(p, res_m)
    jac = np.zeros((4, 7))
    xs, ys = mjcf.corner_geometry(p)
    jac[:, 0], jac[:, 1], jac[:, 2] = 1.0, ys, xs
    jac[np.arange(4), 3 + np.arange(4)] = -1.0

    def energy(qpos, qvel):
        dd = jac @ qpos
        h, lam = s.height_m, 1.3
        # potential of the spring force change: -int_0^d A p_m0 [(h/(h+x))^lam - 1] dx
        w = -0.042 * s.pressure_pa * (h**lam * ((h + dd) ** (1 - lam) - h ** (1 - lam))
                                      / (1 - lam) - dd)
        return 0.5 * qvel @ M[0] @ qvel + w.sum() + 0.5 * 650_000.0 * np.sum(qpos[3:] ** 2)

    e = [energy(d.qpos.copy(), d.qvel.copy())]
    diss = 0.0
    dt = bus.timestep_s
    for _ in range(4000):
        rate = jac @ d.qvel
        diss += dt * 11_085.0 * np.sum(rate**2)
        mujoco.mj_step(bus.model, d)
        e.append(energy(d.qpos.copy(), d.qvel.copy()))
    e = np.array(e)
    assert e[-1] < 0.05 * e[0]
    assert np.all(np.diff(e) < 1e-6 * e[0])
    assert e[0] - e[-1] == pytest.approx(diss, rel=0.02)


# Euler is first order: near wheel hop a 1 ms step overestimates the acceleration amplitude
# by about 2 % (9 Hz), so the high-frequency case runs at 0.25 ms.
@pytest.mark.parametrize(("freq_hz", "timestep_s"), [(0.7, 1e-3), (1.5, 1e-3), (4.0, 1e-3),
                                                     (9.0, 2.5e-4)])
def test_small_amplitude_steady_state_matches_frf(freq_hz: float, timestep_s: float) -> None:
    mass = 15_742.0
    amp = 1e-3
    params = with_overrides(BusParams(), {"sim.timestep_s": timestep_s})
    res = simulate([mass], Sine(amp, freq_hz), 14.0, params=params,
                   channels=["cg_accel_mps2", "deflection_m", "wheel_load_n"])
    t = res.time_s
    sel = t > 8.0
    basis = np.stack([np.sin(2 * np.pi * freq_hz * t[sel]), np.cos(2 * np.pi * freq_hz * t[sel])],
                     axis=1)
    h = frf(BusParams(), mass, [freq_hz])
    for name, corner in (("cg_accel_mps2", None), ("deflection_m", 0), ("wheel_load_n", 2)):
        y = res[name][0][sel] if corner is None else res[name][0][sel, corner]
        coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
        measured = np.hypot(*coef) / amp
        expected = abs(h[name][0, 0] if corner is None else h[name][0, 0, corner])
        assert measured == pytest.approx(expected, rel=0.01), name


def test_modes_are_named_and_shift_with_mass() -> None:
    light = {m.name: m for m in modal_analysis(BusParams(), 12_200.0)}
    heavy = {m.name: m for m in modal_analysis(BusParams(), 20_000.0)}
    expected = {"bounce", "pitch", "roll", "wheel_hop_bounce", "wheel_hop_pitch",
                "wheel_hop_roll", "wheel_hop_warp"}
    assert set(light) == set(heavy) == expected
    for mass, modes in ((12_200.0, light), (20_000.0, heavy)):
        for m in modes.values():
            assert 0 < m.damping_ratio < 1
            assert m.frequency_hz == pytest.approx(
                m.natural_frequency_hz * np.sqrt(1 - m.damping_ratio**2))
        # the undamped frequencies are those of M^-1 K (C = 0), one per mode
        M, _, K, _ = system_matrices(BusParams(), mass)
        w2 = np.linalg.eigvals(np.linalg.solve(M[0], K[0])).real
        np.testing.assert_allclose(sorted(m.undamped_frequency_hz for m in modes.values()),
                                   np.sort(np.sqrt(w2)) / (2 * np.pi), rtol=1e-10)
        # a body mode's undamped frequency is close to its damped one (light damping)
        for name in ("bounce", "roll", "pitch"):
            assert modes[name].undamped_frequency_hz == pytest.approx(
                modes[name].frequency_hz, rel=0.05)
    # body modes near 1 Hz, wheel hop near 6-8 Hz (k_t / m_t)
    assert 0.5 < light["bounce"].frequency_hz < 2.0
    assert 5.0 < light["wheel_hop_bounce"].frequency_hz < 9.0
    # a closed spring stiffens faster than the mass grows: damping ratio falls with load
    assert heavy["bounce"].damping_ratio < light["bounce"].damping_ratio


def test_linearisation_matches_mujoco_finite_differences() -> None:
    mass = 15_742.0
    bus = BusModel(BusParams().with_mass(mass))
    d = bus.make_data()
    nv = bus.model.nv
    na = bus.model.na
    A = np.zeros((2 * nv + na, 2 * nv + na))
    mujoco.mjd_transitionFD(bus.model, d, 1e-7, True, A, None, None, None)
    dt = bus.timestep_s
    M, C, K, _ = system_matrices(BusParams(), mass)
    minv = np.linalg.inv(M[0])
    # continuous-time accel Jacobians from the discrete transition: dv' = dt * (dA/dx)
    dacc_dq = (A[nv:2 * nv, :nv]) / dt
    dacc_dv = (A[nv:2 * nv, nv:2 * nv] - np.eye(nv)) / dt
    np.testing.assert_allclose(dacc_dq, -minv @ K[0], rtol=1e-3, atol=1e-2)
    np.testing.assert_allclose(dacc_dv, -minv @ C[0], rtol=1e-3, atol=1e-2)


def test_crushed_spring_raises_named_divergence() -> None:
    with pytest.raises(SimulationDiverged) as info:
        simulate([20_000.0], Sine(0.5, 7.0), 3.0)
    err = info.value
    assert err.corner in N.CORNERS
    assert 0 < err.time_s < 3.0
    assert "crushed" in str(err) and "corner" in str(err)


def test_simulate_argument_errors() -> None:
    with pytest.raises(ValueError, match="duration_s=0"):
        simulate([15_000.0], Flat(), 0)
    with pytest.raises(ValueError, match="unknown channel 'speed'"):
        simulate([15_000.0], Flat(), 1.0, channels=["speed"])

    class BadRoad:
        def heights(self, t):
            return np.full((np.size(t), 4), np.nan)

    with pytest.raises(ValueError, match="NaN"):
        simulate([15_000.0], BadRoad(), 1.0)


def test_batch_equals_single_runs_and_is_thread_independent() -> None:
    masses = [12_200.0, 16_000.0, 19_500.0]
    road = Sine(0.02, 2.0)
    batch1 = simulate(masses, road, 1.0, nthread=1, segment_steps=137)
    batch2 = simulate(masses, road, 1.0, nthread=2)
    for name in CHANNELS:
        np.testing.assert_array_equal(batch1[name], batch2[name])
    for i, m in enumerate(masses):
        single = simulate([m], road, 1.0)
        for name in CHANNELS:
            np.testing.assert_array_equal(single[name][0], batch1[name][i])


def test_channels_are_consistent() -> None:
    res = simulate([15_742.0], Sine(0.03, 1.3), 2.0)
    s = airspring.static_state(BusParams(), 15_742.0)
    np.testing.assert_allclose(res["spring_height_m"][0], s.height_m + res["deflection_m"][0])
    np.testing.assert_allclose(res["spring_pressure_pa"][0] * res["spring_height_m"][0] ** 1.3,
                               7.75e5 * 0.3**1.3, rtol=1e-12)
    np.testing.assert_allclose(res["road_m"][0][:, 0], 0.03 * np.sin(2 * np.pi * 1.3
                                                                     * res.time_s), atol=1e-12)
    # Euler: v_{k+1} - v_k = dt a_k, so accelerations are exactly consistent with rates
    dt = res.dt_s
    rate = res["deflection_rate_mps"][0]
    acc = res["corner_accel_mps2"][0] - res["wheel_accel_mps2"][0]
    np.testing.assert_allclose(np.diff(rate, axis=0), dt * acc[:-1], atol=1e-10)
    assert res["cg_accel_mps2"][0][0] == pytest.approx(0.0, abs=1e-6)


def test_per_simulation_parameters_equal_separately_built_models() -> None:
    """A batch whose buses differ in springs, tyres, dampers and unsprung masses equals the
    same buses simulated one by one with models built from their own parameters."""
    base = BusParams()
    variants = [
        base,
        with_overrides(base, {"front.air_spring.free_pressure_pa": 8.2e5,
                              "rear.tyre.stiffness_n_per_m": 7.1e5}),
        with_overrides(base, {"front.damper.damping_n_s_per_m": 9000.0,
                              "rear.unsprung_mass_kg": 470.0,
                              "body.pitch_gyration_radius_m": 3.3}),
    ]
    masses = [12_200.0, 15_742.0, 19_000.0]
    road = Sine(0.03, 1.7)
    batch = simulate(masses, road, 1.5, per_sim_params=variants)
    for i, (p, m) in enumerate(zip(variants, masses, strict=True)):
        single = simulate([m], road, 1.5, params=p)
        for name in CHANNELS:
            np.testing.assert_allclose(batch[name][i], single[name][0], rtol=1e-12,
                                       atol=1e-9, err_msg=name)
    with pytest.raises(ValueError, match="front.track_width_m=2.0 differs"):
        simulate([15_000.0], road, 0.1,
                 per_sim_params=[with_overrides(base, {"front.track_width_m": 2.0})])
    with pytest.raises(ValueError, match="2 parameter sets for 3 masses"):
        simulate(masses, road, 0.1, per_sim_params=variants[:2])


def _step_timer(model, data, nstep: int = 20) -> tuple[float, int]:
    """(duration, count) of MuJoCo's mjTIMER_STEP over nstep fresh steps."""
    t = data.timer[mujoco.mjtTimer.mjTIMER_STEP]
    t.duration, t.number = 0.0, 0
    mujoco.mj_step(model, data, nstep=nstep)
    return t.duration, t.number


def test_timers_off_zeroes_profiling_only_inside_and_restores_the_callback() -> None:
    from busuq.envs.timers import timers_off

    bus = BusModel()
    d = bus.make_data()
    assert _step_timer(bus.model, d)[0] > 0  # the bindings' clock
    with timers_off:
        assert _step_timer(bus.model, d) == (0.0, 20)  # counts advance, durations 0
        with timers_off:  # re-entrant
            assert _step_timer(bus.model, d)[0] == 0.0
        assert _step_timer(bus.model, d)[0] == 0.0  # still off after the inner exit
    assert _step_timer(bus.model, d)[0] > 0
    assert mujoco.get_mjcb_time() is None
    # a user's own clock is put back, and not called inside
    calls = []

    def clock() -> float:
        calls.append(1)
        return float(len(calls))

    mujoco.set_mjcb_time(clock)
    try:
        with timers_off:
            mujoco.mj_step(bus.model, d)
        assert not calls and mujoco.get_mjcb_time() is clock
        mujoco.mj_step(bus.model, d)
        assert calls
    finally:
        mujoco.set_mjcb_time(None)


def test_physics_does_not_depend_on_the_profiling_clock() -> None:
    from busuq.envs.timers import timers_off

    bus = BusModel()
    d = bus.make_data()
    d.qvel[:] = 0.05  # a free oscillation
    b = mjbatch.Batch(bus.model, 2, 2)
    b.qvel[...] = d.qvel
    b.ctrl[...] = d.ctrl
    b.act[...] = d.act
    with timers_off:
        b.step(nstep=300)
    mujoco.mj_step(bus.model, d, nstep=300)  # the bindings' clock
    for i in range(2):
        np.testing.assert_array_equal(np.asarray(b.qpos)[i], d.qpos)
        np.testing.assert_array_equal(np.asarray(b.qvel)[i], d.qvel)
    assert mujoco.get_mjcb_time() is None


def test_physics_only_model_has_the_same_ids_and_trajectory() -> None:
    full, bare = BusModel(), BusModel(visual=False)
    assert (bare.model.ngeom, bare.model.nsite, bare.model.ncam, bare.model.nlight) == (0,) * 4
    assert full.model.ngeom and full.model.ncam
    for field in ("nbody", "njnt", "nv", "ntendon", "nu", "na"):
        assert getattr(bare.model, field) == getattr(full.model, field)
    for name, ids in vars(full.index).items():
        np.testing.assert_array_equal(getattr(bare.index, name), ids)
    for bus in (full, bare):
        bus.set_mass(17_500.0)
    d1, d2 = full.make_data(), bare.make_data()
    for d in (d1, d2):
        d.qvel[:] = 0.05
        d.ctrl[full.index.tyre] = [0.02, -0.01, 0.015, 0.0]
    mujoco.mj_step(full.model, d1, nstep=400)
    mujoco.mj_step(bare.model, d2, nstep=400)
    np.testing.assert_array_equal(d1.qpos, d2.qpos)
    np.testing.assert_array_equal(d1.qvel, d2.qvel)
    np.testing.assert_array_equal(d1.act, d2.act)


@pytest.mark.parametrize("spring_model", ["polytropic", "linear"])
def test_mass_fields_equal_per_bus_params_fields(spring_model: str) -> None:
    """The vectorised mass fields are the per-bus parameter fields, bit for bit."""
    bus = BusModel(spring_model=spring_model)
    masses = np.random.default_rng(3).uniform(5_000.0, 40_000.0, 500)
    fast = bus.mass_fields(masses)
    slow = bus.params_fields([bus.params.with_mass(m) for m in masses])
    assert set(fast) == {"body_mass", "body_inertia", "actuator_biasprm"}
    for name, value in fast.items():
        np.testing.assert_array_equal(value, slow[name])
    one = bus.mass_fields(masses[7])
    for name, value in one.items():
        np.testing.assert_array_equal(value[0], fast[name][7])
    with pytest.raises(ValueError, match="mass"):
        bus.mass_fields([15_000.0, 50_000.0])


def test_physical_mass_range() -> None:
    p = BusParams()
    assert p.mass_range_kg == (12_200.0, 20_000.0)
    assert load_preset("table1").mass_range_kg == (12_200.0, 20_000.0)
    with pytest.raises(ValueError, match=r"laden_mass_kg=10000.0 kg .*\(12200, 40000\] kg"):
        with_overrides(p, {"body.laden_mass_kg": 10_000.0})
    with pytest.raises(ValueError, match=r"empty_mass_kg=100.0 kg"):
        with_overrides(p, {"body.empty_mass_kg": 100.0})


def test_a_preset_that_is_not_utf8_names_file_and_line(tmp_path) -> None:
    f = tmp_path / "p.toml"
    f.write_bytes(b"[body]\nsprung_mass_kg = 15000.0 # \x9e\n")
    with pytest.raises(ValueError, match=r"p\.toml: line 2, byte 28: not UTF-8"):
        load_preset(f)
