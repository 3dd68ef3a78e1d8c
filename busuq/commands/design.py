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

from busuq.commands._common import (
    LibraryChoices,
    LibraryDefault,
    add_mass_range_argument,
    add_params_arguments,
    check_writable,
    emit_json,
    given,
    given_options,
    params_from_args,
    parse_mass_range,
    parse_pair,
    show_pair,
    signature_default,
)

_PROBLEM = "busuq.design.problem"
_LIMITS = "busuq.design.constraints"
_SPECTRAL = "busuq.design.spectral"
_OPTIMIZE = "busuq.design.optimize"


#: Options of the constraint limits: flag, :class:`~busuq.design.constraints.Limits` field,
#: help.
_LIMIT_OPTIONS: tuple[tuple[str, str, str], ...] = (
    ("--height-min-m", "static_height_min_m", "lowest static height, m"),
    ("--height-max-m", "static_height_max_m", "highest static height, m"),
    ("--bump-stop-m", "bump_stop_m",
     "bump-stop height: 3 RMS deflection <= static height - this, m"),
    ("--dlc-max", "dlc_max", "largest dynamic load coefficient"),
    ("--pressure-max-pa", "gauge_pressure_max_pa", "largest static gauge pressure, Pa"),
)


def _dest(flag: str) -> str:
    return flag.lstrip("-").replace("-", "_")


def _field(module: str, cls: str, name: str, show=str) -> LibraryDefault:
    """The default of dataclass field ``cls.name`` in ``module``."""
    return LibraryDefault(module, lambda m: getattr(m, cls).__dataclass_fields__[name].default,
                          show)


