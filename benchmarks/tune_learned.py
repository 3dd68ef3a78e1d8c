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
    .venv/bin/python benchmarks/tune_learned.py --policy NAME --env '{"realism": "ideal"}'

``--env`` replaces env keywords of the evaluation (e.g. another bus, ``realism``, or one
realism argument off the profile's value); the passive damper runs on the same bus.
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


def tuning_measure(policy: str, env: dict[str, Any] | None = None) -> dict[str, Any]:
    """W_k / wheel-load change against passive on :data:`TUNING_SEEDS`, worst decile
    (``env``: env keywords replacing the policy's; the passive damper on the same bus)."""
    pol, kw = resolve_policy(policy)
    kw = {**kw, **(env or {})}
    seeds = list(TUNING_SEEDS)
    r = evaluate_policy(pol, seeds=seeds, env_kwargs=kw)
    bus = {k: kw[k] for k in ("realism", "rear_track_offset_m", "speed_range_mps")
           if k in kw}
    p = evaluate_policy("passive", seeds=seeds,
                        env_kwargs={"action_mode": kw.get("action_mode", "semi_active"),
                                    **bus})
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


def _complete(path: str) -> str:
    """A run stopped by ``--max-wall-s`` is measured as it is (its config says so)."""
    from busuq.utils.textio import read_json

    cfg = read_json(f"{path}/config.json")
    if cfg["training"]["complete"]:
        return path
    print(f"incomplete run: {cfg['training']['iterations_done']} of "
          f"{cfg['training']['iterations']} iterations", flush=True)
    raise SystemExit(f"{path}: incomplete; evaluate it with busuq evaluate --allow-incomplete")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default=None, help="train this recipe's variant first")
    ap.add_argument("--set", default="{}", help="JSON object of distill arguments to replace")
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    ap.add_argument("--out", default=None, help="the variant's output folder (--recipe)")
    ap.add_argument("--policy", default=None, help="evaluate this policy only")
    ap.add_argument("--env", default="{}", help="JSON object of env keywords to replace")
    ap.add_argument("--max-wall-s", type=float, default=None,
                    help="stop the training after the iteration that passes this wall time")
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
        if "env_kwargs" in over:  # keywords on top of the recipe's
            from busuq.recipes import recipe_arguments

            over["env_kwargs"] = {**recipe_arguments(args.recipe)["env_kwargs"],
                                  **over["env_kwargs"]}
        t0 = time.perf_counter()
        train_recipe(args.recipe, out=args.out, seed=args.seed, max_wall_s=args.max_wall_s,
                     **over)
        out = {"recipe": args.recipe, "set": json.loads(args.set), "seed": args.seed,
               "train_wall_s": round(time.perf_counter() - t0, 1)}
        target = args.out
    env = json.loads(args.env)
    if args.recipe is not None and args.max_wall_s is not None:
        target = _complete(target)
    print(json.dumps({**out, "policy": target, **({"env": env} if env else {}),
                      **tuning_measure(target, env)}))


if __name__ == "__main__":
    main()
