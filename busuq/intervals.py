"""Bootstrap interval estimates of a paired relative change: ``mean(x) / mean(ref) - 1``.

A controller and the passive reference are run on the same episodes, so episode ``i`` of
``x`` and of ``ref`` share mass, road class, speed and road; resampling keeps the pairs
together (a paired bootstrap, Efron & Tibshirani 1993, ch. 14):

- :func:`paired_change_interval`: one run of a controller; resample the episodes with
  replacement, ``B`` times, and take the bias-corrected and accelerated (BCa) interval of
  the ``B`` statistics (Efron 1987, *Better bootstrap confidence intervals*, JASA 82):
  ``alpha_1 = Phi(z_0 + (z_0 + z_a) / (1 - a (z_0 + z_a)))`` with ``z_0`` the normal
  quantile of the share of resampled statistics below the estimate and the acceleration
  ``a = sum(d^3) / (6 sum(d^2)^1.5)``, ``d_i = mean(theta_(.)) - theta_(i)`` over the
  leave-one-out (jackknife) estimates; or the plain percentile interval.
- :func:`hierarchical_change_interval`: several training runs (seeds) of a learned policy,
  ``x`` of shape ``(runs, episodes)``; a two-stage bootstrap: resample the runs (whole
  runs, with replacement), then the episodes (paired with ``ref``, the same episodes for
  every run); percentile interval (Davison & Hinkley 1997, sec. 3.8, resampling both
  stages).
- :func:`paired_gap_interval`, :func:`hierarchical_gap_interval`: the difference of two
  such changes on the same episodes (a controller on the bus as built minus the same
  controller, or its counterpart, on the ideal bus: the benchmark's reality gap); each
  resample draws the episodes once for both conditions, so a controller compared with
  itself has a gap of exactly 0.

On few training seeds this is the interval estimate rliable (Agarwal et al. 2021, *Deep
RL at the edge of the statistical precipice*, NeurIPS) asks for, but not its
``StratifiedBootstrap``, which resamples the runs independently within each task: here
the tasks would be the episodes, themselves a sample that must be resampled, and a
training seed's effect is shared by all its episodes, so resampling runs per episode
averages that effect out. Measured on synthetic data (100 episodes, 400 repetitions,
nominal 95 %): with a run effect of 5 % (10 %) of the mean the per-episode stratified
interval covered the truth in 85 % (59-64 %) of the repetitions, the two-stage one in
95 % (83-91 %); with no run effect both over-cover (98-100 %).

Every function takes a ``numpy.random.Generator`` (or a seed): same seed, same interval.
rliable itself is not used: besides the stratification above, its resampling draws from
NumPy's global random state (``np.random.choice``), which this package never relies on,
and it needs ``arch``, ``seaborn`` and ``pandas`` for a few lines of indexing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr, ndtri

from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["Interval", "hierarchical_change_interval", "hierarchical_gap_interval",
           "paired_change_interval", "paired_gap_interval", "relative_change"]

#: Resamples drawn per chunk (bounds the memory of the index arrays).
_CHUNK = 2000


@dataclass(frozen=True)
class Interval:
    """A point estimate and its two-sided confidence interval.

    Attributes:
        value: the estimate on the data (``mean(x) / mean(ref) - 1``).
        low, high: the interval's ends.
        confidence: the interval's nominal coverage (e.g. 0.95).
        method: ``"bca"``, ``"percentile"`` or ``"two-stage percentile"``.
        n_resamples: bootstrap resamples behind it.
    """

    value: float
    low: float
    high: float
    confidence: float
    method: str
    n_resamples: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-able ``{"value", "low", "high"}``."""
        return {"value": self.value, "low": self.low, "high": self.high}


def relative_change(x: NDArray, ref: NDArray) -> float:
    """``mean(x) / mean(ref) - 1`` (negative: ``x`` lower than the reference)."""
    return float(np.mean(x) / np.mean(ref) - 1.0)


