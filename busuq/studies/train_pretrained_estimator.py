"""Train the pretrained mass model shipped in ``assets/estimation/pretrained``.

    .venv/bin/python -m busuq.studies.train_pretrained_estimator [--out DIR] [--seed 1000]
        [--scale 1.0]

Training data (all simulated, seeds ``seed`` .. ``seed + 3``; the benchmark uses other seeds):
road tests (10 Hz, 30 min) of 500 varying and 200 nominal-spec buses, telematics trips (1 Hz,
45 min, passengers at stops, gaps) of 300 varying and 100 nominal buses, plus 2 random crops
of every log (8-25 min road, 15-40 min telematics). The physics-informed ensemble is
trained on labels ``torque_gain x mass`` (the gain is unobservable without labels; its prior
variance is added to the uncertainty instead), the paper DNN on the per-sample true mass.
Runs in about 8-10 minutes on one CPU thread.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from busuq.assets import ROOT as ASSETS_ROOT
from busuq.estimation.dnn import PaperDNN, PhysicsDNN
from busuq.estimation.evaluate import error_stats, random_crops, simulate_fleet
from busuq.estimation.logs import preprocess
from busuq.estimation.model_io import MassModel, save_model
from busuq.estimation.physics import LSEstimator
from busuq.estimation.rls import RLSEstimator

GAIN_VAR = 0.06**2 / 12.0  # log-variance of a uniform 0.97-1.03 torque gain


def build_training_set(seed: int, scale: float = 1.0):
    """Simulated training logs and crops (deterministic per seed)."""
    n = lambda k: max(2, int(round(k * scale)))  # noqa: E731
    road = simulate_fleet(seed, n(500), mode="road", batch=500) + simulate_fleet(
        seed + 1, n(200), mode="road", vary=False, batch=500
    )
    tel = simulate_fleet(seed + 2, n(300), mode="telematics", batch=500) + simulate_fleet(
        seed + 3, n(100), mode="telematics", vary=False, batch=500
    )
    crops = random_crops(road, seed + 4, min_s=480, max_s=1500) + random_crops(
        tel, seed + 5, min_s=900, max_s=2400
    )
    return road + tel, crops


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        default=str(ASSETS_ROOT / "estimation" / "pretrained"),
    )
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument(
        "--scale", type=float, default=1.0, help="fraction of the default data set size"
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.time()
    full, crops = build_training_set(args.seed, args.scale)
    t_sim = time.time() - t0
    logs = full + crops
    preps = [preprocess(lg) for lg in logs]
    t_prep = time.time() - t0 - t_sim
    gains = np.array([lg.meta["variation"].torque_gain for lg in logs])
    labels = np.array([p.label_kg for p in preps])
    dnn = PhysicsDNN(seed=args.seed)
    f, m_ls = dnn.features(preps)
    # hold out 15 % of the *full* logs (and their crops) for the report
    rng = np.random.default_rng(args.seed)
    hold_src = {lg.source for lg in full if rng.random() < 0.15}
    is_hold = np.array([lg.source.split("[")[0] in hold_src for lg in logs])
    dnn.fit_features(
        f[~is_hold], m_ls[~is_hold], (gains * labels)[~is_hold], progress=True, extra_var=GAIN_VAR
    )
    m_hold, s_hold = dnn.predict_features(f[is_hold], m_ls[is_hold])
    hold_report = {
        "dnn": error_stats(m_hold, labels[is_hold]),
        "ls": error_stats(m_ls[is_hold], labels[is_hold]),
        "dnn_z_std": float(np.std((m_hold - labels[is_hold]) / s_hold)),
    }
    # final fit on everything
    dnn.fit_features(f, m_ls, gains * labels, progress=True, extra_var=GAIN_VAR)
    t_dnn = time.time() - t0 - t_sim - t_prep
    paper = PaperDNN(seed=args.seed)
    paper.fit([p for p in preps[: len(full)]], progress=True)
    t_paper = time.time() - t0 - t_sim - t_prep - t_dnn
    report = {
        "kind": "pretrained",
        "seed": args.seed,
        "scale": args.scale,
        "n_logs": len(full),
        "n_crops": len(crops),
        "n_features_rows": int(f.shape[0]),
        "holdout": hold_report,
        "seconds": {
            "simulate": t_sim,
            "preprocess": t_prep,
            "dnn": t_dnn,
            "paper_dnn": t_paper,
            "total": time.time() - t0,
        },
        "torch": torch.__version__,
    }
    model = MassModel(
        dnn, paper, RLSEstimator(), LSEstimator(), default_method="dnn", report=report
    )
    save_model(model, args.out)
    print(f"saved {args.out}: {report}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
