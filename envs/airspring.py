"""Polytropic air-spring force law and the static state of each corner (paper Eqs. 1-7).

All functions are pure numpy and broadcast over any batch shape. Corner axis (last, size 4)
is ordered FL, FR, RL, RR.

The gas in each spring is closed: ``p V^lambda = p_0 V_0^lambda`` with ``V = h A``. At static
equilibrium under a load ``F_0`` the absolute pressure is ``p_m0 = F_0 / A + p_atm`` and the
height follows Eq. 5:

    h_m0 = (p_0 A / (F_0 + p_atm A))^(1/lambda) h_0 = (p_0 / p_m0)^(1/lambda) h_0

For a spring extension ``d`` (positive = the body corner moves away from the wheel), the
height is ``h = h_m0 + d`` and the force on the body (Eq. 2 with Eq. 8's ``Delta F``) is

    F(d) = A [p_m0 (h_m0 / (h_m0 + d))^lambda - p_atm]
    dF(d) = F(d) - F_0 = A p_m0 [(h_m0 / (h_m0 + d))^lambda - 1]

whose small-amplitude stiffness is ``k = -dF/dd |_0 = lambda p_m0 A / h_m0``.

Example:
    >>> import numpy as np
    >>> from busuq.envs.params import BusParams
    >>> s = static_state(BusParams(), 12_200.0)
    >>> bool(np.allclose(s.load_n.sum(), 12_200.0 * 9.81))
    True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.envs.params import MASS_RANGE_KG, AxleParams, BusParams

__all__ = [
    "StaticState",
    "corner_loads",
    "static_height",
    "static_pressure",
    "spring_force",
    "spring_force_delta",
    "linear_stiffness",
    "static_state",
    "check_mass",
]


def check_mass(mass_kg: ArrayLike, name: str = "mass_kg") -> NDArray[np.float64]:
    """Validate sprung masses against :data:`MASS_RANGE_KG`; return them as float array."""
    m = np.asarray(mass_kg, dtype=float)
    lo, hi = MASS_RANGE_KG
    bad = ~np.isfinite(m) | (m < lo) | (m > hi)
    if np.any(bad):
        v = float(m[bad].flat[0]) if m.ndim else float(m)
        raise ValueError(f"{name}={v!r} kg is outside the allowed range [{lo:g}, {hi:g}] kg")
    return m


def corner_loads(params: BusParams, mass_kg: ArrayLike) -> NDArray[np.float64]:
    """Static air-spring loads F_0 per corner (Eq. 6), N, shape ``(..., 4)``.

    Front springs carry ``m g l_r / (2 (l_f + l_r))`` each, rear ``m g l_f / (2 (l_f + l_r))``.
    """
    m = np.asarray(mass_kg, dtype=float)[..., None]
    lf, lr = params.front.cg_distance_m, params.rear.cg_distance_m
    w = 0.5 * params.gravity_mps2 / (lf + lr)
    split = np.array([lr, lr, lf, lf]) * w
    return m * split


def _axle_arrays(params: BusParams) -> dict[str, NDArray[np.float64]]:
    """Per-corner spring constants, shape (4,)."""

    def rep(f) -> NDArray[np.float64]:
        return np.array([f(params.front)] * 2 + [f(params.rear)] * 2, dtype=float)

    return {
        "area_m2": rep(lambda a: a.air_spring.effective_area_m2),
        "p0_pa": rep(lambda a: a.air_spring.free_pressure_pa),
        "h0_m": rep(lambda a: a.air_spring.free_height_m),
        "lam": rep(lambda a: a.air_spring.polytropic_index),
        "patm_pa": rep(lambda a: a.air_spring.atmospheric_pressure_pa),
    }


def static_pressure(load_n: ArrayLike, area_m2: ArrayLike, patm_pa: ArrayLike) -> NDArray:
    """Absolute static pressure ``p_m0 = F_0 / A + p_atm``, Pa (Eq. 8)."""
    return np.asarray(load_n, float) / np.asarray(area_m2, float) + np.asarray(patm_pa, float)


def static_height(load_n: ArrayLike, area_m2: ArrayLike, p0_pa: ArrayLike, h0_m: ArrayLike,
                  lam: ArrayLike, patm_pa: ArrayLike) -> NDArray:
    """Static height ``h_m0 = (p_0 A / (F_0 + p_atm A))^(1/lambda) h_0``, m (Eq. 5)."""
    a = np.asarray(area_m2, float)
    ratio = np.asarray(p0_pa, float) * a / (np.asarray(load_n, float) + np.asarray(patm_pa) * a)
    return ratio ** (1.0 / np.asarray(lam, float)) * np.asarray(h0_m, float)


def spring_force(extension_m: ArrayLike, area_m2: ArrayLike, pm0_pa: ArrayLike,
                 hm0_m: ArrayLike, lam: ArrayLike, patm_pa: ArrayLike) -> NDArray:
    """Total air-spring force on the body, N: ``A [p_m0 (h_m0/(h_m0+d))^lambda - p_atm]``.

    Raises:
        ValueError: if a height ``h_m0 + d`` is not positive (the spring is crushed).
    """
    h = np.asarray(hm0_m, float) + np.asarray(extension_m, float)
    if np.any(h <= 0):
        raise ValueError(f"air-spring height h={np.min(h)!r} m must be > 0 m")
    return np.asarray(area_m2) * (np.asarray(pm0_pa) * (np.asarray(hm0_m) / h) ** lam
                                  - np.asarray(patm_pa))


def spring_force_delta(extension_m: ArrayLike, area_m2: ArrayLike, pm0_pa: ArrayLike,
                       hm0_m: ArrayLike, lam: ArrayLike) -> NDArray:
    """Force change from static, N: ``A p_m0 [(h_m0/(h_m0+d))^lambda - 1]`` (Eq. 8)."""
    h = np.asarray(hm0_m, float) + np.asarray(extension_m, float)
    if np.any(h <= 0):
        raise ValueError(f"air-spring height h={np.min(h)!r} m must be > 0 m")
    return np.asarray(area_m2) * np.asarray(pm0_pa) * ((np.asarray(hm0_m) / h) ** lam - 1.0)


def linear_stiffness(area_m2: ArrayLike, pm0_pa: ArrayLike, hm0_m: ArrayLike,
                     lam: ArrayLike) -> NDArray:
    """Small-amplitude stiffness ``k = lambda p_m0 A / h_m0``, N/m."""
    return np.asarray(lam) * np.asarray(pm0_pa) * np.asarray(area_m2) / np.asarray(hm0_m)


@dataclass(frozen=True)
class StaticState:
    """Static equilibrium of the four air springs for given sprung mass(es).

    Every array has shape ``(..., 4)`` (corners FL, FR, RL, RR) for a mass of shape ``(...)``.
    """

    mass_kg: NDArray[np.float64]
    load_n: NDArray[np.float64]
    """F_0: static spring load, N."""
    pressure_pa: NDArray[np.float64]
    """p_m0: absolute static pressure, Pa."""
    height_m: NDArray[np.float64]
    """h_m0: static spring height, m."""
    stiffness_n_per_m: NDArray[np.float64]
    """Linear stiffness lambda p_m0 A / h_m0, N/m."""
    area_m2: NDArray[np.float64]
    polytropic_index: NDArray[np.float64]
    atmospheric_pressure_pa: NDArray[np.float64]

    def force(self, extension_m: ArrayLike) -> NDArray[np.float64]:
        """Total spring force on the body at extension ``d`` (``(..., 4)``), N."""
        return spring_force(extension_m, self.area_m2, self.pressure_pa, self.height_m,
                            self.polytropic_index, self.atmospheric_pressure_pa)

    def pressure(self, extension_m: ArrayLike) -> NDArray[np.float64]:
        """Absolute pressure ``p_m0 (h_m0/(h_m0+d))^lambda`` at extension ``d``, Pa."""
        h = self.height_m + np.asarray(extension_m, float)
        return self.pressure_pa * (self.height_m / h) ** self.polytropic_index


def static_state(params: BusParams, mass_kg: ArrayLike) -> StaticState:
    """Static spring state for sprung mass(es) ``mass_kg`` (Eqs. 5-7).

    Raises:
        ValueError: a mass outside :data:`MASS_RANGE_KG`.
    """
    m = check_mass(mass_kg)
    c = _axle_arrays(params)
    load = corner_loads(params, m)
    pm0 = static_pressure(load, c["area_m2"], c["patm_pa"])
    hm0 = static_height(load, c["area_m2"], c["p0_pa"], c["h0_m"], c["lam"], c["patm_pa"])
    k = linear_stiffness(c["area_m2"], pm0, hm0, c["lam"])
    shape = load.shape
    return StaticState(
        mass_kg=m,
        load_n=load,
        pressure_pa=pm0,
        height_m=hm0,
        stiffness_n_per_m=k,
        area_m2=np.broadcast_to(c["area_m2"], shape).copy(),
        polytropic_index=np.broadcast_to(c["lam"], shape).copy(),
        atmospheric_pressure_pa=np.broadcast_to(c["patm_pa"], shape).copy(),
    )


def axle_of_corner(params: BusParams, corner: int) -> AxleParams:
    """The :class:`AxleParams` of corner index 0-3 (FL, FR, RL, RR)."""
    return params.front if corner < 2 else params.rear
