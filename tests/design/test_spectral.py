"""Random-road RMS of the linear bus: against independent computations and a simulation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, signal

from busuq.design.spectral import RoadSpectrum, frequency_nodes, responses, road_psd
from busuq.envs import mjcf
from busuq.envs.iso2631 import wk_response, wk_sos
from busuq.envs.linear import frf, system_matrices
from busuq.envs.params import BusParams, with_overrides
from busuq.envs.roads import iso8608_road

SPEED = 13.89
GD_C = 256e-6


def _both(params: BusParams, **values: float) -> BusParams:
    over = {}
    for path, v in values.items():
        path = path.replace("__", ".")
        over[f"front.{path}"] = v
        over[f"rear.{path}"] = v
    return with_overrides(params, over)


DESIGNS = {
    "table1": BusParams(),
    "soft_light_damping": _both(BusParams(), damper__damping_n_s_per_m=2000.0,
                                air_spring__effective_area_m2=0.07,
                                air_spring__free_pressure_pa=1.5e6,
                                air_spring__free_height_m=0.2),
    "stiff_heavy_damping": _both(BusParams(), damper__damping_n_s_per_m=40000.0,
                                 air_spring__effective_area_m2=0.025,
                                 air_spring__free_pressure_pa=4e5),
    "aux_volume": _both(BusParams(), air_spring__auxiliary_volume_m3=0.02,
                        damper__damping_n_s_per_m=3000.0),
}


def _reference(params: BusParams, mass: float, tracks: str = "independent") -> np.ndarray:
    """Adaptive quadrature of a per-frequency 7x7 solve: [wk, acc, defl x4, load x4] RMS."""
    M, C, K, B = system_matrices(params, mass)
    M, C, K = M[0], C[0], K[0]
    tau = params.wheelbase_m / SPEED
    xs, ys = mjcf.corner_geometry(params)
    kt = np.array([params.front.tyre.stiffness_n_per_m] * 2
                  + [params.rear.tyre.stiffness_n_per_m] * 2)
    if tracks == "independent":
        inputs = [np.array([1, 0, 1, 0]), np.array([0, 1, 0, 1])]
    else:
        inputs = [np.array([1, 1, 1, 1])]

    def psd(f: float) -> np.ndarray:
        w = 2 * np.pi * f
        z = K - w * w * M + 1j * w * C
        total = np.zeros(10)
        for sel in inputs:
            q = sel * np.array([1, 1, np.exp(-1j * w * tau), np.exp(-1j * w * tau)])
            x = np.linalg.solve(z, B @ q)
            acc = -w * w * x[0]
            d = np.array([x[0] + ys[i] * x[1] + xs[i] * x[2] - x[3 + i] for i in range(4)])
            y = np.concatenate([[acc * wk_response(f), acc], d, kt * (x[3:] - q)])
            total += np.abs(y) ** 2
        return total * GD_C * 0.1**2 * SPEED / f**2

    pts = np.geomspace(0.15, 35.0, 90)
    edges = np.concatenate([[0.1], pts, [40.0]])
    ms = sum(integrate.quad_vec(psd, a, b, epsrel=1e-10, epsabs=0.0)[0]
             for a, b in zip(edges[:-1], edges[1:], strict=True))
    return np.sqrt(ms)


def _ours(params: BusParams, masses, tracks: str = "independent", refine: int = 1):
    r = responses(params, np.asarray(masses, float), RoadSpectrum(tracks=tracks), refine=refine)
    return np.column_stack([r.wk_rms_mps2, r.accel_rms_mps2, r.deflection_rms_m,
                            r.wheel_load_rms_n])


@pytest.mark.slow
@pytest.mark.parametrize("name", list(DESIGNS))
def test_rms_equals_an_independent_adaptive_integration(name: str) -> None:
    params = DESIGNS[name]
    masses = [12_200.0, 20_000.0]
    got = _ours(params, masses)
    for i, m in enumerate(masses):
        ref = _reference(params, m)
        np.testing.assert_allclose(got[i], ref, rtol=2e-5, err_msg=f"{name} at {m} kg")


def test_identical_tracks_match_linear_frf_with_rear_delay() -> None:
    """With both tracks the same profile, every output is |FRF(all wheels, rear delayed)|^2
    S_q integrated: busuq.envs.linear.frf carries the delay on its own code path."""
    params = DESIGNS["table1"]
    tau = params.wheelbase_m / SPEED
    f = np.geomspace(0.1, 40.0, 20001)
    h = frf(params, 15_000.0, f, rear_delay_s=tau)
    s = road_psd(f, SPEED, GD_C)
    wk2 = np.abs(wk_response(f)) ** 2

    def rms(g):
        return np.sqrt(integrate.simpson(g, x=f))

    expect = [rms(np.abs(h["cg_accel_mps2"][0]) ** 2 * s * wk2),
              rms(np.abs(h["cg_accel_mps2"][0]) ** 2 * s)]
    expect += [rms(np.abs(h["deflection_m"][0, :, c]) ** 2 * s) for c in range(4)]
    expect += [rms(np.abs(h["wheel_load_n"][0, :, c]) ** 2 * s) for c in range(4)]
    got = _ours(params, [15_000.0], tracks="identical")[0]
    np.testing.assert_allclose(got, expect, rtol=2e-5)


def test_independent_tracks_are_half_the_roll_and_heave_power_of_identical_ones() -> None:
    """Heave is driven by (zL + zR)/2: independent tracks give it half the power of
    identical ones, so the CG acceleration RMS is 1/sqrt(2) of the identical-track RMS;
    the cross-spectral front/rear term is the same for both."""
    params = DESIGNS["table1"]
    ind = _ours(params, [16_000.0])[0]
    ide = _ours(params, [16_000.0], tracks="identical")[0]
    np.testing.assert_allclose(ind[:2], ide[:2] / np.sqrt(2.0), rtol=1e-9)


def test_frequency_rule_integrates_lorentzians_at_the_poles_exactly() -> None:
    """The pole-adapted rule integrates sum_k 1/((f - f_k)^2 + g_k^2) within 1e-5 of its
    closed form, for light and heavy damping."""
    for params in DESIGNS.values():
        M, C, K, _ = system_matrices(params, np.array([12_200.0, 20_000.0]))
        f, w = frequency_nodes(M, C, K, (0.1, 40.0))
        d = M.shape[1]
        minv = 1.0 / np.diagonal(M, axis1=1, axis2=2)
        A = np.zeros((2, 2 * d, 2 * d))
        A[:, :d, d:] = np.eye(d)
        A[:, d:, :d] = -minv[:, :, None] * K
        A[:, d:, d:] = -minv[:, :, None] * C
        for i in range(2):
            lam = np.linalg.eigvals(A[i])
            lam = lam[lam.imag > 0]
            fk, gk = lam.imag / (2 * np.pi), -lam.real / (2 * np.pi)
            g = np.sum(1.0 / ((f[i][:, None] - fk) ** 2 + gk**2), axis=1)
            exact = np.sum((np.arctan((40.0 - fk) / gk) - np.arctan((0.1 - fk) / gk)) / gk)
            assert abs(w[i] @ g / exact - 1.0) < 1e-5


def test_finer_frequency_rules_converge_to_the_default() -> None:
    params = DESIGNS["soft_light_damping"]
    masses = [12_200.0, 16_000.0, 20_000.0]
    r1, r2, r4 = (_ours(params, masses, refine=k) for k in (1, 2, 4))
    np.testing.assert_allclose(r1, r4, rtol=2e-5)
    assert np.max(np.abs(r2 / r4 - 1)) <= np.max(np.abs(r1 / r4 - 1)) + 1e-12


def test_nodes_move_smoothly_with_the_parameters() -> None:
    """Finite differences of the RMS over a wide range of steps agree (no jumps in the
    rule): the optimiser's gradients are meaningful."""
    base = DESIGNS["table1"]
    d = []
    for h in (1e-3, 1e-4, 1e-5):
        hi = _both(base, damper__damping_n_s_per_m=11085.0 * (1 + h))
        lo = _both(base, damper__damping_n_s_per_m=11085.0 * (1 - h))
        d.append((_ours(hi, [15_000.0])[0, 0] - _ours(lo, [15_000.0])[0, 0]) / (2 * h))
    np.testing.assert_allclose(d, d[0], rtol=1e-3)


