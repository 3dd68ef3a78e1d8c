"""Telematics trips to per-trip and per-stop-segment mass estimates with their errors.

A trip's mass changes only at stops. Each stop-to-stop segment (split at standstills and
gaps, see :func:`busuq.estimation.logs.preprocess`) gets its own mass ``m_j`` in one joint
least-squares fit of the sign-pooled Eq. 14 rows ``y' = m_j phi + c_sign`` (a slope per
segment, the offsets shared by the trip). Nothing pulls a segment towards the trip mean:
each estimate is the segment's mass plus an error whose standard deviation ``se_kg`` comes
with it (the fit's covariance, the residuals' autocorrelation within a valid run included,
and the error of the trip estimate the segments are scaled to),
so the fleet distribution can be fitted to the *true* masses by deconvolution
(:func:`busuq.uq.fit_deconvolved`) instead of to the scattered or shrunk point estimates.

The segment masses are scaled so their phi^2-weighted mean equals the trip estimate of the
chosen method (which carries the calibration); the trip's driving-time-weighted mean is
reported beside it. ``prior_std_kg`` adds a ridge pull towards the trip mass
(a better point estimate of one short segment, but a distribution of such estimates is
narrower than the truth).
"""

from __future__ import annotations

import numpy as np

from busuq.estimation.logs import Log, Prepared, preprocess
from busuq.estimation.physics import fit_ls, pooled_rows

#: Lags of the residual autocorrelation used in the segment errors, in seconds.
RESIDUAL_CORRELATION_S = 5.0


