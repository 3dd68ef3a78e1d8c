"""Cost of a rerun recording relative to the simulation it records.

Simulates ``--runs`` masses (evenly spread over 8,000-30,000 kg) over a 1 Hz, 0.05 m sine
road with the rear delay for ``--duration-s`` (:func:`busuq.envs.simulate.simulate`, all
channels), then writes them with :func:`busuq.envs.recording.record_runs` at
``--display-rate-hz`` (file written, flushed, closed and renamed: the whole cost). Both are
timed in the same process, interleaved, best of ``--repeats``; the ratio record / simulate
must stay at most ``--max-ratio`` (default 0.5: recording adds at most 50 %).

    python benchmarks/bench_recording.py [--runs 100] [--duration-s 5] [--repeats 3] [--json]

Exit code 1 if the ratio exceeds ``--max-ratio``.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np

from busuq.envs.recording import DEFAULT_DISPLAY_RATE_HZ, record_runs
from busuq.envs.roads import rear_delay_s, sine_road
from busuq.envs.simulate import simulate


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--duration-s", type=float, default=5.0)
    ap.add_argument("--display-rate-hz", type=float, default=DEFAULT_DISPLAY_RATE_HZ)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-ratio", type=float, default=0.5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    masses = np.linspace(8_000.0, 30_000.0, args.runs)
    road = sine_road(0.05, 1.0, rear_delay_s=rear_delay_s(8.85, 16.67))
    best_sim = best_rec = np.inf
    size = 0
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "runs.rrd")
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = simulate(masses, road, args.duration_s)
            t1 = time.perf_counter()
            record_runs(res, path, display_rate_hz=args.display_rate_hz)
            t2 = time.perf_counter()
            best_sim, best_rec = min(best_sim, t1 - t0), min(best_rec, t2 - t1)
            size = os.path.getsize(path)
    ratio = best_rec / best_sim
    report = {"runs": args.runs, "duration_s": args.duration_s,
              "display_rate_hz": args.display_rate_hz, "simulate_s": round(best_sim, 3),
              "record_s": round(best_rec, 3), "ratio": round(ratio, 3),
              "file_mb": round(size / 1e6, 1), "max_ratio": args.max_ratio,
              "cpu_count": os.cpu_count()}
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{args.runs} runs x {args.duration_s:g} s, display {args.display_rate_hz:g} Hz, "
              f"{os.cpu_count()} CPUs (best of {args.repeats})")
        print(f"  simulate     {best_sim:8.3f} s")
        print(f"  record .rrd  {best_rec:8.3f} s   ({size / 1e6:.1f} MB)")
        print(f"  ratio record / simulate = {ratio:.3f}  (limit {args.max_ratio:g})")
    return 0 if ratio <= args.max_ratio else 1


if __name__ == "__main__":
    raise SystemExit(main())
