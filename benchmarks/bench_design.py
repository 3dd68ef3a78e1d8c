"""busuq design: wall time, design evaluations, and the same optimum by brute force and DE.

Measured in one run, on the default problem (closed chamber with auxiliary volume, Real
distribution) unless ``--spring levelled``:

1. ``fast``: ``optimize(problem)``: multi-start SLSQP, the distribution's 12-node Gauss rule.
2. ``brute``: the same problem with expectations on a fine mass grid (composite Simpson on
   ``--grid-nodes`` masses, every grid mass in the band also a constraint mass), optimised
   by multi-start SLSQP from the same starts as the fast run (the baseline and the Sobol
   points of ``--seed``; nothing of the fast optimum is used): it must land on the same
   optimum, showing that the 12-node rule loses nothing. Its cost per evaluation is the
   ratio that the cheaper evaluation buys.
3. ``de``: scipy's differential evolution (a global method, seeded), polished: an
   independent optimiser that must reach the SLSQP objective within 1 %.
4. ``compare``: ``busuq design compare`` for real, ass1, ass2 (``--compare``).

    python benchmarks/bench_design.py [--spring closed|levelled] [--grid-nodes 201]
                                      [--de-popsize 15] [--de-maxiter 40] [--compare]
                                      [--json]

The machine is shared with other engineers: wall times vary with its load; the ratios and
the evaluation counts are the robust numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from busuq.design.compare import compare
from busuq.design.evaluation import evaluate
from busuq.design.optimize import optimize
from busuq.design.problem import make_problem
from busuq.uq import load_distribution


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _rel(a: float, b: float) -> float:
    return a / b - 1.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spring", choices=("closed", "levelled"), default="closed")
    ap.add_argument("--grid-nodes", type=int, default=201)
    ap.add_argument("--de-popsize", type=int, default=15)
    ap.add_argument("--de-maxiter", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--starts", type=int, default=8,
                    help="SLSQP starts of both the fast and the brute-force run (default 8)")
    ap.add_argument("--compare", action="store_true", help="also time compare real,ass1,ass2")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    problem = make_problem(spring=args.spring)
    fast, t_fast = _timed(lambda: optimize(problem, starts=args.starts, seed=args.seed))
    brute_problem = dataclasses.replace(problem, mass_rule="grid", mass_nodes=args.grid_nodes)
    brute_at_fast, t_eval_brute = _timed(lambda: evaluate(brute_problem, fast.design))
    _, t_eval_fast = _timed(lambda: evaluate(problem, fast.design))
    brute, t_brute = _timed(lambda: optimize(brute_problem, starts=args.starts,
                                             seed=args.seed))
    de, t_de = _timed(lambda: optimize(problem, method="de", seed=args.seed,
                                       de_options={"popsize": args.de_popsize,
                                                   "maxiter": args.de_maxiter}))
    report = {
        "problem": {"spring": args.spring, "variables": problem.names},
        "fast": {"wall_s": t_fast, "evaluations": fast.evaluations,
                 "objective": fast.best.objective, "design": fast.design,
                 "statistics": fast.best.statistics},
        "brute_force": {
            "grid_nodes": args.grid_nodes, "starts": args.starts,
            "wall_s": t_brute, "evaluations": brute.evaluations,
            "objective": brute.best.objective, "design": brute.design,
            "objective_vs_fast": _rel(brute.best.objective, fast.best.objective),
            "fast_optimum_objective_on_grid": brute_at_fast.objective,
            "fast_optimum_grid_vs_rule": _rel(brute_at_fast.objective, fast.best.objective),
            "fast_optimum_feasible_on_grid": brute_at_fast.feasible,
            "seconds_per_evaluation": t_eval_brute,
            "evaluation_cost_ratio_vs_fast": t_eval_brute / t_eval_fast,
        },
        "differential_evolution": {
            "wall_s": t_de, "evaluations": de.evaluations, "objective": de.best.objective,
            "design": de.design, "objective_vs_slsqp": _rel(de.best.objective,
                                                            fast.best.objective),
            "wall_ratio_vs_slsqp": t_de / t_fast,
        },
    }
    if args.compare:
        dists = {n: load_distribution(n) for n in ("real", "ass1", "ass2")}
        res, t_cmp = _timed(lambda: compare(problem, dists, seed=args.seed))
        report["compare"] = {"wall_s": t_cmp, "evaluations": sum(
            r.evaluations for r in res.optima.values())}
    if args.json:
        print(json.dumps(report, indent=2))
        return
    f, b, d = report["fast"], report["brute_force"], report["differential_evolution"]
    print(f"problem: {args.spring}, variables {', '.join(problem.names)}")
    print(f"fast (multi-start SLSQP, 12-node Gauss rule): {f['wall_s']:.1f} s, "
          f"{f['evaluations']} evaluations, objective {f['objective']:.6g}")
    print(f"brute force ({b['grid_nodes']}-mass Simpson grid, the same {b['starts']} starts): "
          f"{b['wall_s']:.1f} s, "
          f"{b['evaluations']} evaluations, objective {b['objective']:.6g} "
          f"({b['objective_vs_fast']:+.2e} vs fast); the fast optimum on the grid "
          f"{b['fast_optimum_objective_on_grid']:.6g} ({b['fast_optimum_grid_vs_rule']:+.2e}),"
          f" feasible {b['fast_optimum_feasible_on_grid']}; one evaluation "
          f"{b['evaluation_cost_ratio_vs_fast']:.1f}x the fast one")
    print(f"differential evolution: {d['wall_s']:.1f} s, {d['evaluations']} evaluations, "
          f"objective {d['objective']:.6g} ({d['objective_vs_slsqp']:+.2e} vs SLSQP), "
          f"{d['wall_ratio_vs_slsqp']:.1f}x the SLSQP wall time")
    if "compare" in report:
        c = report["compare"]
        print(f"compare real,ass1,ass2: {c['wall_s']:.1f} s, {c['evaluations']} evaluations")
    print("(shared machine: wall times vary with its load)")


if __name__ == "__main__":
    main()
