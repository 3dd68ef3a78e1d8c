"""Design under uncertainty: optimise the air suspension over the fleet's mass distribution.

- :mod:`~busuq.design.constraints`: the constraint table (:data:`CONSTRAINTS`) and
  :class:`Limits`; every use of a constraint is derived from its row.
- :mod:`~busuq.design.problem`: :class:`Problem` (data), :func:`make_problem` (the
  reference problem and changes to it).
- :mod:`~busuq.design.evaluation`: :func:`evaluate` (pure), the one evaluation every
  report and optimiser uses.
- :mod:`~busuq.design.spectral`: exact band-limited RMS of the linear bus on ISO 8608 roads.
- :mod:`~busuq.design.quadrature`: Gauss rules over the truncated mass distribution.
- :mod:`~busuq.design.optimize`: multi-start SLSQP / differential evolution.
- :mod:`~busuq.design.pareto`: NSGA-II fronts (pymoo).
- :mod:`~busuq.design.compare`: optimise under each distribution, judge under the truth.
- :mod:`~busuq.design.verify`: the linear prediction checked in the nonlinear MuJoCo model.
- :mod:`~busuq.design.report`: figures, ``report.md``, ``design.json``, the preset.

The results (:class:`DesignResult`, :class:`ParetoResult`, :class:`CompareResult`,
:class:`VerifyResult`) carry ``success``, ``message`` and ``nfev``; a single optimum also
``x`` and ``fun``, a front pymoo's ``X`` and ``F``; each has ``to_dict()``, the command's
JSON. See ``docs/design.md``.
"""

from __future__ import annotations

from busuq.design.compare import CompareResult, compare, violated_probability
from busuq.design.constraints import CONSTRAINTS, Constraint, Limits
from busuq.design.evaluation import Evaluation, check_valid, evaluate, evaluate_params
from busuq.design.optimize import DesignResult, InfeasibleProblem, optimize
from busuq.design.pareto import ParetoResult, pareto
from busuq.design.problem import (
    STATISTICS,
    Problem,
    Variable,
    default_variables,
    make_problem,
)
from busuq.design.quadrature import MASS_RULES, MassRule, mass_rule
from busuq.design.spectral import RoadSpectrum, responses
from busuq.design.verify import VerifyResult, verify

__all__ = [
    "CONSTRAINTS",
    "MASS_RULES",
    "STATISTICS",
    "CompareResult",
    "Constraint",
    "DesignResult",
    "Evaluation",
    "InfeasibleProblem",
    "Limits",
    "MassRule",
    "ParetoResult",
    "Problem",
    "RoadSpectrum",
    "Variable",
    "VerifyResult",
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
