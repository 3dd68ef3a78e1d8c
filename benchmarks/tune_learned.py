"""The learned policies' tuning measure: a recipe's student on the tuning seeds.

How the recipes of :data:`busuq.recipes.RECIPES` were chosen: a variant is trained (a recipe
with some of its :func:`busuq.distillation.distill` arguments replaced) and evaluated on 64
episodes of the default env with reset seeds 100-163 (the training range, never an
evaluation road), against the passive damper on the same episodes; the worst mass decile
is that of those 64 episodes (6-7 each: a noisy figure, the benchmark's 512-episode
deciles are the measure). Prints one JSON line: W_k and wheel-load change (%), the worst
decile's W_k change, terminations, the training wall time.

    .venv/bin/python benchmarks/tune_learned.py --recipe semi_active --out DIR \\
        [--set '{"iterations": 10, "fit_steps": 800}'] [--seed 0]
    .venv/bin/python benchmarks/tune_learned.py --policy DIR_OR_NAME   # evaluate only
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from busuq.evaluation import evaluate_policy, resolve_policy

#: The tuning episodes' reset seeds (training range, disjoint from the evaluation seeds).
TUNING_SEEDS = tuple(range(100, 164))


def tuning_measure(policy: str) -> dict[str, Any]:
    """W_k / wheel-load change against passive on :data:`TUNING_SEEDS`, worst decile."""
    pol, kw = resolve_policy(policy)
    seeds = list(TUNING_SEEDS)
    r = evaluate_policy(pol, seeds=seeds, env_kwargs=kw)
    p = evaluate_policy("passive", seeds=seeds,
                        env_kwargs={"action_mode": kw.get("action_mode", "semi_active")})
    if not np.array_equal(r["mass_kg"], p["mass_kg"]):
        raise RuntimeError("the episodes are not paired with the passive run")
    e, q = r["per_episode"], p["per_episode"]

    def rel(a: np.ndarray, b: np.ndarray) -> float:
        return 100.0 * (float(np.mean(a)) / float(np.mean(b)) - 1.0)

    decile = np.argsort(np.argsort(r["mass_kg"])) * 10 // len(seeds)
    per = [rel(e["wk_accel_rms_mps2"][decile == k], q["wk_accel_rms_mps2"][decile == k])
           for k in range(10)]
    k = int(np.argmax(per))
    return {"wk_change_pct": rel(e["wk_accel_rms_mps2"], q["wk_accel_rms_mps2"]),
            "wheel_load_change_pct": rel(e["wheel_load_rms_n"], q["wheel_load_rms_n"]),
            "worst_decile": f"D{k + 1}", "worst_decile_wk_change_pct": per[k],
            "terminated_episodes": int(np.sum(r["terminated"]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default=None, help="train this recipe's variant first")
    ap.add_argument("--set", default="{}", help="JSON object of distill arguments to replace")
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    ap.add_argument("--out", default=None, help="the variant's output folder (--recipe)")
    ap.add_argument("--policy", default=None, help="evaluate this policy only")
    args = ap.parse_args()
    if (args.recipe is None) == (args.policy is None):
        ap.error("give --recipe (with --out) or --policy")
    out: dict[str, Any] = {}
    target = args.policy
    if args.recipe is not None:
        from busuq.learned import FeatureSpec
        from busuq.recipes import train_recipe

        if args.out is None:
            ap.error("--recipe needs --out")
        over = json.loads(args.set)
        if "features" in over:
            over["features"] = FeatureSpec(**over["features"])
        if "hidden" in over:
            over["hidden"] = tuple(over["hidden"])
        t0 = time.perf_counter()
        train_recipe(args.recipe, out=args.out, seed=args.seed, **over)
        out = {"recipe": args.recipe, "set": json.loads(args.set), "seed": args.seed,
               "train_wall_s": round(time.perf_counter() - t0, 1)}
        target = args.out
    print(json.dumps({**out, "policy": target, **tuning_measure(target)}))


if __name__ == "__main__":
    main()
