"""ISO 8608 roads: how close the synthesis is to the class PSD, what the interpolation loses,
and what the synthesis costs (ratios against one-at-a-time, measured in the same run).

Accuracy (deterministic, seeded):

- Welch PSD of each track (left, right) of a 12 km class A and class D profile over the
  octave bands 0.011-2.83 cycles/m, divided by G_d(n): min and max over the bands (what
  ``tests/envs/test_roads.py -k welch`` checks to 10 %);
- linear interpolation between grid points: the amplitude transfer at the top road
  frequency n_max (closed form sinc^2(n_max dx), and measured on a road of only the top
  band) and the off-grid mean-square loss of a full-band road.

Speed (wall clock; a shared 2-core machine: compare the ratios, not the times): the 64
roads of one vector-env reset (1,000 m at 4 cm, two tracks) synthesised one at a time, in
one batch on one thread and on two threads; and ``heights`` of 300 s at 1 ms.

    python benchmarks/bench_roads.py [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from scipy import signal

from busuq.envs import roads as R


def welch_ratio_ranges(seed: int = 21) -> dict[str, dict[str, list[float]]]:
    """Per class and track: [min, max] over octave bands of mean Welch PSD / mean G_d."""
    out: dict[str, dict[str, list[float]]] = {}
    edges = 0.011 * 2.0 ** np.arange(0, 9)
    edges = np.append(edges[edges < 2.83], 2.83)
    for iso_class in ("A", "D"):
        road = R.iso8608_road(iso_class, length_m=12000.0, seed=seed, ramp_length_m=0.0)
        z = road.profile(np.arange(road.n_grid) * road.dx_m)
        gd0 = R.ISO8608_GD_N0_M3[iso_class]
        out[iso_class] = {}
        for trk, name in enumerate(("left", "right")):
            n, g = signal.welch(z[:, trk], fs=1.0 / road.dx_m, nperseg=2**18)
            ratios = []
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                sel = (n >= lo) & (n < hi)
                ratios.append(float(np.mean(g[sel]) / np.mean(gd0 * (n[sel] / 0.1) ** -2.0)))
            out[iso_class][name] = [min(ratios), max(ratios)]
    return out


def _exact_off_grid_mean_square(road: R.Iso8608Road) -> float:
    """Mean square of the interpolated profile over a whole period, both tracks (exact).

    On each grid cell the interpolant is linear, its square quadratic: the two-point Gauss
    rule in the cell (offsets 1/2 -+ 1/(2 sqrt 3) of dx) integrates it exactly.
    """
    k = np.arange(road.n_grid)
    u = np.array([0.5 - 0.5 / math.sqrt(3.0), 0.5 + 0.5 / math.sqrt(3.0)])
    x = ((k[:, None] + u[None, :]) * road.dx_m).ravel()
    return float(np.mean(road.profile(x) ** 2))


def interpolation_loss(seed: int = 3) -> dict[str, float]:
    """What linear interpolation between the grid points does to the profile."""
    n_max = R.ISO8608_BAND_CPM[1]
    top = R.iso8608_road("A", band_cpm=(0.999 * n_max, n_max), length_m=20000.0, seed=seed,
                         ramp_length_m=0.0)
    theta = 2 * math.pi * n_max * top.dx_m  # phase step between grid points at n_max
    full = R.iso8608_road("A", seed=seed, ramp_length_m=0.0)
    return {
        "dx_m": full.dx_m, "n_max_cpm": n_max,
        "samples_per_period_at_n_max": 1 / (n_max * full.dx_m),
        # the interpolant's Fourier component at n: sinc^2(n dx) of the true one
        "amplitude_transfer_at_n_max": float(np.sinc(n_max * full.dx_m) ** 2),
        # mean square of the interpolant of a sampled sinusoid / the sinusoid's:
        # (s_k^2 + s_k s_k+1 + s_k+1^2) / 3 averaged over k, i.e. (2 + cos theta) / 3
        "mean_square_ratio_at_n_max_closed_form": (2.0 + math.cos(theta)) / 3.0,
        "mean_square_ratio_at_n_max_measured": _exact_off_grid_mean_square(top) / top.rms_m**2,
        "mean_square_ratio_full_band_measured":
            _exact_off_grid_mean_square(full) / full.rms_m**2,
    }


def _best(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def synthesis_times(repeats: int) -> dict[str, float]:
    """64 env-reset roads: one at a time vs batched (1 and 2 threads), best of ``repeats``."""
    classes = ["A", "B", "C"] * 21 + ["A"]
    speeds = list(np.linspace(8.0, 20.0, 64))
    seeds = list(range(64))
    kw = {"wheelbase_m": R.PAPER_WHEELBASE_M, "length_m": 1000.0, "dx_m": 0.04,
          "ramp_length_m": 10.0}
    one = _best(lambda: [R.iso8608_road(c, speed_mps=v, seed=s, **kw)
                         for c, v, s in zip(classes, speeds, seeds, strict=True)], repeats)
    batch1 = _best(lambda: R.iso8608_roads(classes, speeds_mps=speeds, seeds=seeds, workers=1,
                                           **kw), repeats)
    batch2 = _best(lambda: R.iso8608_roads(classes, speeds_mps=speeds, seeds=seeds, workers=2,
                                           **kw), repeats)
    road = R.iso8608_road("A", seed=1)
    t = np.arange(0.0, 300.0, 1e-3)
    heights = _best(lambda: road.heights(t), repeats)
    build = _best(lambda: R.iso8608_road("A", seed=1), repeats)
    return {"one_at_a_time_s": one, "batched_1_thread_s": batch1, "batched_2_threads_s": batch2,
            "speedup_batched_1_thread": one / batch1, "speedup_batched_2_threads": one / batch2,
            "heights_300s_at_1ms_s": heights, "build_2000m_s": build}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    report = {"welch_psd_ratio": welch_ratio_ranges(), "interpolation": interpolation_loss(),
              "speed": synthesis_times(args.repeats)}
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print("ISO 8608 Welch PSD / G_d(n), octave bands 0.011-2.83 cycles/m, 12 km (seed 21):")
    for c, tracks in report["welch_psd_ratio"].items():
        print(f"  class {c}: " + ", ".join(f"{t} {lo:.3f}-{hi:.3f}" for t, (lo, hi)
                                           in tracks.items()))
    ip = report["interpolation"]
    print(f"linear interpolation, dx = {ip['dx_m'] * 1e3:.2f} mm "
          f"({ip['samples_per_period_at_n_max']:.1f} points per period at n_max = "
          f"{ip['n_max_cpm']} cycles/m):")
    print(f"  amplitude at n_max: x {ip['amplitude_transfer_at_n_max']:.5f} "
          f"(loss {100 * (1 - ip['amplitude_transfer_at_n_max']):.2f} %)")
    print(f"  mean square at n_max: x {ip['mean_square_ratio_at_n_max_measured']:.5f} measured,"
          f" x {ip['mean_square_ratio_at_n_max_closed_form']:.5f} closed form")
    print(f"  mean square of the full band: x {ip['mean_square_ratio_full_band_measured']:.6f}")
    sp = report["speed"]
    print("64 env-reset roads (1,000 m at 4 cm, two tracks), best of "
          f"{args.repeats} (shared machine):")
    print(f"  one at a time {1e3 * sp['one_at_a_time_s']:.0f} ms; batched, 1 thread "
          f"{1e3 * sp['batched_1_thread_s']:.0f} ms ({sp['speedup_batched_1_thread']:.2f}x); "
          f"2 threads {1e3 * sp['batched_2_threads_s']:.0f} ms "
          f"({sp['speedup_batched_2_threads']:.2f}x)")
    print(f"  heights of 300 s at 1 ms: {1e3 * sp['heights_300s_at_1ms_s']:.0f} ms; "
          f"build of a 2000 m class A road: {1e3 * sp['build_2000m_s']:.0f} ms")


if __name__ == "__main__":
    main()
