"""Design under uncertainty: optimise the air suspension over the fleet's mass distribution.

- :mod:`~busuq.design.problem`: :class:`Problem` (data), :func:`evaluate` (pure),
  :func:`make_problem` (the reference problem and changes to it).
- :mod:`~busuq.design.spectral`: exact band-limited RMS of the linear bus on ISO 8608 roads.
- :mod:`~busuq.design.quadrature`: Gauss rules over the truncated mass distribution.
- :mod:`~busuq.design.optimize`: multi-start SLSQP / differential evolution, NSGA-II fronts.
- :mod:`~busuq.design.compare`: optimise under each distribution, judge under the truth.
- :mod:`~busuq.design.verify`: the linear prediction checked in the nonlinear MuJoCo model.
- :mod:`~busuq.design.report`: figures, ``report.md``, ``design.json``, the preset.

See ``docs/design.md``.
"""

from __future__ import annotations

from busuq.design.compare import CompareResult, compare, violated_probability
from busuq.design.optimize import (
    InfeasibleProblem,
    OptimizeResult,
    ParetoResult,
    optimize,
    pareto,
)
from busuq.design.problem import (
    CONSTRAINTS,
    STATISTICS,
    Evaluation,
    Limits,
    Problem,
    Variable,
    check_valid,
    default_variables,
    evaluate,
    evaluate_params,
    make_problem,
)
from busuq.design.quadrature import MASS_RULES, MassRule, mass_rule
from busuq.design.spectral import RoadSpectrum, responses
from busuq.design.verify import verify

__all__ = [
    "CONSTRAINTS",
    "MASS_RULES",
    "STATISTICS",
    "CompareResult",
    "Evaluation",
    "InfeasibleProblem",
    "Limits",
    "MassRule",
    "OptimizeResult",
    "ParetoResult",
    "Problem",
    "RoadSpectrum",
    "Variable",
    "check_valid",
    "compare",
    "default_variables",
    "evaluate",
    "evaluate_params",
    "make_problem",
    "mass_rule",
    "optimize",
    "pareto",
    "responses",
    "verify",
    "violated_probability",
]
