"""Fleet mass distribution against the simulated time-weighted truth, and its goals.

    .venv/bin/python benchmarks/bench_fleet.py [--trips 400] [--duration-s 2700]
        [--scenarios unimodal,rush_hour,terminal] [--buses calibrated,nominal] [--json OUT]

For each bus and passenger-load scenario (:mod:`busuq.estimation.service`) it simulates one
bus's telematics trips, estimates every stop segment, fits the fleet distribution as
``busuq estimate fleet`` does (:func:`busuq.studies.fleet_distribution.fit_fleet_distribution`:
driving-time weights, the physical range 12,200-20,000 kg, deconvolution, family by
cross-validation) and compares its mean, std and 1/5/95/99 % quantiles with the truth: the
mass at every second the bus moves. Buses: ``calibrated`` (a non-nominal bus drawn from the
nuisance ranges, the pretrained model calibrated on its 15 simulated weighed road tests at
12,000-20,000 kg) and ``nominal`` (a nominal-spec bus and the pretrained model). Beside the
fit, two baselines measured on the same trips: the raw weighted segment estimates (no
deconvolution) and the ridge baseline (segments shrunk towards the trip mass, one weight
each, a skew normal fitted to them). Goal: mean within 0.3 %, std within 3 %, quantiles
within 1.5 %, no probability below the empty mass. Seeds 7000+ (none used in training).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch

from busuq import uq
from busuq.estimation.bus import BusVariation
from busuq.estimation.calibrate import calibrate
from busuq.estimation.evaluate import simulate_fleet
from busuq.estimation.fleet import trip_estimate
from busuq.estimation.logs import preprocess
from busuq.estimation.model_io import load_model
from busuq.estimation.service import SCENARIOS, simulate_service
from busuq.studies.fleet_distribution import (
    fit_fleet_distribution,
    quantile_summary,
    weighted_quantile_summary,
)

EMPTY_KG, LADEN_KG = 12_200.0, 20_000.0
STATS = ("mean_kg", "std_kg", "q01_kg", "q05_kg", "q95_kg", "q99_kg")
GOALS = {"mean_kg": 0.3, "std_kg": 3.0, "q01_kg": 1.5, "q05_kg": 1.5, "q95_kg": 1.5,
         "q99_kg": 1.5}


def _err(est: dict, truth: dict) -> dict:
    return {k: 100.0 * (est[k] / truth[k] - 1.0) for k in STATS}


def _row(label: str, err: dict, below: float | str) -> str:
    cells = " | ".join(f"{err[k]:+.2f}" for k in STATS)
    b = below if isinstance(below, str) else f"{below:.2g}"
    return f"| {label} | {cells} | {b} |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trips", type=int, default=400, help="trips per fleet (default 400)")
    ap.add_argument("--duration-s", type=float, default=2700.0,
                    help="trip length, s (default 2700)")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--buses", default="calibrated,nominal")
    ap.add_argument("--json", default=None, help="write all numbers to this JSON file")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.time()
    pretrained = load_model(None)
    results: dict = {"trips": args.trips, "duration_s": args.duration_s, "cases": {}}
    print(f"# fleet distribution vs time-weighted truth ({args.trips} trips of "
          f"{args.duration_s / 60:.0f} min per fleet)\n")
    print("errors in % of the truth; last column: probability below the empty mass\n")
    print("| case | mean | std | q01 | q05 | q95 | q99 | P(< empty) |")
    print("|---|---|---|---|---|---|---|---|")
    for b_i, bus_kind in enumerate(args.buses.split(",")):
        if bus_kind == "calibrated":
            bus = BusVariation.sample(np.random.default_rng(7000))
            train = simulate_fleet(7001, 15, mode="road", variation=bus,
                                   masses_kg=np.linspace(12_000.0, 20_000.0, 15))
            tc = time.time()
            model = calibrate(pretrained, train, seed=0)
            print(f"calibrated {bus} in {time.time() - tc:.0f} s", file=sys.stderr)
        elif bus_kind == "nominal":
            bus, model = BusVariation(), pretrained
        else:
            raise ValueError(f"--buses: {bus_kind!r} is not calibrated or nominal")
        for s_i, scen in enumerate(args.scenarios.split(",")):
            ts = time.time()
            fleet = simulate_service(scen, args.trips, 7100 + 10 * b_i + s_i, variation=bus,
                                     duration_s=args.duration_s, empty_kg=EMPTY_KG,
                                     laden_kg=LADEN_KG)
            t_sim = time.time() - ts
            truth = weighted_quantile_summary(fleet.driving_time_truth())
            allt = weighted_quantile_summary(np.concatenate(fleet.all_masses_kg))
            te = time.time()
            trips, ridged = [], []
            for lg in fleet.logs:
                prep = preprocess(lg, model.spec)
                trips.append(trip_estimate(model, prep))
                ridged.append(trip_estimate(model, prep, prior_std_kg=1500.0))
            t_est = time.time() - te
            tf = time.time()
            fd = fit_fleet_distribution(trips, (EMPTY_KG, LADEN_KG))
            t_fit = time.time() - tf
            est = quantile_summary(fd.main)
            below = float(fd.main.cdf(np.nextafter(EMPTY_KG, 0.0)))
            raw = weighted_quantile_summary(fd.x_kg, fd.weights)
            ridge_x = np.array([s["mass_kg"] for t in ridged for s in t["segments"]])
            ridge_fit = uq.fit_distribution(ridge_x, "skewnorm")
            ridge_est = quantile_summary(ridge_fit)
            case = f"{bus_kind} / {scen}"
            e_fit, e_raw, e_ridge = _err(est, truth), _err(raw, truth), _err(ridge_est, truth)
            print(_row(f"{case}: **{fd.main_kind}**", e_fit, below))
            print(_row(f"{case}: raw weighted estimates", e_raw,
                       float(np.sum(fd.weights[fd.x_kg < EMPTY_KG]) / fd.weights.sum())))
            print(_row(f"{case}: ridge baseline (ridge + skew normal)", e_ridge,
                       float(ridge_fit.cdf(EMPTY_KG))))
            ok = all(abs(e_fit[k]) <= g for k, g in GOALS.items()) and below == 0.0
            results["cases"][case] = {
                "truth_driving_time": truth, "truth_all_time": allt, "fit": est,
                "fit_kind": fd.main_kind, "fit_error_pct": e_fit, "below_empty": below,
                "raw_error_pct": e_raw, "ridge_error_pct": e_ridge,
                "criteria": fd.result.table(), "measurements": fd.measurement_summary(),
                "goal_met": ok, "seconds": {"simulate": t_sim, "estimate": t_est,
                                            "fit": t_fit},
                "empty_share_truth": float(np.mean(fleet.driving_time_truth() == EMPTY_KG)),
            }
            print(f"{case}: truth mean {truth['mean_kg']:,.0f} std {truth['std_kg']:,.0f} "
                  f"q01 {truth['q01_kg']:,.0f} q99 {truth['q99_kg']:,.0f} kg "
                  f"(all-time mean {allt['mean_kg']:,.0f} std {allt['std_kg']:,.0f}); "
                  f"{fd.x_kg.size} segments; goal {'met' if ok else 'MISSED'}; "
                  f"simulate {t_sim:.0f} s, estimate {t_est:.0f} s, fit {t_fit:.0f} s",
                  file=sys.stderr)
    results["seconds"] = time.time() - t0
    print(f"\ntotal {results['seconds']:.0f} s (2-core machine shared with other jobs)")
    if args.json:
        from busuq.utils.atomic import atomic_open

        with atomic_open(args.json) as fh:
            json.dump(results, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
