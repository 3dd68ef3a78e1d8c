"""What the bus as built costs the env: ``realism="as_built"`` against ``"ideal"``.

The as-built profile adds the actuator lag (an activation per controlled actuator, advanced
by the C callback at every physics step), the transport delay's FIFO, the sensor noise
(drawn per episode, added every step) with the leaky velocity integrators (8 more states
in the episode core's linear map), and the camera's latency and bias (at reset). Both
envs run random actions with their episode ends (resets) inside the blocks, in
alternating blocks in one process, for the single env (semi-active and active) and the
native vector env; the ratios are the median block rates' (wall time) and the median
rates in this process's CPU time (less sensitive to other processes on a shared machine).

Usage:
    .venv/bin/python benchmarks/bench_as_built.py [--blocks 7] [--steps 3000]
        [--num-envs 64] [--nthread N] [--json]

Goal: the as-built profile adds at most 15 % to the env's step time (ratio <= 1.15).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import gymnasium as gym
import numpy as np

import busuq.envs  # noqa: F401  (registers BusAirSuspension-v0)


def _block(env, actions: np.ndarray, steps: int, vector: bool) -> tuple[float, float]:
    """(steps/s wall, steps/s CPU) over one block (env steps for the vector env)."""
    t0, c0 = time.perf_counter(), time.process_time()
    na = len(actions)
    for i in range(steps):
        out = env.step(actions[i % na])
        if not vector and (out[2] or out[3]):
            env.reset()
    n = env.num_envs if vector else 1
    return steps * n / (time.perf_counter() - t0), steps * n / (time.process_time() - c0)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=7, help="alternating blocks per env")
    ap.add_argument("--steps", type=int, default=3000, help="single-env steps per block")
    ap.add_argument("--num-envs", type=int, default=64, help="buses in the vector env")
    ap.add_argument("--nthread", type=int, default=None, help="vector env batch threads")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    rng = np.random.default_rng(0)
    vec_kw = {} if args.nthread is None else {"nthread": args.nthread}
    envs = {}
    for mode in ("semi_active", "active"):
        for realism in ("ideal", "as_built"):
            envs[f"single_{mode}_{realism}"] = (gym.make(
                "busuq.envs:BusAirSuspension-v0", action_mode=mode, realism=realism), False)
    for realism in ("ideal", "as_built"):
        envs[f"vector_semi_active_{realism}"] = (gym.make_vec(
            "busuq.envs:BusAirSuspension-v0", num_envs=args.num_envs,
            vectorization_mode="vector_entry_point", realism=realism, **vec_kw), True)
    a1 = rng.uniform(-1, 1, (512, 4)).astype(np.float32)
    an = rng.uniform(-1, 1, (64, args.num_envs, 4)).astype(np.float32)
    for env, _ in envs.values():
        env.reset(seed=0)
    vec_steps = envs["vector_semi_active_ideal"][0].unwrapped.core.horizon + 1
    wall: dict[str, list[float]] = {k: [] for k in envs}
    cpu: dict[str, list[float]] = {k: [] for k in envs}
    for env, vector in envs.values():  # warm-up
        _block(env, an if vector else a1, 5 if vector else 200, vector)
    for _ in range(args.blocks):
        for name, (env, vector) in envs.items():
            w, c = _block(env, an if vector else a1, vec_steps if vector else args.steps,
                          vector)
            wall[name].append(w)
            cpu[name].append(c)
    med = {k: statistics.median(v) for k, v in wall.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    cases = ("single_semi_active", "single_active", "vector_semi_active")
    out = {
        "steps_per_s": {k: round(v, 1) for k, v in med.items()},
        # the as-built profile's cost: time per step as built / ideal
        "cost": {c: round(med[f"{c}_ideal"] / med[f"{c}_as_built"], 3) for c in cases},
        "cost_cpu": {c: round(med_cpu[f"{c}_ideal"] / med_cpu[f"{c}_as_built"], 3)
                     for c in cases},
        "num_envs": args.num_envs,
        "cpu_count": os.cpu_count(),
        "blocks": args.blocks,
        "goal": 1.15,
    }
    if args.json:
        print(json.dumps(out))
    else:
        s = out["steps_per_s"]
        for c in cases:
            print(f"{c:<20} ideal {s[f'{c}_ideal']:>10.0f}  as built {s[f'{c}_as_built']:>10.0f}"
                  f" steps/s: {out['cost'][c]:.3f}x (CPU time {out['cost_cpu'][c]:.3f}x; "
                  "goal <= 1.15x)")
    for env, _ in envs.values():
        env.close()
    return out


if __name__ == "__main__":
    main()
