"""CAN-log simulator: Eq. 14 integrated at 50 Hz with grades, a driver and sensor models.

A batch of buses is integrated together (numpy arrays of shape (B,), one time loop), so a
few hundred 30-minute logs take seconds to a minute. Each bus has its own
:class:`~busuq.estimation.bus.BusVariation` (fixed per bus) and
:class:`~busuq.estimation.bus.TripConditions` (per log), its own road (grade profile as a
sum of sinusoids in distance, up to about +-5 %), and its own driver:

* launch at 0.5-1.3 m/s^2 to a cruise speed of 25-65 km/h (road tests) / 20-55 km/h
  (telematics), cruise with speed fluctuations and pedal noise, decelerate at
  0.4-1.3 m/s^2 with regeneration, mechanical brake blended in below 2 m/s and whenever
  regeneration cannot deliver, stop, dwell with the brake held;
* in telematics mode passengers board and alight during each dwell (68 kg each).

Sensors: speed with noise and quantisation that reads exactly 0 below 1 km/h, integer logged
torque = gain x true torque (the controller's torque limits apply to the logged value, so
saturation does not reveal the gain), brake flag, accelerometer = dv/dt + g sin(alpha) +
bias + drift + noise. Road tests log at 10 Hz; telematics at 1 Hz with gaps (rows missing in
chunks of 5-120 s, about 2 % of rows). The unmodelled force F_e is an Ornstein-Uhlenbeck
process (about 60 N rms, 2 s correlation time).

Everything is deterministic per seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from busuq.estimation.bus import (
    NOMINAL,
    BusSpec,
    BusVariation,
    TripConditions,
    aero_force_n,
    rolling_coefficient,
    torque_for_force_nm,
    tractive_force_n,
)
from busuq.estimation.logs import Log
from busuq.utils.validation import MASS_RANGE_KG

SIM_RATE_HZ = 50
PASSENGER_KG = 68.0
_DWELL, _ACCEL, _CRUISE, _DECEL = 0, 1, 2, 3


@dataclass
class SimResult:
    """Simulated logs and the truth behind them.

    Attributes:
        logs: one :class:`Log` per bus (telematics logs have gaps).
        truth: per bus a dict of true signals at the logged samples (keys ``time_s``,
            ``speed_mps``, ``accel_mps2``, ``torque_nm``, ``grade_rad``, ``brake_force_n``,
            ``fe_n``, ``mass_kg``) plus the scalars ``variation`` and ``conditions``.
    """

    logs: list[Log]
    truth: list[dict]


def _field(objs, name):
    return np.array([getattr(o, name) for o in objs], dtype=float)


def simulate_batch(
    masses_kg: np.ndarray | list[float],
    rng: np.random.Generator | int,
    *,
    duration_s: float = 1800.0,
    rate_hz: float = 10.0,
    mode: str = "road",
    variations: list[BusVariation] | None = None,
    conditions: list[TripConditions] | None = None,
    spec: BusSpec = NOMINAL,
    gap_fraction: float = 0.02,
    fe_rms_n: float = 60.0,
    sensor_noise: bool = True,
    stop_masses_kg: list[np.ndarray] | None = None,
) -> SimResult:
    """Simulate B logs at once.

    Args:
        masses_kg: (B,) total mass in kg (road tests) or initial mass (telematics).
        rng: numpy Generator or seed.
        duration_s: log length in s.
        rate_hz: logging rate in Hz; must divide 50 Hz (e.g. 50, 10, 5, 1).
        mode: ``"road"`` (fixed mass) or ``"telematics"`` (passengers at stops, gaps).
        variations: per-bus deviations from the spec (default: the nominal bus).
        conditions: per-log conditions (default: nominal).
        spec: the nominal bus.
        gap_fraction: fraction of rows removed as gaps (telematics only).
        fe_rms_n: rms of the unmodelled force F_e in N.
        sensor_noise: add noise and quantisation (False: exact sensors, still integer torque).
        stop_masses_kg: telematics only: per bus the mass in kg after each of its stops, in
            order (the last value holds after the list ends), instead of random boarding and
            alighting (see :mod:`busuq.estimation.service`).

    Returns:
        A :class:`SimResult`.
    """
    rng = np.random.default_rng(rng)
    m = np.array(masses_kg, dtype=float).copy()
    if m.ndim != 1 or m.size == 0:
        raise ValueError(f"masses_kg must be a non-empty 1-D array, got shape {m.shape}")
    lo, hi = MASS_RANGE_KG
    if np.any(~np.isfinite(m) | (m < lo) | (m > hi)):
        raise ValueError(f"masses_kg={m.tolist()} kg outside the allowed range "
                         f"[{lo:g}, {hi:g}] kg")
    if mode not in ("road", "telematics"):
        raise ValueError(f"mode={mode!r} is not one of 'road', 'telematics'")
    if not 10.0 <= duration_s <= 86400.0:
        raise ValueError(f"duration_s={duration_s} s is outside the allowed range [10, 86400] s")
    dec = SIM_RATE_HZ / rate_hz
    if rate_hz <= 0 or abs(dec - round(dec)) > 1e-9:
        raise ValueError(f"rate_hz={rate_hz} Hz must divide {SIM_RATE_HZ} Hz (e.g. 50, 10, 5, 1)")
    dec = int(round(dec))
    B = m.size
    if stop_masses_kg is not None:
        if mode != "telematics":
            raise ValueError("stop_masses_kg needs mode='telematics' (road tests keep their mass)")
        if len(stop_masses_kg) != B:
            raise ValueError(f"stop_masses_kg must have {B} entries, got {len(stop_masses_kg)}")
        sched = [np.asarray(v, dtype=float).ravel() for v in stop_masses_kg]
        for b, v in enumerate(sched):
            if v.size == 0 or np.any(~np.isfinite(v) | (v < lo) | (v > hi)):
                raise ValueError(f"stop_masses_kg[{b}] must be a non-empty list of masses in "
                                 f"the allowed range [{lo:g}, {hi:g}] kg")
        n_stops = np.zeros(B, int)
    var = variations or [BusVariation() for _ in range(B)]
    cond = conditions or [TripConditions() for _ in range(B)]
    if len(var) != B or len(cond) != B:
        raise ValueError(f"variations/conditions must have {B} entries, got {len(var)}/{len(cond)}")
    gain, eta, dscale = (
        _field(var, "torque_gain"),
        _field(var, "efficiency"),
        _field(var, "drag_scale"),
    )
    jscale, bias = _field(var, "rotational_scale"), _field(var, "accel_bias_mps2")
    rscale, wind = _field(cond, "rolling_scale"), _field(cond, "wind_mps")
    drift = _field(cond, "bias_drift_mps2_per_h") / 3600.0
    telem = mode == "telematics"
    dt = 1.0 / SIM_RATE_HZ
    g = spec.gravity_mps2
    J = jscale * spec.rotational_mass_kg
    # road: grade = sum_k A_k sin(2 pi x / L_k + p_k)
    K = 3
    amp = rng.uniform(0.0, 0.02, (B, K)) * rng.choice([0.5, 1.0, 1.5], (B, 1))
    wl = rng.uniform(150.0, 2000.0, (B, K))
    ph = rng.uniform(0, 2 * np.pi, (B, K))
    vmax_cruise = 55.0 if telem else 64.0
    vmin_cruise = 20.0 if telem else 25.0

    def new_trip(mask):
        k = int(mask.sum())
        vc[mask] = rng.uniform(vmin_cruise, vmax_cruise, k) / 3.6
        alaunch[mask] = rng.uniform(0.5, 1.3, k)
        adecel[mask] = rng.uniform(0.4, 1.3, k)
        ctimer[mask] = rng.uniform(5.0, 60.0 if telem else 90.0, k)
        famp[mask] = rng.uniform(0.0, 1.5, k)
        fper[mask] = rng.uniform(8.0, 30.0, k)

    vc, alaunch, adecel, ctimer = (np.zeros(B) for _ in range(4))
    famp, fper = np.zeros(B), np.ones(B)
    new_trip(np.ones(B, bool))
    phase = np.full(B, _DWELL)
    dwell = rng.uniform(2.0, 20.0, B)
    v = np.zeros(B)
    x = np.zeros(B)
    torque = np.zeros(B)
    pedal = np.zeros(B)
    fe = rng.normal(0.0, fe_rms_n, B)
    steps = int(round(duration_s * SIM_RATE_HZ))
    n_out = steps // dec
    rec = {
        k: np.zeros((n_out, B))
        for k in (
            "speed_mps",
            "accel_mps2",
            "torque_nm",
            "grade_rad",
            "brake_force_n",
            "fe_n",
            "mass_kg",
            "brake",
        )
    }
    tau_fe, tau_pedal, tau_motor = 2.0, 1.5, 0.15
    a_fe = np.exp(-dt / tau_fe)
    a_pd = np.exp(-dt / tau_pedal)
    sd_pd = rng.uniform(300.0, 1200.0, B)  # pedal noise rms in N (driver style)
    min_mass, max_mass = spec.min_mass_kg, spec.max_mass_kg
    for n in range(steps):
        t = n * dt
        alpha = np.sum(amp * np.sin(2 * np.pi * x[:, None] / wl + ph), axis=1)
        sa, ca = np.sin(alpha), np.cos(alpha)
        fa = aero_force_n(v - wind, spec, dscale)
        fr = m * g * rolling_coefficient(v, spec, rscale) * ca
        fg = m * g * sa
        # driver: desired acceleration per phase
        a_des = np.zeros(B)
        acc_m = phase == _ACCEL
        a_des[acc_m] = np.minimum(alaunch[acc_m], 0.6 * (vc[acc_m] - v[acc_m]) + 0.1)
        cr_m = phase == _CRUISE
        vref = np.minimum(vc + famp * np.sin(2 * np.pi * t / fper), spec.top_speed_mps - 0.5)
        a_des[cr_m] = np.clip(0.5 * (vref[cr_m] - v[cr_m]), -0.6, 0.6)
        de_m = phase == _DECEL
        a_des[de_m] = -adecel[de_m]
        pedal = a_pd * pedal + np.sqrt(1 - a_pd**2) * rng.standard_normal(B) * sd_pd
        f_req = (m + J) * a_des + fa + fr + fg + np.where(acc_m | cr_m, pedal, 0.0)
        t_cmd = torque_for_force_nm(f_req, spec, eta)
        omega = np.maximum(v, 0.5) * spec.final_drive_ratio / spec.wheel_radius_m
        # the motor controller limits its own (logged) torque: true limits are limit / gain
        t_hi = np.minimum(spec.max_torque_nm, spec.max_power_w / omega) / gain
        t_lo = spec.min_torque_nm * np.clip((v - 1.0) / 2.0, 0.0, 1.0) / gain
        t_cmd = np.clip(t_cmd, t_lo, t_hi)
        t_cmd = np.where(phase == _DWELL, 0.0, t_cmd)
        torque = torque + (t_cmd - torque) * (dt / (tau_motor + dt))
        torque = np.clip(torque, t_lo, t_hi)
        ft = tractive_force_n(torque, spec, eta)
        fe = a_fe * fe + np.sqrt(1 - a_fe**2) * rng.standard_normal(B) * fe_rms_n
        # mechanical brake: in decel when regeneration cannot deliver (or below 2 m/s)
        fb = np.where(de_m, np.maximum(0.0, ft - f_req), 0.0)
        fb = np.where(de_m & (v > 2.0) & (fb < 300.0), 0.0, fb)
        a = (ft - fa - fr - fg - fb + fe) / (m + J)
        v_new = v + a * dt
        hold = (phase == _DWELL) | (v_new < 0.0)
        # hold: the brake takes whatever force keeps (or brings) the bus at v = 0
        a = np.where(hold, -v / dt, a)
        fb = np.where(hold, ft - fa - fr - fg + fe - (m + J) * a, fb)
        v_new = np.where(hold, 0.0, v_new)
        brake_on = hold | (fb > 0.0)
        if n % dec == 0 and n // dec < n_out:
            i = n // dec
            rec["speed_mps"][i] = v
            rec["accel_mps2"][i] = a
            rec["torque_nm"][i] = torque
            rec["grade_rad"][i] = alpha
            rec["brake_force_n"][i] = fb
            rec["fe_n"][i] = fe
            rec["mass_kg"][i] = m
            rec["brake"][i] = brake_on
        x = x + v * dt + 0.5 * a * dt * dt
        v = v_new
        # phase transitions
        ctimer = np.where(cr_m, ctimer - dt, ctimer)
        to_cruise = acc_m & (v >= vc - 0.3)
        to_decel = cr_m & (ctimer <= 0.0)
        to_dwell = (de_m | acc_m) & (v <= 0.0) & (t > 1.0)
        to_dwell &= de_m  # a launch that rolls back simply keeps launching
        dwell = np.where(phase == _DWELL, dwell - dt, dwell)
        to_launch = (phase == _DWELL) & (dwell <= 0.0)
        phase = np.where(to_cruise, _CRUISE, phase)
        phase = np.where(to_decel, _DECEL, phase)
        if to_dwell.any():
            phase = np.where(to_dwell, _DWELL, phase)
            k = int(to_dwell.sum())
            dwell[to_dwell] = rng.uniform(8.0, 45.0, k) if telem else rng.uniform(3.0, 15.0, k)
            if telem and stop_masses_kg is not None:
                for b in np.flatnonzero(to_dwell):
                    m[b] = sched[b][min(n_stops[b], sched[b].size - 1)]
                    n_stops[b] += 1
            elif telem:
                board = rng.poisson(rng.uniform(0.0, 12.0, k))
                alight = rng.poisson(rng.uniform(0.0, 12.0, k))
                m[to_dwell] = np.clip(
                    m[to_dwell] + PASSENGER_KG * (board - alight), min_mass, max_mass
                )
        if to_launch.any():
            phase = np.where(to_launch, _ACCEL, phase)
            new_trip(to_launch)
    return _sensors(
        rec, rng, dec, rate_hz, telem, gain, bias, drift, gap_fraction, sensor_noise, var, cond
    )


def _sensors(rec, rng, dec, rate_hz, telem, gain, bias, drift, gap_fraction, noise, var, cond):
    n_out, B = rec["speed_mps"].shape
    t = np.arange(n_out) / rate_hz
    g = NOMINAL.gravity_mps2
    logs, truth = [], []
    v_res = (0.1 if telem else 1.0 / 256.0) / 3.6
    for b in range(B):
        v = rec["speed_mps"][:, b]
        a_true = rec["accel_mps2"][:, b]
        alpha = rec["grade_rad"][:, b]
        acc = a_true + g * np.sin(alpha) + bias[b] + drift[b] * t
        vm = v.copy()
        if noise:
            vm = vm + rng.normal(0.0, 0.02, n_out)
            acc = acc + rng.normal(0.0, 0.04, n_out)
            vm = np.round(vm / v_res) * v_res
            acc = np.round(acc, 3)
        vm = np.where(v < 1.0 / 3.6, 0.0, np.maximum(vm, 0.0))
        tq = np.round(gain[b] * rec["torque_nm"][:, b])
        br = rec["brake"][:, b].astype(np.int8)
        keep = np.ones(n_out, bool)
        if telem and gap_fraction > 0:
            target = gap_fraction * n_out
            removed = 0
            while removed < target:
                length = int(rng.uniform(5.0, 120.0) * rate_hz)
                start = int(rng.integers(1, max(2, n_out - length - 1)))
                keep[start : start + length] = False
                removed = int((~keep).sum())
        mass = rec["mass_kg"][:, b]
        sel = np.flatnonzero(keep)
        log = Log(
            time_s=t[sel],
            speed_mps=vm[sel],
            motor_torque_nm=tq[sel],
            brake=br[sel],
            accel_mps2=acc[sel],
            mass_kg=None if telem else float(mass[0]),
            source=f"sim[{b}]",
            mass_timeline_kg=mass[sel] if telem else None,
            meta={"variation": var[b], "conditions": cond[b]},
        )
        logs.append(log)
        tr = {k: rec[k][sel, b].copy() for k in rec}
        tr["time_s"] = t[sel]
        tr["variation"] = var[b]
        tr["conditions"] = cond[b]
        tr["true_mean_mass_kg"] = float(np.mean(mass))
        truth.append(tr)
    return SimResult(logs, truth)


def random_fleet(
    n: int,
    rng: np.random.Generator | int,
    *,
    vary: bool = True,
    mass_range_kg: tuple[float, float] = (12_000.0, 20_000.0),
) -> tuple[np.ndarray, list[BusVariation], list[TripConditions]]:
    """Draw n (mass, bus variation, trip conditions) triples, uniform and independent.

    Args:
        n: number of buses/logs.
        rng: numpy Generator or seed.
        vary: False gives nominal-spec buses and conditions.
        mass_range_kg: uniform mass range in kg.
    """
    rng = np.random.default_rng(rng)
    masses = rng.uniform(*mass_range_kg, n)
    if not vary:
        return masses, [BusVariation() for _ in range(n)], [TripConditions() for _ in range(n)]
    return (
        masses,
        [BusVariation.sample(rng) for _ in range(n)],
        [TripConditions.sample(rng) for _ in range(n)],
    )
