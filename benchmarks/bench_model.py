"""Physics steps per second: the polytropic air-spring model vs the same MJCF with linear springs.

Both models are built from the same parameters; the linear one uses MuJoCo's native affine
bias (F_0 - k d) instead of the C callback. Each is stepped from the same perturbed state for
``--steps`` physics steps with ``mj_step(model, data, nstep=...)``, best of ``--repeats``, in
the same run. Also reported: a batch of ``--nsim`` buses stepped by ``mujoco.batch.Batch``
(the UQ study's engine), in buses x steps per second.

The spring models of :mod:`busuq.envs.airspring` against the paper's closed chamber, in the
same run: ``mj_step`` steps/s, ``simulate()`` (a batch of ``--nsim`` buses over a sine) and
the Gymnasium env's steps/s, each as the cost ratio to the closed chamber (goals: <= 1.10 for
the rigid auxiliary volume and the levelled spring, <= 1.25 for the orifice reservoir).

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
from busuq.envs.params import BusParams, load_preset, with_overrides

SPRING_GOALS = {"closed+aux": 1.10, "levelled": 1.10, "levelled+aux": 1.10,
                "levelled+orifice": 1.25}


def spring_variants() -> dict[str, BusParams]:
    """The spring models compared, named as ``AirSpringParams.model`` names them."""

    def both(base: BusParams, **kw) -> BusParams:
        return with_overrides(base, {f"{ax}.air_spring.{k}": v for ax in ("front", "rear")
                                     for k, v in kw.items()})

    lev = load_preset("levelled")
    return {"closed": BusParams(), "closed+aux": both(BusParams(), auxiliary_volume_m3=0.01),
            "levelled": lev, "levelled+aux": both(lev, auxiliary_volume_m3=0.02),
            "levelled+orifice": both(lev, auxiliary_volume_m3=0.02,
                                     orifice_conductance_m3_per_s_pa=1e-7)}


def _simulate_time(params: BusParams, nsim: int) -> float:
    from busuq.envs.roads import sine_road
    from busuq.envs.simulate import simulate

    t0 = time.perf_counter()
    simulate(np.linspace(12_200.0, 20_000.0, nsim), sine_road(0.03, 1.0), 6.0, params=params,
             channels=["cg_accel_mps2", "deflection_m", "wheel_load_n"])
    return time.perf_counter() - t0


def _env_time(params: BusParams, steps: int) -> float:
    import gymnasium as gym

    import busuq.envs  # noqa: F401  (registers the env)

    env = gym.make("busuq.envs:BusAirSuspension-v0", params=params)
    env.reset(seed=0)
    a = np.zeros(4, dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return time.perf_counter() - t0


def spring_model_costs(steps: int, repeats: int, nsim: int) -> dict[str, dict[str, float]]:
    """Cost ratios of each spring model to the closed chamber (interleaved best-of runs)."""
    variants = spring_variants()
    buses = [BusModel(p) for p in variants.values()]
    rates = interleaved_steps_per_second(buses, steps, repeats)
    sim = {k: np.inf for k in variants}
    env = {k: np.inf for k in variants}
    env_steps = max(2_000, steps // 10)
    for _ in range(repeats):
        for k, p in variants.items():
            sim[k] = min(sim[k], _simulate_time(p, nsim))
            env[k] = min(env[k], _env_time(p, env_steps))
    out = {}
    for (k, _), r in zip(variants.items(), rates, strict=True):
        out[k] = {"mj_step_steps_per_s": r,
                  "mj_step_cost_ratio": rates[0] / r,
                  "simulate_cost_ratio": sim[k] / sim["closed"],
                  "env_steps_per_s": env_steps / env[k],
                  "env_cost_ratio": env[k] / env["closed"],
                  "goal_cost_ratio_max": SPRING_GOALS.get(k, 1.0)}
    return out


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


def python_callback_steps_per_second(bus: BusModel, steps: int, repeats: int) -> float:
    """Steps/s of the same model with the force law as a Python ``mjcb_act_bias`` (the
    alternative to the C callback), best of ``repeats``; the C callback is restored after."""
    from busuq.envs import mjcf, native

    def bias(m, d, i):  # the same law as _airspring.c, for a closed chamber
        prm = m.actuator_biasprm[i]
        if prm[0] != mjcf.BIAS_TAG:
            return 0.0
        h = prm[mjcf.BIAS_HM0] + d.actuator_length[i]
        e = prm[mjcf.BIAS_OFFSET]
        return prm[1] * (prm[2] * ((prm[3] + e) / (h + e)) ** prm[4] - prm[5])

    mujoco.set_mjcb_act_bias(None)
    mujoco.set_mjcb_act_bias(bias)
    try:
        best = min(_one_run(bus, steps) for _ in range(repeats))
    finally:
        mujoco.set_mjcb_act_bias(None)
        native.install()
    return steps / best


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
    springs = spring_model_costs(args.steps // 4, args.repeats, args.nsim)
    r_py = python_callback_steps_per_second(air, max(1000, args.steps // 10), args.repeats)
    out = {
        "spring_models": springs,
        "air_spring_steps_per_s": r_air,
        "linear_spring_steps_per_s": r_lin,
        "cost_ratio_air_over_linear": r_lin / r_air,
        "python_callback_steps_per_s": r_py,
        "cost_ratio_python_over_c_callback": r_air / r_py,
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
    print(f"same law as a Python callback  : {r_py:12,.0f} physics steps/s "
          f"({r_air / r_py:.2f}x the C callback's cost)")
    print(f"batch of {args.nsim}, 1 thread      : {b1:12,.0f} bus-steps/s")
    print(f"batch of {args.nsim}, 2 threads     : {b2:12,.0f} bus-steps/s")
    print("\nspring models, cost relative to the closed chamber (same run):")
    print(f"{'model':<18} {'mj_step/s':>11} {'mj_step':>8} {'simulate':>9} {'env':>7} {'goal':>6}")
    for k, r in springs.items():
        print(f"{k:<18} {r['mj_step_steps_per_s']:>11,.0f} {r['mj_step_cost_ratio']:>7.3f}x"
              f" {r['simulate_cost_ratio']:>8.3f}x {r['env_cost_ratio']:>6.3f}x"
              f" {r['goal_cost_ratio_max']:>5.2f}x")


if __name__ == "__main__":
    main()
