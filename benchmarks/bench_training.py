"""Training throughput of a learned-policy recipe (DAgger) against its bare vector env.

Runs ``--iterations`` iterations of a recipe of :data:`busuq.recipes.RECIPES` (its own
settings: buses, episode length, teacher, network, fit steps) in a temporary folder and
reports, per iteration and as medians:

- env steps per second while training: the bus-steps the iteration made (its DAgger
  episodes and the held-out episodes) over the iteration's wall time (rollouts, teacher,
  student, the fit, the held-out loss, the checkpoint);
- the share of that time spent in the env's ``reset`` and ``step``, in the teacher's
  ``predict``, in the student's features and network, and in the supervised fit;
- the bare vector env's rate on the same settings (zero actions, same buses and episode
  length; measured before and after the training iterations in the same process: the
  machine's speed drifts), and the ratio of the two;
- the projected wall time of the whole recipe (its iterations times the median iteration),
  and this process's CPU time per iteration (all threads; less sensitive to other
  processes than the wall time).

Usage:
    .venv/bin/python benchmarks/bench_training.py [--recipe active] [--iterations 3]
        [--json]

Goal: a recipe trains in at most 30 minutes of wall time on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

import numpy as np


def bare_env_rate(env_kwargs: dict, n_envs: int, episodes: int = 2) -> float:
    """Bus-steps per second of the vector env alone (zero actions), resets included."""
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    venv = BusAirSuspensionVectorEnv(n_envs, **env_kwargs)
    zero = np.zeros((n_envs, 4), np.float32)
    t0 = time.perf_counter()
    steps = 0
    for e in range(episodes):
        venv.reset(seed=10_000 * (e + 1))
        for _ in range(venv.settings.horizon):
            venv.step(zero)
            steps += n_envs
    rate = steps / (time.perf_counter() - t0)
    venv.close()
    return rate


def main() -> None:
    from busuq.distillation import Distiller
    from busuq.recipes import RECIPES, recipe_arguments, train_recipe

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--recipe", default="active", choices=sorted(RECIPES))
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    args = recipe_arguments(a.recipe)
    # the env the training runs: the student's settings plus the teacher's entries
    probe = Distiller(teacher=args["teacher"], teacher_options=args["teacher_options"],
                      env_kwargs=args["env_kwargs"], features=args["features"],
                      hidden=tuple(args["hidden"]), n_envs=1)
    env_kw = probe.env_kwargs
    probe.close()
    bare = [bare_env_rate(env_kw, args["n_envs"])]
    c0 = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = train_recipe(a.recipe, out=tmp, seed=0, iterations=a.iterations)
    cpu = time.process_time() - c0
    bare.append(bare_env_rate(env_kw, args["n_envs"]))
    rows = cfg["training"]["log"]
    its = [r["iteration_s"] for r in rows]
    med = statistics.median(its)
    rate = [r["bus_steps"] / r["iteration_s"] for r in rows]
    share = {k: statistics.median(r[k] / r["iteration_s"] for r in rows)
             for k in ("env_s", "teacher_s", "student_s", "fit_s")}
    bare_rate = statistics.median(bare)
    out = {
        "recipe": a.recipe, "iterations_run": len(rows),
        "recipe_iterations": args["iterations"], "n_envs": args["n_envs"],
        "episode_duration_s": env_kw.get("episode_duration_s"),
        "iteration_s": its, "median_iteration_s": med,
        "training_env_steps_per_s": statistics.median(rate),
        "bare_env_steps_per_s": bare_rate,
        "training_vs_bare": statistics.median(rate) / bare_rate,
        "share": share,
        # the whole run's CPU (setup, the untrained student's held-out pass, the save
        # included) over its iterations: an upper bound on one iteration's CPU
        "cpu_s_per_iteration_with_setup": cpu / len(rows),
        "projected_recipe_wall_s": med * args["iterations"],
    }
    if a.json:
        print(json.dumps(out, indent=2))
        return
    print(f"recipe {a.recipe}: {args['n_envs']} buses x {env_kw.get('episode_duration_s')} s "
          f"episodes, {len(rows)} of {args['iterations']} iterations run")
    print(f"  iteration wall time      {', '.join(f'{t:.1f}' for t in its)} s "
          f"(median {med:.1f} s; CPU {out['cpu_s_per_iteration_with_setup']:.1f} s per "
          f"iteration, setup included)")
    print(f"  env steps/s while training {out['training_env_steps_per_s']:9.0f}")
    print(f"  bare vector env            {bare_rate:9.0f}  (ratio "
          f"{out['training_vs_bare']:.2f})")
    print("  share of the iteration: env {env_s:.0%}, teacher {teacher_s:.0%}, "
          "student {student_s:.0%}, fit {fit_s:.0%}".format(**share))
    print(f"  projected recipe wall time {out['projected_recipe_wall_s'] / 60:.1f} min "
          "(goal <= 30 min on 2 cores)")


if __name__ == "__main__":
    main()
