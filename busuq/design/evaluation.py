"""The one evaluation of a design: statistics, constraints and margins, a pure function.

:func:`evaluate_params` is the single path from bus parameters to everything a design
reports and the optimisers see: the linear model's responses
(:func:`busuq.design.spectral.responses`) at the mass rule's nodes and at the constraint
masses in one batch, the robust objective from the nodes (:func:`measure_value`), every
constraint's statistic from the constraint masses (the problem's constraint table,
:mod:`busuq.design.constraints`), their margins, and the optimiser's scaled constraint
functions (:meth:`Evaluation.scaled_constraints`). The reported evaluation takes the band
grid as its constraint masses (:attr:`~busuq.design.problem.Problem.band_grid_kg`); the
optimiser takes the band's ends, the rule's nodes inside it and the masses its exchange
step adds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.design.constraints import table
from busuq.design.problem import Problem
from busuq.design.spectral import Responses, responses
from busuq.envs.params import BusParams, get_parameter

__all__ = [
    "Evaluation",
    "check_valid",
    "evaluate",
    "evaluate_params",
    "measure_value",
    "robust_objective",
    "statistics",
    "surrogate_at",
    "surrogate_on_measure",
    "take_masses",
    "weighted_quantile",
]


@dataclass(frozen=True)
class Evaluation:
    """Everything :func:`evaluate` knows about one design.

    Attributes:
        problem: the problem it was evaluated under.
        design: ``{path: value}``.
        statistics: the comfort statistics and one per constraint (the worst value over
            the constraint masses), in :meth:`Problem.statistic_names` order.
        constraints: name -> ``{"value", "limit", "margin", "active"}`` (margin >= 0:
            satisfied; relative to the limit, or in the limit's unit for the heights).
        nodes: responses at the quadrature nodes.
        band: responses at the constraint masses (the band grid unless the optimiser
            chose others).
    """

    problem: Problem
    design: dict[str, float | None]
    statistics: dict[str, float]
    constraints: dict[str, dict[str, float | bool]]
    nodes: Responses
    band: Responses

    @property
    def feasible(self) -> bool:
        """Every constraint met (margin >= 0)."""
        return all(c["margin"] >= 0 for c in self.constraints.values())

    @property
    def objective(self) -> float:
        """The robust objective (``statistics["objective"]``), m/s^2."""
        return self.statistics["objective"]

    def scaled_constraints(self, tolerance: float) -> dict[str, NDArray[np.float64]]:
        """Every constraint's scaled margin at every constraint mass and column,
        ``{name: (n, columns)}``, >= 0 where it is met with the relative margin
        ``tolerance`` (:meth:`busuq.design.constraints.Constraint.scaled`)."""
        p = self.problem
        return {c.name: c.scaled(self.band, p.limits, tolerance) for c in p.constraints}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: a non-finite value (``travel_ratio_max`` of a spring with no travel
        left above the bump stop) is ``None``."""
        def clean(d: Mapping[str, Any]) -> dict[str, Any]:
            return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                    for k, v in d.items()}

        return {"design": dict(self.design), "statistics": clean(self.statistics),
                "constraints": {k: clean(v) for k, v in self.constraints.items()}}


def robust_objective(problem: Problem, mean: float, std: float,
                     quantile: Callable[[float], float]) -> float:
    """The problem's robustness measure of the comfort: ``mean``, ``mean + k std`` or the
    ``quantile`` (``quantile(q)`` is called only for that measure)."""
    if problem.measure == "mean":
        return mean
    if problem.measure == "mean+kstd":
        return mean + problem.k * std
    return float(quantile(problem.quantile))


def measure_value(problem: Problem, wk_at_nodes: NDArray) -> tuple[float, float, float]:
    """``(mean, std, objective)`` of the comfort from its values at the rule's nodes.

    ``quantile``: the comfort's quantile over the distribution, from the polynomial that
    interpolates the node values (a PCE surrogate on the rule's nodes) evaluated on
    :attr:`Problem.measure_points`.
    """
    rule = problem.rule
    mean = float(rule.mean(wk_at_nodes))
    std = float(rule.std(wk_at_nodes))

    def quantile(q: float) -> float:
        y, w = surrogate_on_measure(problem, wk_at_nodes)
        return weighted_quantile(y, w, q, problem.measure_atoms)

    return mean, std, robust_objective(problem, mean, std, quantile)


def statistics(problem: Problem, mean: float, std: float, objective: float,
               band: Responses) -> dict[str, float]:
    """The comfort statistics and every constraint's worst value over the masses of
    ``band``, in :meth:`Problem.statistic_names` order."""
    out = {"wk_rms_mean_mps2": float(mean), "wk_rms_std_mps2": float(std),
           "objective": float(objective)}
    for c in problem.constraints:
        out[c.name] = c.worst(band, problem.limits)
    return out