def _check(x: Any, ref: Any, confidence: float, n_resamples: int,
           runs: bool = False) -> tuple[NDArray, NDArray]:
    xa = np.asarray(x, float)
    ra = np.asarray(ref, float)
    check_number("confidence", confidence, "", 0.0, 1.0, lo_open=True, hi_open=True)
    check_count("n_resamples", n_resamples, 100)
    want = 2 if runs else 1
    if xa.ndim != want or ra.ndim != 1 or xa.shape[-1] != ra.shape[0]:
        shape = "(runs, episodes)" if runs else "(episodes,)"
        raise ValueError(f"x of shape {xa.shape} and ref of shape {ra.shape}: expected x "
                         f"{shape} and ref (episodes,) with the same episodes")
    if ra.shape[0] < 2:
        raise ValueError(f"{ra.shape[0]} episode(s): a bootstrap interval needs at least 2")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ra))):
        raise ValueError("x and ref must be finite")
    if np.any(ra <= 0.0) or np.any(xa < 0.0):
        raise ValueError("ref must be positive and x non-negative (RMS values)")
    return xa, ra


def _resampled_changes(x: NDArray, ref: NDArray, rng: np.random.Generator,
                       n_resamples: int) -> NDArray:
    """``(B,)`` statistics of paired resamples of the episodes (chunked)."""
    n = ref.shape[0]
    out = np.empty(n_resamples)
    for start in range(0, n_resamples, _CHUNK):
        b = min(_CHUNK, n_resamples - start)
        idx = rng.integers(0, n, (b, n))
        out[start:start + b] = x[idx].mean(axis=1) / ref[idx].mean(axis=1) - 1.0
    return out


def paired_change_interval(x: Any, ref: Any, *, rng: np.random.Generator | int | None = 0,
                           n_resamples: int = 10_000, confidence: float = 0.95,
                           method: str = "bca") -> Interval:
    """Paired bootstrap interval of ``mean(x) / mean(ref) - 1``.

    Args:
        x: ``(episodes,)`` per-episode values of the controller (e.g. W_k RMS, m/s^2).
        ref: ``(episodes,)`` the reference's values on the same episodes.
        rng: a ``numpy.random.Generator`` or a seed.
        n_resamples: bootstrap resamples ``B`` (>= 100).
        confidence: two-sided coverage in (0, 1).
        method: ``"bca"`` (bias-corrected and accelerated) or ``"percentile"``.

    Returns:
        The :class:`Interval`; a degenerate one (``low = high = value``) when every
        resample gives the same statistic (e.g. ``x`` proportional to ``ref``).
    """
    xa, ra = _check(x, ref, confidence, n_resamples)
    check_choice("method", method, ("bca", "percentile"))
    gen = np.random.default_rng(rng)
    theta = relative_change(xa, ra)
    boot = _resampled_changes(xa, ra, gen, n_resamples)
    jack = (xa.sum() - xa) / (ra.sum() - ra) - 1.0  # leave-one-out estimates
    return _bca_interval(theta, boot, jack, confidence, method, n_resamples)


def _bca_interval(theta: float, boot: NDArray, jack: NDArray, confidence: float, method: str,
                  n_resamples: int) -> Interval:
    """The BCa (or percentile) interval of the estimate ``theta`` from its ``(B,)``
    bootstrap statistics and its ``(n,)`` leave-one-out (jackknife) estimates; degenerate
    (``low = high = value``) when every resample gives the same statistic."""
    alpha = 0.5 * (1.0 - confidence)
    tol = 1e-12 * max(1.0, abs(theta))
    if np.ptp(boot) <= tol:
        return Interval(theta, theta, theta, confidence, method, n_resamples)
    probs = np.array([alpha, 1.0 - alpha])
    if method == "bca":
        below = np.mean(boot < theta - tol) + 0.5 * np.mean(np.abs(boot - theta) <= tol)
        z0 = float(ndtri(np.clip(below, 1.0 / (n_resamples + 1), n_resamples / (n_resamples + 1))))
        n = jack.shape[0]
        d = jack.mean() - jack
        ss = float(np.sum(d * d))
        a = float(np.sum(d**3)) / (6.0 * ss**1.5) if ss > 0 and n > 2 else 0.0
        z = ndtri(probs)
        probs = ndtr(z0 + (z0 + z) / (1.0 - a * (z0 + z)))
    low, high = np.quantile(boot, probs)
    return Interval(theta, float(low), float(high), confidence, method, n_resamples)


