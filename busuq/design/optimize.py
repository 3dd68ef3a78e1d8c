"""Single-objective optimisers of a :class:`~busuq.design.problem.Problem`: library methods.

- :func:`optimize` (default ``method="slsqp"``): scipy's SLSQP from several starts (the
  baseline clipped to the bounds and a scrambled Sobol sequence seeded by ``seed``), each
  run to a loose tolerance (objective change 1e-4), then the two best polished to 1e-10;
  on the variables scaled to [0, 1] (logarithmically between positive bounds), with
  forward-difference gradients of the objective and of every per-mass, per-corner
  constraint. The constraints are a semi-infinite family (every
  mass of the band): SLSQP sees them at the band's ends and the quadrature nodes inside it;
  the best design is then checked on the band grid and any mass where it violates a
  constraint is added to the set and the design re-polished (an exchange method), so the
  reported optimum meets every limit on the whole grid. ``method="de"``: scipy's
  differential evolution with the same constraints (a global method; used to confirm the
  SLSQP optimum in the benchmark and the tests).

Every value an optimiser sees comes from :func:`busuq.design.evaluation.evaluate_params`
at the optimiser's constraint masses (:class:`ScaledEvaluator`), the same evaluation the
reports use on the band grid; the constraint functions are the table's scaled margins
(:meth:`busuq.design.constraints.Constraint.scaled`). Every limit is met with a relative
safety margin ``tolerance`` (default 1e-4), so that an independent model of the same
problem, whose RMS integrals differ in the sixth digit, finds the design feasible too. An
infeasible problem raises :class:`InfeasibleProblem` with the closest design found (the one
whose largest scaled violation is least). :mod:`busuq.design.pareto` uses the same
evaluator for NSGA-II.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize as sopt
from scipy.stats import qmc

from busuq.design.evaluation import Evaluation, evaluate, evaluate_params
from busuq.design.problem import Problem
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["OPTIMIZERS", "DesignResult", "InfeasibleProblem", "ScaledEvaluator", "optimize"]

#: Single-objective methods of :func:`optimize`.
OPTIMIZERS: tuple[str, ...] = ("slsqp", "de")
_FD_STEP = 1e-6  # forward-difference step in the scaled variables
FEASIBLE_TOL = 1e-9  # scaled constraint value counted as met
_EXPLORE_FTOL = 1e-4  # SLSQP ftol of the exploring starts (objective within ~0.2 %)
_EXPLORE_MAXITER = 40  # SLSQP iterations of an exploring start
_POLISH_FTOL = 1e-10  # SLSQP ftol of the polished runs
_POLISHED = 2  # best explored starts that are polished
_NEAR_FEASIBLE = 1e-3  # scaled violation below which an explored start may be polished
_STALL_ITERATIONS = 4  # an infeasible run stops after this many iterations without
_STALL_IMPROVEMENT = 0.01  # this relative decrease of its largest violation
INVALID_OBJECTIVE = 1e3  # scaled objective of a design that is not a valid bus
INVALID_VIOLATION = 1e3  # scaled violation of every constraint of such a design
_NON_FINITE = -1e6  # scaled value of a constraint that is not finite (no travel left)
_CACHE_SIZE = 256  # valid evaluations cached before the cache is cleared


class InfeasibleProblem(RuntimeError):
    """No design within the bounds meets every constraint.

    Attributes:
        closest: the :class:`Evaluation` of the design with the least largest violation.
        violated: ``[(name, value, limit, margin)]`` of its violated constraints, worst
            first.
    """

    def __init__(self, closest: Evaluation, evaluations: int):
        self.closest = closest
        self.evaluations = evaluations
        self.violated = sorted(
            ((k, c["value"], c["limit"], c["margin"]) for k, c in closest.constraints.items()
             if c["margin"] < 0), key=lambda t: t[3])
        parts = [f"{k} = {v:.6g} against the limit {lim:.6g} (margin {m:.3g})"
                 for k, v, lim, m in self.violated]
        design = ", ".join(f"{k}={v:.6g}" for k, v in closest.design.items())
        least = self.violated[-1][0] if self.violated else "none"
        super().__init__(
            "infeasible design problem: no design within the bounds meets every constraint; "
            f"the closest design found ({design}) violates " + "; ".join(parts)
            + f" (least violated: {least})")


@dataclass
class DesignResult:
    """The optimum with its evidence.

    The fields scipy's ``OptimizeResult`` and pymoo's ``Result`` users look for are
    properties: :attr:`x` (the optimum in variable order), :attr:`fun` (its objective),
    :attr:`success`, :attr:`message`, :attr:`nfev`.

    Attributes:
        problem: the problem solved.
        best: evaluation of the optimum (statistics on the band grid).
        baseline: evaluation of the baseline parameters.
        method: ``"slsqp"`` or ``"de"``.
        evaluations: design evaluations (objective + constraints at one design), all told.
        wall_s: wall time of the optimisation, s.
        starts: per SLSQP run: ``stage`` (``explore``: a start to a loose tolerance;
            ``polish``: one of the best explored points to a tight one; ``de``), ``x0``,
            ``x``, ``objective``, ``violation`` (largest scaled), ``evaluations``,
            ``message``.
        history: ``(evaluation index, start, objective, largest scaled violation)`` of every
            design the optimiser stepped to (finite-difference probes excluded).
        added_masses_kg: masses the exchange step added to the constraint set.
    """

    problem: Problem
    best: Evaluation
    baseline: Evaluation
    method: str
    evaluations: int
    wall_s: float
    starts: list[dict[str, Any]] = field(default_factory=list)
    history: list[tuple[int, int, float, float]] = field(default_factory=list)
    added_masses_kg: list[float] = field(default_factory=list)

    @property
    def design(self) -> dict[str, float]:
        """The optimum, ``{path: value}``."""
        return dict(self.best.design)

    @property
    def x(self) -> NDArray[np.float64]:
        """The optimum as a vector in variable order (:attr:`Problem.names`)."""
        return self.problem.design_vector(self.best.design)

    @property
    def fun(self) -> float:
        """The optimum's robust objective, m/s^2."""
        return self.best.objective

    @property
    def success(self) -> bool:
        """The optimum meets every constraint on the band grid (an optimisation that finds
        no such design raises :class:`InfeasibleProblem` instead)."""
        return self.best.feasible

    @property
    def nfev(self) -> int:
        """Design evaluations, all told (:attr:`evaluations`)."""
        return int(self.evaluations)

    @property
    def message(self) -> str:
        """What the optimiser did, in words."""
        runs = {stage: sum(r["stage"] == stage for r in self.starts)
                for stage in ("explore", "polish", "de")}
        how = ("differential evolution, polished by SLSQP" if self.method == "de" else
               f"multi-start SLSQP: {runs['explore']} starts explored, "
               f"{runs['polish']} polished")
        added = (f"; {len(self.added_masses_kg)} masses added to the constraint set"
                 if self.added_masses_kg else "")
        met = "every" if self.success else "not every"
        return (f"{how}{added}; {met} constraint met on the "
                f"{self.best.band.mass_kg.size}-mass band grid")

    def improvement(self) -> dict[str, float]:
        """Relative change of objective, mean and std against the baseline (negative = better)."""
        b, o = self.baseline.statistics, self.best.statistics
        return {"objective": o["objective"] / b["objective"] - 1.0,
                "wk_rms_mean_mps2": o["wk_rms_mean_mps2"] / b["wk_rms_mean_mps2"] - 1.0,
                "wk_rms_std_mps2": o["wk_rms_std_mps2"] / b["wk_rms_std_mps2"] - 1.0}

    def to_dict(self) -> dict[str, Any]:
        """The ``busuq design run --json`` object (without ``verify``)."""
        best, base = self.best.to_dict(), self.baseline.to_dict()
        return {
            "design": self.design,
            "statistics": best["statistics"],
            "baseline": base,
            "improvement": self.improvement(),
            "constraints": best["constraints"],
            "evaluations": int(self.evaluations),
            "wall_s": float(self.wall_s),
            "method": self.method,
            "problem": self.problem.describe(),
        }