def _state_space(params: BusParams, mass: float):
    M, C, K, B = (a[0] if a.ndim == 3 else a for a in system_matrices(params, mass))
    minv = np.linalg.inv(M)
    A = np.block([[np.zeros((7, 7)), np.eye(7)], [-minv @ K, -minv @ C]])
    Bs = np.vstack([np.zeros((7, 4)), minv @ B])
    xs, ys = mjcf.corner_geometry(params)
    jac = np.zeros((4, 7))
    jac[:, 0], jac[:, 1], jac[:, 2] = 1.0, ys, xs
    jac[np.arange(4), 3 + np.arange(4)] = -1.0
    kt = params.front.tyre.stiffness_n_per_m
    Cout = np.vstack([A[7:8], np.hstack([jac, np.zeros((4, 7))]),
                      np.hstack([kt * np.eye(4, 7, 3), np.zeros((4, 7))])])
    Dout = np.vstack([Bs[7:8], np.zeros((4, 4)), -kt * np.eye(4)])
    return A, Bs, Cout, Dout


@pytest.mark.slow
def test_rms_equals_a_time_domain_simulation_of_the_linear_system() -> None:
    """An ISO 8608 class C profile (independent tracks, rear on the front's track delayed)
    through the linear state-space model: time RMS over one road period within 1.5 %.

    Per corner, one realisation carries a random left/right cross term (the same bin of
    both tracks); it cancels between the left and right corners of an axle, so deflection
    and wheel load are compared as axle means of the mean square."""
    params = DESIGNS["table1"]
    mass = 15_000.0
    window = 200.0
    road = iso8608_road("C", speed_mps=SPEED, wheelbase_m=params.wheelbase_m,
                        length_m=SPEED * window, band_cpm=(0.1 / SPEED, 40.0 / SPEED),
                        tracks="independent", ramp_length_m=20.0, seed=3)
    dt = 1e-3
    settle = 10.0
    t = np.arange(0.0, settle + window, dt)
    q = road.heights(t)
    A, Bs, Cout, Dout = _state_space(params, mass)
    sysd = signal.cont2discrete((A, Bs, Cout, Dout), dt, method="foh")
    _, y, _ = signal.dlsim(sysd[:4] + (dt,), q)
    k0 = int(settle / dt)
    aw = signal.sosfilt(wk_sos(1.0 / dt), y[:, 0])[k0:]
    ms = np.mean(y[k0:, 1:] ** 2, axis=0).reshape(2, 2, 2).mean(axis=2)  # (defl/load, axle)
    sim = np.concatenate([[np.sqrt(np.mean(aw**2)), np.sqrt(np.mean(y[k0:, 0] ** 2))],
                          np.sqrt(ms).ravel()])
    got = _ours(params, [mass])[0]
    pred = np.concatenate([got[:2], np.sqrt((got[2:].reshape(2, 2, 2) ** 2).mean(axis=2)).ravel()])
    np.testing.assert_allclose(sim, pred, rtol=0.015)