def hierarchical_change_interval(x: Any, ref: Any, *,
                                 rng: np.random.Generator | int | None = 0,
                                 n_resamples: int = 10_000,
                                 confidence: float = 0.95) -> Interval:
    """Two-stage bootstrap interval over training runs, then episodes.

    Args:
        x: ``(runs, episodes)`` per-episode values of each training run (seed) of a
            policy, every run on the same episodes as ``ref``.
        ref: ``(episodes,)`` the reference's values.
        rng, n_resamples, confidence: as for :func:`paired_change_interval`.

    Returns:
        The percentile :class:`Interval` of ``mean(x**) / mean(ref*) - 1``: each resample
        draws ``runs`` whole runs with replacement, then the episodes with replacement
        (the same for the runs and ``ref``); the estimate is over all runs and episodes.
    """
    xa, ra = _check(x, ref, confidence, n_resamples, runs=True)
    gen = np.random.default_rng(rng)
    runs, n = xa.shape
    theta = relative_change(xa, ra)
    boot = np.empty(n_resamples)
    chunk = max(1, _CHUNK // runs)
    for start in range(0, n_resamples, chunk):
        b = min(chunk, n_resamples - start)
        run = gen.integers(0, runs, (b, runs))
        idx = gen.integers(0, n, (b, n))
        boot[start:start + b] = (xa[run[:, :, None], idx[:, None, :]].mean(axis=(1, 2))
                                 / ra[idx].mean(axis=1) - 1.0)
    alpha = 0.5 * (1.0 - confidence)
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return Interval(theta, float(low), float(high), confidence, "two-stage percentile",
                    n_resamples)


def _check_gap(x_a: Any, ref_a: Any, x_b: Any, ref_b: Any, confidence: float,
               n_resamples: int, runs: bool) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    xa, ra = _check(x_a, ref_a, confidence, n_resamples, runs)
    xb, rb = _check(x_b, ref_b, confidence, n_resamples, runs)
    if ra.shape != rb.shape:
        raise ValueError(f"ref_a of shape {ra.shape} and ref_b of shape {rb.shape}: a gap "
                         "compares two changes on the same episodes")
    return xa, ra, xb, rb


def paired_gap_interval(x_a: Any, ref_a: Any, x_b: Any, ref_b: Any, *,
                        rng: np.random.Generator | int | None = 0,
                        n_resamples: int = 10_000, confidence: float = 0.95,
                        method: str = "bca") -> Interval:
    """Paired bootstrap interval of the difference of two changes on the same episodes.

    The statistic is ``(mean(x_b) / mean(ref_b) - 1) - (mean(x_a) / mean(ref_a) - 1)``:
    e.g. a controller's change against passive on the bus as built (``b``) minus its change
    on the ideal bus (``a``), episode ``i`` of all four arrays sharing mass, road class,
    speed and road. Each resample draws the episodes once for all four arrays; the interval
    is BCa with the jackknife of the same statistic (or the percentile interval).

    Args:
        x_a, ref_a: ``(episodes,)`` the controller and its reference in condition ``a``.
        x_b, ref_b: ``(episodes,)`` the same in condition ``b``.
        rng, n_resamples, confidence, method: as for :func:`paired_change_interval`.

    Returns:
        The :class:`Interval`; exactly ``0`` with ``low = high = 0`` when ``b`` is ``a``
        (every resample gives 0).

    Example:
        >>> import numpy as np
        >>> x = np.random.default_rng(0).uniform(1.0, 2.0, 50)
        >>> ref = x + 1.0
        >>> paired_gap_interval(x, ref, x, ref).to_dict()
        {'value': 0.0, 'low': 0.0, 'high': 0.0}
    """
    xa, ra, xb, rb = _check_gap(x_a, ref_a, x_b, ref_b, confidence, n_resamples, False)
    check_choice("method", method, ("bca", "percentile"))
    gen = np.random.default_rng(rng)
    theta = (float(np.mean(xb) / np.mean(rb)) - 1.0) - (float(np.mean(xa) / np.mean(ra)) - 1.0)
    n = ra.shape[0]
    boot = np.empty(n_resamples)
    for start in range(0, n_resamples, _CHUNK):
        b = min(_CHUNK, n_resamples - start)
        idx = gen.integers(0, n, (b, n))
        boot[start:start + b] = ((xb[idx].mean(axis=1) / rb[idx].mean(axis=1) - 1.0)
                                 - (xa[idx].mean(axis=1) / ra[idx].mean(axis=1) - 1.0))
    jack = (((xb.sum() - xb) / (rb.sum() - rb) - 1.0)
            - ((xa.sum() - xa) / (ra.sum() - ra) - 1.0))
    return _bca_interval(theta, boot, jack, confidence, method, n_resamples)


def hierarchical_gap_interval(x_a: Any, ref_a: Any, x_b: Any, ref_b: Any, *,
                              paired_runs: bool,
                              rng: np.random.Generator | int | None = 0,
                              n_resamples: int = 10_000,
                              confidence: float = 0.95) -> Interval:
    """Two-stage bootstrap interval of the difference of two changes of learned policies.

    The statistic is that of :func:`paired_gap_interval` over all runs and episodes:
    ``(mean(x_b) / mean(ref_b) - 1) - (mean(x_a) / mean(ref_a) - 1)``. Each resample draws
    the training runs with replacement, then the episodes (once for all four arrays);
    percentile interval, as :func:`hierarchical_change_interval`.

    Args:
        x_a: ``(runs_a, episodes)`` per-episode values of each training run in condition
            ``a``; ``ref_a`` ``(episodes,)`` its reference.
        x_b, ref_b: the same in condition ``b``.
        paired_runs: the rows of ``x_a`` and ``x_b`` are the same training runs (the same
            networks evaluated in both conditions): one draw of run indices serves both
            (``runs_a == runs_b`` required). Otherwise (two policies, e.g. one trained for
            each bus) their runs are drawn independently.
        rng, n_resamples, confidence: as for :func:`paired_change_interval`.

    Returns:
        The percentile :class:`Interval`; exactly 0 when ``b`` is ``a`` and the runs are
        paired.
    """
    xa, ra, xb, rb = _check_gap(x_a, ref_a, x_b, ref_b, confidence, n_resamples, True)
    if paired_runs and xa.shape[0] != xb.shape[0]:
        raise ValueError(f"paired_runs=True needs as many runs in both conditions; got "
                         f"{xa.shape[0]} and {xb.shape[0]}")
    gen = np.random.default_rng(rng)
    n = ra.shape[0]
    theta = relative_change(xb, rb) - relative_change(xa, ra)
    boot = np.empty(n_resamples)
    chunk = max(1, _CHUNK // max(xa.shape[0], xb.shape[0]))
    for start in range(0, n_resamples, chunk):
        b = min(chunk, n_resamples - start)
        run_a = gen.integers(0, xa.shape[0], (b, xa.shape[0]))
        run_b = run_a if paired_runs else gen.integers(0, xb.shape[0], (b, xb.shape[0]))
        idx = gen.integers(0, n, (b, n))
        boot[start:start + b] = (
            (xb[run_b[:, :, None], idx[:, None, :]].mean(axis=(1, 2)) / rb[idx].mean(axis=1))
            - (xa[run_a[:, :, None], idx[:, None, :]].mean(axis=(1, 2))
               / ra[idx].mean(axis=1)))
    alpha = 0.5 * (1.0 - confidence)
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    if np.ptp(boot) <= 1e-12 * max(1.0, abs(theta)):
        low = high = theta
    return Interval(theta, float(low), float(high), confidence, "two-stage percentile",
                    n_resamples)
