"""``busuq evaluate``: metrics of a controller on evaluation roads, or the robustness study."""

from __future__ import annotations

import argparse

from busuq.commands._common import check_writable, emit_json, positive
from busuq.validation import check_count


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate a controller / run the robustness study",
                       description=__doc__)
    p.add_argument("--policy", default="default",
                   help="default (the shipped policy), passive, skyhook, groundhook, hybrid, "
                        "sh_add, lqr, or a trained policy folder/zip (default: default)")
    p.add_argument("--episodes", type=int, default=32, help="episodes (default 32)")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed index (default 0)")
    p.add_argument("--mass-kg", type=float, default=None,
                   help="fix the sprung mass, kg (default: drawn from --mass-dist)")
    p.add_argument("--mass-dist", default=None,
                   help="mass distribution: real (default), ass1, ass2 or a file")
    p.add_argument("--study", choices=("robustness",), default=None,
                   help="run a study instead (needs --out)")
    p.add_argument("--per-decile", type=int, default=8,
                   help="study: episodes per mass decile (default 8)")
    p.add_argument("--episodes-per-dist", type=int, default=48,
                   help="study: episodes per mass distribution (default 48)")
    p.add_argument("--policies", default=None,
                   help="study: comma-separated policies (default: passive, skyhook, sh_add, "
                        "groundhook, hybrid, default and the shipped Ass1-trained policy)")
    p.add_argument("--duration-s", type=float, default=None,
                   help="episode duration, s (default: the env's 10 s)")
    p.add_argument("--out", default=None, help="study output folder")
    p.add_argument("--rrd", default=None,
                   help="also record the first --rrd-episodes evaluation episodes to rerun")
    p.add_argument("--rrd-episodes", type=int, default=4,
                   help="episodes in the recording (default 4)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from busuq.evaluation import (
        evaluate_policy,
        record_policy_episodes,
        resolve_policy,
        summarize,
    )

    check_count("--episodes", args.episodes)
    check_count("--seed", args.seed, 0)
    overrides = {}
    if args.duration_s is not None:
        positive("--duration-s", args.duration_s, "s")
        overrides["episode_duration_s"] = args.duration_s
    if args.study == "robustness":
        if not args.out:
            raise ValueError("--study robustness needs --out DIR")
        check_count("--per-decile", args.per_decile)
        check_count("--episodes-per-dist", args.episodes_per_dist)
        from busuq.robustness import robustness_study

        pols = ([p.strip() for p in args.policies.split(",") if p.strip()]
                if args.policies else None)
        res = robustness_study(args.out, policies=pols, per_decile=args.per_decile,
                               episodes_per_dist=args.episodes_per_dist, seed=args.seed,
                               env_overrides=overrides,
                               progress=None if args.json else print)
        if args.json:
            emit_json({"study": "robustness", "out": args.out, **res})
        else:
            print(f"wrote {args.out}/robustness.md, robustness.json, deciles.png, "
                  "distributions.png")
        return 0
    if args.mass_kg is not None:
        from busuq.envs.airspring import check_mass

        check_mass(args.mass_kg)
    policy, policy_kw = resolve_policy(args.policy)  # loaded once
    kw = {**policy_kw, **overrides}
    if args.mass_dist is not None:
        kw["mass_dist"] = args.mass_dist
    if args.rrd:
        check_count("--rrd-episodes", args.rrd_episodes)
        check_writable(args.rrd, "--rrd")
    res = evaluate_policy(policy, episodes=args.episodes, seed=args.seed,
                          mass_kg=args.mass_kg, env_kwargs=kw)
    metrics = summarize(res)
    report = {"policy": args.policy, "episodes": res["episodes"], "seed": args.seed,
              "mass_kg": args.mass_kg, "mass_dist": kw.get("mass_dist", "real"),
              "metrics": metrics,
              "mean_mass_kg": float(res["mass_kg"].mean()),
              "terminated_episodes": int(res["terminated"].sum()),
              "eval_seeds": [int(res["seeds"][0]), int(res["seeds"][-1])]}
    if args.policy != "passive":
        # the passive damper on the same roads, masses and env: the paired comparison
        ref = summarize(evaluate_policy("passive", episodes=args.episodes, seed=args.seed,
                                        mass_kg=args.mass_kg, env_kwargs=kw))
        report["relative_to_passive"] = {
            k: metrics[k] / ref[k] - 1.0
            for k in ("wk_accel_rms_mps2", "wheel_load_rms_n", "deflection_rms_m")}
    if args.rrd:
        k = min(args.rrd_episodes, len(res["seeds"]))
        record_policy_episodes(policy, args.rrd, seeds=list(res["seeds"][:k]),
                               mass_kg=args.mass_kg, env_kwargs=kw, label=args.policy)
        report["rrd"] = {"path": str(args.rrd), "episodes": k}
    if args.json:
        emit_json(report)
        return 0
    print(f"policy {args.policy}: {res['episodes']} episodes (eval seeds "
          f"{report['eval_seeds'][0]}..{report['eval_seeds'][1]})")
    rel = report.get("relative_to_passive", {})
    for k, v in metrics.items():
        vs = f"  ({100 * rel[k]:+.1f} % vs passive)" if k in rel else ""
        print(f"  {k:<20} {v:.5g}{vs}")
    return 0
