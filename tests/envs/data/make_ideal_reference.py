"""Write ``ideal_reference.npz``: episodes of the ideal env as busuq d625af7 ran them.

Run once with that release installed (``git worktree add ../orig d625af7``, a venv with it
installed, then ``python tests/envs/data/make_ideal_reference.py OUT.npz``): it records, for
a few settings and seeds, the observations and the reward terms that do not involve the W_k
filter under random actions. ``tests/envs/test_as_built.py`` replays the same episodes on
today's env with ``rear_track_offset_m=0`` and checks them bit for bit (the W_k weighting
and the rear tracks are the two corrections that change numbers on purpose).
"""

from __future__ import annotations

import sys

import numpy as np

#: (name, env keyword arguments): the settings the file covers
CASES = (
    ("semi", {}),
    ("active", {"action_mode": "active"}),
    ("lookahead", {"preview": "lookahead", "preview_points": 6, "preview_distance_m": 7.5,
                   "preview_noise_std_m": 0.002}),
    ("wheelbase_state", {"action_mode": "active", "preview": "wheelbase", "preview_points": 4,
                         "observe_full_state": True, "observe_mass": True,
                         "mass_noise_std_kg": 300.0, "bump_probability": 1.0}),
)
SEEDS = (5, 6)
STEPS = 150
TERMS = ("road_holding", "travel", "energy")


def record(make_env) -> dict[str, np.ndarray]:
    out = {}
    for name, kw in CASES:
        env = make_env(kw)
        for seed in SEEDS:
            rng = np.random.default_rng(seed)
            obs, _ = env.reset(seed=seed)
            rows, terms = [obs], []
            for _ in range(STEPS):
                a = rng.uniform(-1, 1, 4).astype(np.float32)
                obs, _, term, trunc, info = env.step(a)
                rows.append(obs)
                terms.append([info[f"reward_{t}"] for t in TERMS])
                if term or trunc:
                    break
            out[f"{name}/{seed}/obs"] = np.array(rows)
            out[f"{name}/{seed}/terms"] = np.array(terms)
    return out


if __name__ == "__main__":
    from busuq.envs.bus_env import BusAirSuspensionEnv

    np.savez_compressed(sys.argv[1], **record(lambda kw: BusAirSuspensionEnv(**kw)))