def _keyword(module: str, function: str, name: str) -> LibraryDefault:
    """The default of keyword ``name`` of ``module.function``."""
    return LibraryDefault(module, lambda m: signature_default(getattr(m, function), name))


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
    g.add_argument("--spring", choices=LibraryChoices(_PROBLEM, lambda m: m.SPRINGS),
                   default=_keyword(_PROBLEM, "make_problem", "spring"), metavar="SPRING",
                   help="closed chamber (free pressure and height) or levelled spring (ride "
                        "height): %(choices)s (default %(default)s)")
    if dist:
        g.add_argument("--dist", default=LibraryDefault(_PROBLEM,
                                                        lambda m: m.DEFAULT_DISTRIBUTION),
                       help="mass distribution: real | ass1 | ass2 | a distribution JSON file "
                            "(default %(default)s)")
    add_mass_range_argument(g, "the physical range the distribution is truncated to; "
                               "default: the preset's empty_mass_kg:laden_mass_kg")
    g.add_argument("--var", action="append", default=[], metavar="PATH=LO:HI",
                   help="add or change a design variable (any numeric --set path; a path "
                        "inside an axle sets both axles), e.g. damper.damping_n_s_per_m="
                        "2000:40000")
    g.add_argument("--fix", action="append", default=[], metavar="PATH=VALUE",
                   help="fix a parameter (removes it from the variables)")
    g.add_argument("--per-axle", action="store_true",
                   help="design the front and rear springs and dampers separately")
    g.add_argument("--measure", choices=LibraryChoices(_PROBLEM, lambda m: m.MEASURES),
                   default=_field(_PROBLEM, "Problem", "measure"), metavar="MEASURE",
                   help="robustness measure of the comfort: %(choices)s (default "
                        "%(default)s)")
    g.add_argument("--k", type=float, default=_field(_PROBLEM, "Problem", "k"),
                   help="k of mean+kstd (default %(default)s)")
    g.add_argument("--quantile", type=float, default=_field(_PROBLEM, "Problem", "quantile"),
                   help="probability of --measure quantile (default %(default)s)")
    g.add_argument("--band-quantiles", metavar="LO:HI",
                   default=_field(_PROBLEM, "Problem", "band_quantiles", show_pair),
                   help="quantiles of the distribution bounding the constraint band "
                        "(default %(default)s)")
    for flag, name, text in _LIMIT_OPTIONS:
        g.add_argument(flag, type=float, default=_field(_LIMITS, "Limits", name),
                       help=f"{text} (default %(default)s)")
    g.add_argument("--iso-class", default=_field(_SPECTRAL, "RoadSpectrum", "iso_class"),
                   help="ISO 8608 road class A-H (default %(default)s)")
    g.add_argument("--speed-mps", type=float,
                   default=_field(_SPECTRAL, "RoadSpectrum", "speed_mps"),
                   help="speed, m/s (default %(default)s)")
    g.add_argument("--band-hz", metavar="LO:HI",
                   default=_field(_SPECTRAL, "RoadSpectrum", "band_hz", show_pair),
                   help="frequency band of the RMS integrals, Hz (default %(default)s)")
    g.add_argument("--mass-nodes", type=int, default=_field(_PROBLEM, "Problem", "mass_nodes"),
                   help="nodes of the mass quadrature (default %(default)s)")
    g.add_argument("--mass-rule", choices=LibraryChoices(_PROBLEM, lambda m: m.MASS_RULES),
                   default=_field(_PROBLEM, "Problem", "mass_rule"), metavar="RULE",
                   help="mass quadrature: %(choices)s (default %(default)s: the "
                        "distribution's own Gauss rule; grid: the brute-force Simpson grid)")
    o = p.add_argument_group("optimiser")
    o.add_argument("--method", choices=LibraryChoices(_OPTIMIZE, lambda m: m.OPTIMIZERS),
                   default=_keyword(_OPTIMIZE, "optimize", "method"), metavar="METHOD",
                   help="multi-start SLSQP or differential evolution: %(choices)s (default "
                        "%(default)s)")
    o.add_argument("--starts", type=int, default=_keyword(_OPTIMIZE, "optimize", "starts"),
                   help="SLSQP starts (default %(default)s)")
    o.add_argument("--seed", type=int, default=_keyword(_OPTIMIZE, "optimize", "seed"),
                   help="seed of the starts and of the nonlinear check (default %(default)s)")
    o.add_argument("--tolerance", type=float,
                   default=_keyword(_OPTIMIZE, "optimize", "tolerance"),
                   help="relative margin every limit is met by (default %(default)s)")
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
    v.add_argument("--verify-window-s", type=float,
                   default=_keyword("busuq.design.verify", "verify", "window_s"),
                   help="RMS window = road period, s (default %(default)s)")
    v.add_argument("--verify-iso-class", default=None,
                   help="road class of the check (default --iso-class)")
    v.add_argument("--verify-batch", type=int,
                   default=_keyword("busuq.design.verify", "verify", "batch"),
                   help="masses per native batch (default %(default)s)")
    v.add_argument("--workers", type=int, default=None,
                   help="run the check on a local Dask cluster of N processes")
    v.add_argument("--scheduler", default=None, help="or on a Dask scheduler tcp://host:port")
    r.set_defaults(func=run_run)

    c = dsub.add_parser("compare", help="optimise under each distribution, judge under the "
                                        "truth")
    _add_problem_arguments(c, dist=False)
    c.add_argument("--dists",
                   default=LibraryDefault("busuq.uq.io", lambda m: m.BUILTIN_NAMES, ",".join),
                   help="comma-separated distributions to design under (default "
                        "%(default)s)")
    c.add_argument("--truth", default=_keyword("busuq.design.compare", "compare", "truth"),
                   help="distribution the optima are judged under (default %(default)s)")
    c.set_defaults(func=run_compare)

    pa = dsub.add_parser("pareto", help="NSGA-II front of comfort against the worst DLC")
    _add_problem_arguments(pa)
    pa.add_argument("--pop-size", type=int,
                    default=_keyword("busuq.design.pareto", "pareto", "pop_size"),
                    help="population (default %(default)s)")
    pa.add_argument("--generations", type=int,
                    default=_keyword("busuq.design.pareto", "pareto", "generations"),
                    help="generations (default %(default)s)")
    pa.set_defaults(func=run_pareto)


def _problem(args: argparse.Namespace, dist: Any):
    """The problem of the options: library defaults where an option was not given."""
    from busuq.design.constraints import Limits
    from busuq.design.problem import make_problem
    from busuq.design.spectral import RoadSpectrum

    params = params_from_args(args)
    variables = _assignments("--var", args.var, lambda o, t: parse_pair(o, t))
    fixed = _assignments("--fix", args.fix, _number)
    limits = Limits(**given_options(**{name: getattr(args, _dest(flag))
                                       for flag, name, _ in _LIMIT_OPTIONS}))
    band = given(args.band_hz)
    road = RoadSpectrum(**given_options(
        iso_class=args.iso_class, speed_mps=args.speed_mps,
        band_hz=None if band is None else parse_pair("--band-hz", band, "Hz")))
    quantiles = given(args.band_quantiles)
    options = given_options(
        spring=args.spring, measure=args.measure, k=args.k, quantile=args.quantile,
        band_quantiles=(None if quantiles is None
                        else parse_pair("--band-quantiles", quantiles, example="0.005:0.995")),
        mass_nodes=args.mass_nodes, mass_rule=args.mass_rule)
    return make_problem(params, dist, per_axle=args.per_axle, variables=variables,
                        fixed=fixed,
                        mass_range_kg=parse_mass_range(args.mass_range, params=params),
                        road=road, limits=limits, **options)


