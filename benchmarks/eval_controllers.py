"""The controllers on evaluation roads, relative to passive on the same episodes.

Each case is built as the benchmark builds it, ``CONTROLLERS[name].env_requirements(**opts)``
then ``CONTROLLERS[name](env, **opts)``, and run by :func:`busuq.evaluation.evaluate_policy`
(64 buses per vector env) on evaluation seed ``--seed``; the passive reference is the passive
damper (semi-active) or zero force (active) on the same episodes. Prints one JSON line per
case: W_k RMS and its change against passive, the wheel-load RMS and its change, the
deflection RMS, the return, terminated episodes, and the controller's cost per bus-step
(``predict`` alone, microseconds; compare it with ``sh_add``'s in the same run).

    .venv/bin/python benchmarks/eval_controllers.py --episodes 512 --seed 1 \\
        [--only sh_add,lqr] [--out results.jsonl]
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from busuq.controllers import CONTROLLERS
from busuq.evaluation import evaluate_policy, improvement
from busuq.utils.atomic import atomic_open

#: (label, controller, options)
CASES: list[tuple[str, str, dict[str, Any]]] = [
    ("sh_add", "sh_add", {}),
    ("lqr", "lqr", {}),
    ("lqr, design_mass=true", "lqr", {"design_mass": "true"}),
    ("lqr, design_mass=estimate", "lqr", {"design_mass": "estimate"}),
    ("lqg", "lqg", {}),
    ("clipped_lqr", "clipped_lqr", {}),
    ("preview_lqr 6 m", "preview_lqr", {"preview": "lookahead"}),
    ("preview_lqr wheelbase", "preview_lqr", {"preview": "wheelbase"}),
    ("clipped_preview_lqr 6 m", "clipped_preview_lqr", {"preview": "lookahead"}),
    ("clipped_preview_lqr wheelbase", "clipped_preview_lqr", {"preview": "wheelbase"}),
    ("mpc_active", "mpc_active", {}),
    ("mpc_active 6 m", "mpc_active", {"preview": "lookahead"}),
    ("mpc_semi_active", "mpc_semi_active", {}),
    ("mpc_semi_active 6 m", "mpc_semi_active", {"preview": "lookahead"}),
]


class _Timed:
    """A controller whose ``predict`` time is added up (per bus-step)."""

    def __init__(self, ctrl: Any) -> None:
        self.ctrl, self.seconds, self.bus_steps = ctrl, 0.0, 0

    def predict(self, obs: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        out = self.ctrl.predict(obs, **kw)
        self.seconds += time.perf_counter() - t0
        self.bus_steps += np.asarray(obs).shape[0]
        return out


def evaluate_case(name: str, options: dict[str, Any], episodes: int, seed: int,
                  passive: dict[str, Any]) -> dict[str, Any]:
    """One case against the passive run of its action mode (cached in ``passive``)."""
    cls = CONTROLLERS[name]
    kw = cls.env_requirements(**options)
    mode = kw.get("action_mode", "semi_active")
    if mode not in passive:
        passive[mode] = evaluate_policy("passive", episodes=episodes, seed=seed,
                                        env_kwargs={"action_mode": mode})
    timers: list[_Timed] = []

    def factory(env: Any) -> _Timed:
        timers.append(_Timed(cls(env, **options)))
        return timers[-1]

    t0 = time.perf_counter()
    r = evaluate_policy(factory, episodes=episodes, seed=seed, env_kwargs=kw)
    wall = time.perf_counter() - t0
    p = passive[mode]
    if not np.array_equal(r["mass_kg"], p["mass_kg"]):  # pragma: no cover - paired runs
        raise RuntimeError("the episodes are not paired with the passive run")
    pe, pp = r["per_episode"], p["per_episode"]
    out = {"controller": name, "options": options, "action_mode": mode,
           "wk_accel_rms_mps2": float(np.mean(pe["wk_accel_rms_mps2"])),
           "wk_change_pct": -100.0 * improvement(pe["wk_accel_rms_mps2"],
                                                 pp["wk_accel_rms_mps2"]),
           "wheel_load_rms_n": float(np.mean(pe["wheel_load_rms_n"])),
           "wheel_load_change_pct": -100.0 * improvement(pe["wheel_load_rms_n"],
                                                         pp["wheel_load_rms_n"]),
           "deflection_rms_mm": 1e3 * float(np.mean(pe["deflection_rms_m"])),
           "return": float(np.mean(pe["return"])),
           "terminated_episodes": int(np.sum(r["terminated"])),
           "us_per_bus_step": 1e6 * sum(t.seconds for t in timers)
           / max(1, sum(t.bus_steps for t in timers)),
           "wall_s": wall}
    for key in ("qp_rows", "solves", "fallback_steps", "steps"):
        vals = [getattr(t.ctrl, key) for t in timers if hasattr(t.ctrl, key)]
        if vals:
            out[key] = int(sum(vals))
    sched = [t.ctrl.schedule for t in timers if hasattr(t.ctrl, "schedule")]
    if sched:
        out["designs_built"] = sum(s.designs_built for s in sched)
        out["design_s"] = sum(s.design_seconds for s in sched)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=512)
    ap.add_argument("--seed", type=int, default=1, help="evaluation seed index")
    ap.add_argument("--only", default="", help="comma-separated case labels")
    ap.add_argument("--out", default="", help="also write the JSON lines to this file")
    args = ap.parse_args()
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    passive: dict[str, Any] = {}
    lines = []
    for label, name, options in CASES:
        if only and label not in only:
            continue
        res = {"case": label, **evaluate_case(name, options, args.episodes, args.seed,
                                              passive)}
        lines.append(json.dumps(res))
        print(lines[-1], flush=True)
        if args.out:
            with atomic_open(args.out, encoding="utf-8") as f:
                f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
