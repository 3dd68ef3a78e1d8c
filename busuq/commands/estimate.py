"""``busuq estimate``: bus mass from CAN / telematics logs (train, predict, fleet, table).

* ``train --logs DIR --out MODEL_DIR``: calibrate the pretrained model to one bus from its
  labelled road tests (CSV with ``mass_kg``).
* ``predict --csv F`` (or ``--logs DIR`` for a batch table): the mass of one log.
* ``fleet --logs DIR --out FILE``: telematics trips -> the distribution of the mass over
  driving time on the bus's physical range, fitted to the true masses behind the noisy
  segment estimates (busuq.uq JSON format, usable as ``--dist FILE``).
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

from busuq.commands._common import add_mass_range_argument
from busuq.utils.atomic import atomic_path, write_text
from busuq.utils.validation import check_count

METHOD_CHOICES = ("dnn", "rls", "ls", "paper-dnn")
#: Families of ``busuq estimate fleet --main`` (busuq.uq.fit_deconvolved kinds).
FLEET_KINDS = (
    "histogram",
    "bounded_kde",
    "truncated_skewnorm",
    "histogram+atom",
    "bounded_kde+atom",
    "truncated_skewnorm+atom",
)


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

    fl = es.add_parser(
        "fleet",
        help="telematics trips -> fleet mass distribution file (time-weighted, deconvolved)",
        description="Estimate every stop-to-stop segment of every trip (mass and its error), "
        "then fit the distribution of the true mass over driving time on the bus's physical "
        "range (empty to fully laden) by maximum marginal likelihood, and write it with the "
        "other fitted families and their criterion values. Calibrate first (busuq estimate "
        "train on the bus's weighed road tests) and pass --model.",
    )
    common(fl)
    fl.add_argument("--out", required=True, help="distribution JSON file (busuq.uq format)")
    fl.add_argument("--method", choices=METHOD_CHOICES, default=None, help="trip estimator")
    fl.add_argument(
        "--samples",
        choices=("time", "segment", "trip"),
        default="time",
        help="time (default): the mass over driving time (segments weighted by driving "
        "time); segment: every stop segment once; trip: every trip's mean once",
    )
    fl.add_argument(
        "--main",
        choices=("auto", *FLEET_KINDS),
        default="auto",
        help="main distribution of the file (default auto: the best by cross-validated "
        "marginal likelihood)",
    )
    add_mass_range_argument(fl, "the support of the distribution; default: the Table 1 "
                                "bus's empty to fully laden mass")
    fl.add_argument(
        "--no-atom", action="store_true", help="no point mass at the empty mass in any family"
    )
    fl.add_argument("--seed", type=int, default=0, help="seed of the cross-validation folds")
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
            write_text(out, json.dumps({"rows": rows}, indent=1))
        else:
            buf = io.StringIO()
            keys = ["source", "mass_kg", "uncertainty_kg", "method", "valid_s", "mass_label_kg"]
            w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
            write_text(out, buf.getvalue())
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
        write_text(Path(args.out), md + "\n")
    if args.json:
        tab["markdown"] = md
        print(json.dumps(tab))
    else:
        print(md)
    return 0


def run_fleet(args: argparse.Namespace) -> int:
    import busuq.uq as uq
    from busuq.commands._common import parse_mass_range
    from busuq.envs.mass_range import physical_mass_range
    from busuq.estimation.fleet import trip_estimate
    from busuq.estimation.logs import read_log
    from busuq.studies.fleet_distribution import fit_fleet_distribution, quantile_summary

    mass_range = parse_mass_range(args.mass_range) or physical_mass_range()
    main_kind = None if args.main == "auto" else args.main
    if args.no_atom and main_kind and main_kind.endswith("+atom"):
        raise ValueError(f"--main {main_kind} needs the atom: drop --no-atom")
    files = _csv_files(args.logs)
    model = _load(args)
    calibrated = model.report.get("kind") == "calibrated"
    if not calibrated:
        print(
            "busuq estimate fleet: warning: the model is not calibrated to this bus "
            f"({model.report.get('kind', 'unknown')} model): on a bus that differs from the "
            "nominal spec its masses are off by the bus's torque gain (a few per cent); "
            "run busuq estimate train on its weighed road tests and pass --model",
            file=sys.stderr,
        )
    trips = []
    for f in files:
        tr = trip_estimate(model, read_log(f), args.method)
        tr["source"] = str(f)
        trips.append(tr)
    fd = fit_fleet_distribution(
        trips,
        mass_range,
        samples=args.samples,
        main=main_kind,
        atom=not args.no_atom,
        seed=args.seed,
    )
    for note in fd.notes:
        print(f"busuq estimate fleet: warning: {note}", file=sys.stderr)
    table = fd.result.table()
    main = fd.main
    n_segments = sum(len(t["segments"]) for t in trips)
    driving = float(sum(t["driving_s"] for t in trips))
    unreported = float(sum(t["unreported_driving_s"] for t in trips))
    what = {"time": "stop-segment masses weighted by driving time",
            "segment": "stop-segment masses, one weight each",
            "trip": "trip mean masses, one weight each"}[args.samples]
    main.name = main.name or "fleet"
    main.provenance = (
        f"busuq estimate fleet: {what} of {len(trips)} telematics trips in {args.logs} "
        f"({trips[0]['method']} estimator, {'calibrated' if calibrated else 'uncalibrated'} "
        f"model {args.model or 'pretrained'}); the distribution of the true masses on "
        f"[{mass_range[0]:g}, {mass_range[1]:g}] kg by maximum marginal likelihood "
        f"(deconvolution of the estimates' errors); family {fd.main_kind} "
        f"chosen by {fd.selected_by}."
    )
    alternatives = {k: f.distribution for k, f in fd.result.fits.items() if k != fd.main_kind}
    extra = {
        "source": "busuq estimate fleet",
        "logs": str(args.logs),
        "n_trips": len(trips),
        "n_segments": n_segments,
        "samples": args.samples,
        "method": trips[0]["method"],
        "model": str(args.model or "pretrained"),
        "calibrated": calibrated,
        "mass_range_kg": list(mass_range),
        "main_kind": fd.main_kind,
        "selected_by": fd.selected_by,
        "criterion": "cv_log_likelihood: held-out weighted marginal log-likelihood per unit "
        f"weight ({fd.result.folds}-fold); higher is better",
        "criteria": table,
        "measurements": fd.measurement_summary(),
        "driving_s": driving,
        "unreported_driving_s": unreported,
        "outside_range_estimates": fd.result.outside,
        "trip_masses_kg": [t["time_weighted_kg"] for t in trips],
        "main_summary": quantile_summary(main),
    }
    out = uq.save_distribution(
        main, args.out, alternatives=alternatives, extra=extra,
        goodness_of_fit=table[fd.main_kind],
    )
    if args.plot:
        _plot(fd, Path(args.plot))
    summ = quantile_summary(main)
    summary = {
        "out": str(out),
        "n_trips": len(trips),
        "n_segments": n_segments,
        "samples": args.samples,
        "main_kind": fd.main_kind,
        "selected_by": fd.selected_by,
        "calibrated": calibrated,
        "mass_range_kg": list(mass_range),
        **summ,
        "atom_probability": float(sum(p for _, p in main.atoms)),
        "measurements": fd.measurement_summary(),
        "criteria": {k: v["cv_log_likelihood"] for k, v in table.items()},
    }
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        print(
            f"wrote {out}: {fd.main_kind} ({fd.selected_by}) of {fd.x_kg.size} "
            f"{args.samples} masses from {len(trips)} trips: mean {summ['mean_kg']:,.0f} kg, "
            f"std {summ['std_kg']:,.0f} kg, 1 % / 99 % quantiles {summ['q01_kg']:,.0f} / "
            f"{summ['q99_kg']:,.0f} kg, support [{mass_range[0]:,.0f}, {mass_range[1]:,.0f}] kg"
        )
        for k, v in sorted(table.items(), key=lambda kv: -kv[1]["cv_log_likelihood"]):
            print(f"  {k:<24} cv log-likelihood {v['cv_log_likelihood']:.5f}  "
                  f"KS p {v['ks_pvalue']:.3g}")
    return 0


def _plot(fd, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    lo, hi = fd.mass_range_kg
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.hist(fd.x_kg, bins=np.histogram_bin_edges(fd.x_kg, "auto"), weights=fd.weights,
            density=True, alpha=0.35, color="0.5",
            label=f"estimated masses ({fd.samples})")
    x = np.linspace(lo, hi, 600)
    for kind, f in fd.result.fits.items():
        if kind.endswith("+atom") and not f.distribution.atoms:
            continue
        style = "-" if kind == fd.main_kind else ":"
        ax.plot(x, f.distribution.pdf(x), style, lw=2 if kind == fd.main_kind else 1,
                label=kind + (" (main)" if kind == fd.main_kind else ""))
    for v, p in fd.main.atoms:
        ax.axvline(v, color="k", lw=1)
        ax.annotate(f"{p:.1%} at {v:,.0f} kg", (v, ax.get_ylim()[1] * 0.9), xytext=(5, 0),
                    textcoords="offset points", fontsize=8)
    ax.set_xlabel("total mass (kg)")
    ax.set_ylabel("probability density (1/kg)")
    ax.legend(fontsize=8)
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
