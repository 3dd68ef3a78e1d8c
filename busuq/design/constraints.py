"""The design constraints: one table, from which every use of them is derived.

A :class:`Constraint` is a row of the table: the statistic it limits (its name), its sense
(``<=`` or ``>=``), its limit (a field of :class:`Limits` or a number), its per-mass values
(one column per corner, from the linear model's :class:`~busuq.design.spectral.Responses`)
and, where the default does not fit, its scaled margin for the optimiser. From the row
follow the statistic (the worst value over masses and corners), the reported margin and
whether it is active, the probability of violating it (:mod:`busuq.design.compare`), the
optimiser's constraint functions, the nonlinear check's statistics and the report's
figures and tables. :data:`CONSTRAINTS` is the reference problem's table; a
:class:`~busuq.design.problem.Problem` carries its own (``constraints``), so a further
constraint is one more row.

Margins (>= 0: met):

- reported, :meth:`Constraint.margin`: ``limit - value`` (``<=``) or ``value - limit``
  (``>=``) in the limit's unit where ``absolute_margin`` (the static heights, in m),
  otherwise relative, ``1 - value / limit`` (``<=``) or ``value / limit - 1`` (``>=``);
  a non-finite value has the margin ``-inf``;
- scaled, :meth:`Constraint.scaled`, what the optimiser keeps >= 0 at every constraint
  mass and corner: the relative margin less a safety margin ``tolerance`` (the travel ratio
  has a form that stays finite where no travel is left).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from busuq.design.spectral import Responses
from busuq.envs.params import AirSpringParams
from busuq.utils.validation import check_choice, check_number

__all__ = [
    "ACTIVE_TOLERANCE",
    "COMFORT_STATISTICS",
    "CONSTRAINTS",
    "Constraint",
    "Limits",
    "constraint_names",
    "statistic_names",
]

#: Relative margin within which a constraint counts as active at a design.
ACTIVE_TOLERANCE: float = 1e-3
#: Statistics of the comfort (the W_k-weighted RMS CG acceleration) over the fleet, m/s^2.
COMFORT_STATISTICS: tuple[str, ...] = ("wk_rms_mean_mps2", "wk_rms_std_mps2", "objective")
#: Constraint senses.
SENSES: tuple[str, ...] = ("<=", ">=")


@dataclass(frozen=True)
class Limits:
    """Constraint limits, SI units (every one an option of ``busuq design``).

    Attributes:
        static_height_min_m, static_height_max_m: the ride-height window of every corner.
        bump_stop_m: the bump-stop height: 3 RMS deflection <= static height - bump_stop_m.
        dlc_max: dynamic load coefficient RMS(F_d) / static wheel load, worst wheel.
        gauge_pressure_max_pa: static gauge pressure of every spring.
    """

    static_height_min_m: float = 0.20
    static_height_max_m: float = 0.32
    bump_stop_m: float = AirSpringParams.bump_stop_height_m  # the spring's own, 0.12 m
    dlc_max: float = 0.15
    gauge_pressure_max_pa: float = AirSpringParams.max_gauge_pressure_pa  # 1.2 MPa

    def __post_init__(self) -> None:
        check_number("static_height_min_m", self.static_height_min_m, "m", 0.0, 5.0,
                     lo_open=True)
        check_number("static_height_max_m", self.static_height_max_m, "m",
                     self.static_height_min_m, 5.0, lo_open=True)
        check_number("bump_stop_m", self.bump_stop_m, "m", 0.0, self.static_height_min_m,
                     hi_open=True)
        check_number("dlc_max", self.dlc_max, "", 0.0, 10.0, lo_open=True)
        check_number("gauge_pressure_max_pa", self.gauge_pressure_max_pa, "Pa", 0.0, 1e8,
                     lo_open=True)


PerMass = Callable[[Responses, Limits], NDArray[np.float64]]
Scaled = Callable[[Responses, Limits, float], NDArray[np.float64]]


@dataclass(frozen=True)
class Constraint:
    """One design constraint: ``worst value (sense) limit`` over every mass of the band.

    Attributes:
        name: the statistic it limits (a key of the evaluation's statistics).
        sense: ``"<="`` (the worst value is the largest) or ``">="`` (the smallest).
        limit: the name of the :class:`Limits` field that holds the limit, or the limit.
        per_mass: ``(responses, limits) -> (n, columns)`` values at each mass (one column
            per corner for the per-corner constraints).
        description: what it limits and why, with the unit.
        absolute_margin: the reported margin in the limit's unit (else relative).
        scaled_margin: ``(responses, limits, tolerance) -> (n, columns)``, the optimiser's
            constraint function (>= 0: met with the relative safety margin ``tolerance``);
            default: the relative margin less ``tolerance``.
        columns: columns of ``per_mass`` (4: the corners FL, FR, RL, RR).
    """

    name: str
    sense: str
    limit: str | float
    per_mass: PerMass
    description: str = ""
    absolute_margin: bool = False
    scaled_margin: Scaled | None = None
    columns: int = 4

    def __post_init__(self) -> None:
        check_choice("sense", self.sense, SENSES)
        if not isinstance(self.limit, str):
            check_number(f"{self.name} limit", self.limit, "", -math.inf, math.inf)
            if self.limit == 0:
                raise ValueError(f"{self.name}: a limit of 0 has no relative margin; "
                                 "scale the constraint so that its limit is not 0")

    def limit_value(self, limits: Limits) -> float:
        """The limit under ``limits``."""
        if isinstance(self.limit, str):
            return float(getattr(limits, self.limit))
        return float(self.limit)

    def values(self, r: Responses, limits: Limits) -> NDArray[np.float64]:
        """Per-mass values, ``(n, columns)``."""
        v = np.asarray(self.per_mass(r, limits), dtype=float)
        return v.reshape(v.shape[0], -1)

    def worst_per_mass(self, r: Responses, limits: Limits) -> NDArray[np.float64]:
        """The worst column at each mass, ``(n,)`` (largest for ``<=``, smallest for ``>=``)."""
        v = self.values(r, limits)
        return v.min(axis=1) if self.sense == ">=" else v.max(axis=1)

    def worst(self, r: Responses, limits: Limits) -> float:
        """The statistic: the worst value over every mass and column of ``r``."""
        v = self.worst_per_mass(r, limits)
        return float(np.min(v) if self.sense == ">=" else np.max(v))

    def excess(self, values: NDArray, limits: Limits) -> NDArray[np.float64]:
        """How far ``values`` exceed the limit (> 0: violated; a non-finite value: 1e300)."""
        lim = self.limit_value(limits)
        v = np.asarray(values, dtype=float)
        g = (lim - v) if self.sense == ">=" else (v - lim)
        return np.where(np.isfinite(g), g, 1e300)

    def margin(self, value: float, limits: Limits) -> float:
        """The reported margin of the statistic ``value`` (>= 0: met)."""
        v, lim = float(value), self.limit_value(limits)
        if not math.isfinite(v):
            return -math.inf
        if self.absolute_margin:
            return v - lim if self.sense == ">=" else lim - v
        return v / lim - 1.0 if self.sense == ">=" else 1.0 - v / lim

    def relative_margin(self, value: float, limits: Limits) -> float:
        """The margin relative to the limit (the absolute one divided by the limit)."""
        m = self.margin(value, limits)
        return m / self.limit_value(limits) if self.absolute_margin else m

    def entry(self, value: float, limits: Limits) -> dict[str, float | bool]:
        """``{"value", "limit", "margin", "active"}`` of the statistic ``value``."""
        rel = self.relative_margin(value, limits)
        return {"value": float(value), "limit": self.limit_value(limits),
                "margin": self.margin(value, limits),
                "active": bool(abs(rel) <= ACTIVE_TOLERANCE)}

    def scaled(self, r: Responses, limits: Limits, tolerance: float) -> NDArray[np.float64]:
        """The optimiser's constraint function at every mass and column, ``(n, columns)``:
        >= 0 where the limit is met with the relative safety margin ``tolerance``."""
        if self.scaled_margin is not None:
            v = np.asarray(self.scaled_margin(r, limits, tolerance), dtype=float)
            return v.reshape(v.shape[0], -1)
        lim = self.limit_value(limits)
        v = self.values(r, limits)
        if self.sense == ">=":
            return v / lim - 1.0 - tolerance
        return 1.0 - v / lim - tolerance


def _travel_scaled(r: Responses, limits: Limits, tolerance: float) -> NDArray[np.float64]:
    """``(room (1 - t) - 3 RMS deflection) / h_min`` with ``room = static height - bump
    stop``: >= 0 exactly where the travel ratio is <= 1 - t, and finite where no travel is
    left (a spring at its bump stop), scaled by the lowest allowed static height."""
    room = r.static_height_m - limits.bump_stop_m
    return (room * (1.0 - tolerance) - 3.0 * r.deflection_rms_m) / limits.static_height_min_m


#: The reference problem's constraints, for every mass of the band (every corner).
CONSTRAINTS: tuple[Constraint, ...] = (
    Constraint("static_height_min_m", ">=", "static_height_min_m",
               lambda r, lim: r.static_height_m,
               "lowest static spring height, m (the ride-height window)",
               absolute_margin=True),
    Constraint("static_height_max_m", "<=", "static_height_max_m",
               lambda r, lim: r.static_height_m,
               "highest static spring height, m (the ride-height window)",
               absolute_margin=True),
    Constraint("travel_ratio_max", "<=", 1.0,
               lambda r, lim: r.travel_ratio(lim.bump_stop_m),
               "3 RMS deflection / (static height - bump stop): the travel left above the "
               "bump stop", scaled_margin=_travel_scaled),
    Constraint("dlc_worst", "<=", "dlc_max", lambda r, lim: r.dlc,
               "dynamic load coefficient RMS(F_d) / static wheel load (road holding)"),
    Constraint("gauge_pressure_max_pa", "<=", "gauge_pressure_max_pa",
               lambda r, lim: r.gauge_pressure_pa, "static gauge pressure of the springs, Pa"),
)


def constraint_names(constraints: Sequence[Constraint] = CONSTRAINTS) -> tuple[str, ...]:
    """The constraints' names in table order."""
    return tuple(c.name for c in constraints)


def statistic_names(constraints: Sequence[Constraint] = CONSTRAINTS) -> tuple[str, ...]:
    """The statistics an evaluation reports: the comfort's, then one per constraint."""
    names = constraint_names(constraints)
    clash = set(names) & set(COMFORT_STATISTICS)
    if clash or len(set(names)) != len(names):
        raise ValueError(f"constraint names {list(names)} must be distinct and differ from "
                         f"the comfort statistics {list(COMFORT_STATISTICS)}")
    return COMFORT_STATISTICS + names


def check_constraints(constraints: Sequence[Constraint], limits: Limits) -> None:
    """ValueError unless ``constraints`` is a non-empty table of distinct constraints whose
    limits ``limits`` has."""
    if not constraints or not all(isinstance(c, Constraint) for c in constraints):
        raise ValueError("constraints must be a non-empty sequence of Constraint")
    statistic_names(constraints)
    for c in constraints:
        if isinstance(c.limit, str) and not hasattr(limits, c.limit):
            raise ValueError(f"constraint {c.name!r}: its limit {c.limit!r} is not a field "
                             f"of Limits")


def table(constraints: Sequence[Constraint], statistics: Mapping[str, float],
          limits: Limits) -> dict[str, dict[str, float | bool]]:
    """``{name: {value, limit, margin, active}}`` of every constraint from the statistics."""
    return {c.name: c.entry(statistics[c.name], limits) for c in constraints}
