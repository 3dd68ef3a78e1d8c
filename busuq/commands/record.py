"""``busuq record``: simulate N sampled masses over a road and write one rerun recording.

Masses are drawn with ``busuq.uq.load_distribution(--dist).sample(N, default_rng(--seed))``,
simulated together (:func:`busuq.envs.simulate.simulate`) and written with
:func:`busuq.envs.recording.record_runs` (one entity subtree per run, the 3D bus, time
series decimated to ``--display-rate-hz``, a default blueprint). The ``.rrd`` is written to
a temporary file next to ``--out`` and renamed; bad input is reported before any work.
"""

from __future__ import annotations

import argparse
import math
import time

from busuq.commands._common import (
    add_mass_range_argument,
    add_params_arguments,
    add_road_arguments,
    check_writable,
    emit_json,
    params_from_args,
    parse_mass_range,
    positive,
    road_from_args,
    speed_from_args,
)
from busuq.utils.validation import check_count


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="simulate sampled masses and write a rerun recording",
                       description=__doc__)
    p.add_argument("--dist", default="real",
                   help="mass distribution: real, ass1, ass2 or a busuq.distribution JSON "
                        "file (default real)")
    p.add_argument("--samples", type=int, default=10,
                   help="number of sampled masses (runs), >= 1 (default 10)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the mass draw (numpy default_rng) and of a random road "
                        "(default 0)")
    p.add_argument("--duration-s", type=float, default=5.0, help="simulated time, s (default 5)")
    add_road_arguments(p)
    add_params_arguments(p)
    g = p.add_argument_group("recording")
    g.add_argument("--out", required=True, help="the .rrd file to write")
    g.add_argument("--display-rate-hz", type=float, default=100.0,
                   help="recorded rate of series and 3D, Hz (default 100; 0 = every physics "
                        "step)")
    g.add_argument("--lane-spacing-m", type=float, default=3.5,
                   help="lateral distance between the runs' buses in 3D, m (0 overlays them; "
                        "default 3.5)")
    g.add_argument("--motion-scale", type=float, default=1.0,
                   help="factor on the displayed 3D displacements (default 1 = true scale)")
    add_mass_range_argument(g, "the ends of the mass colour scale; default: the sampled "
                               "min and max")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from busuq.envs.airspring import check_mass
    from busuq.envs.recording import record_runs
    from busuq.envs.simulate import simulate
    from busuq.uq import load_distribution

    # ---- validate everything before any work or any file
    check_count("--samples", args.samples)
    positive("--duration-s", args.duration_s, "s")
    if not (math.isfinite(args.display_rate_hz) and args.display_rate_hz >= 0):
        raise ValueError(f"--display-rate-hz={args.display_rate_hz!r} Hz must be >= 0 Hz")
    for name, value in (("--lane-spacing-m", args.lane_spacing_m),
                        ("--motion-scale", args.motion_scale)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name}={value!r} must be finite and >= 0")
    colour_range = parse_mass_range(args.mass_range)
    dist = load_distribution(args.dist)
    params = params_from_args(args)
    road = road_from_args(args, params)
    out = check_writable(args.out, "--out")

    masses = np.asarray(dist.sample(args.samples, np.random.default_rng(args.seed)), float)
    try:
        check_mass(masses, "sampled mass_kg")
    except ValueError as exc:
        raise ValueError(f"--dist {args.dist} --seed {args.seed}: {exc}") from None

    t0 = time.perf_counter()
    res = simulate(masses, road, args.duration_s, params=params)
    t1 = time.perf_counter()
    rate = None if args.display_rate_hz == 0 else args.display_rate_hz
    record_runs(res, out, params=params, display_rate_hz=rate,
                lane_spacing_m=args.lane_spacing_m, motion_scale=args.motion_scale,
                mass_range_kg=colour_range,
                speed_mps=speed_from_args(args) if args.road == "sine" else None,
                recording_name=f"busuq record --dist {args.dist} --samples {args.samples} "
                               f"--seed {args.seed}")
    t2 = time.perf_counter()
    report = {"out": str(out), "dist": str(args.dist), "samples": int(args.samples),
              "seed": int(args.seed), "mass_kg": [float(m) for m in masses],
              "duration_s": res.meta["duration_s"], "road": res.meta["road"],
              "display_rate_hz": rate, "simulate_s": round(t1 - t0, 3),
              "record_s": round(t2 - t1, 3)}
    if args.json:
        emit_json(report)
        return 0
    print(f"{args.samples} runs ({args.dist}, seed {args.seed}, masses {masses.min():.0f}-"
          f"{masses.max():.0f} kg), {res.meta['duration_s']:.3f} s on {road.describe()}: "
          f"simulated in {t1 - t0:.2f} s, recorded in {t2 - t1:.2f} s -> {out}")
    print(f"view it with: busuq play {out}")
    return 0
