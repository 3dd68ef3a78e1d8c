"""A robust suspension design problem as data.

A :class:`Problem` holds the baseline parameters, the design variables (parameter paths and
bounds), the fleet's mass distribution truncated to the bus's physical range, the random
road, the robustness measure, the constraints (:mod:`busuq.design.constraints`) and their
limits. Its evaluation, a pure function of the problem and a design, is
:func:`busuq.design.evaluation.evaluate`.

Expectations over the mass use a Gauss rule of the truncated distribution
(:mod:`busuq.design.quadrature`); constraints hold for every mass between the
``band_quantiles`` of that distribution (0.5 % and 99.5 % by default), checked on a grid
of the band (:attr:`Problem.band_grid_kg`); the optimiser works on the band's ends, the
rule's nodes inside it and any masses added by :func:`busuq.design.optimize.optimize`.

Parameter paths are those of :func:`busuq.envs.params.with_overrides`
(:func:`~busuq.envs.params.get_parameter` reads them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.design.constraints import (
    CONSTRAINTS,
    Constraint,
    Limits,
    check_constraints,
    statistic_names,
)
from busuq.design.quadrature import MASS_RULES, MassRule, discretised_measure, mass_rule
from busuq.design.spectral import RoadSpectrum
from busuq.envs.params import (
    BusParams,
    get_parameter,
    is_number_parameter,
    with_overrides,
)
from busuq.uq.distributions import Distribution, restrict
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = [
    "BAND_GRID_POINTS",
    "DEFAULT_BOUNDS",
    "DEFAULT_DISTRIBUTION",
    "MEASURES",
    "SPRINGS",
    "STATISTICS",
    "Problem",
    "Variable",
    "default_variables",
    "expand_path",
    "make_problem",
    "spring_overrides",
]

#: Robustness measures of the comfort over the fleet.
MEASURES: tuple[str, ...] = ("mean", "mean+kstd", "quantile")
#: Spring models the design can use.
SPRINGS: tuple[str, ...] = ("closed", "levelled")
#: Statistics the reference problem's evaluation reports (the comfort's, one per constraint).
STATISTICS: tuple[str, ...] = statistic_names(CONSTRAINTS)
#: Masses in the band grid on which constraints are checked and reported.
BAND_GRID_POINTS: int = 101
#: The mass distribution of the reference problem (a built-in of :mod:`busuq.uq.io`).
DEFAULT_DISTRIBUTION: str = "real"

#: Bounds of the reference problem's design variables (axle-relative paths).
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "air_spring.free_pressure_pa": (4.0e5, 1.5e6),
    "air_spring.effective_area_m2": (0.025, 0.07),
    "air_spring.free_height_m": (0.2, 0.5),
    "air_spring.ride_height_m": (0.2, 0.5),
    "damper.damping_n_s_per_m": (2000.0, 40000.0),
    "air_spring.auxiliary_volume_m3": (0.0, 0.04),
}


def spring_overrides(spring: str) -> dict[str, Any]:
    """Parameter overrides that select the spring model (both axles)."""
    if spring == "levelled":
        return {"front.air_spring.levelling": True, "rear.air_spring.levelling": True}
    return {}


def expand_path(params: BusParams, path: str) -> tuple[str, ...]:
    """The full parameter paths a design-variable path sets.

    A full path (``"front.damper.damping_n_s_per_m"``, ``"body.sprung_mass_kg"``) sets itself;
    a path inside an axle (``"air_spring.free_pressure_pa"``) sets it on both axles (the
    same part at all four corners).

    Raises:
        ValueError: an unknown path, a group rather than a value, or a non-numeric field.
    """
    if not isinstance(path, str) or not path or any(not p for p in path.split(".")):
        raise ValueError(f"design variable path {path!r} is not a dotted parameter path")
    top = {f.name for f in fields(params)}
    targets = ((path,) if path.split(".")[0] in top
               else (f"front.{path}", f"rear.{path}"))
    try:
        value = get_parameter(params, targets[0], group=True)
    except ValueError as exc:
        raise ValueError(f"unknown parameter path {path!r} ({exc}); a path is either a full "
                         "parameter path (e.g. front.damper.damping_n_s_per_m) or one inside "
                         "an axle for both axles (e.g. damper.damping_n_s_per_m)") from None
    if dataclasses.is_dataclass(value):
        raise ValueError(f"parameter path {path!r} is a group, not a value")
    if not is_number_parameter(params, targets[0]):
        raise ValueError(f"parameter {path!r} = {value!r} is not numeric; a design variable "
                         "must be a numeric parameter")
    return targets


@dataclass(frozen=True)
class Variable:
    """One design variable: a parameter path and its bounds (in the parameter's unit).

    Attributes:
        path: as the user named it; an axle-relative path sets both axles.
        lower, upper: bounds, ``lower < upper``.
        targets: the full parameter paths it sets (from :func:`expand_path`).
    """

    path: str
    lower: float
    upper: float
    targets: tuple[str, ...]

    @property
    def unit(self) -> str:
        """The unit suffix of the parameter's name (``pa``, ``m2``, ``n_s_per_m``...)."""
        name = self.path.rsplit(".", 1)[-1]
        for suffix in ("n_s_per_m", "n_per_m", "m3", "m2", "pa", "kg", "m"):
            if name.endswith("_" + suffix):
                return suffix
        return ""


def _make_variable(params: BusParams, path: str, lower: float, upper: float,
                   spring: str = "closed", *, validate: bool = True) -> Variable:
    lo = check_number(f"{path} lower bound", lower, "", -math.inf, math.inf)
    hi = check_number(f"{path} upper bound", upper, "", -math.inf, math.inf)
    if not lo < hi:
        raise ValueError(f"design variable {path}: bounds {lo:g}:{hi:g} are inverted or empty "
                         "(need lower < upper)")
    var = Variable(path=path, lower=lo, upper=hi, targets=expand_path(params, path))
    if validate:
        _check_bounds(params, var, spring)
    return var


def _check_bounds(params: BusParams, var: Variable, spring: str) -> None:
    """ValueError unless both bounds of ``var`` are valid values of its parameters."""
    context = spring_overrides(spring)
    if spring == "levelled" and not any(t.endswith("ride_height_m") for t in var.targets):
        context.update({"front.air_spring.ride_height_m": 0.3,
                        "rear.air_spring.ride_height_m": 0.3})
    for bound in (var.lower, var.upper):
        try:
            with_overrides(params, {**context, **{t: bound for t in var.targets}})
        except ValueError as exc:
            raise ValueError(f"design variable {var.path}: bound {bound:g} is outside the "
                             f"parameter's valid range ({exc})") from None


def default_variables(params: BusParams, spring: str = "closed", *,
                      per_axle: bool = False, validate: bool = True) -> list[Variable]:
    """The design variables of the reference problem (bounds :data:`DEFAULT_BOUNDS`).

    ``closed``: free pressure [4e5, 1.5e6] Pa, effective area [0.025, 0.07] m^2, free height
    [0.2, 0.5] m, damping [2000, 40000] N s/m, auxiliary volume [0, 0.04] m^3.
    ``levelled``: the ride height [0.2, 0.5] m replaces the free pressure and height. The
    same spring at all four corners unless ``per_axle``.
    """
    check_choice("spring", spring, SPRINGS)
    if spring == "closed":
        names = ["air_spring.free_pressure_pa", "air_spring.effective_area_m2",
                 "air_spring.free_height_m", "damper.damping_n_s_per_m",
                 "air_spring.auxiliary_volume_m3"]
    else:
        names = ["air_spring.effective_area_m2", "air_spring.ride_height_m",
                 "damper.damping_n_s_per_m", "air_spring.auxiliary_volume_m3"]
    out = []
    for name in names:
        lo, hi = DEFAULT_BOUNDS[name]
        paths = [f"front.{name}", f"rear.{name}"] if per_axle else [name]
        out += [_make_variable(params, p, lo, hi, spring, validate=validate) for p in paths]
    return out


@dataclass(frozen=True)
class Problem:
    """A robust design problem (data only; see :func:`busuq.design.evaluation.evaluate`).

    Attributes:
        baseline: the bus the design starts from and is compared with (Table 1 or a preset).
        variables: the design variables.
        distribution: the mass distribution, already truncated to the physical range.
        spring: ``"closed"`` or ``"levelled"`` (sets ``air_spring.levelling`` on both axles).
        fixed: parameter overrides applied to every design (``--fix``), full or axle paths.
        road: the random road and frequency band.
        limits: constraint limits.
        constraints: the constraints, each for every mass of the band
            (:data:`~busuq.design.constraints.CONSTRAINTS` by default).
        measure: ``"mean"``, ``"mean+kstd"`` (default, ``k`` = 1) or ``"quantile"``.
        k: the ``k`` of ``mean+kstd``.
        quantile: the probability of ``quantile``.
        band_quantiles: probabilities of the distribution bounding the constraint band.
        mass_nodes: nodes of the mass quadrature.
        mass_rule: one of :data:`~busuq.design.quadrature.MASS_RULES`.
        cut_probability: probability of the untruncated distribution outside the range.
        mass_range_kg: the bus's physical mass range the distribution is truncated to, kg.
    """

    baseline: BusParams
    variables: tuple[Variable, ...]
    distribution: Distribution
    spring: str = "closed"
    fixed: Mapping[str, float] = field(default_factory=dict)
    road: RoadSpectrum = field(default_factory=RoadSpectrum)
    limits: Limits = field(default_factory=Limits)
    constraints: tuple[Constraint, ...] = CONSTRAINTS
    measure: str = "mean+kstd"
    k: float = 1.0
    quantile: float = 0.95
    band_quantiles: tuple[float, float] = (0.005, 0.995)
    mass_nodes: int = 12
    mass_rule: str = "gauss"
    cut_probability: float = 0.0
    mass_range_kg: tuple[float, float] = (12_200.0, 20_000.0)

    def __post_init__(self) -> None:
        check_choice("spring", self.spring, SPRINGS)
        object.__setattr__(self, "constraints", tuple(self.constraints))
        check_constraints(self.constraints, self.limits)
        if not self.variables:
            raise ValueError("a design problem needs at least one design variable")
        seen: dict[str, str] = {}
        for v in self.variables:
            for t in v.targets:
                if t in seen:
                    raise ValueError(f"design variables {seen[t]!r} and {v.path!r} both set "
                                     f"{t!r}")
                seen[t] = v.path
        check_choice("measure", self.measure, MEASURES)
        check_number("k", self.k, "", 0.0, 10.0)
        check_number("quantile", self.quantile, "", 0.0, 1.0, lo_open=True, hi_open=True)
        q0, q1 = self.band_quantiles
        check_number("band_quantiles[0]", q0, "", 0.0, 0.5)
        check_number("band_quantiles[1]", q1, "", 0.5, 1.0, lo_open=True)
        check_choice("mass_rule", self.mass_rule, MASS_RULES)
        check_count("mass_nodes", self.mass_nodes, 1, 4001)
        lo, hi = self.distribution.support
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError("the problem's mass distribution must be truncated to the bus's "
                             "mass range (finite support); restrict it with "
                             "busuq.uq.restrict")

    # -- derived data (pure functions of the fields, computed once) ----------------------
    @cached_property
    def rule(self) -> MassRule:
        """The quadrature over the mass distribution."""
        return mass_rule(self.distribution, self.mass_nodes, self.mass_rule)

    @cached_property
    def band_kg(self) -> tuple[float, float]:
        """Masses at the band quantiles, kg."""
        q = np.asarray(self.distribution.ppf(np.asarray(self.band_quantiles)), dtype=float)
        return float(q[0]), float(q[1])

    @cached_property
    def band_grid_kg(self) -> NDArray[np.float64]:
        """:data:`BAND_GRID_POINTS` equally spaced masses over the band, kg."""
        g = np.linspace(*self.band_kg, BAND_GRID_POINTS)
        g.flags.writeable = False
        return g

    @cached_property
    def constraint_masses_kg(self) -> NDArray[np.float64]:
        """The band's ends and the rule's nodes inside the band, kg (sorted)."""
        lo, hi = self.band_kg
        inside = self.rule.mass_kg[(self.rule.mass_kg > lo) & (self.rule.mass_kg < hi)]
        m = np.unique(np.concatenate([[lo, hi], inside]))
        m.flags.writeable = False
        return m

    @cached_property
    def measure_points(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A fine discretisation of the distribution (masses, weights) for quantiles, PDFs;
        its atoms are the last points (:attr:`measure_atoms`)."""
        return discretised_measure(self.distribution)

    @cached_property
    def measure_atoms(self) -> NDArray[np.bool_]:
        """Which of :attr:`measure_points` are the distribution's atoms."""
        flags = np.zeros(self.measure_points[0].size, bool)
        k = len(self.distribution.atoms)
        if k:
            flags[-k:] = True
        return flags

    @property
    def statistic_names(self) -> tuple[str, ...]:
        """Keys of an evaluation's statistics: the comfort's, then one per constraint."""
        return statistic_names(self.constraints)

    @property
    def names(self) -> list[str]:
        """Variable paths in order."""
        return [v.path for v in self.variables]

    @property
    def lower(self) -> NDArray[np.float64]:
        return np.array([v.lower for v in self.variables])

    @property
    def upper(self) -> NDArray[np.float64]:
        return np.array([v.upper for v in self.variables])

    def design_vector(self, design: Mapping[str, float] | ArrayLike) -> NDArray[np.float64]:
        """A design as a vector in variable order (from a mapping path -> value or a vector).

        Raises:
            ValueError: missing or unknown variables, wrong length, non-finite values.
        """
        if isinstance(design, Mapping):
            unknown = set(design) - set(self.names)
            missing = [n for n in self.names if n not in design]
            if unknown or missing:
                raise ValueError(f"design: unknown variables {sorted(unknown)}, missing "
                                 f"{missing}; the variables are {self.names}")
            x = np.array([float(design[n]) for n in self.names])
        else:
            x = np.asarray(design, dtype=float).ravel()
            if x.size != len(self.variables):
                raise ValueError(f"design has {x.size} values for {len(self.variables)} "
                                 "variables")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"design values must be finite, got {x}")
        return x

    def design_dict(self, design: Mapping[str, float] | ArrayLike) -> dict[str, float]:
        """A design as ``{path: value}``."""
        x = self.design_vector(design)
        return {n: float(v) for n, v in zip(self.names, x, strict=True)}

    def params_for(self, design: Mapping[str, float] | ArrayLike) -> BusParams:
        """The bus parameters of a design: baseline, spring model, fixed values, variables.

        Raises:
            ValueError: a value outside a parameter's valid range (names it).
        """
        x = self.design_vector(design)
        over: dict[str, Any] = spring_overrides(self.spring)
        for path, value in self.fixed.items():
            for t in expand_path(self.baseline, path):
                over[t] = float(value)
        for v, xv in zip(self.variables, x, strict=True):
            for t in v.targets:
                over[t] = float(xv)
        return with_overrides(self.baseline, over)

    def baseline_design(self) -> dict[str, float | None]:
        """The baseline's value of every variable (not clipped to the bounds; ``None`` for
        an unset optional one, e.g. the ride height of a closed chamber)."""
        out: dict[str, float | None] = {}
        for v in self.variables:
            val = get_parameter(self.baseline, v.targets[0])
            out[v.path] = None if val is None else float(val)
        return out

    def describe(self) -> dict[str, Any]:
        """JSON-able summary of the problem (for reports)."""
        d = self.distribution
        return {
            "spring": self.spring,
            "variables": {v.path: [v.lower, v.upper] for v in self.variables},
            "fixed": dict(self.fixed),
            "distribution": {"name": d.name, "mean_kg": float(d.mean()),
                             "std_kg": float(d.std()), "support_kg": list(d.support),
                             "cut_probability": self.cut_probability},
            "mass_range_kg": list(self.mass_range_kg),
            "band_kg": list(self.band_kg),
            "band_quantiles": list(self.band_quantiles),
            "measure": self.measure, "k": self.k, "quantile": self.quantile,
            "limits": dataclasses.asdict(self.limits),
            "road": self.road.to_dict(),
            "mass_rule": {"rule": self.mass_rule, "nodes": self.mass_nodes},
        }


def make_problem(params: BusParams | None = None, dist: Distribution | None = None, *,
                 spring: str = "closed", per_axle: bool = False,
                 variables: Mapping[str, tuple[float, float]] | None = None,
                 fixed: Mapping[str, float] | None = None,
                 mass_range_kg: tuple[float, float] | None = None,
                 **options: Any) -> Problem:
    """Build a :class:`Problem` from the reference problem's defaults and changes to them.

    Args:
        params: baseline parameters (default Table 1).
        dist: mass distribution (default :data:`DEFAULT_DISTRIBUTION`, ``real``); truncated to
            ``mass_range_kg`` (default ``params.mass_range_kg``, 12,200-20,000 kg) by
            :func:`busuq.uq.restrict` (an atom at a bound, such as a fleet file's empty bus,
            stays in and is not counted as cut).
        spring: ``"closed"`` or ``"levelled"``.
        per_axle: design front and rear springs and dampers separately.
        variables: ``{path: (lower, upper)}`` added to or replacing the defaults (``--var``).
        fixed: ``{path: value}``: removed from the variables and fixed (``--fix``).
        mass_range_kg: the physical mass range, kg.
        **options: further :class:`Problem` fields (``road``, ``limits``, ``measure``...).

    Raises:
        ValueError: inverted bounds, unknown paths, bounds outside a parameter's valid
            range, a fixed value that is invalid, an empty problem.
    """
    from busuq.uq.io import load_distribution

    params = params or BusParams()
    dist = dist if dist is not None else load_distribution(DEFAULT_DISTRIBUTION)
    rng_kg = mass_range_kg if mass_range_kg is not None else params.mass_range_kg
    lo, hi = (float(v) for v in rng_kg)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"mass_range_kg={rng_kg!r} kg must be finite with lo < hi")
    tdist, cut = restrict(dist, lo, hi, f"the distribution {dist.name or dist!r}")
    # the defaults' bounds are checked once the user's --var/--fix have replaced some (a
    # default bound may be invalid for this baseline, e.g. no auxiliary volume behind an
    # orifice, while the user's own bounds are fine)
    var_list = default_variables(params, spring, per_axle=per_axle, validate=False)
    defaults = list(var_list)
    fixed = dict(fixed or {})
    fixed_by: dict[str, str] = {}
    for path, value in fixed.items():
        try:
            with_overrides(params, {t: float(value) for t in expand_path(params, path)})
        except ValueError as exc:
            raise ValueError(f"fixed {path}={value!r}: {exc}") from None
        for t in expand_path(params, path):
            if t in fixed_by:
                raise ValueError(f"fixed paths {fixed_by[t]!r} and {path!r} both set {t!r} "
                                 "(it is fixed twice)")
            fixed_by[t] = path
    for path, (lo, hi) in (variables or {}).items():
        new = _make_variable(params, path, lo, hi, spring)
        # a variable replaces every default that sets one of the same parameters
        var_list = [v for v in var_list if not set(v.targets) & set(new.targets)]
        if per_axle and len(new.targets) == 2:
            var_list += [_make_variable(params, t, lo, hi, spring) for t in new.targets]
        else:
            var_list.append(new)
    fixed_targets = {t for p in fixed for t in expand_path(params, p)}
    removed = [v for v in var_list if set(v.targets) & fixed_targets]
    for v in removed:
        if not set(v.targets) <= fixed_targets:
            raise ValueError(f"fixed paths {sorted(set(v.targets) & fixed_targets)} fix only "
                             f"part of the design variable {v.path!r}; fix all of "
                             f"{list(v.targets)} or use --per-axle")
    var_list = [v for v in var_list if v not in removed]
    for v in var_list:
        if v in defaults:
            _check_bounds(params, v, spring)
    return Problem(baseline=params, variables=tuple(var_list), distribution=tdist,
                   spring=spring, fixed=fixed, cut_probability=cut,
                   mass_range_kg=(lo, hi), **options)
