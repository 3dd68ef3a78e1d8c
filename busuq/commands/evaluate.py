"""``busuq evaluate``: metrics of a controller on evaluation roads, or a study: the control
benchmark, the robustness, mass and sensitivity studies, the route memory's study.

``--policy`` shows its progress in episodes on stderr (unless ``--json``); Ctrl-C ends it
with one line and exit code 130.
"""

from __future__ import annotations

import argparse
import contextlib
import shlex
import sys
from collections.abc import Callable, Iterator
from typing import Any

from busuq.commands._common import (
    add_dask_arguments,
    check_new_file,
    check_out_folder,
    check_writable,
    dask_options,
    emit_json,
    parse_pair,
    positive,
)
from busuq.utils.validation import check_count

#: Controller option flags: flag -> option name.
_OPTION_FLAGS = {"--preview": "preview", "--preview-distance-m": "preview_distance_m",
                 "--preview-points": "preview_points", "--design-mass": "design_mass",
                 "--design-realism": "design_realism"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate a controller / run the benchmark or the "
                                        "robustness study", description=__doc__)
    p.add_argument("--policy", default=None,
                   help="a controller (passive, skyhook, groundhook, hybrid, sh_add, lqr, "
                        "... every name of busuq.controllers.CONTROLLERS), a shipped policy "
                        "(default: the learned semi-active policy semi_active; "
                        "semi_active_preview, active, active_preview, ppo_semi_active, ...: "
                        "a folder name of busuq.assets/policies; a policy of several "
                        "training runs evaluates its first, seed_0), or a trained policy "
                        "folder/zip (default: default)")
    p.add_argument("--preview", default=None,
                   help="road preview of the controllers that take it: none, lookahead or "
                        "wheelbase (benchmark: a comma list, one row each; default: the "
                        "controller's own, and in the benchmark also lookahead and "
                        "wheelbase)")
    p.add_argument("--preview-distance-m", type=float, default=None,
                   help="look-ahead range, m, (0, 50] (default: the controller's own, 6 m)")
    p.add_argument("--preview-points", type=int, default=None,
                   help="preview points per track, 1-100 (default: the controller's own)")
    p.add_argument("--design-mass", default=None,
                   help="mass the model-based controllers are designed at: robust, nominal, "
                        "true or estimate (benchmark: a comma list, one row each; default: "
                        "the controller's own, robust)")
    p.add_argument("--realism", default=None, metavar="PROFILE",
                   help="the bus evaluated on: ideal or as_built (the env's realism "
                        "profile; benchmark: a comma list, one bus each, placed side by "
                        "side with each row's reality gap, e.g. ideal,as_built; default: "
                        "the env's, ideal)")
    p.add_argument("--design-realism", default=None,
                   help="the bus the model-based controllers are designed for: ideal or "
                        "as_built (benchmark: a comma list, one row each; default: the bus "
                        "they run on, --realism)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes (default 32; benchmark: 512 per controller)")
    p.add_argument("--seed", type=int, default=None,
                   help="evaluation seed index (default 0; benchmark: 1)")
    p.add_argument("--mass-kg", type=float, default=None,
                   help="fix the sprung mass, kg (default: drawn from --mass-dist)")
    p.add_argument("--mass-dist", default=None,
                   help="mass distribution: real (default), ass1, ass2 or a file")
    p.add_argument("--speed-range", default=None, metavar="LO:HI",
                   help="--policy: the episodes' speeds, m/s, drawn uniformly (the env's "
                        "speed_range_mps, within 1-40 m/s; LO = HI for one speed; default: "
                        "the policy's env, 8:20)")
    p.add_argument("--road-classes", default=None, metavar="A,B,...",
                   help="--policy: the ISO 8608 road classes the episodes draw from (the "
                        "env's road_classes, A-H; default: the policy's env, A,B,C)")
    p.add_argument("--recipes", default=None,
                   help="mass study: comma-separated recipes (default semi_active,active)")
    p.add_argument("--study", choices=("benchmark", "robustness", "mass", "sensitivity",
                                       "route"),
                   default=None,
                   help="run a study instead (needs --out): the control benchmark, the "
                        "robustness study, the learned policies' mass study, the "
                        "sensitivity of --policy (a comma list) to the bus's imperfections "
                        "and mass (Sobol indices by polynomial chaos), or the route "
                        "memory's study (a fleet maps a route; the next buses ride on the "
                        "map, against no preview and the camera)")
    p.add_argument("--route", default=None,
                   help="route study: the route, a seed (generated --length-m long) or a "
                        "route file (default 16)")
    p.add_argument("--length-m", type=float, default=None,
                   help="route study: the generated route's length, m, 100-100000 "
                        "(default 1000)")
    p.add_argument("--fleet-runs", type=int, default=None,
                   help="route study: the fleet's runs that build the map (default 20)")
    p.add_argument("--change-runs", type=int, default=None,
                   help="route study: the fleet's runs after the road changes (default 5; "
                        "0: no change)")
    p.add_argument("--curve-runs", default=None, metavar="K,K,...",
                   help="route study: the map states evaluated, in runs fused (default "
                        "1,2,3,5,10,15,20 up to --fleet-runs, and --fleet-runs)")
    p.add_argument("--modes", default=None, metavar="semi_active,active",
                   help="route study: the action modes (default both)")
    p.add_argument("--fleet-policy", default=None,
                   help="route study: the controller the map-building fleet drives with "
                        "(default passive)")
    p.add_argument("--runs", default=None,
                   help="mass study: folder of the policies trained per load assumption, "
                        "RUNS/<variant>/<recipe> (variants nominal, ass1, estimate; real "
                        "defaults to the shipped policy)")
    p.add_argument("--per-decile", type=int, default=None,
                   help="robustness study: episodes per mass decile (default 8)")
    p.add_argument("--episodes-per-dist", type=int, default=None,
                   help="robustness study: episodes per mass distribution (default 48)")
    p.add_argument("--policies", default=None,
                   help="study: comma-separated policies (benchmark default: every "
                        "controller and shipped policy; robustness default: passive, "
                        "skyhook, sh_add, groundhook, hybrid, ppo_semi_active, default and "
                        "the shipped Ass1-trained PPO policy)")
    p.add_argument("--resamples", type=int, default=None,
                   help="benchmark: bootstrap resamples per interval (default 10000)")
    p.add_argument("--no-resume", action="store_true",
                   help="benchmark: evaluate every controller again instead of reusing "
                        "DIR/runs/*.json of an earlier run with the same settings")
    p.add_argument("--samples", type=int, default=None,
                   help="sensitivity: PCE fit points per actuator-delay level (default: "
                        "twice the terms of the degree-2 expansion)")
    p.add_argument("--band", default=None, metavar="LO:HI",
                   help="sensitivity: each realism parameter uniform on [LO, HI] x its "
                        "as_built profile value (default 0:2)")
    p.add_argument("--checks", type=int, default=None,
                   help="sensitivity: fresh direct evaluations per delay level that check "
                        "the expansion (default 4)")
    add_dask_arguments(p, "--study benchmark / sensitivity (the numbers of a serial run, bit "
                          "for bit)")
    p.add_argument("--duration-s", type=float, default=None,
                   help="episode duration, s (default: the env's 10 s)")
    p.add_argument("--out", default=None, help="study output folder")
    p.add_argument("--rrd", default=None,
                   help="also record the first --rrd-episodes evaluation episodes to rerun")
    p.add_argument("--rrd-episodes", type=int, default=None,
                   help="--rrd: episodes in the recording (default 4)")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="--policy: evaluate a trained policy whose training did not finish "
                        "(stopped by --max-wall-s or Ctrl-C); the output says so")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _given_options(args: argparse.Namespace) -> dict[str, Any]:
    """The controller options given on the command line, by option name (unvalidated)."""
    return {name: getattr(args, name) for name in _OPTION_FLAGS.values()
            if getattr(args, name) is not None}


