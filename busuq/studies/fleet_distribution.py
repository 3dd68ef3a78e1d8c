"""The fleet mass distribution from telematics trips: time-weighted, bounded, deconvolved.

Composes :mod:`busuq.estimation.fleet` (per stop-segment masses with their errors) and
:mod:`busuq.uq.deconvolution` (the distribution of the true masses behind noisy estimates):

1. every trip gives its stop-to-stop segments: mass estimate ``x_j``, its standard error
   ``se_j`` and its driving time ``d_j`` (:func:`busuq.estimation.fleet.trip_estimate`);
2. the measurements and their weights (:data:`SAMPLES`): ``"time"`` (default) the segments
   weighted by driving time - the distribution of the mass over the time the bus drives,
   what a ride-comfort or design study integrates over; ``"segment"`` every segment once;
   ``"trip"`` every trip's driving-time mean once;
3. bounded families on the bus's physical range (empty to fully laden), with a point mass
   at the empty mass, fitted to the *true* masses by maximum marginal likelihood and
   compared by cross-validated marginal likelihood (:func:`busuq.uq.fit_deconvolved`);
   the best is the main distribution unless the caller fixes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from busuq import uq

#: What one measurement is and weighs (see the module docstring).
SAMPLES = ("time", "segment", "trip")


@dataclass
class FleetDistribution:
    """A fitted fleet mass distribution.

    Attributes:
        main: the main distribution; main_kind: its family.
        result: all fitted families (:class:`busuq.uq.DeconvolutionResult`).
        x_kg, se_kg, weights, groups: the measurements the fit used.
        samples: one of :data:`SAMPLES`; mass_range_kg: the support.
        selected_by: ``"cross-validated marginal log-likelihood"`` or ``"user (--main)"``.
        notes: warnings for the user (e.g. measurements outside the range).
    """

    main: uq.Distribution
    main_kind: str
    result: uq.DeconvolutionResult
    x_kg: np.ndarray
    se_kg: np.ndarray
    weights: np.ndarray
    groups: np.ndarray
    samples: str
    mass_range_kg: tuple[float, float]
    selected_by: str
    notes: list[str] = field(default_factory=list)

    def measurement_summary(self) -> dict[str, float]:
        """Weighted mean / std of the raw estimates and the rms of their errors (kg)."""
        w = self.weights / self.weights.sum()
        m = float(w @ self.x_kg)
        return {"mean_kg": m, "std_kg": float(np.sqrt(w @ (self.x_kg - m) ** 2)),
                "rms_se_kg": float(np.sqrt(w @ self.se_kg**2)),
                "n": int(self.x_kg.size), "n_eff": float(self.result.n_eff)}


def measurements(trips: list[dict], samples: str = "time"
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x_kg, se_kg, weights, groups)`` from :func:`~busuq.estimation.fleet.trip_estimate`
    outputs, for ``samples`` in :data:`SAMPLES` (groups: the trip index)."""
    if samples not in SAMPLES:
        raise ValueError(f"samples={samples!r} is not one of {SAMPLES}")
    if samples == "trip":
        x = np.array([t["time_weighted_kg"] for t in trips], float)
        se = np.array([t["time_weighted_se_kg"] for t in trips], float)
        return x, se, np.ones(x.size), np.arange(x.size)
    rows = [(s["mass_kg"], s["se_kg"], s["driving_s"], i)
            for i, t in enumerate(trips) for s in t["segments"]]
    if not rows:
        return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, int)
    a = np.array(rows, float)
    w = a[:, 2] if samples == "time" else np.ones(len(a))
    return a[:, 0], a[:, 1], w, a[:, 3].astype(int)


