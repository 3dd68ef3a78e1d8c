"""Physics steps per second: the polytropic air-spring model vs the same MJCF with linear springs.

Both models are built from the same parameters; the linear one uses MuJoCo's native affine
bias (F_0 - k d) instead of the C callback. Each is stepped from the same perturbed state for
``--steps`` physics steps with ``mj_step(model, data, nstep=...)``, best of ``--repeats``, in
the same run. Also reported: a batch of ``--nsim`` buses stepped by ``mujoco.batch.Batch``
(the UQ study's engine), in buses x steps per second.

    python benchmarks/bench_model.py [--steps 200000] [--repeats 5] [--nsim 64] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from busuq.envs.model import BusModel


def _one_run(bus: BusModel, steps: int) -> float:
    d = bus.make_data()
    d.qpos[:] = [0.02, 0.005, 0.003, 0.0, 0.01, 0.0, -0.01]
    d.ctrl[bus.index.tyre] = 0.01  # a slowly rising road keeps every force active
    t0 = time.perf_counter()
    mujoco.mj_step(bus.model, d, nstep=steps)
    return time.perf_counter() - t0


def interleaved_steps_per_second(buses: list[BusModel], steps: int,
                                 repeats: int) -> list[float]:
    """Best-of-``repeats`` steps/s of each model, runs interleaved (same machine load)."""
    best = [np.inf] * len(buses)
    for _ in range(repeats):
        for i, bus in enumerate(buses):
            best[i] = min(best[i], _one_run(bus, steps))
    return [steps / b for b in best]


def batch_steps_per_second(bus: BusModel, nsim: int, steps: int, repeats: int,
                           nthread: int) -> float:
    masses = np.linspace(12_200.0, 20_000.0, nsim)
    b = mjbatch.Batch(bus.model, nsim, nthread)
    for name, value in bus.mass_fields(masses).items():
        b.expand(name)[...] = value
    b.set_const()
    best = np.inf
    for _ in range(repeats):
        b.reset()
        b.ctrl[...] = bus.nominal_ctrl()
        b.ctrl[:, bus.index.tyre] = 0.01
        t0 = time.perf_counter()
        b.step(nstep=steps)
        best = min(best, time.perf_counter() - t0)
    return nsim * steps / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--nsim", type=int, default=64)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    air = BusModel(spring_model="polytropic")
    lin = BusModel(spring_model="linear")
    r_air, r_lin = interleaved_steps_per_second([air, lin], args.steps, args.repeats)
    b_steps = max(1, args.steps // args.nsim)
    b1 = batch_steps_per_second(air, args.nsim, b_steps, args.repeats, 1)
    b2 = batch_steps_per_second(air, args.nsim, b_steps, args.repeats, 2)
    out = {
        "air_spring_steps_per_s": r_air,
        "linear_spring_steps_per_s": r_lin,
        "cost_ratio_air_over_linear": r_lin / r_air,
        "goal_cost_ratio_max": 1.5,
        f"batch{args.nsim}_1thread_bus_steps_per_s": b1,
        f"batch{args.nsim}_2threads_bus_steps_per_s": b2,
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"air-spring model (C callback) : {r_air:12,.0f} physics steps/s")
    print(f"linear-spring model (native)  : {r_lin:12,.0f} physics steps/s")
    print(f"cost ratio air / linear        : {r_lin / r_air:12.3f}x  (goal <= 1.5x)")
    print(f"batch of {args.nsim}, 1 thread      : {b1:12,.0f} bus-steps/s")
    print(f"batch of {args.nsim}, 2 threads     : {b2:12,.0f} bus-steps/s")


if __name__ == "__main__":
    main()
