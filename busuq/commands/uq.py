"""``busuq uq run`` (MC/QMC/PCE, optional Dask campaign) and ``busuq uq paper``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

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
)
from busuq.utils.validation import check_count


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("uq", help="uncertainty propagation of the sprung mass",
                       description=__doc__)
    uqsub = p.add_subparsers(dest="uq_command", required=True, parser_class=type(p))

    r = uqsub.add_parser("run", help="propagate one mass distribution through the bus")
    r.add_argument("--dist", default="real",
                   help="real | ass1 | ass2 | a distribution JSON file (default real)")
    r.add_argument("--method", choices=("mc", "qmc", "pce"), default="mc",
                   help="Monte Carlo, Sobol QMC or polynomial chaos (default mc)")
    r.add_argument("--samples", type=int, default=1000,
                   help="MC/QMC samples, or PCE model evaluations (default 1000)")
    r.add_argument("--degree", type=int, default=None,
                   help="PCE total degree (default: quadrature from --samples; regression "
                        "the degree of least corrected leave-one-out error)")
    r.add_argument("--fit", choices=("quadrature", "regression"), default="quadrature",
                   help="PCE coefficients by Gauss quadrature or least squares on Sobol points")
    r.add_argument("--validation-samples", type=int, default=None,
                   help="PCE: independent model evaluations (masses drawn from --dist with "
                        "--seed) behind the reported validation_error, the relative "
                        "generalisation error estimate (default: 20 for quadrature; 0 for "
                        "regression = its corrected leave-one-out error)")
    r.add_argument("--sampler", choices=("inverse", "rejection"), default="inverse",
                   help="MC masses by inverse CDF or acceptance-rejection (default inverse)")
    r.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    r.add_argument("--duration-s", type=float, default=5.0, help="simulated time, s (default 5)")
    add_road_arguments(r)
    add_params_arguments(r)
    add_mass_range_argument(r, "truncate the distribution to it; default: as given")
    r.add_argument("--out", default=None,
                   help="folder for the time-series statistics (.npz, .json) and plots")
    r.add_argument("--rrd", default=None, help="also write a rerun recording of the samples")
    r.add_argument("--rrd-samples", type=int, default=20,
                   help="samples shown in the recording (default 20)")
    g = r.add_argument_group("campaign (chunked, resumable, optionally on Dask)")
    g.add_argument("--campaign-dir", default=None,
                   help="write one .npz per chunk here; required for --workers/--scheduler")
    g.add_argument("--workers", type=int, default=None,
                   help="run chunks on a local Dask cluster with N worker processes")
    g.add_argument("--scheduler", default=None, help="an existing Dask scheduler tcp://host:port")
    g.add_argument("--chunk-size", type=int, default=200, help="samples per chunk (default 200)")
    g.add_argument("--resume", action="store_true", help="skip chunks already on disk")
    g.add_argument("--record-every", type=int, default=10,
                   help="campaigns store the responses every N physics steps (default 10, as "
                        "float32); 1 stores every step in float64, and the statistics then "
                        "equal the same run without --campaign-dir bit for bit")
    g.add_argument("--road-per-sample", action="store_true",
                   help="a random road (iso8608, paper-noise) of its own for every sample")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=run_run)

    sb = uqsub.add_parser("sobol", help="Sobol indices: mass, damping, tyre stiffness, "
                                        "air-spring pressure")
    sb.add_argument("--dist", default="real",
                    help="mass distribution: real | ass1 | ass2 | FILE (default real)")
    sb.add_argument("--samples", type=int, default=200,
                    help="model evaluations of the regression PCE (default 200)")
    sb.add_argument("--degree", type=int, default=None,
                    help="PCE total degree (default: the degree of least corrected "
                         "leave-one-out error)")
    sb.add_argument("--cv-damping", type=float, default=0.10,
                    help="coefficient of variation of the damper coefficient (default 0.10)")
    sb.add_argument("--cv-tyre", type=float, default=0.05,
                    help="coefficient of variation of the tyre stiffness (default 0.05)")
    sb.add_argument("--cv-pressure", type=float, default=0.05,
                    help="coefficient of variation of the air springs' free pressure "
                         "(default 0.05)")
    sb.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    sb.add_argument("--duration-s", type=float, default=5.0, help="simulated time, s")
    add_road_arguments(sb)
    add_params_arguments(sb)
    add_mass_range_argument(sb, "truncate the mass distribution to it; default: as given")
    sb.add_argument("--no-progress", action="store_true", help="no progress bar")
    sb.add_argument("--json", action="store_true", help="print one JSON object")
    sb.set_defaults(func=run_sobol)

    pp = uqsub.add_parser("paper", help="the paper's whole study: Real vs Ass1 vs Ass2")
    pp.add_argument("--out", required=True, help="output folder (figures, JSON, report.md)")
    pp.add_argument("--samples", type=int, default=500,
                    help="rejection-sampled masses per distribution for the bundles (default 500)")
    pp.add_argument("--pce-evaluations", type=int, default=20,
                    help="PCE model evaluations per distribution for Table 4 (default 20)")
    pp.add_argument("--seed", type=int, default=2023, help="seed (default 2023)")
    add_params_arguments(pp)
    add_mass_range_argument(pp, "truncate all three distributions to it; default: as given, "
                                "as the paper did")
    pp.add_argument("--no-progress", action="store_true", help="no progress bar")
    pp.add_argument("--json", action="store_true", help="print the summary JSON")
    pp.set_defaults(func=run_paper)


def _validate_run(args: argparse.Namespace) -> None:
    positive("--duration-s", args.duration_s, "s")
    check_count("--samples", args.samples, lo=1)
    if args.degree is not None:
        check_count("--degree", args.degree, lo=0)
    if args.validation_samples is not None and args.method != "pce":
        raise ValueError("--validation-samples is for --method pce")
    campaign = args.workers is not None or args.scheduler or args.campaign_dir
    if campaign and args.method == "pce":
        raise ValueError("--method pce needs only a few evaluations: run it without "
                         "--campaign-dir/--workers/--scheduler")
    if (args.workers is not None or args.scheduler) and not args.campaign_dir:
        raise ValueError("--workers/--scheduler need --campaign-dir DIR (chunks are written "
                         "there)")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers={args.workers} must be >= 1")
    if args.chunk_size < 1:
        raise ValueError(f"--chunk-size={args.chunk_size} must be >= 1")
    if args.record_every < 1:
        raise ValueError(f"--record-every={args.record_every} must be >= 1")
    if args.road_per_sample and args.road not in ("iso8608", "paper-noise"):
        raise ValueError("--road-per-sample needs a random road (--road iso8608 or paper-noise)")


def run_run(args: argparse.Namespace) -> int:
    from busuq import uq
    from busuq.studies.uq_study import run_uq

    _validate_run(args)
    uq.load_distribution(args.dist)  # an unknown name fails before any work
    params = params_from_args(args)
    road = road_from_args(args, params)
    out_dir = Path(args.out) if args.out else None
    if out_dir:
        check_writable(out_dir / "summary.json", "--out")
    if args.rrd:
        check_writable(args.rrd, "--rrd")
    if args.campaign_dir:
        from busuq.studies.uq_study import run_campaign_study

        summary = run_campaign_study(
            args.dist, args.method, args.samples, seed=args.seed, road=road,
            duration_s=args.duration_s, params=params, campaign_dir=args.campaign_dir,
            chunk_size=args.chunk_size, workers=args.workers, scheduler=args.scheduler,
            resume=args.resume, record_every=args.record_every,
            road_per_sample=args.road_per_sample,
            mass_range_kg=parse_mass_range(args.mass_range), progress=not args.no_progress)
    else:
        res = run_uq(args.dist, args.method, args.samples, seed=args.seed, road=road,
                     duration_s=args.duration_s, params=params, degree=args.degree,
                     sampler=args.sampler, fit=args.fit, progress=not args.no_progress,
                     n_validation=args.validation_samples,
                     mass_range_kg=parse_mass_range(args.mass_range, params=params))
        summary = res.summary
        if out_dir:
            summary["files"] = write_run_outputs(res, out_dir)
        if args.rrd:
            summary["rrd"] = _record(res, args, params, road)
    if args.json:
        emit_json(summary)
    else:
        _print_summary(summary)
    return 0


def _print_summary(summary: dict) -> None:
    m = summary["mass_kg"]
    print(f"{summary['dist']} ({summary['method']}, {summary['n_evaluations']} evaluations): "
          f"mass mean {m['mean']:.0f} kg, std {m['std']:.0f} kg")
    if "outside_physical_range_probability" in m:
        lo, hi = m["physical_range_kg"]
        cut = (f"; truncated to {m['mass_range_kg'][0]:g}-{m['mass_range_kg'][1]:g} kg"
               if m.get("mass_range_kg") else "; propagated as given")
        print(f"probability outside the bus's physical range {lo:g}-{hi:g} kg: "
              f"{m['outside_physical_range_probability']:.4f}{cut}")
    print(f"{'response (FL corner)':<22} {'MVR max|mean|':>15} {'at s':>7} {'MMR max var':>15}"
          f" {'at s':>7}")
    for name, r in summary["responses"].items():
        print(f"{name:<22} {r['max_abs_mean']:>15.6g} {r['t_max_abs_mean_s']:>7.3f}"
              f" {r['max_var']:>15.6g} {r['t_max_var_s']:>7.3f}")
    if "pce" in summary:
        p = summary["pce"]
        how = (f"{p['n_validation']} independent evaluations" if p["n_validation"]
               else "corrected leave-one-out")
        print(f"PCE degree {p['degree']} ({p['fit']}, {p['n_fit_evaluations']} evaluations); "
              f"validation error (relative generalisation error estimate, {how}): "
              + ", ".join(f"{k} {v:.2g}" for k, v in p["validation_error"].items()))


def write_run_outputs(res, out_dir: Path) -> dict[str, str]:
    """Statistics (.npz), summary (.json) and an envelope plot of a :func:`run_uq` result."""
    from busuq.studies.uq_study import RESPONSES
    from busuq.utils.atomic import atomic_open, write_json

    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = {"time_s": res.time_s, "mass_kg": res.masses_kg, "mean": res.mean,
              "variance": res.variance, "responses": np.array(list(RESPONSES))}
    if res.outputs is not None:
        q = np.quantile(res.outputs, [0.05, 0.5, 0.95], axis=0)
        arrays["quantiles_05_50_95"] = q
    with atomic_open(out_dir / "statistics.npz", "wb") as fh:
        np.savez_compressed(fh, **arrays)
    write_json(out_dir / "summary.json", res.summary)
    from busuq.studies.paper_study import plot_envelopes

    plot_envelopes({res.summary["dist"]: res}, out_dir / "envelopes.png")
    return {"statistics": str(out_dir / "statistics.npz"),
            "summary": str(out_dir / "summary.json"),
            "plot": str(out_dir / "envelopes.png")}


def _record(res, args, params, road) -> str:
    from busuq.envs.recording import record_runs
    from busuq.envs.simulate import simulate

    k = min(args.rrd_samples, len(res.masses_kg))
    if k < 1:
        raise ValueError(f"--rrd-samples={args.rrd_samples} must be >= 1")
    idx = np.linspace(0, len(res.masses_kg) - 1, k).round().astype(int)
    sim = simulate(res.masses_kg[idx], road, args.duration_s, params=params)
    record_runs(sim, args.rrd, params=params)
    return str(args.rrd)


def run_sobol(args: argparse.Namespace) -> int:
    from busuq import uq
    from busuq.studies.uq_study import run_sobol

    positive("--duration-s", args.duration_s, "s")
    check_count("--samples", args.samples, lo=10)
    uq.load_distribution(args.dist)
    params = params_from_args(args)
    road = road_from_args(args, params)
    out = run_sobol(args.dist, args.samples, seed=args.seed, road=road,
                    duration_s=args.duration_s, params=params, degree=args.degree,
                    cv={"damping_n_s_per_m": args.cv_damping,
                        "tyre_stiffness_n_per_m": args.cv_tyre,
                        "free_pressure_pa": args.cv_pressure},
                    progress=not args.no_progress,
                    mass_range_kg=parse_mass_range(args.mass_range, params=params))
    if args.json:
        emit_json(out)
        return 0
    print(f"Sobol indices ({out['n_evaluations']} evaluations, PCE degree {out['degree']}), "
          "aggregated over time (variance-weighted): first-order / total")
    names = list(out["inputs"])
    print(f"{'response (FL)':<16}" + "".join(f"{n:>26}" for n in names))
    for resp, r in out["responses"].items():
        cells = "".join(f"{r['first_order_aggregated'][n]:>15.3f} / "
                        f"{r['total_aggregated'][n]:<8.3f}" for n in names)
        print(f"{resp:<16}{cells}")
    return 0


def run_paper(args: argparse.Namespace) -> int:
    from busuq.studies.paper_study import run_paper_study

    if args.samples < 2:
        raise ValueError(f"--samples={args.samples} must be >= 2")
    if args.pce_evaluations < 2:
        raise ValueError(f"--pce-evaluations={args.pce_evaluations} must be >= 2")
    out = Path(args.out)
    check_writable(out / "report.md", "--out")
    params = params_from_args(args)
    summary = run_paper_study(out, params=params, samples=args.samples,
                              pce_evaluations=args.pce_evaluations, seed=args.seed,
                              progress=not args.no_progress,
                              mass_range_kg=parse_mass_range(args.mass_range, params=params))
    if args.json:
        emit_json(summary)
    else:
        print(f"wrote {out / 'report.md'} and {len(summary['figures'])} figures to {out}")
    return 0
