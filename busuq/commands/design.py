"""``busuq design run|compare|pareto``: robust air-suspension design over the fleet's masses.

A thin front end over :mod:`busuq.design`. Exit codes: 0 done, 2 bad input (one line on
stderr, nothing written), 3 an infeasible problem (the closest design found and the
constraints it violates on stderr, nothing written).
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path
from typing import Any

from busuq.commands._common import add_params_arguments, check_writable, emit_json, params_from_args


def _pair(option: str, text: str, unit: str = "") -> tuple[float, float]:
    """``LO:HI`` as two floats (ValueError naming the option otherwise)."""
    parts = str(text).split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"{option} {text!r}: expected LO:HI{' in ' + unit if unit else ''}, "
                         "e.g. 0.1:40") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{option} {text!r}: bounds must be finite")
    if not lo < hi:
        raise ValueError(f"{option} {text!r}: the bounds are inverted or empty (need LO < HI)")
    return lo, hi


def _assignments(option: str, items: list[str], parse) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"{option} {item!r}: expected PATH=...")
        key, value = item.split("=", 1)
        key = key.strip()
        if key in out:
            raise ValueError(f"{option} {key!r} is given twice")
        out[key] = parse(f"{option} {key}", value.strip())
    return out


def _number(option: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{option}={text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{option}={text!r} must be finite")
    return v


def _add_problem_arguments(p: argparse.ArgumentParser, *, dist: bool = True) -> None:
    g = p.add_argument_group("design problem (defaults: the reference problem)")
    g.add_argument("--spring", choices=("closed", "levelled"), default="closed",
                   help="closed chamber (free pressure and height) or levelled spring (ride "
                        "height) (default closed)")
    if dist:
        g.add_argument("--dist", default="real",
                       help="mass distribution: real | ass1 | ass2 | a distribution JSON file "
                            "(default real)")
    g.add_argument("--mass-range", default=None, metavar="LO:HI",
                   help="physical mass range the distribution is truncated to, kg (default: "
                        "the preset's empty_mass_kg:laden_mass_kg, 12200:20000)")
    g.add_argument("--var", action="append", default=[], metavar="PATH=LO:HI",
                   help="add or change a design variable (any numeric --set path; a path "
                        "inside an axle sets both axles), e.g. damper.damping_n_s_per_m="
                        "2000:40000")
    g.add_argument("--fix", action="append", default=[], metavar="PATH=VALUE",
                   help="fix a parameter (removes it from the variables)")
    g.add_argument("--per-axle", action="store_true",
                   help="design the front and rear springs and dampers separately")
    g.add_argument("--measure", choices=("mean", "mean+kstd", "quantile"), default="mean+kstd",
                   help="robustness measure of the comfort (default mean+kstd)")
    g.add_argument("--k", type=float, default=1.0, help="k of mean+kstd (default 1)")
    g.add_argument("--quantile", type=float, default=0.95,
                   help="probability of --measure quantile (default 0.95)")
    g.add_argument("--band-quantiles", default="0.005:0.995", metavar="LO:HI",
                   help="quantiles of the distribution bounding the constraint band "
                        "(default 0.005:0.995)")
    g.add_argument("--height-min-m", type=float, default=0.20,
                   help="lowest static height, m (default 0.20)")
    g.add_argument("--height-max-m", type=float, default=0.32,
                   help="highest static height, m (default 0.32)")
    g.add_argument("--bump-stop-m", type=float, default=0.12,
                   help="bump-stop height: 3 RMS deflection <= static height - this, m "
                        "(default 0.12)")
    g.add_argument("--dlc-max", type=float, default=0.15,
                   help="largest dynamic load coefficient (default 0.15)")
    g.add_argument("--pressure-max-pa", type=float, default=1.2e6,
                   help="largest static gauge pressure, Pa (default 1.2e6)")
    g.add_argument("--iso-class", default="C", help="ISO 8608 road class A-H (default C)")
    g.add_argument("--speed-mps", type=float, default=13.89,
                   help="speed, m/s (default 13.89 = 50 km/h)")
    g.add_argument("--band-hz", default="0.1:40", metavar="LO:HI",
                   help="frequency band of the RMS integrals, Hz (default 0.1:40)")
    g.add_argument("--mass-nodes", type=int, default=12,
                   help="nodes of the mass quadrature (default 12)")
    g.add_argument("--mass-rule", choices=("gauss", "legendre", "hermite", "grid"),
                   default="gauss",
                   help="mass quadrature (default gauss: the distribution's own Gauss rule; "
                        "grid: the brute-force Simpson grid)")
    o = p.add_argument_group("optimiser")
    o.add_argument("--method", choices=("slsqp", "de"), default="slsqp",
                   help="multi-start SLSQP (default) or differential evolution")
    o.add_argument("--starts", type=int, default=8, help="SLSQP starts (default 8)")
    o.add_argument("--seed", type=int, default=0, help="seed of the starts (default 0)")
    o.add_argument("--tolerance", type=float, default=1e-4,
                   help="relative margin every limit is met by (default 1e-4)")
    add_params_arguments(p)
    p.add_argument("--out", default=None, help="folder for the report, JSON and figures")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("design", help="robust suspension design over the fleet's masses",
                       description=__doc__)
    dsub = p.add_subparsers(dest="design_command", required=True, parser_class=type(p))
    r = dsub.add_parser("run", help="optimise the suspension under one mass distribution")
    _add_problem_arguments(r)
    v = r.add_argument_group("nonlinear check")
    v.add_argument("--verify", type=int, default=None, metavar="N",
                   help="simulate the optimum and the baseline with the nonlinear model for "
                        "N sampled masses")
    v.add_argument("--verify-window-s", type=float, default=100.0,
                   help="RMS window = road period, s (default 100)")
    v.add_argument("--verify-iso-class", default=None,
                   help="road class of the check (default --iso-class)")
    v.add_argument("--verify-batch", type=int, default=8,
                   help="masses per native batch (default 8)")
    v.add_argument("--workers", type=int, default=None,
                   help="run the check on a local Dask cluster of N processes")
    v.add_argument("--scheduler", default=None, help="or on a Dask scheduler tcp://host:port")
    r.set_defaults(func=run_cmd)

    c = dsub.add_parser("compare", help="optimise under each distribution, judge under the "
                                        "truth")
    _add_problem_arguments(c, dist=False)
    c.add_argument("--dists", default="real,ass1,ass2",
                   help="comma-separated distributions to design under (default "
                        "real,ass1,ass2)")
    c.add_argument("--truth", default="real",
                   help="distribution the optima are judged under (default real)")
    c.set_defaults(func=compare_cmd)

    pa = dsub.add_parser("pareto", help="NSGA-II front of comfort against the worst DLC")
    _add_problem_arguments(pa)
    pa.add_argument("--pop-size", type=int, default=40, help="population (default 40)")
    pa.add_argument("--generations", type=int, default=40, help="generations (default 40)")
    pa.set_defaults(func=pareto_cmd)


def _problem(args: argparse.Namespace, dist_name: str | None):
    from busuq.design.problem import Limits, make_problem
    from busuq.design.spectral import RoadSpectrum
    from busuq.uq.io import load_distribution

    params = params_from_args(args)
    variables = _assignments("--var", args.var, lambda o, t: _pair(o, t))
    fixed = _assignments("--fix", args.fix, _number)
    limits = Limits(static_height_min_m=args.height_min_m,
                    static_height_max_m=args.height_max_m, bump_stop_m=args.bump_stop_m,
                    dlc_max=args.dlc_max, gauge_pressure_max_pa=args.pressure_max_pa)
    road = RoadSpectrum(iso_class=args.iso_class, speed_mps=args.speed_mps,
                        band_hz=_pair("--band-hz", args.band_hz, "Hz"))
    rng = _pair("--mass-range", args.mass_range, "kg") if args.mass_range else None
    dist = load_distribution(dist_name) if dist_name is not None else None
    if dist is not None and dist.name is None:
        dist.name = Path(dist_name).stem  # a fleet file without a name: its file name
    return make_problem(params, dist, spring=args.spring, per_axle=args.per_axle,
                        variables=variables, fixed=fixed, mass_range_kg=rng, road=road,
                        limits=limits, measure=args.measure, k=args.k,
                        quantile=args.quantile,
                        band_quantiles=_pair("--band-quantiles", args.band_quantiles),
                        mass_nodes=args.mass_nodes, mass_rule=args.mass_rule)


def _check_common(args: argparse.Namespace) -> None:
    if args.out:
        check_writable(Path(args.out) / "report.md", "--out")
    if getattr(args, "verify", None) is not None:
        if args.verify < 1:
            raise ValueError(f"--verify={args.verify} must be >= 1 (masses to simulate)")
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers={args.workers} must be >= 1")


def _command_line(args: argparse.Namespace) -> str:
    """The command reconstructed from the parsed options (every option explicit)."""
    skip = {"func", "command", "design_command", "json", "no_progress", "out"}
    if getattr(args, "verify", None) is None:
        skip |= {"verify_window_s", "verify_iso_class", "verify_batch", "workers", "scheduler"}
    parts = ["busuq", "design", args.design_command]
    for key, value in vars(args).items():
        if key in skip or value is None or value is False or value == []:
            continue
        flag = "--" + key.replace("_", "-")
        if key == "overrides":
            parts += [a for item in value for a in ("--set", item)]
        elif isinstance(value, list):
            parts += [a for item in value for a in (flag, item)]
        elif value is True:
            parts.append(flag)
        else:
            parts += [flag, str(value)]
    if args.out:
        parts += ["--out", args.out]
    return " ".join(shlex.quote(p) for p in parts)


def _bar(args: argparse.Namespace, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=0, desc=desc, disable=args.no_progress, file=sys.stderr, leave=False)


def _progress(bar):
    def cb(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    return cb


def _infeasible(args: argparse.Namespace, exc: Exception) -> int:
    print(f"busuq design {args.design_command}: {exc}", file=sys.stderr)
    return 3


def run_cmd(args: argparse.Namespace) -> int:
    from busuq.design.optimize import InfeasibleProblem, optimize
    from busuq.design.problem import check_valid

    _check_common(args)
    problem = _problem(args, args.dist)
    check_valid(problem, problem.baseline, "the baseline (--preset/--set)")
    bar = _bar(args, "busuq design run")
    try:
        res = optimize(problem, method=args.method, starts=args.starts, seed=args.seed,
                       tolerance=args.tolerance, progress=_progress(bar))
    except InfeasibleProblem as exc:
        bar.close()
        return _infeasible(args, exc)
    bar.close()
    out = res.to_dict()
    verify = None
    if args.verify is not None:
        from busuq.design.verify import verify as run_verify

        vbar = _bar(args, "nonlinear check")
        verify = run_verify(problem, {"optimum": problem.params_for(res.design),
                                      "baseline": problem.baseline}, args.verify,
                            seed=args.seed, iso_class=args.verify_iso_class,
                            window_s=args.verify_window_s, batch=args.verify_batch,
                            workers=args.workers, scheduler=args.scheduler,
                            progress=_progress(vbar))
        vbar.close()
        out["verify"] = verify
    if args.out:
        from busuq.design.report import run_report, write_outputs

        out["files"] = write_outputs(args.out, run_report(res, _command_line(args), verify))
    if args.json:
        emit_json(out)
        return 0
    _print_run(out)
    return 0


def _print_run(out: dict) -> None:
    print(f"optimum ({out['method']}, {out['evaluations']} evaluations, {out['wall_s']:.1f} s)")
    for k, v in out["design"].items():
        b = out["baseline"]["design"].get(k)
        print(f"  {k:<40} {v:>14.6g}   baseline {'-' if b is None else f'{b:.6g}'}")
    print(f"\n{'statistic':<26} {'baseline':>14} {'optimum':>14}")
    for k, v in out["statistics"].items():
        print(f"{k:<26} {out['baseline']['statistics'][k]:>14.6g} {v:>14.6g}")
    imp = out["improvement"]
    print(f"\nobjective {imp['objective']:+.2%}, mean {imp['wk_rms_mean_mps2']:+.2%}, std "
          f"{imp['wk_rms_std_mps2']:+.2%}")
    print(f"\n{'constraint':<26} {'value':>14} {'limit':>12} {'margin':>11}  active")
    for k, c in out["constraints"].items():
        print(f"{k:<26} {c['value']:>14.6g} {c['limit']:>12.6g} {c['margin']:>11.3g}  "
              f"{'yes' if c['active'] else 'no'}")
    if "verify" in out:
        print("\nnonlinear check (relative difference nonlinear / linear - 1):")
        for name in ("optimum", "baseline"):
            rel = out["verify"][name]["relative_difference"]
            print(f"  {name:<9} mean {rel['wk_rms_mean_mps2']:+.2%}  dlc "
                  f"{rel['dlc_worst']:+.2%}  travel {rel['travel_ratio_max']:+.2%}")
    if "files" in out:
        print("\nwrote " + ", ".join(out["files"]))


def compare_cmd(args: argparse.Namespace) -> int:
    from busuq.design.compare import compare
    from busuq.design.optimize import InfeasibleProblem
    from busuq.design.problem import check_valid
    from busuq.uq.io import load_distribution

    _check_common(args)
    names = [s.strip() for s in args.dists.split(",") if s.strip()]
    if not names or len(set(names)) != len(names):
        raise ValueError(f"--dists {args.dists!r}: give distinct, comma-separated names")
    dists = {n: load_distribution(n) for n in names}
    truth = load_distribution(args.truth)
    for n, d in [*dists.items(), (args.truth, truth)]:
        if d.name is None:
            d.name = Path(n).stem
    problem = _problem(args, args.truth)
    check_valid(problem, problem.baseline, "the baseline (--preset/--set)")
    bar = _bar(args, "busuq design compare")
    bar.total = len(names)
    done = []

    def progress(name: str) -> None:
        bar.n = len(done)
        bar.set_postfix_str(name)
        done.append(name)

    try:
        res = compare(problem, dists, args.truth, truth_dist=truth, progress=progress,
                      method=args.method, starts=args.starts, seed=args.seed,
                      tolerance=args.tolerance)
    except InfeasibleProblem as exc:
        bar.close()
        return _infeasible(args, exc)
    bar.close()
    out = res.to_dict()
    if args.out:
        from busuq.design.report import compare_report, write_outputs

        out["files"] = write_outputs(args.out, compare_report(res, problem,
                                                              _command_line(args)))
    if args.json:
        emit_json(out)
        return 0
    print(f"optima judged under {args.truth} ({out['wall_s']:.1f} s)")
    print(f"{'designed under':<16} {'objective own':>14} {'objective ' + args.truth:>16} "
          f"{'min height m':>13} {'max gauge Pa':>13} {'P(violated)':>12}")
    for name, o in out["optima"].items():
        s, r = o["under_own"]["statistics"], o["under_real"]["statistics"]
        vp = max(o["under_real"]["violated_probability"].values())
        print(f"{name:<16} {s['objective']:>14.6g} {r['objective']:>16.6g} "
              f"{r['static_height_min_m']:>13.4f} {r['gauge_pressure_max_pa']:>13.6g} "
              f"{vp:>12.2%}")
    if "files" in out:
        print("\nwrote " + ", ".join(out["files"]))
    return 0


def pareto_cmd(args: argparse.Namespace) -> int:
    from busuq.design.optimize import InfeasibleProblem, optimize, pareto
    from busuq.design.problem import check_valid, evaluate_params

    _check_common(args)
    problem = _problem(args, args.dist)
    check_valid(problem, problem.baseline, "the baseline (--preset/--set)")
    marks = {"baseline": evaluate_params(problem, problem.baseline)}
    try:
        opt = optimize(problem, method=args.method, starts=args.starts, seed=args.seed,
                       tolerance=args.tolerance)
        marks["single-objective optimum"] = opt.best
    except InfeasibleProblem as exc:
        return _infeasible(args, exc)
    res = pareto(problem, pop_size=args.pop_size, generations=args.generations,
                 seed=args.seed, tolerance=args.tolerance, initial=[opt.design])
    out = res.to_dict()
    out["marks"] = {k: {"design": e.design, "objective": e.statistics["objective"],
                        "dlc_worst": e.statistics["dlc_worst"]} for k, e in marks.items()}
    if args.out:
        from busuq.design.report import pareto_report, write_outputs

        out["files"] = write_outputs(args.out, pareto_report(res, marks, _command_line(args)))
    if args.json:
        emit_json(out)
        return 0
    print(f"NSGA-II front: {len(out['front'])} designs, {out['evaluations']} evaluations, "
          f"{out['wall_s']:.1f} s")
    print(f"{'objective':>12} {'dlc_worst':>10}")
    for f in out["front"]:
        print(f"{f['objective']:>12.6g} {f['dlc_worst']:>10.4g}")
    for k, m in out["marks"].items():
        print(f"{k}: objective {m['objective']:.6g}, dlc_worst {m['dlc_worst']:.4g}")
    if "files" in out:
        print("\nwrote " + ", ".join(out["files"]))
    return 0
