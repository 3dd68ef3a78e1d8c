"""Optimise under assumed mass distributions, judge the optima under the true one.

:func:`compare` optimises the same problem under each of several mass distributions and
evaluates every optimum under the ``truth`` distribution: its statistics, its constraints
on the truth's band, and, for every constraint, the probability mass of the truth (over the
whole physical range) for which the design violates it (:func:`violated_probability`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from busuq.design.evaluation import Evaluation, evaluate, evaluate_params
from busuq.design.optimize import DesignResult, optimize
from busuq.design.problem import DEFAULT_DISTRIBUTION, Problem
from busuq.design.spectral import responses
from busuq.envs.params import BusParams
from busuq.uq.distributions import Distribution, restrict

__all__ = ["CompareResult", "compare", "violated_probability", "with_distribution"]

#: Masses over the truth's range on which the constraint functions are tabulated.
VIOLATION_GRID_POINTS: int = 161


def with_distribution(problem: Problem, dist: Distribution) -> Problem:
    """The same problem under another (untruncated) distribution, truncated to the
    problem's mass range (:func:`busuq.uq.restrict`; ``cut_probability`` is what ``dist``
    puts outside it)."""
    lo, hi = problem.mass_range_kg
    t, cut = restrict(dist, lo, hi, f"the distribution {dist.name or dist!r}")
    return dataclasses.replace(problem, distribution=t, cut_probability=cut)


def violated_probability(problem: Problem, params: BusParams) -> dict[str, float]:
    """Probability under the problem's distribution that each constraint is violated.

    The constraint functions (worst corner) are tabulated on
    :data:`VIOLATION_GRID_POINTS` masses over the distribution's whole support (the bus's
    physical range); each crossing of a limit between two grid masses is located by
    Brent's method on the model itself (to 1e-3 kg), and the probability of the violated
    intervals is summed from the CDF of the continuous part; an atom (the empty bus) counts
    with its whole probability where the constraint is violated at its mass.

    Returns:
        ``{constraint: probability}`` for every constraint of the problem.
    """
    lo, hi = problem.distribution.support
    m = np.linspace(lo, hi, VIOLATION_GRID_POINTS)
    lim = problem.limits
    r = responses(params, m, problem.road)
    out = {}
    for c in problem.constraints:
        def at(mass: float, c=c) -> float:
            one = responses(params, np.array([mass]), problem.road)
            return float(c.excess(c.worst_per_mass(one, lim), lim)[0])

        g = c.excess(c.worst_per_mass(r, lim), lim)
        out[c.name] = _probability_positive(problem.distribution, m, g, at)
    return out


def _probability_positive(dist: Distribution, m: NDArray, g: NDArray,
                          fn: Callable[[float], float]) -> float:
    """P(g(M) > 0) for g tabulated at masses m; crossings refined on ``fn`` (= g).

    The continuous part of ``dist`` contributes the probability of the intervals where
    ``g > 0`` (from its CDF); every atom contributes its probability if ``fn`` is positive
    at it (evaluated there, not read off the grid).
    """
    atoms = sum(p for v, p in dist.atoms if fn(float(v)) > 0.0)
    cont, w_cont = dist.continuous_part()
    if cont is None or w_cont <= 0.0:
        return float(np.clip(atoms, 0.0, 1.0))
    return float(np.clip(atoms + w_cont * _interval_probability(cont, m, g, fn), 0.0, 1.0))


def _interval_probability(dist: Distribution, m: NDArray, g: NDArray,
                          fn: Callable[[float], float]) -> float:
    """P(g(M) > 0) under an atomless ``dist`` from the intervals where ``g > 0``."""
    pos = g > 0
    if not pos.any():
        return 0.0
    edges: list[tuple[float, float]] = []
    start = float(m[0]) if pos[0] else None
    for i in range(1, m.size):
        if pos[i] != pos[i - 1]:
            x = float(brentq(fn, float(m[i - 1]), float(m[i]), xtol=1e-3))
            if pos[i]:
                start = x
            else:
                edges.append((start, x))
                start = None
    if start is not None:
        edges.append((start, float(m[-1])))
    cdf = np.asarray(dist.cdf(np.array(edges).ravel()), dtype=float).reshape(-1, 2)
    return float(np.clip(np.sum(cdf[:, 1] - cdf[:, 0]), 0.0, 1.0))


@dataclass
class CompareResult:
    """Optima under each distribution and their evaluation under the truth.

    Attributes:
        truth: the name of the truth's distribution.
        truth_problem: the problem under the truth (its ``cut_probability`` is what the
            truth puts outside the mass range).
        optima: name -> the optimum under that distribution.
        under_real: name -> that optimum evaluated under the truth.
        violated: name -> ``{constraint: probability of the truth violating it}``.
        baseline_under_real, baseline_violated: the same for the baseline.
        wall_s: wall time, s.

    ``success``, ``message`` and ``nfev`` summarise the optimisations.
    """

    truth: str
    truth_problem: Problem
    optima: dict[str, DesignResult]
    under_real: dict[str, Evaluation]
    violated: dict[str, dict[str, float]]
    baseline_under_real: Evaluation
    baseline_violated: dict[str, float]
    wall_s: float

    @property
    def success(self) -> bool:
        """Every optimisation found a feasible optimum."""
        return all(r.success for r in self.optima.values())

    @property
    def nfev(self) -> int:
        """Design evaluations of all the optimisations."""
        return sum(r.nfev for r in self.optima.values())

    @property
    def message(self) -> str:
        """Which optima meet every constraint under the truth's band."""
        met = [n for n, e in self.under_real.items() if e.feasible]
        return (f"{len(self.optima)} optima judged under {self.truth}; meeting every "
                f"constraint on its band: {', '.join(met) if met else 'none'}")

    def to_dict(self) -> dict[str, Any]:
        """The ``busuq design compare --json`` object."""
        optima = {}
        for name, res in self.optima.items():
            own = res.best.to_dict()
            real = self.under_real[name].to_dict()
            optima[name] = {
                "design": own["design"],
                "under_own": {"statistics": own["statistics"],
                              "constraints": own["constraints"]},
                "under_real": {"statistics": real["statistics"],
                               "constraints": real["constraints"],
                               "violated_probability": dict(self.violated[name])},
                "evaluations": res.evaluations,
                "wall_s": res.wall_s,
            }
        b = self.baseline_under_real.to_dict()
        return {"truth": self.truth, "optima": optima,
                "baseline": {"design": b["design"],
                             "under_real": {"statistics": b["statistics"],
                                            "constraints": b["constraints"],
                                            "violated_probability":
                                                dict(self.baseline_violated)}},
                "wall_s": self.wall_s}


