"""Telematics trips to per-trip and per-stop-segment mass estimates.

A trip's mass changes only at stops. Each stop-to-stop segment (split at standstills and
gaps, see :func:`busuq.estimation.logs.preprocess`) gets its own mass ``m_j`` in a joint
least-squares fit of the sign-pooled Eq. 14 rows ``y' = m_j phi + c_sign`` with a ridge pull
of every ``m_j`` towards the trip's pooled mass (prior std ``prior_std_kg``), so short
segments borrow strength from the trip. The segment masses are scaled so their
phi^2-weighted mean equals the trip estimate of the chosen method (which carries the
calibration); the trip's time-weighted mean is reported beside it.
"""

from __future__ import annotations

import numpy as np

from busuq.estimation.logs import Log, Prepared, preprocess
from busuq.estimation.physics import fit_ls, pooled_rows


def segment_masses(prep: Prepared, prior_std_kg: float = 1500.0) -> dict:
    """Ridge per-segment fit on one prepared trip (uncalibrated, kg).

    Returns:
        dict with ``segment_ids`` (J,), ``mass_kg`` (J,), ``start_s`` (J,), ``end_s`` (J,),
        ``valid_s`` (J,), ``pooled_mass_kg`` (the one-mass fit) and ``weights`` (J,)
        (phi^2 energy per segment).
    """
    fit = fit_ls(prep.x_s, prep.y_s)
    phi, yp = pooled_rows(prep.x_s, prep.y_s, fit)
    tr = prep.x_s[:, 1]
    rg = prep.x_s[:, 3]
    x2 = np.column_stack([phi, tr, rg])
    th, *_ = np.linalg.lstsq(x2, yp, rcond=None)
    m0 = float(th[0])
    res = yp - x2 @ th
    width = max(1.0, 1.0 / prep.sample_period_s)  # smoothed rows are correlated over ~1 s
    s2 = float(res @ res) / max(1, len(yp) - 3) * max(3.0, width)
    seg_ids, inv = np.unique(prep.segment_id, return_inverse=True)
    J = seg_ids.size
    A = np.zeros((len(yp), J + 2))
    A[np.arange(len(yp)), inv] = phi
    A[:, J] = tr
    A[:, J + 1] = rg
    lam = s2 / prior_std_kg**2
    reg = np.zeros(J + 2)
    reg[:J] = lam
    lhs = A.T @ A + np.diag(reg)
    rhs = A.T @ yp + np.r_[lam * m0 * np.ones(J), 0.0, 0.0]
    sol = np.linalg.solve(lhs + 1e-9 * np.eye(J + 2), rhs)
    w = np.bincount(inv, weights=phi**2, minlength=J)
    start = np.array([prep.time_s[inv == j].min() for j in range(J)])
    end = np.array([prep.time_s[inv == j].max() for j in range(J)]) + prep.sample_period_s
    valid = np.bincount(inv, minlength=J) * prep.sample_period_s
    return {
        "segment_ids": seg_ids,
        "mass_kg": sol[:J],
        "start_s": start,
        "end_s": end,
        "valid_s": valid,
        "pooled_mass_kg": m0,
        "weights": w,
    }


def trip_estimate(
    model, log: Log | Prepared, method: str | None = None, min_segment_valid_s: float = 10.0
) -> dict:
    """Trip estimate, segment estimates and the time-weighted mean of one trip.

    Args:
        model: a :class:`~busuq.estimation.model_io.MassModel`.
        log: the trip.
        method: estimator for the trip mass (default: the model's default).
        min_segment_valid_s: segments with less valid driving are merged into the fit but
            not reported.

    Returns:
        ``{"source", "mass_kg", "uncertainty_kg", "method", "valid_s", "time_weighted_kg",
        "removed", "segments": [{"start_s", "end_s", "valid_s", "mass_kg"}]}``.
    """
    prep = log if isinstance(log, Prepared) else preprocess(log, model.spec)
    est = model.predict(prep, method)
    seg = segment_masses(prep)
    w = seg["weights"]
    wmean = float(np.sum(w * seg["mass_kg"]) / np.sum(w))
    scale = est.mass_kg / wmean
    masses = seg["mass_kg"] * scale
    keep = seg["valid_s"] >= min_segment_valid_s
    # time weights: from the start of a segment to the start of the next one
    nxt = np.r_[seg["start_s"][1:], seg["end_s"][-1]]
    dur = np.maximum(nxt - seg["start_s"], seg["end_s"] - seg["start_s"])
    tw = float(np.sum(dur * masses) / np.sum(dur))
    segments = [
        {"start_s": float(a), "end_s": float(b), "valid_s": float(v), "mass_kg": float(m)}
        for a, b, v, m, k in zip(
            seg["start_s"], seg["end_s"], seg["valid_s"], masses, keep, strict=True
        )
        if k
    ]
    return {
        "source": prep.source,
        "mass_kg": est.mass_kg,
        "uncertainty_kg": est.uncertainty_kg,
        "method": est.method,
        "valid_s": est.valid_s,
        "time_weighted_kg": tw,
        "removed": est.removed,
        "segments": segments,
    }
