"""The design mass of the model-based controllers: nominal, true, or scheduled on an estimate.

A model-based controller is designed on the linear model at one sprung mass. Which mass
(``design_mass``):

- ``"nominal"``: the fleet's nominal mass (``NOMINAL_MASS_KG``, the mean of the measured
  distribution, 15,742 kg) for every episode; needs no mass observation. What a bus without
  a mass estimate runs.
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

__all__ = ["DESIGN_MASSES", "ESTIMATED_MASS_NOISE_STD_KG", "NOMINAL_MASS_KG", "MassSchedule",
           "mass_requirements"]

#: The design-mass options of the model-based controllers.
DESIGN_MASSES: tuple[str, ...] = ("nominal", "true", "estimate")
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


class MassSchedule:
    """Which design each row uses, built once per mass and cached.

    Args:
        design_mass: ``"nominal"``, ``"true"`` or ``"estimate"``.
        settings: the env's settings (checked against ``design_mass``).
        slices: the env's observation layout.
        nominal_mass_kg: the mass of ``"nominal"``, kg.
        build: ``mass_kg -> design``.

    Attributes:
        row_designs: the design of each row (after :meth:`update`).
        designs_built: how many designs were built; ``design_seconds`` their total time.
    """

    #: designs kept in the cache at most
    MAX_CACHED = 256

    def __init__(self, design_mass: str, settings: Any, slices: dict[str, slice],
                 nominal_mass_kg: float, build: Callable[[float], Any]) -> None:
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
        self.nominal_mass_kg = float(nominal_mass_kg)
        self._build = build
        self._cache: dict[float, Any] = {}
        self._slice = slices.get("mass_estimate_kg")
        self.designs_built = 0
        self.design_seconds = 0.0
        self.row_mass_kg = np.zeros(0)
        self.row_designs: list[Any] = []
        self.nominal = self.design(self.nominal_mass_kg) if design_mass == "nominal" else None

    @property
    def shared(self) -> bool:
        """True if every row has the same design (``"nominal"``)."""
        return self.nominal is not None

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
            masses = np.full(n, self.nominal_mass_kg)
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
