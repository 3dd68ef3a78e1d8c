"""``busuq estimate``: bus mass from CAN / telematics logs (train, predict, fleet, table).

* ``train --logs DIR --out MODEL_DIR``: calibrate the pretrained model to one bus from its
  labelled road tests (CSV with ``mass_kg``).
* ``predict --csv F`` (or ``--logs DIR`` for a batch table): the mass of one log.
* ``fleet --logs DIR --out FILE``: telematics trips -> fleet mass distribution (busuq.uq
  JSON format, usable as ``--dist FILE``).
* ``table --logs DIR``: Table-2 analogue (true mass, DNN, RLS, errors) for labelled logs.
* ``simulate --out DIR``: simulated logs in the same CSV format (for trying the above).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

from busuq.atomic import atomic_open, atomic_path
from busuq.validation import check_count

METHOD_CHOICES = ("dnn", "rls", "ls", "paper-dnn")


def _atomic_write(path: Path, text: str) -> Path:
    with atomic_open(path) as fh:
        fh.write(text)
    return path


def _csv_files(folder: str, option: str = "--logs") -> list[Path]:
    d = Path(folder)
    if not d.is_dir():
        raise FileNotFoundError(f"{option} {folder}: not a directory")
    files = sorted(d.glob("*.csv"))
    if not files:
        raise ValueError(f"{option} {folder}: no *.csv log files found")
    return files


def _load(args):
    import torch

    from busuq.estimation.model_io import load_model

    torch.set_num_threads(max(1, min(2, getattr(args, "threads", 1))))
    return load_model(args.model)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "estimate",
        help="bus mass from CAN/telematics logs",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    es = p.add_subparsers(dest="estimate_command", required=True, parser_class=type(p))

    def common(q, logs_required: bool = True):
        q.add_argument(
            "--model",
            default=None,
            help="model directory (default: the pretrained model in assets/)",
        )
        q.add_argument("--threads", type=int, default=1, help="torch CPU threads, 1-2 (default 1)")
        if logs_required:
            q.add_argument("--logs", required=True, help="folder of *.csv logs")

    t = es.add_parser("train", help="calibrate a model to one bus from labelled road tests")
    common(t)
    t.add_argument("--out", required=True, help="model directory to write")
    t.add_argument("--seed", type=int, default=0, help="seed of crops and fine-tuning (default 0)")
    t.add_argument("--crops", type=int, default=4, help="random crops per log (default 4)")
    t.add_argument("--epochs", type=int, default=60, help="fine-tuning epochs (default 60)")
    t.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    t.add_argument("--json", action="store_true", help="print the training report as JSON")
    t.set_defaults(func=run_train)

    pr = es.add_parser("predict", help="estimate the mass of one log (or a folder of logs)")
    common(pr, logs_required=False)
    src = pr.add_mutually_exclusive_group(required=True)
    src.add_argument("--csv", help="one log file")
    src.add_argument("--logs", help="folder of logs: one row per log")
    pr.add_argument(
        "--method",
        choices=METHOD_CHOICES,
        default=None,
        help="estimator (default: the model's default method)",
    )
    pr.add_argument(
        "--timeline", action="store_true", help="also give the estimate per stop-to-stop segment"
    )
    pr.add_argument("--out", default=None, help="batch mode: write the table (.csv or .json)")
    pr.add_argument("--json", action="store_true", help="print one JSON object")
    pr.set_defaults(func=run_predict)

    fl = es.add_parser("fleet", help="telematics trips -> fleet mass distribution file")
    common(fl)
    fl.add_argument("--out", required=True, help="distribution JSON file (busuq.uq format)")
    fl.add_argument("--method", choices=METHOD_CHOICES, default=None, help="trip estimator")
    fl.add_argument(
        "--samples",
        choices=("segment", "trip"),
        default="segment",
        help="fit the distribution to stop-segment (default) or trip masses",
    )
    fl.add_argument(
        "--main",
        choices=("skewnorm", "normal", "kde"),
        default="skewnorm",
        help="main distribution of the file (default skewnorm)",
    )
    fl.add_argument("--plot", default=None, help="write a Figure-9-style PNG")
    fl.add_argument("--json", action="store_true", help="print a JSON summary")
    fl.set_defaults(func=run_fleet)

    sm = es.add_parser("simulate", help="write simulated CAN/telematics logs (CSV) to a folder")
    sm.add_argument("--out", required=True, help="folder to write the logs to")
    sm.add_argument(
        "--kind",
        choices=("road", "telematics"),
        default="road",
        help="10 Hz labelled road tests or 1 Hz telematics trips (default road)",
    )
    sm.add_argument("--n", type=int, default=15, help="number of logs (default 15)")
    sm.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    sm.add_argument(
        "--bus-seed",
        type=int,
        default=None,
        help="one fixed real bus drawn with this seed (default: a new bus per log)",
    )
    sm.add_argument("--nominal", action="store_true", help="nominal-spec buses and conditions")
    sm.add_argument(
        "--duration-s",
        type=float,
        default=None,
        help="log length, s (default 1800 road, 2700 telematics)",
    )
    sm.add_argument(
        "--loadings",
        action="store_true",
        help="road: masses evenly from 12,000 to 20,000 kg (the paper's protocol)",
    )
    sm.set_defaults(func=run_simulate)

    tb = es.add_parser("table", help="Table-2 analogue for labelled logs")
    common(tb)
    tb.add_argument(
        "--methods", default="dnn,rls", help="comma-separated methods (default dnn,rls)"
    )
    tb.add_argument("--out", default=None, help="write the Markdown table to this file")
    tb.add_argument("--json", action="store_true", help="print the table as JSON")
    tb.set_defaults(func=run_table)


def run_train(args: argparse.Namespace) -> int:
    from busuq.estimation.calibrate import calibrate
    from busuq.estimation.logs import read_log
    from busuq.estimation.model_io import save_model

    logs = [read_log(f) for f in _csv_files(args.logs)]
    check_count("--crops", args.crops, 0)
    check_count("--epochs", args.epochs, 0)
    model = _load(args)
    new = calibrate(
        model,
        logs,
        crops_per_log=args.crops,
        seed=args.seed,
        progress=not args.no_progress,
        fine_tune_epochs=args.epochs,
    )
    save_model(new, args.out)
    if args.json:
        print(json.dumps({"out": str(args.out), "report": new.report}, default=float))
    else:
        ins = new.report["in_sample"]
        print(
            f"wrote {args.out} ({len(logs)} logs, {new.report['seconds']:.0f} s); in-sample mean "
            "|error|: " + ", ".join(f"{m} {v['mean_abs_pct']:.2f} %" for m, v in ins.items())
        )
    return 0


def _timeline(model, log, method):
    from busuq.estimation.fleet import trip_estimate

    return trip_estimate(model, log, method)


def run_predict(args: argparse.Namespace) -> int:
    from busuq.estimation.logs import preprocess, read_log

    model = _load(args)
    files = [Path(args.csv)] if args.csv else _csv_files(args.logs)
    if args.csv and not files[0].is_file():
        raise FileNotFoundError(f"--csv {args.csv}: no such file")
    rows = []
    for f in files:
        log = read_log(f)
        prep = preprocess(log, model.spec)
        est = model.predict(prep, args.method)
        row = est.to_dict()
        row["source"] = str(f)
        row["mass_label_kg"] = log.mass_kg
        if args.timeline:
            tl = _timeline(model, prep, args.method)
            row["timeline"] = tl["segments"]
            row["time_weighted_kg"] = tl["time_weighted_kg"]
        rows.append(row)
    if args.csv:
        row = rows[0]
        if args.json:
            print(json.dumps(row))
        else:
            print(
                f"{row['source']}: {row['mass_kg']:,.0f} kg +- {row['uncertainty_kg']:,.0f} kg "
                f"({row['method']}, {row['valid_s']:.0f} s valid)"
            )
        return 0
    if args.out:
        out = Path(args.out)
        if out.suffix == ".json":
            _atomic_write(out, json.dumps({"rows": rows}, indent=1))
        else:
            buf = io.StringIO()
            keys = ["source", "mass_kg", "uncertainty_kg", "method", "valid_s", "mass_label_kg"]
            w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
            _atomic_write(out, buf.getvalue())
    if args.json:
        print(json.dumps({"rows": rows}))
    else:
        for r in rows:
            print(f"{r['source']}: {r['mass_kg']:,.0f} kg +- {r['uncertainty_kg']:,.0f} kg")
    return 0


def run_table(args: argparse.Namespace) -> int:
    from busuq.estimation.evaluate import table2, table2_markdown
    from busuq.estimation.logs import read_log

    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    for m in methods:
        if m not in METHOD_CHOICES:
            raise ValueError(f"--methods: {m!r} is not one of {METHOD_CHOICES}")
    logs = [read_log(f) for f in _csv_files(args.logs)]
    for lg in logs:
        if lg.mass_kg is None:
            raise ValueError(
                f"{lg.source}: row 1, column mass_kg, value missing: the table needs labelled logs"
            )
    model = _load(args)
    tab = table2(model, logs, methods)
    md = table2_markdown(tab)
    if args.out:
        _atomic_write(Path(args.out), md + "\n")
    if args.json:
        tab["markdown"] = md
        print(json.dumps(tab))
    else:
        print(md)
    return 0


def run_fleet(args: argparse.Namespace) -> int:
    import numpy as np

    import busuq.uq as uq
    from busuq.estimation.fleet import trip_estimate
    from busuq.estimation.logs import read_log

    files = _csv_files(args.logs)
    model = _load(args)
    trips, seg_m = [], []
    for f in files:
        tr = trip_estimate(model, read_log(f), args.method)
        tr["source"] = str(f)
        trips.append(tr)
        seg_m.extend(s["mass_kg"] for s in tr["segments"])
    trip_m = np.array([t["time_weighted_kg"] for t in trips])
    samples = np.array(seg_m) if args.samples == "segment" else trip_m
    if samples.size < 5:
        raise ValueError(
            f"--logs {args.logs}: only {samples.size} {args.samples} estimates, "
            "at least 5 needed to fit a distribution"
        )
    fits, gof = {}, {}
    for kind in ("normal", "skewnorm", "kde", "histogram"):
        fits[kind] = uq.fit_distribution(samples, kind)
        gof[kind] = uq.goodness_of_fit(fits[kind], samples)
    main = fits[args.main]
    alternatives = {k: v for k, v in fits.items() if k != args.main}
    extra = {
        "source": "busuq estimate fleet",
        "logs": str(args.logs),
        "n_trips": len(trips),
        "n_segments": len(seg_m),
        "samples": args.samples,
        "method": trips[0]["method"],
        "model": str(args.model or "pretrained"),
        "goodness_of_fit": gof,
        "trip_masses_kg": trip_m.tolist(),
    }
    main.provenance = (
        f"busuq estimate fleet: {args.samples} masses of {len(trips)} telematics "
        f"trips in {args.logs}, {trips[0]['method']} estimator"
    )
    out = uq.save_distribution(
        main, args.out, alternatives=alternatives, extra=extra, goodness_of_fit=gof[args.main]
    )
    if args.plot:
        _plot(samples, fits, Path(args.plot))
    summary = {
        "out": str(out),
        "n_trips": len(trips),
        "n_segments": len(seg_m),
        "mean_kg": float(samples.mean()),
        "std_kg": float(samples.std(ddof=1)),
        "goodness_of_fit": gof,
    }
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        print(
            f"wrote {out}: {samples.size} {args.samples} masses, mean {samples.mean():,.0f} kg, "
            f"std {samples.std(ddof=1):,.0f} kg",
            file=sys.stdout,
        )
    return 0


def _plot(samples, fits, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.hist(samples, bins="auto", density=True, alpha=0.4, color="0.5", label="estimated masses")
    x = np.linspace(samples.min() - 500, samples.max() + 500, 400)
    for kind, style in (("normal", "--"), ("skewnorm", "-"), ("kde", ":")):
        ax.plot(x, fits[kind].pdf(x), style, label=kind)
    ax.set_xlabel("total mass (kg)")
    ax.set_ylabel("probability density (1/kg)")
    ax.legend()
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        plt.close(fig)


def run_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from busuq.estimation.bus import BusVariation
    from busuq.estimation.evaluate import simulate_fleet
    from busuq.estimation.logs import write_log

    check_count("--n", args.n, 1, 10_000)
    bus = None
    if args.bus_seed is not None:
        bus = BusVariation.sample(np.random.default_rng(args.bus_seed))
    masses = np.linspace(12_000.0, 20_000.0, args.n) if args.loadings else None
    logs = simulate_fleet(
        args.seed,
        args.n,
        mode=args.kind,
        vary=not args.nominal,
        duration_s=args.duration_s,
        variation=bus,
        masses_kg=masses,
    )
    out = Path(args.out)
    for i, lg in enumerate(logs):
        write_log(lg, out / f"{args.kind}-{args.seed}-{i:04d}.csv", with_mass=args.kind == "road")
    print(f"wrote {len(logs)} {args.kind} logs to {out}" + (f" (bus {bus})" if bus else ""))
    return 0