def _lagged_cross(a: np.ndarray, run: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``i`` and ``i + lag`` of the same run: ``(mask over i, a[i]^T a[i+lag])``."""
    same = run[:-lag] == run[lag:]
    return same, a[:-lag][same].T @ a[lag:][same]


def segment_masses(prep: Prepared, prior_std_kg: float | None = None) -> dict:
    """Per-segment masses on one prepared trip (uncalibrated, kg) and their standard errors.

    Args:
        prep: the prepared trip.
        prior_std_kg: None (default): no prior, every segment from its own rows. A number:
            ridge pull of every segment towards the trip's pooled mass with this prior std
            (shrinks the spread of the estimates).

    Returns:
        dict with ``segment_ids`` (J,), ``mass_kg`` (J,), ``se_kg`` (J,) (one-sigma error of
        ``mass_kg``), ``start_s``/``end_s`` (J,) (first / last valid sample), ``valid_s``
        (J,), ``driving_s`` (J,) (moving time, braking included), ``pooled_mass_kg`` (the
        one-mass fit), ``weights`` (J,) (phi^2 energy) and ``residual_std_n``.
    """
    fit = fit_ls(prep.x_s, prep.y_s)
    phi, yp = pooled_rows(prep.x_s, prep.y_s, fit)
    tr = prep.x_s[:, 1]
    rg = prep.x_s[:, 3]
    x3 = np.column_stack([phi, tr, rg])
    th, *_ = np.linalg.lstsq(x3, yp, rcond=None)
    m0 = float(th[0])
    seg_ids, inv = np.unique(prep.segment_id, return_inverse=True)
    J = seg_ids.size
    n = len(yp)
    A = np.zeros((n, J + 2))
    A[np.arange(n), inv] = phi
    A[:, J] = tr
    A[:, J + 1] = rg
    ata = A.T @ A
    reg = np.zeros(J + 2)
    rhs = A.T @ yp
    res0 = yp - x3 @ th
    if prior_std_kg is not None:
        width = max(1.0, 1.0 / prep.sample_period_s)
        s2p = float(res0 @ res0) / max(1, n - 3) * max(3.0, width)
        lam = s2p / float(prior_std_kg) ** 2
        reg[:J] = lam
        rhs = rhs + np.r_[lam * m0 * np.ones(J), 0.0, 0.0]
    lhs = ata + np.diag(reg) + 1e-9 * np.eye(J + 2) * max(1.0, float(np.mean(np.diag(ata))))
    sol = np.linalg.solve(lhs, rhs)
    res = yp - A @ sol
    s2 = float(res @ res) / max(1, n - J - 2)
    # error covariance with the residuals' autocorrelation inside each valid run
    # (smoothing and the unmodelled force make neighbouring rows correlated):
    # Omega = s2 (M_0 + sum_l rho_l (M_l + M_l^T)), Bartlett-weighted
    omega = ata.copy()
    max_lag = int(np.ceil(RESIDUAL_CORRELATION_S / prep.sample_period_s))
    rr = float(res @ res)
    for lag in range(1, min(max_lag, n - 1) + 1):
        same, m_l = _lagged_cross(A, prep.run_id, lag)
        if not same.any():
            continue
        rho = float(res[:-lag][same] @ res[lag:][same]) / rr
        omega += (1.0 - lag / (max_lag + 1.0)) * rho * (m_l + m_l.T)
    inv_lhs = np.linalg.inv(lhs)
    cov = s2 * inv_lhs @ omega @ inv_lhs
    se = np.sqrt(np.maximum(np.diag(cov)[:J], 0.0))
    w = np.bincount(inv, weights=phi**2, minlength=J)
    start = np.array([prep.time_s[inv == j].min() for j in range(J)])
    end = np.array([prep.time_s[inv == j].max() for j in range(J)]) + prep.sample_period_s
    valid = np.bincount(inv, minlength=J) * prep.sample_period_s
    if prep.segment_driving_s is not None:
        driving = np.asarray(prep.segment_driving_s, float)[seg_ids]
    else:  # a Prepared built without it: the span of the valid samples
        driving = end - start
    return {
        "segment_ids": seg_ids,
        "mass_kg": sol[:J],
        "se_kg": se,
        "start_s": start,
        "end_s": end,
        "valid_s": valid,
        "driving_s": np.maximum(driving, valid),
        "pooled_mass_kg": m0,
        "weights": w,
        "residual_std_n": float(np.sqrt(s2)),
    }


def trip_estimate(
    model,
    log: Log | Prepared,
    method: str | None = None,
    min_segment_valid_s: float = 10.0,
    prior_std_kg: float | None = None,
) -> dict:
    """Trip estimate, segment estimates with errors, and the driving-time-weighted mean.

    Args:
        model: a :class:`~busuq.estimation.model_io.MassModel`.
        log: the trip.
        method: estimator for the trip mass (default: the model's default).
        min_segment_valid_s: segments with less valid driving are in the fit but not
            reported (their driving time is counted in ``unreported_driving_s``).
        prior_std_kg: see :func:`segment_masses` (default None: no shrinkage).

    Returns:
        ``{"source", "mass_kg", "uncertainty_kg", "method", "valid_s", "time_weighted_kg",
        "time_weighted_se_kg", "driving_s", "unreported_driving_s", "removed",
        "trip_noise_rel", "segments": [{"start_s", "end_s", "valid_s", "driving_s",
        "mass_kg", "se_kg"}]}``; ``se_kg`` combines the segment fit's error with the trip
        estimate's per-trip error (``trip_noise_rel``, relative; the estimator's uncertainty
        without the part common to every trip of the bus); ``time_weighted_kg`` is the mean
        of the reported segments weighted by their driving time, ``driving_s`` the trip's
        whole driving time.
    """
    prep = log if isinstance(log, Prepared) else preprocess(log, model.spec)
    est = model.predict(prep, method)
    seg = segment_masses(prep, prior_std_kg)
    w = seg["weights"]
    wmean = float(np.sum(w * seg["mass_kg"]) / np.sum(w))
    scale = est.mass_kg / wmean
    masses = seg["mass_kg"] * scale
    # the trip estimate's own error moves every segment of the trip (the part of its
    # uncertainty common to all trips of the bus, the gain / offset prior, is not noise)
    common = float(getattr(model.estimator(method), "extra_var_", 0.0))
    trip_rel = float(np.sqrt(max(est.uncertainty_kg**2 / est.mass_kg**2 - common, 0.0)))
    se = np.sqrt((seg["se_kg"] * scale) ** 2 + (masses * trip_rel) ** 2)
    keep = seg["valid_s"] >= min_segment_valid_s
    if not keep.any():
        keep = seg["valid_s"] == seg["valid_s"].max()
    dur = seg["driving_s"]
    tw = float(np.sum(dur[keep] * masses[keep]) / np.sum(dur[keep]))
    dk = dur[keep] / np.sum(dur[keep])
    tw_se = float(np.sqrt(np.sum((dk * seg["se_kg"][keep] * scale) ** 2) + (tw * trip_rel) ** 2))
    total_driving = (float(np.sum(prep.segment_driving_s)) if prep.segment_driving_s is not None
                     else float(np.sum(dur)))
    segments = [
        {"start_s": float(a), "end_s": float(b), "valid_s": float(v), "driving_s": float(d),
         "mass_kg": float(m), "se_kg": float(s)}
        for a, b, v, d, m, s, k in zip(
            seg["start_s"], seg["end_s"], seg["valid_s"], dur, masses, se, keep, strict=True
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
        "time_weighted_se_kg": tw_se,
        "driving_s": total_driving,
        "unreported_driving_s": max(0.0, total_driving - float(np.sum(dur[keep]))),
        "trip_noise_rel": trip_rel,
        "removed": est.removed,
        "segments": segments,
    }
