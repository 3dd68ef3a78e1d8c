"""The front of the robust comfort objective against a constraint's statistic (pymoo NSGA-II).

:class:`FrontProblem` is pymoo's view of a :class:`~busuq.design.problem.Problem`: two
objectives, the robust comfort objective and the statistic of one constraint (the worst
dynamic load coefficient, ``dlc_worst``, by default), which is then no constraint; every
other constraint is one, at every constraint mass and column, from the same
:class:`~busuq.design.optimize.ScaledEvaluator` the single-objective optimiser uses.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymoo.core.problem import Problem as PymooProblem
from scipy.stats import qmc

from busuq.design.evaluation import Evaluation, evaluate
from busuq.design.optimize import (
    FEASIBLE_TOL,
    INVALID_OBJECTIVE,
    INVALID_VIOLATION,
    ScaledEvaluator,
)
from busuq.design.problem import Problem
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["FrontProblem", "ParetoResult", "pareto"]


class FrontProblem(PymooProblem):
    """pymoo ``Problem``: minimise (robust objective, ``second``'s statistic) of the scaled
    design ``z`` in [0, 1] under every other constraint.

    ``G <= 0`` is met (pymoo's convention): the negated scaled margins, less
    :data:`~busuq.design.optimize.FEASIBLE_TOL`. The constraint count follows from the table
    (columns times constraint masses); nothing is evaluated to find it.

    Args:
        evaluator: the problem's scaled evaluator (its constraint masses and tolerance).
        second: the constraint whose statistic is the second objective (a ``<=`` one).
    """

    def __init__(self, evaluator: ScaledEvaluator, second: str = "dlc_worst") -> None:
        problem = evaluator.problem
        names = [c.name for c in problem.constraints]
        check_choice("second", second, tuple(names))
        self.evaluator = evaluator
        self.second = second
        self.others = [c.name for c in problem.constraints if c.name != second]
        n_masses = evaluator.constraint_masses_kg.size
        n_ieq = sum(c.columns for c in problem.constraints if c.name != second) * n_masses
        super().__init__(n_var=len(problem.variables), n_obj=2, n_ieq_constr=n_ieq, xl=0.0,
                         xu=1.0)

    def row(self, z: NDArray) -> tuple[float, float, NDArray]:
        """(objective, ``second``'s statistic, scaled margins of the others) at ``z``."""
        ev = self.evaluator
        e = ev.evaluation(z)
        if e is None:  # not a bus: every constraint violated by INVALID_VIOLATION
            return (INVALID_OBJECTIVE * ev.scale, INVALID_OBJECTIVE,
                    np.full(self.n_ieq_constr, -INVALID_VIOLATION))
        scaled = e.scaled_constraints(ev.tolerance)
        other = np.concatenate([scaled[name].ravel() for name in self.others])
        return e.objective, e.statistics[self.second], other

    def _evaluate(self, X, out, *args, **kwargs):
        rows = [self.row(np.asarray(x, dtype=float)) for x in X]
        out["F"] = np.array([[r[0], r[1]] for r in rows])
        out["G"] = -np.array([r[2] for r in rows]) - FEASIBLE_TOL


@dataclass
class ParetoResult:
    """A front of (robust comfort objective, a constraint's statistic) from NSGA-II.

    ``X`` and ``F`` are pymoo's names (designs in variable order, objectives), ``success``,
    ``message`` and ``nfev`` scipy's.

    Attributes:
        problem: the problem.
        front: evaluations of the non-dominated designs (on the band grid), sorted by the
            second objective.
        evaluations: design evaluations.
        wall_s: wall time, s.
        second: the constraint whose statistic is the second objective.
    """

    problem: Problem
    front: list[Evaluation]
    evaluations: int
    wall_s: float
    second: str = "dlc_worst"

    @property
    def X(self) -> NDArray[np.float64]:  # noqa: N802 (pymoo's name)
        """The front's designs, ``(n, variables)``."""
        return np.array([self.problem.design_vector(e.design) for e in self.front]).reshape(
            len(self.front), len(self.problem.variables))

    @property
    def F(self) -> NDArray[np.float64]:  # noqa: N802 (pymoo's name)
        """The front's objectives, ``(n, 2)``: robust objective, the second one."""
        return np.array([[e.objective, e.statistics[self.second]] for e in self.front]
                        ).reshape(len(self.front), 2)

    @property
    def success(self) -> bool:
        """The front holds at least one design that meets the other constraints."""
        return bool(self.front)

    @property
    def nfev(self) -> int:
        """Design evaluations (:attr:`evaluations`)."""
        return int(self.evaluations)

    @property
    def message(self) -> str:
        """What NSGA-II found, in words."""
        return (f"NSGA-II: {len(self.front)} non-dominated designs of the robust objective "
                f"against {self.second}")

    def to_dict(self) -> dict[str, Any]:
        """The ``busuq design pareto --json`` object (without ``marks``)."""
        return {"front": [{"design": e.design, "objective": e.statistics["objective"],
                           self.second: e.statistics[self.second],
                           "statistics": dict(e.statistics)} for e in self.front],
                "evaluations": int(self.evaluations), "wall_s": float(self.wall_s)}


def pareto(problem: Problem, *, pop_size: int = 40, generations: int = 40, seed: int = 0,
           tolerance: float = 1e-4, initial: list[Mapping[str, float]] | None = None,
           second: str = "dlc_worst") -> ParetoResult:
    """NSGA-II front of the robust objective against ``second``'s statistic (pymoo).

    The limit of ``second`` is not a constraint here (it is the second objective); every
    other constraint is.

    Args:
        problem: the design problem.
        pop_size: population size (4-1000).
        generations: generations (1-1000).
        seed: pymoo's seed (same seed, same front).
        tolerance: relative safety margin of the other constraints.
        initial: designs put into the first population (e.g. the single-objective
            optimum, which then anchors the front's low-comfort end); the rest of the
            population is a Latin hypercube drawn with ``seed``.
        second: the constraint whose statistic is the second objective (default the worst
            DLC).
    """
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize as pymoo_minimize

    pop_size = check_count("pop_size", pop_size, 4, 1000)
    generations = check_count("generations", generations, 1, 1000)
    tolerance = check_number("tolerance", tolerance, "", 0.0, 0.01)
    t0 = time.perf_counter()
    ev = ScaledEvaluator(problem, tolerance)
    front_problem = FrontProblem(ev, second)
    n_var = len(problem.variables)
    x0 = qmc.LatinHypercube(n_var, seed=seed).random(pop_size)
    for i, design in enumerate((initial or [])[:pop_size]):
        x0[i] = ev.z_of(problem.design_vector(design))
    res = pymoo_minimize(front_problem, NSGA2(pop_size=pop_size, sampling=x0),
                         ("n_gen", generations), seed=seed, verbose=False)
    X = np.atleast_2d(res.X) if res.X is not None else np.empty((0, n_var))
    front = [evaluate(problem, ev.x_of(x)) for x in X]
    ev.count += len(front)
    front.sort(key=lambda e: e.statistics[second])
    return ParetoResult(problem=problem, front=front, evaluations=ev.count,
                        wall_s=time.perf_counter() - t0, second=second)
