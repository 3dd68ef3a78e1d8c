"""``busuq route``: routes, runs of buses on them, and the road map the fleet builds.

- ``busuq route simulate --route ROUTE --runs N --out DIR``: buses of the fleet drive the
  route (a route file, or a seed: the route is generated and written to ``DIR/route.json``);
  one run log per run (``DIR/run_NNNN.npz``: what each bus recorded).
- ``busuq route build --runs DIR --out MAP``: the route map from the runs' logs.
- ``busuq route update --map MAP --runs DIR``: more runs fused into a map.
- ``busuq route show --map MAP [--json]``: what a map holds.
- ``busuq route record --route ROUTE [--map MAP] --out RUN.rrd``: one bus's run recorded to
  rerun: the bus, the true road and the map along the route
  (:func:`busuq.route.record_route_run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from busuq.commands._common import check_writable, emit_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("route", help="routes, runs and the fleet's road map",
                       description=__doc__)
    s = p.add_subparsers(dest="route_command", required=True)
    sim = s.add_parser("simulate", help="buses of the fleet drive a route; their run logs")
    sim.add_argument("--route", required=True,
                     help="a route file (busuq.route JSON) or an integer seed")
    sim.add_argument("--length-m", type=float, default=5_000.0,
                     help="length of a route generated from a seed, m (default 5,000)")
    sim.add_argument("--runs", type=int, default=10, help="number of runs (default 10)")
    sim.add_argument("--seed", type=int, default=0, help="the first run's seed (default 0)")
    sim.add_argument("--policy", default="passive",
                     help="the controller the buses drive with (default passive)")
    sim.add_argument("--realism", default="as_built", choices=("ideal", "as_built"),
                     help="the buses' sensors and actuators (default as_built)")
    sim.add_argument("--out", required=True, help="folder for the run logs")
    sim.add_argument("--json", action="store_true", help="print one JSON object")
    sim.set_defaults(func=run_simulate)
    b = s.add_parser("build", help="the route map from run logs")
    b.add_argument("--runs", required=True, help="folder of run logs (*.npz)")
    b.add_argument("--out", required=True, help="the map file to write (.npz)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=run_build)
    u = s.add_parser("update", help="fuse more run logs into a map")
    u.add_argument("--map", required=True, help="the map file (.npz), updated in place")
    u.add_argument("--runs", required=True, help="folder of run logs (*.npz)")
    u.add_argument("--json", action="store_true", help="print one JSON object")
    u.set_defaults(func=run_update)
    sh = s.add_parser("show", help="what a map holds")
    sh.add_argument("--map", required=True, help="the map file (.npz)")
    sh.add_argument("--json", action="store_true", help="print one JSON object")
    sh.set_defaults(func=run_show)
    rc = s.add_parser("record", help="one bus's run on a route to rerun: the bus, the true "
                                     "road and the map")
    rc.add_argument("--route", required=True,
                    help="a route file (busuq.route JSON) or an integer seed")
    rc.add_argument("--length-m", type=float, default=5_000.0,
                    help="length of a route generated from a seed, m (default 5,000)")
    rc.add_argument("--map", default=None, help="the route's map file (.npz), shown beside "
                                                "the true road and read by --preview map")
    rc.add_argument("--policy", default="passive",
                    help="the controller the bus drives with (default passive)")
    rc.add_argument("--action-mode", default="semi_active", choices=("semi_active", "active"),
                    help="the bus's actuators (default semi_active)")
    rc.add_argument("--preview", default=None, choices=("lookahead", "map"),
                    help="the controller's preview: the as-built camera or the map (default "
                         "none)")
    rc.add_argument("--realism", default="as_built", choices=("ideal", "as_built"),
                    help="the bus's sensors and actuators (default as_built)")
    rc.add_argument("--seed", type=int, default=0,
                    help="the run's reset seed: its mass, speeds and noise (default 0)")
    rc.add_argument("--out", required=True, help="the .rrd file to write")
    rc.add_argument("--json", action="store_true", help="print one JSON object")
    rc.set_defaults(func=run_record)


def _route_arg(value: str, length_m: float):
    from busuq.envs.routes import load_route, make_route

    try:
        seed = int(value)
    except ValueError:
        return load_route(value)
    return make_route(seed, length_m=length_m)


def run_simulate(args: argparse.Namespace) -> int:
    from busuq.route import simulate_runs
    from busuq.utils.validation import check_count

    check_count("--runs", args.runs, 1, 100_000)
    route = _route_arg(args.route, args.length_m)
    out = Path(args.out)
    check_writable(out / "route.json", "--out")
    route.save(out / "route.json")
    written = []
    for i, log in enumerate(simulate_runs(route, args.runs, seed=args.seed, policy=args.policy,
                                          env_kwargs={"realism": args.realism})):
        path = log.save(out / f"run_{args.seed + i:04d}.npz")
        written.append(str(path))
        if not args.json:
            print(f"run {i + 1} of {args.runs}: {path} (mass {log.truth['mass_kg']:.0f} kg, "
                  f"{log.arrays['speed_mps'].size * log.header['dt_s']:.0f} s)")
    if args.json:
        emit_json({"route": str(out / "route.json"), "runs": written})
    return 0


def _summary(m) -> dict:
    covered = np.isfinite(m.mean_m)
    std = np.sqrt(m.var_m2[covered].astype(float)) if covered.any() else np.array([np.nan])
    return {"length_m": m.length_m, "dx_m": m.dx_m, "runs": m.runs,
            "coverage": float(covered.mean()),
            "median_std_m": float(np.median(std)) if covered.any() else None,
            "changes": [h["changed_m"] for h in m.history],
            "corrections_rms_m": [h["correction_rms_m"] for h in m.history]}


def run_build(args: argparse.Namespace) -> int:
    from busuq.route import build_map, read_run_logs

    out = check_writable(args.out, "--out")
    logs = read_run_logs(args.runs)
    m = build_map(logs)
    m.save(out)
    return _report(m, out, args.json)


def run_update(args: argparse.Namespace) -> int:
    from busuq.envs.route_map import load_route_map
    from busuq.route import read_run_logs, update_map

    m = load_route_map(args.map)
    check_writable(args.map, "--map")
    logs = read_run_logs(args.runs)
    update_map(m, logs)
    m.save(args.map)
    return _report(m, Path(args.map), args.json)


def run_show(args: argparse.Namespace) -> int:
    from busuq.envs.route_map import load_route_map

    m = load_route_map(args.map)
    return _report(m, Path(args.map), args.json)


def _report(m, path: Path, as_json: bool) -> int:
    summary = {"map": str(path), **_summary(m)}
    if as_json:
        emit_json(summary)
        return 0
    print(f"{path}: {m.length_m:g} m route, {m.runs} runs, {100 * summary['coverage']:.1f} % "
          f"of the cells covered, median std {1e3 * (summary['median_std_m'] or np.nan):.2f} mm")
    for i, (spans, corr) in enumerate(zip(summary["changes"], summary["corrections_rms_m"],
                                          strict=True)):
        print(f"  run {i}: position correction {corr:.2f} m RMS, changes at "
              f"{spans if spans else 'none'}")
    return 0


def run_record(args: argparse.Namespace) -> int:
    from busuq.commands._common import check_new_file
    from busuq.route import record_route_run

    route = _route_arg(args.route, args.length_m)
    check_new_file(args.out, "--out")
    res = record_route_run(args.out, route, policy=args.policy, action_mode=args.action_mode,
                           preview=args.preview, route_map=args.map, realism=args.realism,
                           seed=args.seed)
    if args.json:
        emit_json(res)
        return 0
    print(f"wrote {res['path']}: {res['steps']} steps over {res['length_m']:g} m, "
          f"{res['mass_kg']:.0f} kg, W_k {res['wk_accel_rms_mps2']:.3f} m/s^2"
          + (" (terminated early)" if res["terminated"] else ""))
    return 0
