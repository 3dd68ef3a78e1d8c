"""Is the bus PCE's reported error honest? The reported figure against the truth, over seeds.

The default regression PCE of the bus (``busuq uq run --method pce --fit regression
--samples 20``: a 0.05 m / 1 Hz sine, 5 s; CG acceleration, FL deflection, FL wheel load)
reports the corrected leave-one-out error, per response pooled over time. Its truth, the
relative generalisation error ``E[(y - y_hat)^2] / Var[y]`` over the mass distribution, is
computed here by deterministic Gauss quadrature over the expansion's germ (``--nodes``
Gauss-Hermite nodes for a normal germ, Gauss-Legendre for a uniform one; the model run at
every node), so the tails, where most of a polynomial's squared error lies, are weighed as
the distribution weighs them (a few hundred random draws would miss them). For every seed
the ratio reported / true per response; the table gives their range over the seeds.

Usage:
    .venv/bin/python benchmarks/pce_honesty.py [--dists real,ass1] [--seeds 10]
        [--samples 20] [--nodes 80] [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from busuq.studies.uq_study import RESPONSES, BusResponseModel, run_uq


def _road():
    from busuq.envs.roads import SineRoad

    return SineRoad(0.05, 1.0)


def true_errors(result, dist_name: str, nodes: int, model: BusResponseModel) -> list[float]:
    """The relative generalisation error of ``result`` per response, pooled over time, by
    Gauss quadrature over its germ."""
    from busuq.studies.uq_study import pooled_with_variance

    if result.germ == "normal":
        xi, w = np.polynomial.hermite_e.hermegauss(nodes)
        w = w / w.sum()
    else:
        xi, w = np.polynomial.legendre.leggauss(nodes)
        w = w / w.sum()
    pred = result.predict_germ(xi[:, None])  # (nodes, T, 3)
    from busuq.uq.propagation import _germ_to_physical

    x = _germ_to_physical(result.joint, result.germ, xi[:, None])
    y = model(x)
    mean = np.tensordot(w, y, axes=1)
    var = np.tensordot(w, (y - mean) ** 2, axes=1)
    mse = np.tensordot(w, (y - pred) ** 2, axes=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(var > 0, mse / var, 0.0)
    return pooled_with_variance(var, rel)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dists", default="real,ass1")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--nodes", type=int, default=80)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out: dict = {"samples": args.samples, "nodes": args.nodes, "dists": {}}
    for dist_name in args.dists.split(","):
        model = BusResponseModel(_road(), 5.0)
        rows = []
        for seed in range(args.seeds):
            run = run_uq(dist_name, "pce", args.samples, seed=seed, road=_road(),
                         duration_s=5.0, fit="regression")
            rep = [run.summary["pce"]["validation_error"][r] for r in RESPONSES]
            true = true_errors(run.result, dist_name, args.nodes, model)
            rows.append({"seed": seed, "degree": run.summary["pce"]["degree"],
                         "reported": rep, "true": true,
                         "ratio": [a / b if b > 0 else None for a, b in zip(rep, true,
                                                                             strict=True)]})
            if not args.json:
                print(dist_name, seed, "degree", rows[-1]["degree"], "reported",
                      [f"{v:.2g}" for v in rep], "true", [f"{v:.2g}" for v in true],
                      "ratio", [f"{v:.2f}" for v in rows[-1]["ratio"]])
        ratios = np.array([r["ratio"] for r in rows], float)
        out["dists"][dist_name] = {
            "runs": rows, "ratio_min": ratios.min(axis=0).tolist(),
            "ratio_max": ratios.max(axis=0).tolist(),
            "within_3x": bool(np.all((ratios > 1 / 3) & (ratios < 3))),
        }
        if not args.json:
            d = out["dists"][dist_name]
            print(dist_name, "ratio reported/true per response", list(RESPONSES), "min",
                  [f"{v:.2f}" for v in d["ratio_min"]], "max",
                  [f"{v:.2f}" for v in d["ratio_max"]])
    if args.json:
        print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