def _check_options(options: dict[str, Any]) -> dict[str, Any]:
    from busuq.evaluation import check_options

    return check_options(options, {v: k for k, v in _OPTION_FLAGS.items()})


def _refuse(args: argparse.Namespace, flags: dict[str, Any], where: str) -> None:
    for flag, value in flags.items():
        if value not in (None, False):
            raise ValueError(f"{flag} does not apply to {where}")


def _comma_list(flag: str, text: str | None) -> list[str] | None:
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError(f"{flag} {text!r} is empty; give a comma-separated list")
    return items


def run(args: argparse.Namespace) -> int:
    overrides = {}
    if args.duration_s is not None:
        positive("--duration-s", args.duration_s, "s")
        overrides["episode_duration_s"] = args.duration_s
    if args.study != "mass":
        _refuse(args, {"--runs": args.runs, "--recipes": args.recipes},
                "--policy or --study benchmark / robustness")
    if args.study is not None:
        _refuse(args, {"--allow-incomplete": args.allow_incomplete,
                       "--rrd-episodes": args.rrd_episodes}, f"--study {args.study}")
        _refuse(args, {"--speed-range": args.speed_range,
                       "--road-classes": args.road_classes},
                f"--study {args.study} (its episodes are the study's own)")
    if args.study not in ("benchmark", "sensitivity"):
        _refuse(args, {"--workers": args.workers, "--scheduler": args.scheduler},
                f"--study {args.study}" if args.study else "--policy runs (only to --study "
                "benchmark / sensitivity)")
    if args.study != "sensitivity":
        _refuse(args, {"--samples": args.samples, "--checks": args.checks,
                       "--band": args.band},
                f"--study {args.study}" if args.study else "--policy runs (only to --study "
                "sensitivity)")
    if args.study in ("robustness", "mass"):
        _refuse(args, {"--realism": args.realism},
                f"--study {args.study} (it evaluates the ideal bus)")
    if args.study != "route":
        _refuse(args, {"--route": args.route, "--length-m": args.length_m,
                       "--fleet-runs": args.fleet_runs, "--change-runs": args.change_runs,
                       "--curve-runs": args.curve_runs, "--modes": args.modes,
                       "--fleet-policy": args.fleet_policy},
                f"--study {args.study}" if args.study else "--policy runs (only to --study "
                "route)")
    else:
        return _run_route(args)
    if args.study == "sensitivity":
        _refuse(args, {"--realism": args.realism},
                "--study sensitivity (it varies the bus around the as-built profile)")
        return _run_sensitivity(args)
    if args.study == "benchmark":
        return _run_benchmark(args)
    if args.study == "robustness":
        return _run_robustness(args, overrides)
    if args.study == "mass":
        return _run_mass(args)
    _refuse(args, {"--per-decile": args.per_decile,
                   "--episodes-per-dist": args.episodes_per_dist,
                   "--policies": args.policies, "--resamples": args.resamples,
                   "--no-resume": args.no_resume, "--out": args.out},
            "--policy runs (only to --study)")
    if args.realism is not None:
        overrides["realism"] = _check_realism(args.realism)
    overrides.update(_episode_ranges(args))
    return _run_policy(args, overrides)


