"""Recursive least squares with forgetting (Vahidi et al. 2005 style) on the Eq. 14 regression.

Per valid sample (same preprocessing as every estimator): ``y_k = m phi_k`` with
``phi = a_sensor + g f(v)`` and ``y = F_t - F_aero - J_eq dv/dt`` (nominal spec, smoothed).
Scalar recursion with forgetting factor ``lam``::

    K = P phi / (lam + phi^2 P);  m += K (y - phi m);  P = (P - K phi P) / lam

The log estimate is the mean of ``m_k`` after ``burn_in_s`` seconds of valid driving (or
over the second half when the log has less than twice that). Calibration (``fit`` on
labelled logs) learns one least-squares factor ``scale_`` so that ``scale_ * m_rls`` best
matches the labels.
"""

from __future__ import annotations

import numpy as np

from busuq.estimation.base import Estimate, as_prepared, labels_of
from busuq.estimation.bus import NOMINAL, BusSpec
from busuq.estimation.logs import Log, Prepared


def rls_trajectory(
    phi: np.ndarray,
    y: np.ndarray,
    *,
    forgetting: float = 0.9995,
    m0_kg: float = 15_000.0,
    p0: float = 1e8,
) -> np.ndarray:
    """Scalar RLS with forgetting: the estimate after each sample, shape (k,), in kg."""
    if not 0.9 < forgetting <= 1.0:
        raise ValueError(f"forgetting={forgetting} is outside the allowed range (0.9, 1.0]")
    m, p = float(m0_kg), float(p0)
    out = np.empty(phi.shape[0])
    lam = float(forgetting)
    for k, (f, z) in enumerate(zip(phi.tolist(), y.tolist(), strict=True)):
        gain = p * f / (lam + f * f * p)
        m += gain * (z - f * m)
        p = (p - gain * f * p) / lam
        out[k] = m
    return out


class RLSEstimator:
    """RLS mass estimator with forgetting; ``fit`` learns a single scale factor.

    Args:
        forgetting: forgetting factor per sample (0.9995 at 10 Hz ~ 200 s memory).
        burn_in_s: valid seconds skipped before averaging.
        spec: nominal bus constants.
    """

    name = "rls"

    def __init__(
        self, forgetting: float = 0.9995, burn_in_s: float = 300.0, spec: BusSpec = NOMINAL
    ) -> None:
        self.forgetting = forgetting
        self.burn_in_s = burn_in_s
        self.spec = spec
        self.scale_ = 1.0

    def raw(self, log: Log | Prepared) -> tuple[float, float, Prepared]:
        """Uncalibrated estimate and its spread (std of the trajectory) in kg."""
        prep = as_prepared(log, self.spec)
        phi = prep.x_s[:, 0] + prep.x_s[:, 2]
        traj = rls_trajectory(phi, prep.y_s, forgetting=self.forgetting)
        k = phi.shape[0]
        start = int(round(self.burn_in_s / prep.sample_period_s))
        if start > k // 2:
            start = k // 2
        tail = traj[start:]
        return float(np.mean(tail)), float(np.std(tail)), prep

    def fit(self, logs: list[Log | Prepared], masses_kg: np.ndarray | None = None) -> RLSEstimator:
        """Learn ``scale_ = sum(m_true m_rls) / sum(m_rls^2)`` from labelled logs."""
        labels = labels_of(logs, masses_kg)
        raw = np.array([self.raw(lg)[0] for lg in logs])
        self.scale_ = float(labels @ raw / (raw @ raw))
        return self

    def predict(self, log: Log | Prepared) -> Estimate:
        """Estimate the mass of one log."""
        m, s, prep = self.raw(log)
        return Estimate(
            self.scale_ * m,
            self.name,
            prep.valid_s,
            self.scale_ * s,
            prep.removed,
            prep.n_total,
            prep.source,
        )

    def get_config(self) -> dict:
        """Hyperparameters and fitted constants as JSON-ready dict."""
        return {"forgetting": self.forgetting, "burn_in_s": self.burn_in_s, "scale": self.scale_}

    @classmethod
    def from_config(cls, cfg: dict, spec: BusSpec = NOMINAL) -> RLSEstimator:
        """Inverse of :meth:`get_config`."""
        est = cls(float(cfg["forgetting"]), float(cfg["burn_in_s"]), spec)
        est.scale_ = float(cfg.get("scale", 1.0))
        return est