class ScaledEvaluator:
    """The problem's evaluation at scaled designs ``z`` in [0, 1], as the optimisers see it.

    Every value comes from :func:`~busuq.design.evaluation.evaluate_params` at the
    constraint masses (the problem's :attr:`~Problem.constraint_masses_kg` and any
    :meth:`set_extra` adds): the objective divided by the baseline's, and the constraint
    vector, every constraint's scaled margin at every constraint mass and column in table
    order (>= 0: met). A design that is not a bus (the static state refuses it) has
    :data:`INVALID_OBJECTIVE` and every constraint at ``-INVALID_VIOLATION``. Evaluations
    are cached; forward-difference Jacobians.
    """

    def __init__(self, problem: Problem, tolerance: float,
                 extra_masses: list[float] | None = None) -> None:
        self.problem = problem
        self.tolerance = float(tolerance)
        self.lo, self.hi = problem.lower, problem.upper
        self.set_extra(extra_masses or [])
        self.count = 0
        self.history: list[tuple[int, int, float, float]] = []
        self.start = 0
        ref = evaluate_params(problem, problem.baseline).objective
        self.count += 1
        self.scale = ref if ref > 0 else 1.0

    def set_extra(self, extra: list[float]) -> None:
        """Constraint masses: the problem's plus ``extra`` (clears the caches)."""
        self.extra = list(extra)
        self.constraint_masses_kg = np.unique(
            np.concatenate([self.problem.constraint_masses_kg, self.extra]))
        self.n_constraints = (sum(c.columns for c in self.problem.constraints)
                              * self.constraint_masses_kg.size)
        self._cache: dict[bytes, tuple[Evaluation | None, tuple[float, NDArray]]] = {}
        self._jac: dict[bytes, tuple[NDArray, NDArray]] = {}

    def x_of(self, z: NDArray) -> NDArray:
        """Design values of scaled variables ``z`` in [0, 1]: logarithmic between positive
        bounds (pressures, areas, heights, damping: relative changes matter), linear where
        the lower bound is 0 or below (an auxiliary volume that may vanish)."""
        z = np.clip(np.asarray(z, dtype=float), 0.0, 1.0)
        x = self.lo + z * (self.hi - self.lo)
        pos = self.lo > 0
        x[pos] = self.lo[pos] * (self.hi[pos] / self.lo[pos]) ** z[pos]
        return x

    def z_of(self, x: NDArray) -> NDArray:
        """Inverse of :meth:`x_of` (values outside the bounds are clipped to them)."""
        x = np.clip(np.asarray(x, dtype=float), self.lo, self.hi)
        z = (x - self.lo) / (self.hi - self.lo)
        pos = self.lo > 0
        z[pos] = np.log(x[pos] / self.lo[pos]) / np.log(self.hi[pos] / self.lo[pos])
        return np.clip(z, 0.0, 1.0)

    def _lookup(self, z: NDArray) -> tuple[Evaluation | None, tuple[float, NDArray]]:
        key = np.asarray(z, dtype=float).tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        self.count += 1
        x = self.x_of(z)
        try:
            e = evaluate_params(self.problem, self.problem.params_for(x),
                                self.problem.design_dict(x),
                                constraint_masses_kg=self.constraint_masses_kg)
        except ValueError:  # not a bus (e.g. a chamber that cannot carry the load)
            e = None
        if e is None:
            values = (INVALID_OBJECTIVE, np.full(self.n_constraints, -INVALID_VIOLATION))
        else:
            c = np.concatenate([v.ravel() for v in e.scaled_constraints(self.tolerance).values()])
            values = (e.objective / self.scale, np.where(np.isfinite(c), c, _NON_FINITE))
            if len(self._cache) > _CACHE_SIZE:
                self._cache.clear()
        self._cache[key] = (e, values)
        return e, values

    def evaluation(self, z: NDArray) -> Evaluation | None:
        """The evaluation at ``z`` on the constraint masses (None: not a bus)."""
        return self._lookup(z)[0]

    def values(self, z: NDArray) -> tuple[float, NDArray]:
        """(scaled objective, constraint vector >= 0) at scaled design ``z``."""
        return self._lookup(z)[1]

    def jacobians(self, z: NDArray) -> tuple[NDArray, NDArray]:
        """Forward-difference gradients of the scaled objective and the constraint vector."""
        key = np.asarray(z, dtype=float).tobytes()
        hit = self._jac.get(key)
        if hit is not None:
            return hit
        f0, c0 = self.values(z)
        gf = np.empty(z.size)
        gc = np.empty((c0.size, z.size))
        for i in range(z.size):
            h = _FD_STEP if z[i] + _FD_STEP <= 1.0 else -_FD_STEP
            zi = np.array(z, dtype=float)
            zi[i] += h
            fi, ci = self.values(zi)
            gf[i] = (fi - f0) / h
            gc[:, i] = (ci - c0) / h
        self._jac[key] = (gf, gc)
        return gf, gc

    def record(self, z: NDArray) -> None:
        """Append ``z`` to the history (an iterate of the current run)."""
        f, c = self.values(z)
        self.history.append((self.count, self.start, f * self.scale,
                             float(max(0.0, -np.min(c)))))