def _episode_ranges(args: argparse.Namespace) -> dict[str, Any]:
    """``--speed-range`` and ``--road-classes`` as the env's ``speed_range_mps`` and
    ``road_classes``, checked against the env's own ranges (ValueError naming the
    option)."""
    from busuq.envs.roads import ISO8608_GD_N0_M3
    from busuq.utils.validation import check_pair

    out: dict[str, Any] = {}
    if args.speed_range is not None:
        pair = parse_pair("--speed-range", args.speed_range, "m/s", example="3:8",
                          ordered=False)
        out["speed_range_mps"] = check_pair("--speed-range", pair, "m/s", 1.0, 40.0)
    classes = _comma_list("--road-classes", args.road_classes)
    if classes is not None:
        bad = [c for c in classes if c not in ISO8608_GD_N0_M3]
        if bad:
            raise ValueError(f"--road-classes {args.road_classes!r}: {bad} not ISO 8608 "
                             f"classes; allowed: {','.join(ISO8608_GD_N0_M3)}")
        out["road_classes"] = tuple(classes)
    return out


def _check_realism(value: str) -> str:
    """``--realism``: one of the env's realism profiles."""
    from busuq.envs.settings import REALISMS
    from busuq.utils.validation import check_choice

    return check_choice("--realism", value, REALISMS)