def fit_fleet_distribution(
    trips: list[dict],
    mass_range_kg: tuple[float, float],
    *,
    samples: str = "time",
    main: str | None = None,
    atom: bool = True,
    seed: int = 0,
    kinds: list[str] | None = None,
    min_measurements: int = 10,
) -> FleetDistribution:
    """Fit the fleet mass distribution of ``trips`` on ``mass_range_kg``.

    Args:
        trips: outputs of :func:`~busuq.estimation.fleet.trip_estimate`.
        mass_range_kg: (empty, fully laden) mass in kg: the support of every family.
        samples: one of :data:`SAMPLES`.
        main: the main family (a kind of :func:`busuq.uq.fit_deconvolved`); default: the
            best by cross-validated marginal log-likelihood.
        atom: also fit each family with a point mass at the empty mass.
        seed: seed of the cross-validation folds.
        kinds: the families to fit (default: all, with and without the atom).
        min_measurements: fewer measurements raise.

    Raises:
        ValueError: too few measurements, a bad ``samples`` / ``main``, a range without
            measurements.
    """
    lo, hi = float(mass_range_kg[0]), float(mass_range_kg[1])
    x, se, w, grp = measurements(trips, samples)
    if x.size < min_measurements:
        raise ValueError(f"only {x.size} {samples} mass estimates, at least "
                         f"{min_measurements} needed to fit a distribution")
    if kinds is None:
        kinds = list(uq.DECONVOLUTION_KINDS) + (
            [k + "+atom" for k in uq.DECONVOLUTION_KINDS] if atom else [])
    if main is not None and main not in kinds:
        raise ValueError(f"main={main!r} is not one of the fitted kinds {kinds}")
    # folds and the effective sample size over trips: every segment of a trip carries the
    # trip estimate's error (estimation.fleet.trip_estimate), so the segments of one trip are
    # not independent measurements
    res = uq.fit_deconvolved(x, se, lower=lo, upper=hi, weights=w, groups=grp, kinds=kinds,
                             atom=lo if any("+atom" in k for k in kinds) else None, rng=seed)
    kind = main or res.best_kind
    notes = []
    if res.outside:
        notes.append(f"{res.outside} of {x.size} estimates lie more than 5 standard errors "
                     f"outside the mass range [{lo:g}, {hi:g}] kg: check the range "
                     "(--mass-range) or the calibration (--model)")
    return FleetDistribution(
        main=res.fits[kind].distribution, main_kind=kind, result=res, x_kg=x, se_kg=se,
        weights=w, groups=grp, samples=samples, mass_range_kg=(lo, hi),
        selected_by="user (--main)" if main else "cross-validated marginal log-likelihood",
        notes=notes)


def quantile_summary(dist: uq.Distribution) -> dict[str, float]:
    """Mean, std and the 1/5/50/95/99 % quantiles (kg) of ``dist``."""
    q = np.asarray(dist.ppf([0.01, 0.05, 0.5, 0.95, 0.99]), float)
    return {"mean_kg": float(dist.mean()), "std_kg": float(dist.std()),
            "q01_kg": float(q[0]), "q05_kg": float(q[1]), "q50_kg": float(q[2]),
            "q95_kg": float(q[3]), "q99_kg": float(q[4])}


def weighted_quantile_summary(values: np.ndarray, weights: np.ndarray | None = None
                              ) -> dict[str, float]:
    """The same statistics of weighted values (e.g. the simulated truth, one per second).

    The quantile is the smallest value whose cumulative weight reaches the level.
    """
    v = np.asarray(values, float)
    w = np.ones(v.size) if weights is None else np.asarray(weights, float)
    o = np.argsort(v, kind="stable")
    v, w = v[o], w[o] / w.sum()
    c = np.cumsum(w)
    m = float(w @ v)

    def q(p):
        return float(v[min(int(np.searchsorted(c, p - 1e-12)), v.size - 1)])

    return {"mean_kg": m, "std_kg": float(math.sqrt(w @ (v - m) ** 2)),
            "q01_kg": q(0.01), "q05_kg": q(0.05), "q50_kg": q(0.5), "q95_kg": q(0.95),
            "q99_kg": q(0.99)}
