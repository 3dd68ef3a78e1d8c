"""The public bus specification and the longitudinal force model of the paper (Eq. 14/15).

Eq. 14 (the paper, extended with wind, brake force and the regeneration efficiency)::

    (m + J_eq) dv/dt = F_t - 0.5 C_D A_f rho v_air |v_air| - m g f(v) cos(alpha)
                       - m g sin(alpha) - F_brake + F_e

    F_t = T i0 eta / r_w          for T >= 0 (traction)
    F_t = T i0 / (eta r_w)        for T <  0 (regeneration)
    f(v) = 0.0076 + 0.000056 v_kmh

Eq. 15: ``a_sensor = dv/dt + g sin(alpha)`` (plus bias and noise for a real sensor).

All functions are pure numpy and work on scalars and arrays of any (broadcastable) shape.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from busuq.utils.validation import check_number

KMH_PER_MPS = 3.6


@dataclass(frozen=True)
class BusSpec:
    """Nominal (public) specification of the city bus used in Eq. 14.

    The paper names the terms of Eq. 14 but gives a value only for the driveline efficiency
    (0.9, Sec. 3.1.1) and the mass range (Sec. 2.3.2, Table 1); every other constant is
    *assumed*: a typical 12 m battery-electric city bus, the values busuq's simulator and
    estimators are built around. A real operator's bus differs from them, which is what the
    per-bus calibration (:mod:`busuq.estimation.calibrate`) learns.

    Attributes:
        wheel_radius_m: tyre rolling radius r_w in m (assumed: 0.478 m, a 275/70 R22.5 city
            bus tyre).
        final_drive_ratio: main gearbox ratio i0, dimensionless (assumed).
        driveline_efficiency: mechanical efficiency eta, dimensionless (paper, Sec. 3.1.1:
            0.9).
        drag_coefficient: aerodynamic drag coefficient C_D, dimensionless (assumed: 0.65, a
            box-shaped city bus).
        frontal_area_m2: frontal area A_f in m^2 (assumed: 7.8 m^2, 2.55 m wide x ~3.1 m
            high).
        air_density_kg_per_m3: air density rho in kg/m^3 (assumed: 1.206, dry air at
            20 degC and sea level).
        gravity_mps2: gravitational acceleration g in m/s^2 (9.81, as the paper's Table 1).
        rotational_mass_kg: equivalent rotating mass J_eq = sum(I_t)/r_w^2 in kg (assumed).
        rolling_coeff_0: constant part of f(v), dimensionless (assumed: the empirical
            f = 0.0076 + 0.000056 v_kmh of radial tyres on good asphalt; the paper names f
            without a value).
        rolling_coeff_per_kmh: speed part of f(v) in 1/(km/h) (assumed, as above).
        max_torque_nm: largest motor torque in N m (traction limit; assumed).
        min_torque_nm: most negative motor torque in N m (regeneration limit; assumed).
        max_power_w: motor power limit in W (assumed: 250 kW, a typical 12 m e-bus motor).
        top_speed_mps: top speed in m/s (assumed: 70 km/h, a city bus's limiter).
        empty_mass_kg: curb mass in kg (paper, Table 1 and Sec. 2.3.2: 12,200 kg).
        min_mass_kg: smallest total mass the estimators are built for, in kg (the lightest
            test mass of the paper's Table 2, 12,000 kg).
        max_mass_kg: largest total mass the estimators are built for, in kg (paper,
            Sec. 2.3.2: 20,000 kg fully laden).
    """

    wheel_radius_m: float = 0.478
    final_drive_ratio: float = 6.2
    driveline_efficiency: float = 0.9
    drag_coefficient: float = 0.65
    frontal_area_m2: float = 7.8
    air_density_kg_per_m3: float = 1.206
    gravity_mps2: float = 9.81
    rotational_mass_kg: float = 400.0
    rolling_coeff_0: float = 0.0076
    rolling_coeff_per_kmh: float = 0.000056
    max_torque_nm: float = 2800.0
    min_torque_nm: float = -1500.0
    max_power_w: float = 250_000.0
    top_speed_mps: float = 70.0 / KMH_PER_MPS
    empty_mass_kg: float = 12_200.0
    min_mass_kg: float = 12_000.0
    max_mass_kg: float = 20_000.0

    def __post_init__(self) -> None:
        check_number("wheel_radius_m", self.wheel_radius_m, "m", 0.1, 2.0)
        check_number("final_drive_ratio", self.final_drive_ratio, "-", 0.5, 50.0)
        check_number("driveline_efficiency", self.driveline_efficiency, "-", 0.5, 1.0)
        check_number("drag_coefficient", self.drag_coefficient, "-", 0.1, 2.0)
        check_number("frontal_area_m2", self.frontal_area_m2, "m2", 1.0, 20.0)
        check_number("rotational_mass_kg", self.rotational_mass_kg, "kg", 0.0, 5000.0)
        check_number("max_torque_nm", self.max_torque_nm, "N m", 1.0, 1e5)
        check_number("min_torque_nm", self.min_torque_nm, "N m", -1e5, 0.0)
        if not self.min_mass_kg < self.max_mass_kg:
            raise ValueError(
                f"min_mass_kg={self.min_mass_kg} kg must be below max_mass_kg={self.max_mass_kg} kg"
            )

    @property
    def drag_area_m2(self) -> float:
        """C_D A_f in m^2."""
        return self.drag_coefficient * self.frontal_area_m2

    def to_dict(self) -> dict[str, float]:
        """All fields as a JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> BusSpec:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown BusSpec keys {sorted(unknown)}")
        return cls(**data)


#: The nominal bus: the paper's efficiency and masses, every other constant assumed.
NOMINAL = BusSpec()


def tractive_force_n(
    torque_nm: np.ndarray | float, spec: BusSpec = NOMINAL, efficiency: float | None = None
) -> np.ndarray:
    """Wheel force from motor torque, Eq. 14: ``T i0 eta / r_w`` (T >= 0), ``T i0 / (eta r_w)``.

    Args:
        torque_nm: motor torque in N m, any shape; negative is regeneration.
        spec: the bus constants.
        efficiency: driveline efficiency (default ``spec.driveline_efficiency``).

    Returns:
        Force in N, same shape as ``torque_nm``.
    """
    eta = spec.driveline_efficiency if efficiency is None else efficiency
    t = np.asarray(torque_nm, dtype=float)
    k = spec.final_drive_ratio / spec.wheel_radius_m
    return np.where(t >= 0.0, t * k * eta, t * k / eta)


def torque_for_force_nm(
    force_n: np.ndarray | float,
    spec: BusSpec = NOMINAL,
    efficiency: float | np.ndarray | None = None,
) -> np.ndarray:
    """Inverse of :func:`tractive_force_n`: the motor torque in N m giving ``force_n`` N."""
    eta = spec.driveline_efficiency if efficiency is None else efficiency
    f = np.asarray(force_n, dtype=float)
    k = spec.final_drive_ratio / spec.wheel_radius_m
    return np.where(f >= 0.0, f / (k * eta), f * eta / k)


def aero_force_n(
    air_speed_mps: np.ndarray | float, spec: BusSpec = NOMINAL, drag_scale: float = 1.0
) -> np.ndarray:
    """Aerodynamic drag ``0.5 C_D A_f rho v_air |v_air|`` in N (positive opposes travel).

    Args:
        air_speed_mps: speed of the bus relative to the air in m/s (v minus the tail wind).
        spec: the bus constants.
        drag_scale: factor on C_D A_f (a real bus differs from the spec by 0.9-1.1).
    """
    v = np.asarray(air_speed_mps, dtype=float)
    return 0.5 * drag_scale * spec.drag_area_m2 * spec.air_density_kg_per_m3 * v * np.abs(v)


def rolling_coefficient(
    speed_mps: np.ndarray | float, spec: BusSpec = NOMINAL, scale: float = 1.0
) -> np.ndarray:
    """Rolling-resistance coefficient ``f(v) = 0.0076 + 0.000056 v_kmh`` (dimensionless)."""
    v = np.asarray(speed_mps, dtype=float)
    return scale * (spec.rolling_coeff_0 + spec.rolling_coeff_per_kmh * KMH_PER_MPS * v)


def eq14_residual_n(
    *,
    mass_kg: np.ndarray | float,
    accel_mps2: np.ndarray | float,
    speed_mps: np.ndarray | float,
    torque_nm: np.ndarray | float,
    grade_rad: np.ndarray | float,
    brake_force_n: np.ndarray | float,
    wind_mps: np.ndarray | float = 0.0,
    spec: BusSpec = NOMINAL,
    efficiency: float | None = None,
    drag_scale: float = 1.0,
    rotational_scale: float = 1.0,
    rolling_scale: float = 1.0,
) -> np.ndarray:
    """The system error F_e in N that closes Eq. 14 for the given true signals.

    ``F_e = (m + J_eq) dv/dt - F_t + F_aero + m g f cos(alpha) + m g sin(alpha) + F_brake``.
    ``wind_mps`` is the tail wind along the direction of travel (air speed = v - wind).
    """
    m = np.asarray(mass_kg, dtype=float)
    a = np.asarray(accel_mps2, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    alpha = np.asarray(grade_rad, dtype=float)
    g = spec.gravity_mps2
    ft = tractive_force_n(torque_nm, spec, efficiency)
    fa = aero_force_n(v - np.asarray(wind_mps, dtype=float), spec, drag_scale)
    fr = m * g * rolling_coefficient(v, spec, rolling_scale) * np.cos(alpha)
    fg = m * g * np.sin(alpha)
    return (m + rotational_scale * spec.rotational_mass_kg) * a - ft + fa + fr + fg + brake_force_n


@dataclass(frozen=True)
class BusVariation:
    """How one real bus differs from the spec (fixed per bus; a calibration can learn them).

    Attributes:
        torque_gain: logged torque = gain x true torque, dimensionless (range 0.97-1.03).
        efficiency: true driveline efficiency, dimensionless (range 0.85-0.95).
        drag_scale: true C_D A_f / spec C_D A_f (range 0.9-1.1).
        rotational_scale: true J_eq / spec J_eq (range 0.8-1.2).
        accel_bias_mps2: accelerometer offset in m/s^2 (range -0.05..0.05).
    """

    torque_gain: float = 1.0
    efficiency: float = NOMINAL.driveline_efficiency
    drag_scale: float = 1.0
    rotational_scale: float = 1.0
    accel_bias_mps2: float = 0.0

    RANGES = {
        "torque_gain": (0.97, 1.03),
        "efficiency": (0.85, 0.95),
        "drag_scale": (0.9, 1.1),
        "rotational_scale": (0.8, 1.2),
        "accel_bias_mps2": (-0.05, 0.05),
    }

    @classmethod
    def sample(cls, rng: np.random.Generator) -> BusVariation:
        """Draw each field uniformly and independently from :attr:`RANGES`."""
        return cls(**{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in cls.RANGES.items()})

    def to_dict(self) -> dict[str, float]:
        """All fields as a JSON-ready dict."""
        return asdict(self)


@dataclass(frozen=True)
class TripConditions:
    """What varies per log or trip (not learnable by a calibration).

    Attributes:
        rolling_scale: true f(v) / spec f(v) (range 0.8-1.2).
        wind_mps: steady tail wind along the direction of travel in m/s (range -3..3).
        bias_drift_mps2_per_h: linear accelerometer bias drift in m/s^2 per hour
            (range -0.01..0.01, "a small drift").
    """

    rolling_scale: float = 1.0
    wind_mps: float = 0.0
    bias_drift_mps2_per_h: float = 0.0

    RANGES = {
        "rolling_scale": (0.8, 1.2),
        "wind_mps": (-3.0, 3.0),
        "bias_drift_mps2_per_h": (-0.01, 0.01),
    }

    @classmethod
    def sample(cls, rng: np.random.Generator) -> TripConditions:
        """Draw each field uniformly and independently from :attr:`RANGES`."""
        return cls(**{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in cls.RANGES.items()})

    def to_dict(self) -> dict[str, float]:
        """All fields as a JSON-ready dict."""
        return asdict(self)