class _EpisodeBar:
    """A progress bar on stderr in whole episodes, fed with :func:`evaluate_policy`'s
    fractions of episodes."""

    def __init__(self, bar: Any) -> None:
        self.bar, self.done, self.sent = bar, 0.0, 0

    def __call__(self, episodes: float) -> None:
        self.done += episodes
        whole = int(self.done + 1e-9) - self.sent
        if whole > 0:
            self.bar.update(whole)
            self.sent += whole


@contextlib.contextmanager
def _progress(total: int, desc: str, enabled: bool) -> Iterator[Callable[[float], None] | None]:
    """``evaluate_policy``'s ``progress`` callback behind a bar of ``total`` episodes (None,
    and no bar, unless ``enabled``)."""
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm

    with tqdm(total=total, desc=desc, unit="episode", file=sys.stderr,
              dynamic_ncols=True) as bar:
        yield _EpisodeBar(bar)


def _refuse_unused_preview_options(options: dict[str, Any], env_kw: dict[str, Any]) -> None:
    """The preview's distance and points apply only where the controller runs with that
    preview (``env_kw``: the env it asked for)."""
    mode = env_kw.get("preview", "none")
    if "preview_distance_m" in options and mode != "lookahead":
        raise ValueError(f"--preview-distance-m={options['preview_distance_m']:g} m applies to "
                         f"the lookahead preview only; the controller runs with "
                         f"preview={mode!r} (--preview lookahead to use it)")
    if "preview_points" in options and mode == "none":
        raise ValueError(f"--preview-points={options['preview_points']} applies to a road "
                         f"preview only; the controller runs with preview='none' "
                         f"(--preview lookahead or wheelbase to use it)")


def _run_policy(args: argparse.Namespace, overrides: dict[str, Any]) -> int:
    from busuq.evaluation import (
        evaluate_policy,
        record_policy_episodes,
        resolve_policy,
        summarize,
        training_status,
    )

    episodes = check_count("--episodes", 32 if args.episodes is None else args.episodes)
    seed = check_count("--seed", 0 if args.seed is None else args.seed, 0)
    options = _check_options(_given_options(args))
    if args.mass_kg is not None:
        from busuq.envs.airspring import check_mass

        check_mass(args.mass_kg)
    if args.rrd:
        rrd_episodes = check_count("--rrd-episodes",
                                   4 if args.rrd_episodes is None else args.rrd_episodes)
        check_new_file(args.rrd, "--rrd")
    elif args.rrd_episodes is not None:
        raise ValueError(f"--rrd-episodes={args.rrd_episodes} applies to a recording only; "
                         f"give --rrd FILE")
    name = "default" if args.policy is None else args.policy
    policy, policy_kw = resolve_policy(name, allow_incomplete=args.allow_incomplete,
                                       **options)  # loaded once
    _refuse_unused_preview_options(options, policy_kw)
    incomplete = training_status(policy)
    kw = {**policy_kw, **overrides}
    memory = getattr(policy, "memory", None)  # a learned preview policy's road memory
    if memory is not None and "speed_range_mps" in overrides and \
            overrides["speed_range_mps"][0] < memory.min_speed_mps:
        raise ValueError(f"--speed-range {args.speed_range!r}: {name}'s road memory covers "
                         f"speeds from {memory.min_speed_mps:g} m/s (its training env's); "
                         f"allowed LO >= {memory.min_speed_mps:g} m/s")
    if args.mass_dist is not None:
        kw["mass_dist"] = args.mass_dist
    paired = name != "passive"
    with _progress(episodes * (2 if paired else 1), f"evaluate {name}",
                   not args.json) as prog:
        res = evaluate_policy(policy, episodes=episodes, seed=seed, mass_kg=args.mass_kg,
                              env_kwargs=kw, progress=prog)
        if paired:  # the passive damper on the same roads, masses and env
            ref = summarize(evaluate_policy("passive", episodes=episodes, seed=seed,
                                            mass_kg=args.mass_kg, env_kwargs=kw,
                                            progress=prog))
    metrics = summarize(res)
    report = {"policy": name, "options": options, "episodes": res["episodes"],
              "seed": seed, "mass_kg": args.mass_kg,
              "mass_dist": kw.get("mass_dist", "real"),
              "realism": kw.get("realism", "ideal"),
              **{k: list(kw[k]) for k in ("speed_range_mps", "road_classes") if k in kw},
              "metrics": metrics,
              "mean_mass_kg": float(res["mass_kg"].mean()),
              "terminated_episodes": int(res["terminated"].sum()),
              "eval_seeds": [int(res["seeds"][0]), int(res["seeds"][-1])]}
    if incomplete is not None:
        report["incomplete_training"] = incomplete
    if paired:
        report["relative_to_passive"] = {
            k: metrics[k] / ref[k] - 1.0
            for k in ("wk_accel_rms_mps2", "wheel_load_rms_n", "deflection_rms_m")}
    if args.rrd:
        k = min(rrd_episodes, len(res["seeds"]))
        record_policy_episodes(policy, args.rrd, seeds=list(res["seeds"][:k]),
                               mass_kg=args.mass_kg, env_kwargs=kw, label=name)
        report["rrd"] = {"path": str(args.rrd), "episodes": k}
    if args.json:
        emit_json(report)
        return 0
    opts = "".join(f" {k}={v}" for k, v in options.items())
    print(f"policy {name}{opts}: {res['episodes']} episodes (eval seeds "
          f"{report['eval_seeds'][0]}..{report['eval_seeds'][1]})")
    if incomplete is not None:
        done, total = incomplete.values()
        print(f"  an incomplete training run: {done} of {total} "
              f"{'iterations' if 'iterations' in incomplete else 'steps'} (--allow-incomplete)")
    rel = report.get("relative_to_passive", {})
    for k, v in metrics.items():
        vs = f"  ({100 * rel[k]:+.1f} % vs passive)" if k in rel else ""
        print(f"  {k:<20} {v:.5g}{vs}")
    return 0


