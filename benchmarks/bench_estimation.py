"""Mass-identification benchmark on a fresh simulated test fleet (seeds differ from training).

    .venv/bin/python benchmarks/bench_estimation.py [--quick] [--buses 3] [--json OUT]

Prints, for the pretrained model (``assets/estimation/pretrained``, trained on seeds
1000-1005) and for buses calibrated from 15 labelled road tests: mean / max |error| of the
paper DNN, busuq's DNN, the 4-parameter LS and the nominal-spec RLS baseline (forgetting
0.9995, mean after 300 s), plus an ablation of the DNN's ingredients. Test seeds: 5000+.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch

from busuq.estimation.bus import BusVariation
from busuq.estimation.calibrate import calibrate
from busuq.estimation.evaluate import error_stats, simulate_fleet
from busuq.estimation.fleet import trip_estimate
from busuq.estimation.logs import preprocess
from busuq.estimation.model_io import load_model
from busuq.estimation.physics import M_REF_KG

METHODS = ("paper-dnn", "dnn", "ls", "rls")
GOALS = {  # the estimator's accuracy goals: (mean, max) |error| in %
    "nominal road": (0.3, 0.9),
    "varying road": (1.8, 4.5),
    "calibrated road": (0.6, 1.5),
    "calibrated telematics": (1.2, None),
}


def _fmt(s: dict) -> str:
    return f"{s['mean_abs_pct']:5.2f} / {s['max_abs_pct']:5.2f}"


def evaluate(model, preps, methods=METHODS) -> dict:
    truth = np.array([p.label_kg for p in preps])
    return {
        m: error_stats(np.array([model.predict(p, m).mass_kg for p in preps]), truth)
        for m in methods
    }


def ablation(model, preps) -> dict:
    truth = np.array([p.label_kg for p in preps])
    f, m_ls = model.dnn.features(preps)
    single = type(model.dnn).from_config(model.dnn.get_config(), model.dnn.state_dict())
    single.members_ = single.members_[:1]
    return {
        "1-param LS (no offset, no sign split)": error_stats(m_ls * np.exp(f[:, 4]), truth),
        "2-param LS (offset, sign-pooled slope)": error_stats(m_ls * np.exp(f[:, 5]), truth),
        "4-param LS (offset + slope per torque sign)": error_stats(m_ls, truth),
        "DNN, 1 member": error_stats(single.predict_features(f, m_ls)[0], truth),
        f"DNN, {model.dnn.n_members}-member ensemble": error_stats(
            model.dnn.predict_features(f, m_ls)[0], truth
        ),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small fleets (smoke run)")
    ap.add_argument("--buses", type=int, default=3, help="calibrated buses (default 3)")
    ap.add_argument("--json", default=None, help="write all numbers to this JSON file")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    q = 0.2 if args.quick else 1.0
    n = lambda k: max(3, int(k * q))  # noqa: E731
    t0 = time.time()
    model = load_model(None)
    results: dict = {"methods": METHODS}
    print(
        f"# mass identification benchmark (pretrained: {model.report.get('n_logs')} training logs)"
    )
    print("errors are mean / max |relative error| in %\n")
    scen = {
        "nominal road": simulate_fleet(5000, n(30), mode="road", vary=False),
        "varying road": simulate_fleet(5001, n(60), mode="road"),
        "varying telematics": simulate_fleet(5002, n(40), mode="telematics"),
    }
    print("| scenario | " + " | ".join(METHODS) + " | goal |")
    print("|---|" + "---|" * (len(METHODS) + 1))
    abl = {}
    for name, logs in scen.items():
        preps = [preprocess(lg) for lg in logs]
        r = evaluate(model, preps)
        results[name] = r
        goal = GOALS.get(name)
        print(
            f"| {name} ({len(logs)}) | "
            + " | ".join(_fmt(r[m]) for m in METHODS)
            + (f" | {goal[0]} / {goal[1]} |" if goal else " | - |")
        )
        if name != "nominal road":
            abl[name] = ablation(model, preps)
            # the torque gain is unobservable without labels: what is left once it is known
            gains = np.array([lg.meta["variation"].torque_gain for lg in logs])
            truth = np.array([p.label_kg for p in preps])
            m_dnn = np.array([model.predict(p, "dnn").mass_kg for p in preps])
            results[name]["dnn / true torque gain (oracle)"] = error_stats(m_dnn / gains, truth)
            results[name]["torque-gain floor |gain - 1|"] = error_stats(gains, np.ones_like(gains))
    # calibrated buses
    cal_rows = {
        "calibrated road": {m: [] for m in METHODS},
        "calibrated telematics": {m: [] for m in METHODS + ("dnn+segments",)},
    }
    truth_acc = {"calibrated road": [], "calibrated telematics": []}
    cal_seconds = []
    seg_est: list[float] = []
    seg_true: list[float] = []
    for b in range(args.buses):
        rng = np.random.default_rng(6000 + b)
        bus = BusVariation.sample(rng)
        train = simulate_fleet(
            6100 + b, 15, mode="road", variation=bus, masses_kg=np.linspace(12_000.0, 20_000.0, 15)
        )
        tc = time.time()
        cal = calibrate(model, train, seed=b)
        cal_seconds.append(time.time() - tc)
        test_road = [
            preprocess(lg) for lg in simulate_fleet(6200 + b, n(15), mode="road", variation=bus)
        ]
        test_tel = simulate_fleet(6300 + b, n(30), mode="telematics", variation=bus)
        tel_preps = [preprocess(lg) for lg in test_tel]
        truth_acc["calibrated road"].extend(p.label_kg for p in test_road)
        truth_acc["calibrated telematics"].extend(p.label_kg for p in tel_preps)
        for m in METHODS:
            cal_rows["calibrated road"][m].extend(cal.predict(p, m).mass_kg for p in test_road)
            cal_rows["calibrated telematics"][m].extend(
                cal.predict(p, m).mass_kg for p in tel_preps
            )
        for p in tel_preps:
            tr = trip_estimate(cal, p, "dnn")
            cal_rows["calibrated telematics"]["dnn+segments"].append(tr["time_weighted_kg"])
            for sg in tr["segments"]:
                sel = (p.time_s >= sg["start_s"]) & (p.time_s < sg["end_s"])
                seg_est.append(sg["mass_kg"])
                seg_true.append(float(p.mass_timeline_kg[sel].mean()))
        print(
            f"\nbus {b}: {bus}, calibrated in {cal_seconds[-1]:.0f} s, dnn offset "
            f"{cal.dnn.offset_:+.4f}, rls scale {cal.rls.scale_:.4f}",
            file=sys.stderr,
        )
    for name, rows in cal_rows.items():
        truth = np.array(truth_acc[name])
        r = {m: error_stats(np.array(v), truth) for m, v in rows.items()}
        results[name] = r
        goal = GOALS[name]
        print(
            f"| {name} ({args.buses} buses, {truth.size}) | "
            + " | ".join(_fmt(r[m]) for m in METHODS)
            + f" | {goal[0]} / {goal[1] or '-'} |"
        )
    for name in ("varying road", "varying telematics"):
        for k in ("dnn / true torque gain (oracle)", "torque-gain floor |gain - 1|"):
            print(f"{name}, {k}: {_fmt(results[name][k])}")
    segs = error_stats(np.array(seg_est), np.array(seg_true))
    results["calibrated telematics stop segments"] = segs
    print(
        f"calibrated telematics, per stop segment ({segs['n']} segments, true mean mass of "
        f"the segment): {_fmt(segs)}"
    )
    seg = results["calibrated telematics"]["dnn+segments"]
    print(f"\ncalibrated telematics, dnn + time-weighted stop segments: {_fmt(seg)}")
    print(f"calibration time per bus (15 logs, 1 thread): {np.mean(cal_seconds):.0f} s")
    print("\n## ablation of the DNN (pretrained, uncalibrated)\n")
    names = list(next(iter(abl.values())))
    print("| variant | " + " | ".join(abl) + " |")
    print("|---|" + "---|" * len(abl))
    for v in names:
        print(f"| {v} | " + " | ".join(_fmt(abl[s][v]) for s in abl) + " |")
    results["ablation"] = abl
    results["calibration_seconds"] = cal_seconds
    results["seconds"] = time.time() - t0
    print(f"\ntotal {results['seconds']:.0f} s; reference mass for features {M_REF_KG:.0f} kg")
    if args.json:
        from busuq.utils.atomic import atomic_open

        with atomic_open(args.json) as fh:
            json.dump(results, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