def weighted_quantile(y: NDArray, w: NDArray, q: float,
                      atom: NDArray | None = None) -> float:
    """The ``q`` quantile of the discrete measure ``sum_i w_i delta(y_i)`` (weights sum 1).

    Points of the continuous part stand for their neighbourhood (the CDF is interpolated
    through ``(F_i - w_i / 2, y_i)``); a point flagged in ``atom`` is a jump of the CDF, so
    every ``q`` inside its jump has exactly its value.
    """
    atom = np.zeros(y.size, bool) if atom is None else np.asarray(atom, bool)
    order = np.argsort(y, kind="stable")
    y, w, atom = y[order], w[order], atom[order]
    cdf = np.cumsum(w)
    xs = np.where(atom, cdf - w, cdf - 0.5 * w)
    knots_x = np.concatenate([xs, cdf[atom]])
    knots_y = np.concatenate([y, y[atom]])
    o = np.argsort(knots_x, kind="stable")
    return float(np.interp(q, knots_x[o], knots_y[o]))


def surrogate_on_measure(problem: Problem, values_at_nodes: NDArray
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A response on :attr:`Problem.measure_points` via the node interpolant; (values, weights)."""
    m, w = problem.measure_points
    return surrogate_at(problem, values_at_nodes, m), w


def surrogate_at(problem: Problem, values_at_nodes: NDArray, mass_kg: NDArray
                 ) -> NDArray[np.float64]:
    """The response at ``mass_kg`` from its values at the rule's nodes: the polynomial
    through them (a PCE surrogate on the nodes)."""
    m_nodes = problem.rule.mass_kg
    m = np.asarray(mass_kg, dtype=float)
    lo, hi = problem.distribution.support
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    if m_nodes.size == 1:
        return np.full(m.shape, float(values_at_nodes[0]))
    cheb = np.polynomial.chebyshev.Chebyshev.fit((m_nodes - c) / h, values_at_nodes,
                                                 m_nodes.size - 1, domain=[-1, 1])
    return cheb((m - c) / h)


def take_masses(r: Responses, index: ArrayLike) -> Responses:
    """The responses at the masses ``index`` (integer positions or a slice) of ``r``."""
    idx = index if isinstance(index, slice) else np.asarray(index)
    return Responses(**{f.name: getattr(r, f.name)[idx] for f in fields(Responses)})


def evaluate(problem: Problem, design: Mapping[str, float] | ArrayLike) -> Evaluation:
    """Objective, statistics and constraints of one design (a pure function).

    Args:
        problem: the problem.
        design: ``{path: value}`` or a vector in variable order. Values outside the bounds
            are evaluated as they are (the bounds are the optimiser's, not the model's).

    Returns:
        :class:`Evaluation` on the band grid.
    """
    params = problem.params_for(design)
    return evaluate_params(problem, params, problem.design_dict(design))


def evaluate_params(problem: Problem, params: BusParams,
                    design: Mapping[str, float | None] | None = None, *,
                    constraint_masses_kg: ArrayLike | None = None) -> Evaluation:
    """:func:`evaluate` for a parameter set directly (e.g. the baseline).

    Args:
        problem: the problem.
        params: the bus.
        design: the variables' values (default: read from ``params``).
        constraint_masses_kg: the masses the constraint statistics are taken over (default
            the band grid); one of them that is a node of the mass rule is not computed
            twice.

    Raises:
        ValueError: a mass at which ``params`` is not a bus (the static state refuses it).
    """
    nodes_kg = problem.rule.mass_kg
    cm = (problem.band_grid_kg if constraint_masses_kg is None
          else np.asarray(constraint_masses_kg, dtype=float).ravel())
    new = cm[~np.isin(cm, nodes_kg)]
    masses = np.concatenate([nodes_kg, new])
    where = {float(m): i for i, m in enumerate(masses)}
    index = np.array([where[float(m)] for m in cm], dtype=int)
    r = responses(params, masses, problem.road)
    nodes = take_masses(r, slice(0, nodes_kg.size))
    band = take_masses(r, index)
    mean, std, obj = measure_value(problem, nodes.wk_rms_mps2)
    stats = statistics(problem, mean, std, obj, band)
    if design is None:
        design = {}
        for v in problem.variables:
            val = get_parameter(params, v.targets[0])
            design[v.path] = None if val is None else float(val)
    return Evaluation(problem=problem, design=dict(design), statistics=stats,
                      constraints=table(problem.constraints, stats, problem.limits),
                      nodes=nodes, band=band)


def check_valid(problem: Problem, params: BusParams, what: str) -> None:
    """Raise ValueError if ``params`` is not a valid bus over the whole mass range.

    Valid: at every mass of the range (its ends and the band grid) every spring carries its
    load within its travel (static height between its ``bump_stop_height_m`` and
    ``rebound_height_m``) and every response is finite. ``what`` names the parameter set.
    """
    lo, hi = problem.mass_range_kg
    masses = np.concatenate([[lo, hi], problem.band_grid_kg])
    try:
        r = responses(params, masses, problem.road)
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from None
    springs = [params.front.air_spring] * 2 + [params.rear.air_spring] * 2
    stop = np.array([s.bump_stop_height_m for s in springs])
    rebound = np.array([s.rebound_height_m for s in springs])
    h = r.static_height_m
    bad = (~np.isfinite(r.wk_rms_mps2) | np.any(h <= stop, axis=1)
           | np.any(h >= rebound, axis=1))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{what} is not a valid bus at mass_kg={float(masses[i]):g} kg: static spring "
            f"heights {', '.join(f'{v:.4g}' for v in h[i])} m must lie within the springs' "
            f"travel ({stop.min():g}, {rebound.max():g}) m (bump stop to rebound stop)")