def _run_mass(args: argparse.Namespace) -> int:
    if not args.out:
        raise ValueError("--study mass needs --out DIR")
    _refuse(args, {**{f: getattr(args, n) for f, n in _OPTION_FLAGS.items()},
                   "--no-resume": args.no_resume, "--mass-kg": args.mass_kg,
                   "--mass-dist": args.mass_dist, "--rrd": args.rrd, "--policy": args.policy,
                   "--per-decile": args.per_decile, "--policies": args.policies,
                   "--episodes-per-dist": args.episodes_per_dist}, "--study mass")
    from busuq.studies.mass_study import MODEL_BASED, mass_study

    recipes = _comma_list("--recipes", args.recipes) or list(MODEL_BASED)
    for r in recipes:
        if r not in MODEL_BASED:
            raise ValueError(f"--recipes: {r!r} is not one of {list(MODEL_BASED)}")
    check_out_folder(args.out, "--out")

    episodes = check_count("--episodes", 512 if args.episodes is None else args.episodes, 20)
    seed = check_count("--seed", 1 if args.seed is None else args.seed, 0)
    resamples = check_count("--resamples", 10_000 if args.resamples is None else
                            args.resamples, 100)
    res = mass_study(args.out, runs_dir=args.runs, recipes=tuple(recipes),
                     episodes=episodes, seed=seed, duration_s=args.duration_s,
                     n_resamples=resamples, log=None if args.json else print)
    if args.json:
        emit_json({"study": "mass", "out": args.out, **res})
    else:
        print(f"wrote {args.out}/mass_study.md, mass_study.json and deciles.png "
              f"({res['wall_s']:.0f} s)")
    return 0