def _starts(ev: ScaledEvaluator, n: int, seed: int) -> NDArray:
    """The baseline (clipped to the bounds) and ``n - 1`` scrambled Sobol points."""
    problem = ev.problem
    base = problem.baseline_design()
    # an unset baseline value (a levelled design from a closed baseline) starts mid-range
    mid = ev.x_of(np.full(len(problem.variables), 0.5))
    x0 = np.array([mid[i] if base[v.path] is None else base[v.path]
                   for i, v in enumerate(problem.variables)])
    pts = [ev.z_of(x0)]
    if n > 1:
        sob = qmc.Sobol(len(problem.variables), scramble=True, seed=seed)
        pts += list(sob.random_base2(max(0, math.ceil(math.log2(n - 1))))[:n - 1])
    return np.array(pts[:max(1, n)])


def _valid(ev: ScaledEvaluator, z: NDArray) -> bool:
    return ev.values(z)[0] < INVALID_OBJECTIVE


def _valid_start(ev: ScaledEvaluator, z0: NDArray, z_ref: NDArray) -> NDArray:
    """``z0``, or the first point towards ``z_ref`` (the baseline) that is a valid bus."""
    for t in np.linspace(0.0, 1.0, 9):
        z = z0 + t * (z_ref - z0)
        if _valid(ev, z):
            return z
    return z0