def _load(name: str):
    """A distribution by name or file; a file without a name is named after it."""
    from busuq.uq.io import load_distribution

    dist = load_distribution(name)
    if dist.name is None:
        dist.name = Path(name).stem
    return dist


def _optimizer_options(args: argparse.Namespace) -> dict[str, Any]:
    return given_options(method=args.method, starts=args.starts, seed=args.seed,
                         tolerance=args.tolerance)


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


def run_run(args: argparse.Namespace) -> int:
    """``busuq design run``."""
    from busuq.design.evaluation import check_valid
    from busuq.design.optimize import InfeasibleProblem, optimize

    _check_common(args)
    problem = _problem(args, _load(str(args.dist)))
    check_valid(problem, problem.baseline, "the baseline (--preset/--set)")
    bar = _bar(args, "busuq design run")
    try:
        res = optimize(problem, progress=_progress(bar), **_optimizer_options(args))
    except InfeasibleProblem as exc:
        bar.close()
        return _infeasible(args, exc)
    bar.close()
    out = res.to_dict()
    check = None
    if args.verify is not None:
        from busuq.design.verify import verify

        vbar = _bar(args, "nonlinear check")
        check = verify(problem, {"optimum": problem.params_for(res.design),
                                 "baseline": problem.baseline}, args.verify,
                       iso_class=args.verify_iso_class, workers=args.workers,
                       scheduler=args.scheduler, progress=_progress(vbar),
                       **given_options(seed=args.seed, window_s=args.verify_window_s,
                                       batch=args.verify_batch))
        vbar.close()
        out["verify"] = check.to_dict()
    if args.out:
        from busuq.design.report import run_report
        from busuq.utils.atomic import write_files

        out["files"] = write_files(args.out, run_report(res, _command_line(args), check))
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


def run_compare(args: argparse.Namespace) -> int:
    """``busuq design compare``."""
    from busuq.design.compare import compare
    from busuq.design.evaluation import check_valid
    from busuq.design.optimize import InfeasibleProblem

    _check_common(args)
    text = str(args.dists)
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names or len(set(names)) != len(names):
        raise ValueError(f"--dists {text!r}: give distinct, comma-separated names")
    truth_name = str(args.truth)
    dists = {n: _load(n) for n in names}
    truth = dists[truth_name] if truth_name in dists else _load(truth_name)
    problem = _problem(args, truth)
    check_valid(problem, problem.baseline, "the baseline (--preset/--set)")
    bar = _bar(args, "busuq design compare")
    bar.total = len(names)
    done = []

    def progress(name: str) -> None:
        bar.n = len(done)
        bar.set_postfix_str(name)
        done.append(name)

    try:
        res = compare(problem, dists, truth_name, truth_dist=truth, progress=progress,
                      **_optimizer_options(args))
    except InfeasibleProblem as exc:
        bar.close()
        return _infeasible(args, exc)
    bar.close()
    out = res.to_dict()
    if args.out:
        from busuq.design.report import compare_report
        from busuq.utils.atomic import write_files

        out["files"] = write_files(args.out, compare_report(res, _command_line(args)))
    if args.json:
        emit_json(out)
        return 0
    print(f"optima judged under {truth_name} ({out['wall_s']:.1f} s)")
    print(f"{'designed under':<16} {'objective own':>14} {'objective ' + truth_name:>16} "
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


def run_pareto(args: argparse.Namespace) -> int:
    """``busuq design pareto``."""
    from busuq.design.evaluation import check_valid, evaluate_params
    from busuq.design.optimize import InfeasibleProblem, optimize
    from busuq.design.pareto import pareto
    from busuq.design.report import pareto_marks

    _check_common(args)
    problem = _problem(args, _load(str(args.dist)))
    check_valid(problem, problem.baseline, "the baseline (--preset/--set)")
    marks = {"baseline": evaluate_params(problem, problem.baseline)}
    options = _optimizer_options(args)
    try:
        opt = optimize(problem, **options)
        marks["single-objective optimum"] = opt.best
    except InfeasibleProblem as exc:
        return _infeasible(args, exc)
    res = pareto(problem, initial=[opt.design],
                 **given_options(pop_size=args.pop_size, generations=args.generations,
                                 seed=options.get("seed"), tolerance=options.get("tolerance")))
    out = res.to_dict()
    out["marks"] = pareto_marks(res, marks)
    if args.out:
        from busuq.design.report import pareto_report
        from busuq.utils.atomic import write_files

        out["files"] = write_files(args.out, pareto_report(res, marks, _command_line(args)))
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