def _run_robustness(args: argparse.Namespace, overrides: dict[str, Any]) -> int:
    if not args.out:
        raise ValueError("--study robustness needs --out DIR")
    _refuse(args, {**{f: getattr(args, n) for f, n in _OPTION_FLAGS.items()},
                   "--resamples": args.resamples, "--no-resume": args.no_resume,
                   "--mass-kg": args.mass_kg, "--mass-dist": args.mass_dist,
                   "--rrd": args.rrd, "--episodes": args.episodes,
                   "--policy": args.policy}, "--study robustness (use --policies)")
    per_decile = check_count("--per-decile", 8 if args.per_decile is None else args.per_decile)
    per_dist = check_count("--episodes-per-dist",
                           48 if args.episodes_per_dist is None else args.episodes_per_dist)
    seed = check_count("--seed", 0 if args.seed is None else args.seed, 0)
    from busuq.studies.robustness import robustness_study

    res = robustness_study(args.out, policies=_comma_list("--policies", args.policies),
                           per_decile=per_decile, episodes_per_dist=per_dist, seed=seed,
                           env_overrides=overrides, progress=None if args.json else print)
    if args.json:
        emit_json({"study": "robustness", "out": args.out, **res})
    else:
        print(f"wrote {args.out}/robustness.md, robustness.json, deciles.png, "
              "distributions.png")
    return 0


def _run_benchmark(args: argparse.Namespace) -> int:
    from busuq.studies.benchmark import (
        DECILES,
        DEFAULT_EPISODES,
        DEFAULT_SEED,
        benchmark_entries,
        run_benchmark,
    )

    if not args.out:
        raise ValueError("--study benchmark needs --out DIR")
    _refuse(args, {"--mass-kg": args.mass_kg, "--mass-dist": args.mass_dist,
                   "--rrd": args.rrd, "--per-decile": args.per_decile,
                   "--episodes-per-dist": args.episodes_per_dist, "--policy": args.policy},
            "--study benchmark (it runs the env's default episodes; use --policies)")
    episodes = check_count("--episodes",
                           DEFAULT_EPISODES if args.episodes is None else args.episodes,
                           2 * DECILES)
    seed = check_count("--seed", DEFAULT_SEED if args.seed is None else args.seed, 0)
    resamples = check_count("--resamples", 10_000 if args.resamples is None else
                            args.resamples, 100)
    dask = dask_options(args)
    buses = [_check_realism(v) for v in _comma_list("--realism", args.realism) or ["ideal"]]
    from busuq.studies.benchmark import check_realisms

    check_realisms(buses)
    previews = _comma_list("--preview", args.preview)
    masses = _comma_list("--design-mass", args.design_mass)
    realisms = _comma_list("--design-realism", args.design_realism)
    for v in previews or ():
        _check_options({"preview": v})
    for v in masses or ():
        _check_options({"design_mass": v})
    for v in realisms or ():
        _check_options({"design_realism": v})
    given = {k: v for k, v in _given_options(args).items()
             if k in ("preview_distance_m", "preview_points")}
    checked = _check_options(given)
    if previews is not None:  # the distance and the points need a row with that preview
        _refuse_unused_preview_options(
            {k: v for k, v in checked.items() if k == "preview_distance_m"},
            {"preview": "lookahead" if "lookahead" in previews else previews[0]})
        _refuse_unused_preview_options(
            {k: v for k, v in checked.items() if k == "preview_points"},
            {"preview": next((v for v in previews if v != "none"), "none")})
    rows = {"policies": _comma_list("--policies", args.policies), "previews": previews,
            "preview_distance_m": checked.get("preview_distance_m"),
            "preview_points": checked.get("preview_points"), "design_masses": masses,
            "design_realisms": realisms}
    for bus in buses:  # every row valid before any folder is made
        benchmark_entries(**rows, realism=bus)
    check_writable(f"{args.out}/benchmark.json", "--out")
    cmd = ["busuq", "evaluate", "--study", "benchmark", "--out", str(args.out)]
    for flag, value in (("--realism", args.realism),
                        ("--policies", args.policies), ("--episodes", args.episodes),
                        ("--seed", args.seed), ("--duration-s", args.duration_s),
                        ("--preview", args.preview),
                        ("--preview-distance-m", args.preview_distance_m),
                        ("--preview-points", args.preview_points),
                        ("--design-mass", args.design_mass),
                        ("--design-realism", args.design_realism),
                        ("--resamples", args.resamples)):
        if value is not None:
            cmd += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    res = run_benchmark(args.out, **rows, realisms=buses, episodes=episodes, seed=seed,
                        duration_s=args.duration_s, n_resamples=resamples,
                        resume=not args.no_resume, progress=not args.json,
                        command=shlex.join(cmd), **dask)
    if args.json:
        emit_json({**res, "out": str(args.out)})
        return 0
    from busuq.studies.benchmark import benchmark_files

    print(f"wrote {args.out}/" + ", ".join(benchmark_files(buses))
          + f" ({episodes} episodes per controller, {res['wall_s']:.0f} s)")
    for bus in buses:
        rows_of = res["controllers"] if len(buses) == 1 else res["buses"][bus]["controllers"]
        if len(buses) > 1:
            print(f"  {bus}:")
        for c in rows_of:
            iv = c["wk_change_vs_passive"]
            print(f"  {c['rank']:>2} {c['label']:<28} W_k {100 * iv['value']:+6.1f} % "
                  f"[{100 * iv['low']:+.1f}, {100 * iv['high']:+.1f}]")
    for bus, gap in res.get("reality_gap", {}).items():
        print(f"  reality gap, ideal -> {bus} (W_k change, points):")
        for g in gap["rows"]:
            iv = g["wk_gap"]
            print(f"     {g['label']:<28} {100 * iv['value']:+6.1f} "
                  f"[{100 * iv['low']:+.1f}, {100 * iv['high']:+.1f}]")
    return 0


