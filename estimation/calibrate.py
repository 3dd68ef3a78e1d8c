"""Calibration of one bus from labelled road tests (the paper's sand-bag protocol).

:func:`calibrate` starts from a (pretrained) :class:`~busuq.estimation.model_io.MassModel` and
adapts every estimator to the bus:

* ``dnn``: learns the bus's log-mass offset (mostly its torque gain) and fine-tunes the
  ensemble with an L2 pull towards the pretrained weights, on the logs and random crops;
* ``rls`` and ``ls``: one least-squares scale factor each;
* ``paper-dnn``: five epochs of fine-tuning on the bus's samples (the paper trains on the
  bus's own loadings).
"""

from __future__ import annotations

import copy
import time

import numpy as np

from busuq.estimation.evaluate import error_stats, random_crops
from busuq.estimation.logs import Log, preprocess
from busuq.estimation.model_io import METHODS, MassModel

MIN_CALIBRATION_LOGS = 3


def calibrate(
    model: MassModel,
    logs: list[Log],
    *,
    crops_per_log: int = 4,
    seed: int = 0,
    progress: bool = False,
    fine_tune_epochs: int = 60,
) -> MassModel:
    """Return a copy of ``model`` adapted to the bus that produced the labelled ``logs``.

    Args:
        model: the starting model (not modified).
        logs: labelled logs (``mass_kg`` column) of one bus, at least 3 (15 recommended).
        crops_per_log: random crops (8-25 min) added per log to train on shorter spans.
        seed: seed for the crops and the fine-tuning.
        progress: show progress bars.
        fine_tune_epochs: fine-tuning epochs of the ensemble (0: offset only).

    Raises:
        ValueError: fewer than 3 logs, or a log without ``mass_kg``.
    """
    if len(logs) < MIN_CALIBRATION_LOGS:
        raise ValueError(
            f"logs: {len(logs)} labelled logs, at least {MIN_CALIBRATION_LOGS} "
            "required (the protocol uses about 15 loadings)"
        )
    for lg in logs:
        if lg.mass_kg is None and lg.mass_timeline_kg is None:
            raise ValueError(
                f"{lg.source}: column mass_kg missing: calibration needs labelled logs"
            )
    t0 = time.time()
    new = copy.deepcopy(model)
    crops = random_crops(logs, seed, per_log=crops_per_log, min_s=480.0, max_s=1500.0)
    preps = [preprocess(lg, new.spec) for lg in logs]
    for c in crops:
        try:
            preps.append(preprocess(c, new.spec))
        except ValueError:  # a crop with too little valid driving is simply not used
            pass
    labels = np.array([p.label_kg for p in preps])
    full = slice(0, len(logs))
    f, m_ls = new.dnn.features(preps)
    new.dnn.calibrate_features(f, m_ls, labels, epochs=fine_tune_epochs, progress=progress)
    new.rls.fit(preps[full])
    new.ls.fit(preps[full])
    new.paper.epochs = 5
    new.paper.lr = 5e-4
    new.paper.fit(preps[full], progress=progress, init=False)
    in_sample = {
        m: error_stats(np.array([new.predict(p, m).mass_kg for p in preps[full]]), labels[full])
        for m in METHODS
    }
    new.report = {
        "kind": "calibrated",
        "base": model.report.get("kind", "?"),
        "n_logs": len(logs),
        "n_crops_used": len(preps) - len(logs),
        "seed": seed,
        "sources": [lg.source for lg in logs],
        "labels_kg": labels[full].tolist(),
        "dnn_offset": new.dnn.offset_,
        "rls_scale": new.rls.scale_,
        "ls_scale": new.ls.scale_,
        "in_sample": in_sample,
        "seconds": time.time() - t0,
    }
    return new