def _slsqp(ev: ScaledEvaluator, z0: NDArray, maxiter: int, ftol: float) -> Any:
    """SLSQP from ``z0``; stops early when it stalls at an infeasible point."""
    ev.record(z0)
    stall: list[float] = []

    def callback(z: NDArray) -> None:
        ev.record(z)
        v = ev.history[-1][3]
        stall.append(v)
        if (v > _NEAR_FEASIBLE and len(stall) > _STALL_ITERATIONS
                and v > (1.0 - _STALL_IMPROVEMENT) * stall[-1 - _STALL_ITERATIONS]):
            raise StopIteration  # infeasible and no longer getting closer

    cons = {"type": "ineq", "fun": lambda z: ev.values(z)[1],
            "jac": lambda z: ev.jacobians(z)[1]}
    return sopt.minimize(lambda z: ev.values(z)[0], z0, jac=lambda z: ev.jacobians(z)[0],
                         method="SLSQP", bounds=[(0.0, 1.0)] * z0.size, constraints=[cons],
                         callback=callback, options={"maxiter": maxiter, "ftol": ftol})


def _min_violation(ev: ScaledEvaluator, z0: NDArray, maxiter: int) -> NDArray:
    """The design minimising the largest scaled violation (slack formulation, SLSQP)."""
    d = z0.size

    def cons(y):
        return ev.values(y[:d])[1] + y[d]

    def cons_jac(y):
        gc = ev.jacobians(y[:d])[1]
        return np.hstack([gc, np.ones((gc.shape[0], 1))])

    s0 = _violation(ev, z0)
    res = sopt.minimize(lambda y: y[d], np.append(z0, s0),
                        jac=lambda y: np.append(np.zeros(d), 1.0), method="SLSQP",
                        bounds=[(0.0, 1.0)] * d + [(0.0, None)],
                        constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                        options={"maxiter": maxiter, "ftol": 1e-8})
    z = np.clip(res.x[:d], 0.0, 1.0)
    return z if _violation(ev, z) <= s0 else z0