def _run_sensitivity(args: argparse.Namespace) -> int:
    if not args.out:
        raise ValueError("--study sensitivity needs --out DIR")
    _refuse(args, {"--mass-kg": args.mass_kg, "--mass-dist": args.mass_dist,
                   "--rrd": args.rrd, "--per-decile": args.per_decile,
                   "--episodes-per-dist": args.episodes_per_dist,
                   "--policies": args.policies, "--resamples": args.resamples},
            "--study sensitivity (it draws the masses from the fleet; name the controllers "
            "with --policy A,B,...)")
    from busuq.studies.sensitivity import (
        DEFAULT_CHECKS,
        DEFAULT_EPISODES,
        DEFAULT_SEED,
        SENSITIVITY_FILES,
        check_policies,
        sensitivity_study,
    )

    dask = dask_options(args)
    policies = _comma_list("--policy", "default" if args.policy is None else args.policy)
    episodes = check_count("--episodes",
                           DEFAULT_EPISODES if args.episodes is None else args.episodes, 1)
    seed = check_count("--seed", DEFAULT_SEED if args.seed is None else args.seed, 0)
    checks = check_count("--checks", DEFAULT_CHECKS if args.checks is None else args.checks,
                         2)
    samples = None if args.samples is None else check_count("--samples", args.samples, 3)
    band = ({} if args.band is None else
            {"band": parse_pair("--band", args.band, example="0.5:2")})
    options = _check_options(_given_options(args))
    check_policies(policies, options, **band)  # before any folder is made
    check_out_folder(args.out, "--out")
    cmd = ["busuq", "evaluate", "--study", "sensitivity", "--policy", ",".join(policies),
           "--out", str(args.out)]
    for flag, value in (("--episodes", args.episodes), ("--seed", args.seed),
                        ("--samples", args.samples), ("--checks", args.checks),
                        ("--band", args.band),
                        ("--duration-s", args.duration_s),
                        *((f, getattr(args, n)) for f, n in _OPTION_FLAGS.items())):
        if value is not None:
            cmd += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    res = sensitivity_study(args.out, policies, options=options, episodes=episodes,
                            seed=seed, samples=samples, checks=checks, **band,
                            duration_s=args.duration_s, resume=not args.no_resume,
                            progress=not args.json, command=shlex.join(cmd), **dask)
    if args.json:
        emit_json({**res, "out": str(args.out)})
        return 0
    print(f"wrote {args.out}/" + ", ".join(SENSITIVITY_FILES) + f" ({res['wall_s']:.0f} s)")
    for st in res.get("policies", [res]):
        e = st["error"]
        print(f"  {st['policy']}: W_k change {st['mean_points']:+.1f} +- "
              f"{st['std_points']:.1f} points; {st['evaluations']['points']} points; error "
              f"LOO {e['loo_error']:.3f}, fresh {e['check_error']:.3f}")
        order = sorted(st["indices"]["total"], key=lambda n: -st["indices"]["total"][n])
        for n in order:
            print(f"     {n:<28} first {st['indices']['first_order'][n]:.3f}  total "
                  f"{st['indices']['total'][n]:.3f}")
    return 0





