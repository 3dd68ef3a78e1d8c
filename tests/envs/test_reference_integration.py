"""The MuJoCo model against an independent integration of the paper's equations.

The reference below is written from the paper (Eqs. 5-8, Table 1) with the restoring damper
and tyre signs, integrated with ``scipy.integrate.solve_ivp``; it shares no code with
``busuq.envs`` (Table 1 is typed in again on purpose).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from busuq.envs.simulate import simulate

# --- Table 1, typed in independently --------------------------------------------------
G = 9.81
P0, H0, AREA, LAM, PATM = 7.75e5, 0.3, 0.042, 1.3, 101_000.0
C_DAMP, KT, MT = 11_085.0, 650_000.0, 435.0
LF = LR = 4.425
BF, BR = 1.744, 1.529
X = np.array([LF, LF, -LR, -LR])
Y = np.array([BF / 2, -BF / 2, BR / 2, -BR / 2])


class SineRoad:
    def __init__(self, amplitude_m: float, frequency_hz: float, delay_s: float | None):
        self.a, self.f, self.tau = amplitude_m, frequency_hz, delay_s

    def heights(self, t):
        t = np.asarray(t, float)
        front = self.a * np.sin(2 * np.pi * self.f * t)
        if self.tau is None:
            rear = front
        else:
            rear = np.where(t >= self.tau, self.a * np.sin(2 * np.pi * self.f * (t - self.tau)),
                            0.0)
        return np.stack([front, front, rear, rear], axis=-1)


def reference(mass_kg: float, road: SineRoad, t_eval: np.ndarray):
    """Integrate Eq. 8 (restoring signs) with an adaptive Runge-Kutta method."""
    ms = mass_kg
    ix, iy = ms * 0.9**2, ms * 3.0**2
    f0 = 0.5 * ms * G * np.array([LR, LR, LF, LF]) / (LF + LR)  # Eq. 6
    pm0 = f0 / AREA + PATM
    hm0 = (P0 * AREA / (f0 + PATM * AREA)) ** (1 / LAM) * H0  # Eq. 7

    def forces(y, t):
        zs, tx, ty, zt = y[0], y[1], y[2], y[3:7]
        vzs, vtx, vty, vzt = y[7], y[8], y[9], y[10:14]
        d = zs + Y * tx + X * ty - zt
        dd = vzs + Y * vtx + X * vty - vzt
        f_spring = AREA * (pm0 * (hm0 / (hm0 + d)) ** LAM - PATM)
        f_susp = f_spring - C_DAMP * dd
        q = road.heights(np.array([t]))[0]
        f_tyre = (f0 + MT * G) + KT * (q - zt)
        return f_susp, f_tyre, d, zt, q

    def rhs(t, y):
        f_susp, f_tyre, *_ = forces(y, t)
        acc = np.empty(7)
        acc[0] = f_susp.sum() / ms - G
        acc[1] = (Y * f_susp).sum() / ix
        acc[2] = (X * f_susp).sum() / iy
        acc[3:] = (-f_susp + f_tyre) / MT - G
        return np.concatenate([y[7:], acc])

    y0 = np.zeros(14)
    # split at the rear-road kink so the adaptive solver does not step over it
    breaks = [0.0] + ([road.tau] if road.tau else []) + [t_eval[-1]]
    ys = []
    for a, b in zip(breaks[:-1], breaks[1:], strict=True):
        sel = t_eval[(t_eval >= a) & (t_eval <= b)] if b == t_eval[-1] else \
            t_eval[(t_eval >= a) & (t_eval < b)]
        sol = solve_ivp(rhs, (a, b), y0, method="DOP853", t_eval=sel, rtol=1e-10,
                        atol=1e-12, max_step=2e-3)
        ys.append(sol.y.T)
        y0 = solve_ivp(rhs, (a, b), y0, method="DOP853", rtol=1e-10, atol=1e-12,
                       max_step=2e-3).y[:, -1]
    y = np.concatenate(ys)
    out = {"cg_accel_mps2": [], "deflection_m": [], "wheel_load_n": []}
    for k, t in enumerate(t_eval):
        acc = rhs(t, y[k])[7:]
        _, _, d, zt, q = forces(y[k], t)
        out["cg_accel_mps2"].append(acc[0])
        out["deflection_m"].append(d)
        out["wheel_load_n"].append(KT * (zt - q))
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.slow
@pytest.mark.parametrize("mass_kg", [12_200.0, 16_100.0, 20_000.0])
@pytest.mark.parametrize("delayed", [False, True])
def test_sine_maxima_match_independent_integration(mass_kg: float, delayed: bool) -> None:
    tau = (LF + LR) / 16.67 if delayed else None
    road = SineRoad(0.05, 1.0, tau)
    res = simulate([mass_kg], road, 5.0,
                   channels=["cg_accel_mps2", "deflection_m", "wheel_load_n"])
    t = res.time_s
    ref = reference(mass_kg, road, t[::5])
    for name in ("cg_accel_mps2", "deflection_m", "wheel_load_n"):
        ours = np.max(np.abs(res[name][0]))
        theirs = np.max(np.abs(ref[name]))
        assert ours == pytest.approx(theirs, rel=5e-3), name
    # the whole time history, not only the maxima, follows the reference
    dev = np.max(np.abs(res["deflection_m"][0][::5] - ref["deflection_m"]))
    assert dev < 5e-3 * np.max(np.abs(ref["deflection_m"]))