def compare(problem: Problem, dists: Mapping[str, Distribution],
            truth: str = DEFAULT_DISTRIBUTION, *,
            truth_dist: Distribution | None = None,
            progress: Callable[[str], None] | None = None,
            **optimize_options: Any) -> CompareResult:
    """Optimise under each distribution; judge every optimum under ``truth``.

    Args:
        problem: the problem (its own distribution is replaced by each of ``dists``).
        dists: name -> untruncated distribution to design under.
        truth: the name of the distribution the optima are judged under (one of ``dists``
            or given as ``truth_dist``).
        truth_dist: the truth's distribution if it is not among ``dists``.
        progress: called with each distribution's name before it is optimised.
        **optimize_options: passed to :func:`busuq.design.optimize.optimize`.

    Raises:
        ValueError: no truth distribution.
        InfeasibleProblem: a distribution under which no design is feasible.
    """
    t0 = time.perf_counter()
    if truth_dist is None:
        if truth not in dists:
            raise ValueError(f"truth={truth!r} is not one of the distributions "
                             f"{', '.join(dists)}; give truth_dist")
        truth_dist = dists[truth]
    p_truth = with_distribution(problem, truth_dist)
    optima: dict[str, DesignResult] = {}
    under: dict[str, Evaluation] = {}
    viol: dict[str, dict[str, float]] = {}
    for name, dist in dists.items():
        if progress:
            progress(name)
        p = with_distribution(problem, dist)
        res = optimize(p, **optimize_options)
        optima[name] = res
        under[name] = evaluate(p_truth, res.design)
        viol[name] = violated_probability(p_truth, p.params_for(res.design))
    base = evaluate_params(p_truth, p_truth.baseline)
    return CompareResult(truth=truth, truth_problem=p_truth, optima=optima, under_real=under,
                         violated=viol, baseline_under_real=base,
                         baseline_violated=violated_probability(p_truth, p_truth.baseline),
                         wall_s=time.perf_counter() - t0)