def _run_route(args: argparse.Namespace) -> int:
    if not args.out:
        raise ValueError("--study route needs --out DIR")
    _refuse(args, {**{f: getattr(args, n) for f, n in _OPTION_FLAGS.items()},
                   "--mass-kg": args.mass_kg, "--mass-dist": args.mass_dist,
                   "--rrd": args.rrd, "--per-decile": args.per_decile,
                   "--episodes-per-dist": args.episodes_per_dist, "--policy": args.policy,
                   "--policies": args.policies, "--realism": args.realism,
                   "--duration-s": args.duration_s},
            "--study route (its buses drive the route as built with the rows of "
            "busuq.studies.route_study.ROUTE_MODES; choose them with --modes)")
    from busuq.studies.route_study import ROUTE_FILES, route_study

    route: Any = 16 if args.route is None else args.route
    if isinstance(route, str) and route.strip().lstrip("-").isdigit():
        route = int(route)
    curve = None
    if args.curve_runs is not None:
        items = _comma_list("--curve-runs", args.curve_runs) or []
        try:
            curve = [int(k) for k in items]
        except ValueError:
            raise ValueError(f"--curve-runs {args.curve_runs!r}: give whole numbers of "
                             "runs, e.g. 1,5,20") from None
    kwargs = {"route": route, "length_m": 1000.0 if args.length_m is None else args.length_m,
              "runs": 20 if args.fleet_runs is None else args.fleet_runs,
              "eval_runs": 8 if args.episodes is None else args.episodes,
              "change_runs": 5 if args.change_runs is None else args.change_runs,
              "curve_runs": curve, "seed": 0 if args.seed is None else args.seed,
              "modes": tuple(_comma_list("--modes", args.modes) or ("semi_active", "active")),
              "fleet_policy": "passive" if args.fleet_policy is None else args.fleet_policy,
              "n_resamples": 10_000 if args.resamples is None else args.resamples}
    from busuq.studies.route_study import check_arguments

    check_arguments(**kwargs)  # every argument named before any folder is made
    check_out_folder(args.out, "--out")
    cmd = ["busuq", "evaluate", "--study", "route", "--out", str(args.out)]
    for flag, value in (("--route", args.route), ("--length-m", args.length_m),
                        ("--fleet-runs", args.fleet_runs), ("--episodes", args.episodes),
                        ("--change-runs", args.change_runs),
                        ("--curve-runs", args.curve_runs), ("--seed", args.seed),
                        ("--modes", args.modes), ("--fleet-policy", args.fleet_policy),
                        ("--resamples", args.resamples)):
        if value is not None:
            cmd += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    res = route_study(args.out, **kwargs, resume=not args.no_resume, progress=not args.json,
                      command=shlex.join(cmd))
    if args.json:
        emit_json({**res, "out": str(args.out)})
        return 0
    print(f"wrote {args.out}/" + ", ".join(ROUTE_FILES) + f" ({res['wall_s']:.0f} s)")
    for mode in kwargs["modes"]:
        r = res[mode]
        for key in ("all", "slow", "fast"):
            b = r if key == "all" else r[key]
            frac = b["map_gain_fraction"]
            print(f"  {mode:<11} {key:<4} camera {b['camera_gain_points']['value']:+5.1f}, "
                  f"map {b['map_gain_points'][-1]['value']:+5.1f} points over "
                  f"{r['baseline']} ({'-' if frac is None else f'{100 * frac:.0f} %'} of "
                  "the camera's gain)")
    return 0
