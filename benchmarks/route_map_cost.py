"""What a route map costs to build: the road from each run's sensors, its fusion, the file.

Buses of the fleet (as built, passive) drive a generated route ``--runs`` times
(:func:`busuq.route.simulate_runs`); each run's road is estimated from its log
(:func:`busuq.route.run_profile`) and fused (:meth:`RouteMap.update`), each timed; the map
is saved and its size reported. The figures per run give the cost of ``--target-runs``
runs (issue 25: a 10 km route and 100 runs "in minutes on 2 cores", the file "a few MB").

Usage:
    .venv/bin/python benchmarks/route_map_cost.py --route 21 --length-m 10000 --runs 2
        [--target-runs 100] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

from busuq.envs.route_map import RouteMap
from busuq.envs.routes import make_route
from busuq.route import run_profile, simulate_runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--route", type=int, default=21, help="the route's seed (default 21)")
    ap.add_argument("--length-m", type=float, default=10_000.0, help="its length, m")
    ap.add_argument("--runs", type=int, default=2, help="runs timed (default 2)")
    ap.add_argument("--seed", type=int, default=77, help="the first run's seed")
    ap.add_argument("--target-runs", type=int, default=100, help="runs extrapolated to")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    route = make_route(args.route, length_m=args.length_m)
    t = time.perf_counter()
    logs = list(simulate_runs(route, args.runs, seed=args.seed))
    sim = (time.perf_counter() - t) / args.runs
    m = RouteMap(route.length_m)
    est = fuse = 0.0
    for log in logs:
        t = time.perf_counter()
        prof = run_profile(log)
        est += time.perf_counter() - t
        t = time.perf_counter()
        m.update(prof)
        fuse += time.perf_counter() - t
    est, fuse = est / args.runs, fuse / args.runs
    with tempfile.TemporaryDirectory() as d:
        size = os.path.getsize(m.save(os.path.join(d, "map.npz")))
    res = {"route": args.route, "length_m": args.length_m, "runs": args.runs,
           "steps_per_run": int(logs[0].arrays["speed_mps"].size),
           "simulate_s_per_run": sim, "road_estimate_s_per_run": est,
           "fusion_s_per_run": fuse, "map_file_mb": size / 1e6,
           "build_minutes_for_target_runs": args.target_runs * (est + fuse) / 60.0,
           "target_runs": args.target_runs}
    if args.json:
        print(json.dumps(res))
        return
    print(f"route {args.route}, {args.length_m:g} m, {res['steps_per_run']} steps per run")
    print(f"  simulate {sim:.1f} s, road estimate {est:.1f} s, fusion {fuse:.2f} s per run")
    print(f"  map file {res['map_file_mb']:.2f} MB; {args.target_runs} runs build in "
          f"{res['build_minutes_for_target_runs']:.0f} min on one core")


if __name__ == "__main__":
    main()
