"""PCE efficiency: <= 20 model evaluations against Monte Carlo with 10,000 samples.

For each distribution, the 0.05 m / 1 Hz / 5 s sine study's MVR (max over time of |mean|) and
MMR (max over time of the variance) of the three responses (CG acceleration, FL deflection,
FL wheel load) from a PCE (Gauss-Hermite quadrature on a standard normal germ) and from plain
Monte Carlo, side by side with their wall times, measured in the same run. Goal: PCE within
0.5 % (MVR) and 2 % (MMR) of MC. MC's own standard error on a variance is about
sqrt(2/n) = 1.4 % for n = 10,000, which bounds what the comparison can resolve. The PCE's
wall time includes its 20 independent validation evaluations (the reported
``validation_error``, the relative generalisation error estimate); both counts are printed.

    python benchmarks/bench_uq.py [--dist real ass1 ass2] [--mc-samples 10000]
                                  [--pce-evaluations 20] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

from busuq.envs.roads import sine_road
from busuq.studies.uq_study import run_uq


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dist", nargs="+", default=["real"])
    ap.add_argument("--mc-samples", type=int, default=10_000)
    ap.add_argument("--pce-evaluations", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    road = sine_road(0.05, 1.0)
    report = {}
    for dist in args.dist:
        t0 = time.perf_counter()
        pce = run_uq(dist, "pce", args.pce_evaluations, seed=args.seed, road=road,
                     duration_s=5.0)
        t_pce = time.perf_counter() - t0
        t0 = time.perf_counter()
        mc = run_uq(dist, "mc", args.mc_samples, seed=args.seed, road=road, duration_s=5.0,
                    progress=not args.json)
        t_mc = time.perf_counter() - t0
        rows = {}
        for name, a in pce.summary["responses"].items():
            b = mc.summary["responses"][name]
            rows[name] = {
                "pce_mvr": a["max_abs_mean"], "mc_mvr": b["max_abs_mean"],
                "mvr_rel_diff": a["max_abs_mean"] / b["max_abs_mean"] - 1,
                "pce_mmr": a["max_var"], "mc_mmr": b["max_var"],
                "mmr_rel_diff": a["max_var"] / b["max_var"] - 1,
                "pce_validation_error": pce.summary["pce"]["validation_error"][name],
            }
        report[dist] = {"pce_evaluations": pce.summary["pce"]["n_fit_evaluations"],
                        "pce_validation_evaluations": pce.summary["pce"]["n_validation"],
                        "pce_degree": pce.summary["pce"]["degree"],
                        "mc_samples": mc.summary["n_evaluations"],
                        "pce_wall_s": t_pce, "mc_wall_s": t_mc,
                        "speedup": t_mc / t_pce, "responses": rows}
    if args.json:
        print(json.dumps(report, indent=2))
        return
    for dist, r in report.items():
        print(f"\n{dist}: PCE {r['pce_evaluations']} + {r['pce_validation_evaluations']} "
              f"validation evaluations (degree {r['pce_degree']}) "
              f"{r['pce_wall_s']:.1f} s  vs  MC {r['mc_samples']} samples {r['mc_wall_s']:.1f} s"
              f"  ({r['speedup']:.0f}x)")
        print(f"  {'response':<15} {'PCE MVR':>12} {'MC MVR':>12} {'diff':>8} {'PCE MMR':>12}"
              f" {'MC MMR':>12} {'diff':>8} {'PCE val. err':>12}")
        for name, x in r["responses"].items():
            print(f"  {name:<15} {x['pce_mvr']:>12.5g} {x['mc_mvr']:>12.5g}"
                  f" {100 * x['mvr_rel_diff']:>+7.2f}% {x['pce_mmr']:>12.5g} {x['mc_mmr']:>12.5g}"
                  f" {100 * x['mmr_rel_diff']:>+7.2f}% {x['pce_validation_error']:>12.2g}")
    print("\ngoal: |MVR diff| <= 0.5 %, |MMR diff| <= 2 % (MC's own error on a variance ~1.4 %)")


if __name__ == "__main__":
    main()
