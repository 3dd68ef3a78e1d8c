"""Physics-informed least squares on the Eq. 14 regression (the core of the improved estimators).

Eq. 14 with Eq. 15 and the nominal spec gives per valid sample (see
:class:`~busuq.estimation.logs.Prepared`) ``y = F_t,nom(T) - F_aero,nom(v) - J_eq dv/dt`` and
``phi = a_sensor + g f_nom(v)``. For a real bus whose logged torque has gain ``k`` and whose
efficiency is ``eta`` (spec ``eta0``)::

    traction:      y = (k eta0 / eta) (m phi + c)          (approximately)
    regeneration:  y = (k eta / eta0) (m phi + c)

where ``c`` collects the accelerometer bias times m, the rolling-resistance error and the
mean wind/drag error. A separate slope and offset per torque sign (4 parameters) removes the
offset and the efficiency: ``sqrt(beta_tr * beta_rg) = k m``. Only the torque gain ``k``
remains (unobservable without labels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from busuq.estimation.logs import Prepared

#: Reference mass for log-scaled features in kg.
M_REF_KG = 15_000.0
#: Names of :func:`log_features` outputs, in order.
FEATURE_NAMES = (
    "log_m_ls",
    "half_log_slope_ratio",
    "offset_tr_mps2",
    "offset_rg_mps2",
    "log_m1_over_ls",
    "log_m2_over_ls",
    "win_median",
    "win_iqr",
    "log_valid_s",
    "log_period_s",
    "mean_speed",
    "rms_phi",
    "mean_phi_tr",
    "frac_tr",
    "res_std_mps2",
    "rel_se",
)


@dataclass
class LSFit:
    """Result of the 4-parameter fit.

    Attributes:
        mass_kg: ``sqrt(beta_tr * beta_rg)`` (or the one available slope).
        theta: (4,) ``[beta_tr, c_tr, beta_rg, c_rg]`` in kg, N, kg, N.
        se_kg: standard error of ``mass_kg`` in kg (delta method).
        res_std_n: residual standard deviation in N.
        both_signs: True when traction and regeneration were both well excited.
    """

    mass_kg: float
    theta: np.ndarray
    se_kg: float
    res_std_n: float
    both_signs: bool


def fit_ls(x: np.ndarray, y: np.ndarray, min_share: float = 0.05) -> LSFit:
    """Fit ``y = x @ [beta_tr, c_tr, beta_rg, c_rg]`` and combine the two slopes.

    Args:
        x: (k, 4) design rows ``[phi*tr, tr, phi*rg, rg]`` (smoothed), phi in m/s^2.
        y: (k,) targets in N.
        min_share: a torque sign whose centred phi energy is below this share of the total is
            treated as missing (then a 2-parameter fit over all rows is used).
    """
    tr = x[:, 1] > 0.5
    rg = x[:, 3] > 0.5
    phi = x[:, 0] + x[:, 2]
    e_tr = float(np.sum((phi[tr] - phi[tr].mean()) ** 2)) if tr.sum() > 2 else 0.0
    e_rg = float(np.sum((phi[rg] - phi[rg].mean()) ** 2)) if rg.sum() > 2 else 0.0
    tot = e_tr + e_rg
    both = tot > 0 and min(e_tr, e_rg) > min_share * tot
    if both:
        xtx = x.T @ x
        theta = np.linalg.solve(xtx + 1e-9 * np.eye(4), x.T @ y)
        res = y - x @ theta
        s2 = float(res @ res) / max(1, len(y) - 4)
        cov = s2 * np.linalg.inv(xtx + 1e-9 * np.eye(4))
        b1, b2 = max(theta[0], 1.0), max(theta[2], 1.0)
        mass = float(np.sqrt(b1 * b2))
        grad = np.array([0.5 * mass / b1, 0.0, 0.5 * mass / b2, 0.0])
        se = float(np.sqrt(max(grad @ cov @ grad, 0.0)))
    else:
        x2 = np.column_stack([phi, np.ones_like(phi)])
        th2, *_ = np.linalg.lstsq(x2, y, rcond=None)
        res = y - x2 @ th2
        s2 = float(res @ res) / max(1, len(y) - 2)
        cov = s2 * np.linalg.pinv(x2.T @ x2)
        theta = np.array([th2[0], th2[1] * tr.mean(), th2[0], th2[1] * rg.mean()])
        mass = float(max(th2[0], 1.0))
        se = float(np.sqrt(max(cov[0, 0], 0.0)))
    return LSFit(mass, theta, se, float(np.sqrt(s2)), bool(both))


def mass_no_offset(x: np.ndarray, y: np.ndarray) -> float:
    """One-parameter LS mass ``sum(phi y) / sum(phi^2)`` in kg (no offset, no sign split)."""
    phi = x[:, 0] + x[:, 2]
    return float(phi @ y / max(phi @ phi, 1e-12))


def pooled_rows(x: np.ndarray, y: np.ndarray, fit: LSFit) -> tuple[np.ndarray, np.ndarray]:
    """Rescale the rows by the fitted sign asymmetry so one slope fits both signs.

    Returns ``(phi, y')`` with ``y' = y / rho`` on traction rows and ``y * rho`` on
    regeneration rows, ``rho = sqrt(beta_tr / beta_rg)``.
    """
    tr = x[:, 1] > 0.5
    rho = np.sqrt(max(fit.theta[0], 1.0) / max(fit.theta[2], 1.0)) if fit.both_signs else 1.0
    scale = np.where(tr, 1.0 / rho, rho)
    return x[:, 0] + x[:, 2], y * scale


def window_masses(prep: Prepared, fit: LSFit, window_s: float = 120.0) -> np.ndarray:
    """Masses in kg from a 2-parameter fit on consecutive windows of ``window_s`` valid seconds."""
    phi, yp = pooled_rows(prep.x_s, prep.y_s, fit)
    n = phi.shape[0]
    w = max(10, int(round(window_s / prep.sample_period_s)))
    out = []
    for s in range(0, n - w // 2, w):
        p, q = phi[s : s + w], yp[s : s + w]
        if p.size < 10:
            continue
        pc = p - p.mean()
        den = float(pc @ pc)
        if den <= 1e-9:
            continue
        out.append(float(pc @ (q - q.mean()) / den))
    return np.asarray(out)


def log_features(prep: Prepared) -> np.ndarray:
    """Physics-informed features of one log, shape (16,), names :data:`FEATURE_NAMES`."""
    x, y = prep.x_s, prep.y_s
    fit = fit_ls(x, y)
    m = fit.mass_kg
    m1 = max(mass_no_offset(x, y), 1.0)
    phi, yp = pooled_rows(x, y, fit)
    x2 = np.column_stack([phi, np.ones_like(phi)])
    m2 = max(float(np.linalg.lstsq(x2, yp, rcond=None)[0][0]), 1.0)
    wm = window_masses(prep, fit)
    wl = np.log(np.clip(wm, 1000.0, 1e5) / m) if wm.size else np.zeros(1)
    tr = prep.traction
    rho = 0.5 * np.log(max(fit.theta[0], 1.0) / max(fit.theta[2], 1.0))
    return np.array(
        [
            np.log(m / M_REF_KG),
            rho,
            fit.theta[1] / m,
            fit.theta[3] / m,
            np.log(m1 / m),
            np.log(m2 / m),
            float(np.median(wl)),
            float(np.subtract(*np.percentile(wl, [75, 25]))),
            np.log(prep.valid_s / 600.0),
            np.log(prep.sample_period_s),
            float(np.mean(prep.speed_mps)) / 10.0,
            float(np.sqrt(np.mean(phi**2))),
            float(np.mean(phi[tr])) if tr.any() else 0.0,
            float(np.mean(tr)),
            fit.res_std_n / m,
            fit.se_kg / m,
        ]
    )


class LSEstimator:
    """Batch 4-parameter least squares (see the module docstring); ``fit`` learns one scale.

    Args:
        spec: nominal bus constants.
    """

    name = "ls"

    def __init__(self, spec=None) -> None:
        from busuq.estimation.bus import NOMINAL

        self.spec = NOMINAL if spec is None else spec
        self.scale_ = 1.0

    def fit(self, logs, masses_kg=None) -> LSEstimator:
        """Learn ``scale_`` (least squares of the labels on the raw estimates)."""
        from busuq.estimation.base import as_prepared, labels_of

        labels = labels_of(logs, masses_kg)
        raw = np.array(
            [fit_ls(p.x_s, p.y_s).mass_kg for p in (as_prepared(lg, self.spec) for lg in logs)]
        )
        self.scale_ = float(labels @ raw / (raw @ raw))
        return self

    def predict(self, log):
        """Estimate the mass of one log."""
        from busuq.estimation.base import Estimate, as_prepared

        prep = as_prepared(log, self.spec)
        f = fit_ls(prep.x_s, prep.y_s)
        return Estimate(
            self.scale_ * f.mass_kg,
            self.name,
            prep.valid_s,
            self.scale_ * f.se_kg,
            prep.removed,
            prep.n_total,
            prep.source,
        )
