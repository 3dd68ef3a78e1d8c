"""The design mass of the model-based controllers: robust, nominal, true, or on an estimate.

A model-based controller is designed on the linear model at one sprung mass. Which mass
(``design_mass``):

- ``"robust"`` (the default): one design for every episode, at the heaviest mass up to the
  nominal one whose closed loop is stable with a margin on every mass of the env's range
  (:func:`robust_design_mass`: the linear closed loop's spectral radius at most
  ``exp(-dt / ROBUST_TIME_CONSTANT_S)`` on a grid of :data:`FLEET_GRID_POINTS` masses);
  needs no mass observation. What a bus without a mass estimate runs. An LQ design for
  comfort softens the air springs (its deflection feedback is a negative stiffness, about
  180 kN/m per corner at the nominal mass); the air springs' stiffness scales with the
  load (154 kN/m per corner at 12.2 t, 229 kN/m at 15.7 t), so a design at the nominal
  mass leaves the lightest buses a negative heave stiffness: a growing mode.
- ``"nominal"``: the fleet's nominal mass (``NOMINAL_MASS_KG``, the mean of the measured
  distribution, 15,742 kg, or the controller's ``mass_kg``) for every episode; needs no mass
  observation. Its closed loop grows on the lightest buses for the active LQ designs.
- ``"true"``: the episode's exact mass (``observe_mass=True``, ``mass_noise_std_kg=0``).
  *Privileged*: no bus knows its mass exactly; an upper bound on what scheduling can give.
- ``"estimate"``: scheduled on the observed mass estimate (``observe_mass=True`` with
  ``mass_noise_std_kg = ESTIMATED_MASS_NOISE_STD_KG``, the estimator's measured error):
  what a bus with the mass estimator of :mod:`busuq.estimation` can run.

:data:`ESTIMATED_MASS_NOISE_STD_KG` = 190 kg: the DNN estimator's stop-segment masses are
off by 0.95 % mean absolute error (docs/estimation.md, 2,844 segments of the calibrated
``dnn``); a Gaussian error with that mean absolute value has ``std = 0.95 % / sqrt(2 / pi)
= 1.19 %``, 187 kg at the nominal mass, rounded to 190 kg. The per-segment error is the right
one (the mass changes at every stop and the controller runs between stops), not the 0.34 %
of a whole-trip mean.

The designs are cached per mass value (:class:`MassSchedule`): each episode's mass is
designed for once, exactly (no interpolation), when a row first observes it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.utils.validation import check_choice

__all__ = ["DESIGN_MASSES", "ESTIMATED_MASS_NOISE_STD_KG", "FLEET_GRID_POINTS",
           "NOMINAL_MASS_KG", "ROBUST_TIME_CONSTANT_S", "MassSchedule", "fleet_masses",
           "mass_requirements", "robust_design_mass"]

#: The design-mass options of the model-based controllers.
DESIGN_MASSES: tuple[str, ...] = ("robust", "nominal", "true", "estimate")
#: A robust design's margin: every mode of its linear closed loop decays with a time
#: constant of at most this, s, on every mass of the range (the passive bus's slowest mode,
#: 2.6 s, and the clipped semi-active LQ designs at the nominal mass, 2.8 s at 12.2 t, keep
#: it; the active LQR at the nominal mass grows at 1.1 /s on 12.2 t).
ROBUST_TIME_CONSTANT_S = 5.0
#: Masses of the grid a design's stability is checked on, evenly over the env's range.
FLEET_GRID_POINTS = 33
#: Resolution of the robust design mass, kg.
ROBUST_MASS_STEP_KG = 10.0
#: Nominal design mass, kg: the mean of the measured fleet distribution ("real").
NOMINAL_MASS_KG = 15_742.0
#: Std of the mass estimate's error, kg, for ``design_mass="estimate"`` (module docstring).
ESTIMATED_MASS_NOISE_STD_KG = 190.0


def mass_requirements(design_mass: str) -> dict[str, Any]:
    """The env keywords ``design_mass`` needs (``{}`` for ``"nominal"``)."""
    check_choice("design_mass", design_mass, DESIGN_MASSES)
    if design_mass == "true":
        return {"observe_mass": True, "mass_noise_std_kg": 0.0}
    if design_mass == "estimate":
        return {"observe_mass": True, "mass_noise_std_kg": ESTIMATED_MASS_NOISE_STD_KG}
    return {}


def fleet_masses(mass_range_kg: tuple[float, float],
                 points: int = FLEET_GRID_POINTS) -> NDArray[np.float64]:
    """``(points,)`` masses evenly over ``mass_range_kg`` (both ends included), kg."""
    lo, hi = (float(v) for v in mass_range_kg)
    return np.linspace(lo, hi, points)


def robust_design_mass(fleet_radius: Callable[[float], float], mass_range_kg: tuple[float, float],
                       upper_kg: float, max_radius: float,
                       step_kg: float = ROBUST_MASS_STEP_KG) -> float:
    """The heaviest design mass in ``[lo, upper_kg]`` (a multiple of ``step_kg`` or
    ``upper_kg`` itself) whose design keeps the closed loop's spectral radius at most
    ``max_radius`` on every mass of the fleet.

    A design at a lighter mass softens the springs less, so stability over the fleet is
    lost from some design mass on; it is found by bisection.

    Args:
        fleet_radius: ``design_mass_kg ->`` the largest spectral radius of that design's
            closed loop over the fleet's masses.
        mass_range_kg: ``(lo, hi)``, the fleet's masses, kg.
        upper_kg: the heaviest design mass considered (the nominal one), kg.
        max_radius: the margin, ``< 1``.
        step_kg: the resolution, kg.

    Raises:
        ValueError: not even a design at the lightest mass is stable with that margin.
    """
    lo = float(mass_range_kg[0])
    up = float(upper_kg)
    if fleet_radius(up) <= max_radius:
        return up
    if fleet_radius(lo) > max_radius:
        raise ValueError(f"no design mass in [{lo:g}, {up:g}] kg keeps the closed loop's "
                         f"spectral radius at most {max_radius:.6g} over the mass range "
                         f"{mass_range_kg} kg (check the weights)")
    good, bad = 0, int(np.ceil((up - lo) / step_kg))  # in steps above lo
    while bad - good > 1:
        mid = (good + bad) // 2
        if fleet_radius(lo + mid * step_kg) <= max_radius:
            good = mid
        else:
            bad = mid
    return lo + good * step_kg


class MassSchedule:
    """Which design each row uses, built once per mass and cached.

    Args:
        design_mass: ``"robust"``, ``"nominal"``, ``"true"`` or ``"estimate"``.
        settings: the env's settings (checked against ``design_mass``).
        slices: the env's observation layout.
        fixed_mass_kg: the one mass of ``"robust"`` and ``"nominal"``, kg.
        build: ``mass_kg -> design``.

    Attributes:
        fixed: the design every row shares (``"robust"``, ``"nominal"``), else None.
        row_designs: the design of each row (after :meth:`update`).
        designs_built: how many designs were built; ``design_seconds`` their total time.
    """

    #: designs kept in the cache at most
    MAX_CACHED = 256

    def __init__(self, design_mass: str, settings: Any, slices: dict[str, slice],
                 fixed_mass_kg: float, build: Callable[[float], Any]) -> None:
        self.design_mass = check_choice("design_mass", design_mass, DESIGN_MASSES)
        if design_mass == "true" and not (settings.observe_mass
                                          and settings.mass_noise_std_kg == 0.0):
            raise ValueError("design_mass='true' needs the exact mass: an env with "
                             "observe_mass=True and mass_noise_std_kg=0 (has "
                             f"observe_mass={settings.observe_mass!r}, mass_noise_std_kg="
                             f"{settings.mass_noise_std_kg!r} kg)")
        if design_mass == "estimate" and not settings.observe_mass:
            raise ValueError("design_mass='estimate' needs an env with observe_mass=True "
                             f"(mass_noise_std_kg={ESTIMATED_MASS_NOISE_STD_KG:g} kg: the "
                             "estimator's measured error)")
        self.fixed_mass_kg = float(fixed_mass_kg)
        self._build = build
        self._cache: dict[float, Any] = {}
        self._slice = slices.get("mass_estimate_kg")
        self.designs_built = 0
        self.design_seconds = 0.0
        self.row_mass_kg = np.zeros(0)
        self.row_designs: list[Any] = []
        self.fixed = (self.design(self.fixed_mass_kg) if design_mass in ("robust", "nominal")
                      else None)

    @property
    def shared(self) -> bool:
        """True if every row has the same design (``"robust"``, ``"nominal"``)."""
        return self.fixed is not None

    def design(self, mass_kg: float) -> Any:
        """The design at ``mass_kg`` (built on first use)."""
        m = float(mass_kg)
        if m not in self._cache:
            if len(self._cache) >= self.MAX_CACHED:  # the oldest first (rows keep theirs)
                self._cache.pop(next(iter(self._cache)))
            t0 = time.perf_counter()
            self._cache[m] = self._build(m)
            self.design_seconds += time.perf_counter() - t0
            self.designs_built += 1
        return self._cache[m]

    def update(self, obs: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Point each row at the design of its mass; ``(n,)`` True where it changed."""
        n = obs.shape[0]
        if self.shared:
            masses = np.full(n, self.fixed_mass_kg)
        else:
            masses = obs[:, self._slice][:, 0]
        if self.row_mass_kg.shape != (n,):
            self.row_mass_kg = np.full(n, np.nan)
            self.row_designs = [None] * n
        changed = masses != self.row_mass_kg
        for i in np.flatnonzero(changed):
            self.row_designs[i] = self.design(masses[i])
        self.row_mass_kg = masses.copy()
        return changed
