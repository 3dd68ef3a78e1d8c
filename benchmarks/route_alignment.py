"""The route map's alignment and change test under the runs' real localisation.

Buses of the fleet (as built, passive) drive a generated route ``--runs`` times
(:func:`busuq.route.simulate_runs`: the runs' GNSS-like error, 1.5 m / 30 s Gauss-Markov
plus the odometry's drift since the last stop, as :class:`busuq.envs.routes.RouteRun`
draws it); each run's road comes from its own sensors (:func:`busuq.route.run_profile`:
the odometry placed on the route by the fix) and is fused into the map in turn. Then
``--change-runs`` runs drive the same route changed (:meth:`Route.with_features`: a new
pothole in the middle, a new patch 15 m after a stop, where the bus is slow, and a
manhole cover removed) and are fused too.

Reported (JSON with ``--json``):

- ``alignment_rms_m``: per run, the RMS over the run of its aligned position against the
  map's frame (the truth moved into the frame the map's first run defined), m;
- ``localisation_rms_m``: per run, its position on the road from the final map
  (:meth:`RouteMap.localise`: the alignment and the map's frame estimate) against the
  truth, m;
- ``false_spans``: per unchanged run, the changed spans the map reported (all false), and
  for the changed runs the spans farther than 1.5 m from a change;
- ``changes_found``: for each change, whether the first changed run flagged a span within
  1.5 m of it.

Usage (the cache folder keeps the run logs: a second call only rebuilds the map):
    .venv/bin/python benchmarks/route_alignment.py --route 8 --length-m 1000 --runs 15
        --seed 1000 --change-runs 2 --cache /tmp/route_alignment [--json]

Goals (issue 25): the localised position within 0.3 m RMS, no false change on an
unchanged road, a real change found where it was made.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from busuq.envs.route_map import RouteMap
from busuq.envs.routes import make_route
from busuq.route import example_change, load_run_log, run_profile, simulate_runs


def _logs(route, runs: int, seed: int, folder: Path, changed=None) -> list:
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"run_{seed + i:04d}.npz" for i in range(runs)]
    if not all(p.is_file() for p in paths):
        for p, log in zip(paths, simulate_runs(route, runs, seed=seed, route_change=changed),
                          strict=True):
            log.save(p)
    return [load_run_log(p) for p in paths]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--route", type=int, default=8, help="the route's seed (default 8)")
    ap.add_argument("--length-m", type=float, default=1000.0, help="its length, m")
    ap.add_argument("--runs", type=int, default=15, help="runs of the unchanged route")
    ap.add_argument("--seed", type=int, default=1000, help="the first run's seed")
    ap.add_argument("--change-runs", type=int, default=2, help="runs of the changed route")
    ap.add_argument("--cache", default="/tmp/route_alignment", help="run-log folder")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    route = make_route(args.route, length_m=args.length_m)
    changed, spans = example_change(route)
    base = Path(args.cache) / f"route{args.route}_{args.length_m:g}"
    logs = _logs(route, args.runs, args.seed, base / "same")
    logs_c = _logs(route, args.change_runs, args.seed + 100_000, base / "changed", changed)
    profiles = [run_profile(log) for log in logs + logs_c]
    m = RouteMap(route.length_m)
    frame = None
    align, false, found = [], [], []
    for i, (log, prof) in enumerate(zip(logs + logs_c, profiles, strict=True)):
        truth = log.truth["position_m"]
        out = m.update(prof)
        if frame is None:
            frame = (truth, out["position_m"])
        align.append(float(np.sqrt(np.mean((out["position_m"] - np.interp(truth, *frame))**2))))
        got = out["changed_m"]
        if i < len(logs):
            false.append(got)
        else:
            false.append([s for s in got if not any(s[0] - 1.5 <= b and s[1] + 1.5 >= a
                                                    for a, b in spans)])
            if i == len(logs):
                found = [any(s[0] - 1.5 <= b and s[1] + 1.5 >= a for s in got)
                         for a, b in spans]
    loc = [float(np.sqrt(np.mean((m.localise(p) - log.truth["position_m"]) ** 2)))
           for log, p in zip(logs + logs_c, profiles, strict=True)]
    result = {"route": args.route, "length_m": args.length_m, "runs": args.runs,
              "change_runs": args.change_runs, "alignment_rms_m": align,
              "localisation_rms_m": loc, "false_spans": false,
              "false_span_count": sum(len(f) for f in false),
              "changes": [list(s) for s in spans], "changes_found": found}
    if args.json:
        print(json.dumps(result))
        return
    print(f"route {args.route}, {args.length_m:g} m: {args.runs} runs + {args.change_runs} "
          "changed")
    print(f"alignment against the map's frame: RMS {np.round(align, 3).tolist()} m")
    print(f"localisation against the truth:    RMS {np.round(loc, 3).tolist()} m "
          f"(max {max(loc):.3f})")
    print(f"false change spans: {result['false_span_count']} ({false})")
    print(f"changes {result['changes']} found: {found}")


if __name__ == "__main__":
    main()