def _violation(ev: ScaledEvaluator, z: NDArray) -> float:
    return float(max(0.0, -np.min(ev.values(z)[1])))


def _exchange_masses(best: Evaluation, tolerance: float) -> list[float]:
    """Band-grid masses where ``best`` violates a constraint (with half the margin): for
    each constraint, the mass of its worst violation."""
    out = []
    for fam in best.scaled_constraints(0.5 * tolerance).values():
        worst = fam.min(axis=1)
        if np.min(worst) < -FEASIBLE_TOL:
            out.append(float(best.band.mass_kg[int(np.argmin(worst))]))
    return sorted(set(out))


def optimize(problem: Problem, *, method: str = "slsqp", starts: int = 8, seed: int = 0,
             tolerance: float = 1e-4, maxiter: int = 200,
             progress: Callable[[int, int], None] | None = None,
             de_options: dict[str, Any] | None = None,
             x0: Mapping[str, float] | None = None) -> DesignResult:
    """Minimise the problem's robust objective under its constraints.

    Args:
        problem: the design problem.
        method: ``"slsqp"`` (multi-start, default) or ``"de"`` (differential evolution).
        starts: SLSQP starts (the baseline and ``starts - 1`` Sobol points), 1-64.
        seed: seed of the Sobol starts / of differential evolution.
        tolerance: relative safety margin every limit is met by, in [0, 0.01].
        maxiter: SLSQP iterations per start.
        progress: called as ``progress(done, total)`` after each start.
        de_options: extra keyword arguments of ``scipy.optimize.differential_evolution``.
        x0: a design to start from instead of the baseline (SLSQP's first start).

    Returns:
        :class:`DesignResult`.

    Raises:
        InfeasibleProblem: no start reaches a feasible design.
        ValueError: bad options.
    """
    check_choice("method", method, OPTIMIZERS)
    starts = check_count("starts", starts, 1, 64)
    maxiter = check_count("maxiter", maxiter, 1, 10_000)
    tolerance = check_number("tolerance", tolerance, "", 0.0, 0.01)
    t0 = time.perf_counter()
    ev = ScaledEvaluator(problem, tolerance)
    baseline = evaluate_params(problem, problem.baseline)
    ev.count += 1
    records: list[dict[str, Any]] = []
    candidates: list[NDArray] = []
    if method == "slsqp":
        # stage 1: every start to a loose tolerance; stage 2: polish the best POLISHED
        z_starts = _starts(ev, starts, seed)
        if x0 is not None:
            z_starts[0] = ev.z_of(problem.design_vector(x0))
        explored = []
        for i, z0 in enumerate(z_starts):
            ev.start = i
            n0 = ev.count
            z0 = _valid_start(ev, z0, z_starts[0])
            res = _slsqp(ev, z0, min(maxiter, _EXPLORE_MAXITER), _EXPLORE_FTOL)
            z = np.clip(res.x, 0.0, 1.0)
            explored.append(z)
            records.append({"stage": "explore", "x0": ev.x_of(z0).tolist(),
                            "x": ev.x_of(z).tolist(), "objective": ev.values(z)[0] * ev.scale,
                            "violation": _violation(ev, z), "evaluations": ev.count - n0,
                            "message": str(res.message)})
            if progress:
                progress(i + 1, len(z_starts) + _POLISHED)
        order = sorted(range(len(explored)),
                       key=lambda j: (_violation(ev, explored[j]) > _NEAR_FEASIBLE,
                                      ev.values(explored[j])[0]))
        for k, j in enumerate(order[:_POLISHED]):
            ev.start = len(z_starts) + k
            n0 = ev.count
            res = _slsqp(ev, explored[j], maxiter, _POLISH_FTOL)
            z = np.clip(res.x, 0.0, 1.0)
            candidates.append(z)
            records.append({"stage": "polish", "from_start": j,
                            "x0": ev.x_of(explored[j]).tolist(), "x": ev.x_of(z).tolist(),
                            "objective": ev.values(z)[0] * ev.scale,
                            "violation": _violation(ev, z), "evaluations": ev.count - n0,
                            "message": str(res.message)})
            if progress:
                progress(len(z_starts) + k + 1, len(z_starts) + _POLISHED)
        candidates += explored
    else:
        opts = {"popsize": 15, "maxiter": 300, "tol": 1e-8, "polish": False,
                "init": "sobol"}
        opts.update(de_options or {})
        nlc = sopt.NonlinearConstraint(lambda z: ev.values(z)[1], 0.0, np.inf)
        res = sopt.differential_evolution(lambda z: ev.values(z)[0],
                                          [(0.0, 1.0)] * len(problem.variables),
                                          constraints=(nlc,), rng=seed, **opts)
        z = np.clip(res.x, 0.0, 1.0)
        ev.start = 0
        pol = _slsqp(ev, z, maxiter, 1e-10)  # local polish of the DE optimum
        zp = np.clip(pol.x, 0.0, 1.0)
        if _violation(ev, zp) <= FEASIBLE_TOL and ev.values(zp)[0] <= ev.values(z)[0]:
            z = zp
        candidates.append(z)
        records.append({"stage": "de", "x0": None, "x": ev.x_of(z).tolist(),
                        "objective": ev.values(z)[0] * ev.scale,
                        "violation": _violation(ev, z), "evaluations": ev.count,
                        "message": str(res.message)})
        if progress:
            progress(1, 1)
    feasible = [z for z in candidates if _violation(ev, z) <= FEASIBLE_TOL]
    if not feasible:
        closest = min(candidates, key=lambda z: _violation(ev, z))
        closest = _min_violation(ev, closest, min(maxiter, 50))
        raise InfeasibleProblem(evaluate(problem, ev.x_of(closest)), ev.count)
    z_best = min(feasible, key=lambda z: ev.values(z)[0])
    best = evaluate(problem, ev.x_of(z_best))
    ev.count += 1
    added: list[float] = []
    for _ in range(8):  # exchange: masses of the band grid where a limit is exceeded
        new = [m for m in _exchange_masses(best, tolerance) if m not in added]
        if not new:
            break
        added += new
        ev.set_extra(added)
        ev.start = len(records)
        res = _slsqp(ev, z_best, maxiter, 1e-10)
        z = np.clip(res.x, 0.0, 1.0)
        if _violation(ev, z) > FEASIBLE_TOL:
            z = _min_violation(ev, z, maxiter)
            if _violation(ev, z) > FEASIBLE_TOL:
                raise InfeasibleProblem(evaluate(problem, ev.x_of(z)), ev.count)
        z_best = z
        best = evaluate(problem, ev.x_of(z_best))
        ev.count += 1
    return DesignResult(problem=problem, best=best, baseline=baseline, method=method,
                          evaluations=ev.count, wall_s=time.perf_counter() - t0,
                          starts=records, history=list(ev.history),
                          added_masses_kg=added)