def test_an_orifice_reservoir_matches_linear_frf_and_its_limits() -> None:
    """An orifice reservoir's K(w) in the impedance: identical tracks against the dense
    integral of busuq.envs.linear.frf (which builds K(w) on its own path); a huge
    conductance equals the rigid volume, zero conductance the chamber alone."""
    lev = _both(with_overrides(BusParams(), {"front.air_spring.levelling": True,
                                             "front.air_spring.ride_height_m": 0.28,
                                             "rear.air_spring.levelling": True,
                                             "rear.air_spring.ride_height_m": 0.28}),
                air_spring__auxiliary_volume_m3=0.02, damper__damping_n_s_per_m=3000.0)
    orifice = _both(lev, air_spring__orifice_conductance_m3_per_s_pa=1e-7)
    tau = orifice.wheelbase_m / SPEED
    f = np.geomspace(0.1, 40.0, 20001)
    h = frf(orifice, 15_000.0, f, rear_delay_s=tau)
    s = road_psd(f, SPEED, GD_C)
    wk2 = np.abs(wk_response(f)) ** 2

    def rms(g):
        return np.sqrt(integrate.simpson(g, x=f))

    expect = [rms(np.abs(h["cg_accel_mps2"][0]) ** 2 * s * wk2),
              rms(np.abs(h["cg_accel_mps2"][0]) ** 2 * s)]
    expect += [rms(np.abs(h["deflection_m"][0, :, c]) ** 2 * s) for c in range(4)]
    expect += [rms(np.abs(h["wheel_load_n"][0, :, c]) ** 2 * s) for c in range(4)]
    got = _ours(orifice, [15_000.0], tracks="identical")[0]
    np.testing.assert_allclose(got, expect, rtol=2e-5)
    # the limits
    rigid = _ours(lev, [15_000.0])[0]
    np.testing.assert_allclose(
        _ours(_both(lev, air_spring__orifice_conductance_m3_per_s_pa=1e3), [15_000.0])[0],
        rigid, rtol=1e-6)
    # same ride height, no volume; the closed-off model's nodes sit at the rigid spring's
    # poles, so the default rule is within 1e-5 there (the module's figure): compare on the
    # finer rule, where both integrals are converged
    alone = _both(lev, air_spring__auxiliary_volume_m3=0.0)
    np.testing.assert_allclose(
        _ours(_both(lev, air_spring__orifice_conductance_m3_per_s_pa=0.0), [15_000.0],
              refine=2)[0], _ours(alone, [15_000.0], refine=2)[0], rtol=1e-6)
    # and in between it is neither
    mid = _ours(orifice, [15_000.0])[0]
    assert abs(mid[0] / rigid[0] - 1) > 0.01
