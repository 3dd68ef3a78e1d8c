"""Uncertainty propagation: Monte Carlo, quasi-Monte Carlo and polynomial chaos (chaospy).

A *model* maps a batch of inputs ``x`` of shape ``(n, d)`` (physical units, one row per
sample, columns in the order of the :class:`~busuq.uq.distributions.Joint`) to outputs of
shape ``(n, ...)``: a scalar per sample ``(n,)``, a time series ``(n, T)``, or any trailing
shape. All statistics keep the trailing shape.

Polynomial chaos is built on a standard germ: xi ~ N(0, 1) (Hermite, default) or
U(-1, 1) (Legendre) per input, mapped to the physical input by the inverse CDF
(x = F^-1(Phi(xi)) resp. F^-1((xi + 1)/2)). Building the expansion directly on inputs near
15,000 kg is numerically useless; on the germ it is exact to round-off for smooth models.

Every expansion reports one honest error figure, :attr:`PCEResult.validation_error`: an
estimate of the relative generalisation error E[(y - y_hat)^2] / Var[y] over the input
distribution (see :func:`pce` for how it is estimated per fit, and why).

Example:
    >>> import numpy as np
    >>> from busuq.uq import Normal, pce, monte_carlo
    >>> model = lambda x: np.exp(x[:, 0] / 1000.0)      # lognormal output
    >>> r = pce(model, Normal(500.0, 100.0), n=9)       # degree 8, 9 Gauss-Hermite nodes
    >>> r.degree, r.n_evaluations
    (8, 9)
    >>> exact = np.exp(0.5 + 0.5 * 0.1 ** 2)
    >>> bool(abs(r.mean / exact - 1) < 1e-12), bool(r.validation_error < 1e-8)
    (True, True)
    >>> r.validation_method, r.n_validation, r.loo_error is None  # 20 independent points
    ('independent', 20, True)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import chaospy
import numpy as np
from scipy.linalg import solve_triangular

from busuq.uq.distributions import Joint, as_joint, as_rng
from busuq.uq.sampling import uniform_points
from busuq.utils.validation import check_count

__all__ = [
    "SampleResult",
    "PCEResult",
    "monte_carlo",
    "quasi_monte_carlo",
    "pce",
    "propagate",
    "to_chaospy",
    "from_chaospy",
    "n_terms",
    "loo_errors",
    "select_regression_degree",
    "stratified_sobol",
    "StratifiedSobol",
    "PROPAGATION_METHODS",
    "DEFAULT_N_VALIDATION",
]

#: methods of :func:`propagate`.
PROPAGATION_METHODS = ("mc", "qmc", "pce")
Model = Callable[[np.ndarray], Any]


def to_chaospy(x: Any) -> np.ndarray:
    """Convert samples from the ``(n, d)`` layout used here to chaospy's ``(d, n)``."""
    x = np.asarray(x, dtype=float)
    return x[None, :] if x.ndim == 1 else x.T


def from_chaospy(a: Any) -> np.ndarray:
    """Convert chaospy's ``(d, n)`` samples to the ``(n, d)`` layout used here."""
    a = np.asarray(a, dtype=float)
    return a[:, None] if a.ndim == 1 else a.T


def n_terms(degree: int, d: int) -> int:
    """Number of terms of a total-degree expansion: C(degree + d, d)."""
    return math.comb(int(degree) + int(d), int(d))


def _evaluate(model: Model, x: np.ndarray) -> np.ndarray:
    y = np.asarray(model(x), dtype=float)
    if y.ndim == 0 or y.shape[0] != x.shape[0]:
        raise ValueError(f"model returned shape {y.shape} for {x.shape[0]} input rows; "
                         f"expected ({x.shape[0]}, ...)")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"model returned {int(np.sum(~np.isfinite(y)))} non-finite values")
    return y


@dataclass
class SampleResult:
    """Outcome of :func:`monte_carlo` / :func:`quasi_monte_carlo`.

    Attributes:
        method: ``"mc"`` or ``"qmc"``.
        inputs: shape ``(n, d)``.
        outputs: shape ``(n, ...)``.
        mean: sample mean, shape ``(...)``.
        variance: sample variance (ddof = 1), shape ``(...)``.
        joint: the input distribution.
        sequence: point set (``"random"``, ``"sobol"``, ``"halton"``).
    """

    method: str
    inputs: np.ndarray
    outputs: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    joint: Joint
    sequence: str = "random"

    @property
    def std(self) -> np.ndarray:
        """Sample standard deviation, shape ``(...)``."""
        return np.sqrt(self.variance)

    @property
    def n_evaluations(self) -> int:
        """Number of model evaluations."""
        return int(self.inputs.shape[0])

    def response_samples(self, n: int | None = None, rng: Any = None) -> np.ndarray:
        """The output samples ``(n, ...)`` (``n``/``rng`` are ignored: no surrogate)."""
        return self.outputs


def _sampled(model, dists, n, rng, sequence, method) -> SampleResult:
    j = as_joint(dists)
    n = check_count("n", n, lo=2)
    x = j.ppf(uniform_points(n, j.dim, sequence, rng))
    y = _evaluate(model, x)
    return SampleResult(method, x, y, y.mean(axis=0), y.var(axis=0, ddof=1), j, sequence)


def monte_carlo(model: Model, dists: Any, n: int, rng: Any = None) -> SampleResult:
    """Plain Monte Carlo: ``n`` i.i.d. inputs (inverse CDF of ``rng.random``), one batch call.

    Args:
        model: ``(n, d) -> (n, ...)``.
        dists: a Distribution, a sequence of them, or a Joint.
        n: number of samples (>= 2).
        rng: Generator or seed.
    """
    return _sampled(model, dists, n, rng, "random", "mc")


def quasi_monte_carlo(model: Model, dists: Any, n: int, rng: Any = None,
                      sequence: str = "sobol") -> SampleResult:
    """Quasi-Monte Carlo with a scrambled Sobol or Halton set (scrambling seeded by ``rng``).

    Powers of two keep Sobol's balance properties.
    """
    if sequence not in ("sobol", "halton"):
        raise ValueError(f"sequence={sequence!r} is not 'sobol' or 'halton'")
    return _sampled(model, dists, n, rng, sequence, "qmc")


# ----------------------------------------------------------------------------------------
# polynomial chaos
# ----------------------------------------------------------------------------------------
_GERMS = ("normal", "uniform")
_FITS = ("quadrature", "regression")
#: Independent evaluations behind a quadrature fit's ``validation_error`` by default.
DEFAULT_N_VALIDATION = 20


def _germ_dist(germ: str):
    return chaospy.Normal(0.0, 1.0) if germ == "normal" else chaospy.Uniform(-1.0, 1.0)


def _germ_inv(germ: str, u: np.ndarray) -> np.ndarray:
    """Map uniforms ``u`` (n, d) to germ values (n, d) with the chaospy germ's ``inv``."""
    n, d = u.shape
    gd = chaospy.Iid(_germ_dist(germ), d) if d > 1 else _germ_dist(germ)
    return from_chaospy(np.asarray(gd.inv(to_chaospy(u) if d > 1 else u[:, 0])).reshape(d, n))


def _germ_to_physical(joint: Joint, germ: str, xi: np.ndarray) -> np.ndarray:
    if germ == "normal":
        return joint.from_normal_germ(xi)
    return joint.ppf(np.clip((xi + 1.0) / 2.0, 0.0, 1.0))


def _physical_to_germ(joint: Joint, germ: str, x: np.ndarray) -> np.ndarray:
    if germ == "normal":
        return joint.to_normal_germ(x)
    return 2.0 * joint.cdf(x) - 1.0


def _basis_matrix(xi: np.ndarray, multi: np.ndarray, germ: str) -> np.ndarray:
    """Orthonormal product basis at germ points ``xi`` (m, d): shape (m, P)."""
    degree = int(multi.max()) if multi.size else 0
    uni = chaospy.generate_expansion(degree, _germ_dist(germ), normed=True)
    out = np.ones((xi.shape[0], multi.shape[0]))
    for j in range(xi.shape[1]):
        vals = np.asarray(uni(xi[:, j]), dtype=float).reshape(degree + 1, -1)  # (p+1, m)
        out *= vals[multi[:, j], :].T
    return out


def _relative(mse: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, float]:
    """Per output ``mse / var`` (0/0 = 0, x/0 = inf) and the pooled ``sum mse / sum var``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        per = np.where(var > 0, mse / var, np.where(mse > 0, np.inf, 0.0))
    tot_var, tot_mse = float(var.sum()), float(mse.sum())
    pooled = tot_mse / tot_var if tot_var > 0 else (0.0 if tot_mse == 0 else math.inf)
    return per, pooled


def loo_errors(phi: np.ndarray, y2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                          np.ndarray, float]:
    """Leave-one-out statistics of the least-squares fit of ``y2`` (n, k) on ``phi`` (n, P).

    The LOO residual of sample i is ``(y_i - y_hat_i) / (1 - h_i)`` with ``h_i`` the i-th
    diagonal element of the hat matrix ``phi (phi^T phi)^-1 phi^T`` (exact, no refit).

    - standard relative LOO error (Blatman & Sudret 2010):
      ``eps_LOO = mean_i(residual_i^2) / var(y)`` (variance with ddof = 1);
    - corrected LOO error (Chapelle, Vapnik & Bengio 2002; Blatman 2009, the variant
      OpenTURNS reports): ``eps_LOO * T`` with
      ``T = n / (n - P) * (1 + tr(C^-1) / n)``, ``C = phi^T phi / n`` the empirical Gram
      matrix of the basis, which corrects the optimism of the LOO estimate when n is not
      much larger than P (T -> 1 as n / P grows).

    Requires n > P. Returns (MSE of the LOO residuals per output (k,), output variances (k,),
    standard relative LOO per output, corrected per output, the correction factor T).
    """
    n, p = phi.shape
    if n <= p:
        raise ValueError(f"leave-one-out needs more samples than basis terms; n={n}, P={p}")
    q, r = np.linalg.qr(phi)
    h = np.minimum(np.sum(q * q, axis=1), 1.0 - 1e-12)
    coef = solve_triangular(r, q.T @ y2)
    res = (y2 - phi @ coef) / (1.0 - h)[:, None]
    mse = np.mean(res**2, axis=0)
    var = np.var(y2, axis=0, ddof=1)
    r_inv = solve_triangular(r, np.eye(p))
    trace_c_inv_over_n = float(np.sum(r_inv**2))  # tr((phi^T phi)^-1) = tr(C^-1) / n
    t = n / (n - p) * (1.0 + trace_c_inv_over_n)
    per, _ = _relative(mse, var)
    return mse, var, per, per * t, t


@dataclass
class PCEResult:
    """A polynomial chaos expansion y(xi) = sum_k c_k Psi_k(xi) on an orthonormal germ basis.

    Attributes:
        fit: ``"quadrature"`` (pseudo-spectral, Gauss nodes) or ``"regression"``.
        germ: ``"normal"`` (Hermite) or ``"uniform"`` (Legendre on [-1, 1]).
        degree: total degree p.
        multi_indices: shape ``(P, d)``, graded order (the constant term first).
        coefficients: shape ``(P, ...)``.
        germ_nodes: evaluation points in germ space, shape ``(n, d)``.
        inputs: the same points in physical units, shape ``(n, d)``.
        outputs: model outputs, shape ``(n, ...)``.
        weights: node weights (quadrature weights, or 1/n), shape ``(n,)``.
        mean: c_0, shape ``(...)``.
        variance: sum of c_k^2 over k >= 1, shape ``(...)``.
        validation_error: the relative generalisation error estimate, pooled over outputs
            (``sum of mean squared errors / sum of output variances``): how far the surrogate
            is from the model on inputs drawn from the input distribution, relative to the
            output's variance (0 = exact, 1 = no better than the mean). Estimated as said by
            ``validation_method``.
        validation_error_output: the same per output, shape ``(...)``.
        validation_method: ``"independent"`` (mean squared error at ``n_validation`` fresh
            model evaluations at inputs drawn from the input distribution with the fit's
            ``rng``, relative to their sample variance) or ``"corrected_loo"`` (regression:
            :attr:`corrected_loo_error`, no extra evaluations).
        validation_inputs, validation_outputs: the independent evaluations, shapes
            ``(m, d)`` and ``(m, ...)`` (``None`` for ``"corrected_loo"``).
        loo_error: the standard relative leave-one-out error of a regression fit (Blatman &
            Sudret 2010), pooled over outputs; ``None`` for a quadrature fit, whose
            pseudo-spectral projection is no least-squares fit with a leave-one-out formula.
        loo_error_output: the same per output, shape ``(...)``, or ``None``.
        corrected_loo_error: the small-sample corrected leave-one-out error (Chapelle et al.
            2002 / Blatman 2009, as OpenTURNS reports it) of a regression fit, pooled;
            ``None`` for quadrature. See :func:`loo_errors`.
        corrected_loo_error_output: the same per output, or ``None``.
        degree_selection: how :attr:`degree` was chosen: ``"given"`` (the caller's),
            ``"budget"`` (quadrature: from the evaluations) or ``"corrected_loo"``
            (regression: the degree of least pooled corrected leave-one-out error among
            :attr:`degree_errors`).
        degree_errors: for ``"corrected_loo"``, ``{degree: pooled corrected LOO error}`` of
            every candidate degree fitted to the same evaluations; else ``None``.
        sobol_first, sobol_total: first-order and total Sobol indices, shape ``(d, ...)``
            (0 where the variance is 0).
        joint: input distribution.
    """

    fit: str
    germ: str
    degree: int
    multi_indices: np.ndarray
    coefficients: np.ndarray
    germ_nodes: np.ndarray
    inputs: np.ndarray
    outputs: np.ndarray
    weights: np.ndarray
    validation_error: float
    validation_error_output: np.ndarray
    validation_method: str
    joint: Joint
    validation_inputs: np.ndarray | None = None
    validation_outputs: np.ndarray | None = None
    loo_error: float | None = None
    loo_error_output: np.ndarray | None = None
    corrected_loo_error: float | None = None
    corrected_loo_error_output: np.ndarray | None = None
    degree_selection: str = "given"
    degree_errors: dict[int, float] | None = None
    mean: np.ndarray = field(init=False)
    variance: np.ndarray = field(init=False)
    sobol_first: np.ndarray = field(init=False)
    sobol_total: np.ndarray = field(init=False)
    method: str = "pce"

    def __post_init__(self) -> None:
        c = self.coefficients
        self.mean = c[0].copy()
        c2 = c[1:] ** 2
        self.variance = c2.sum(axis=0)
        nz = self.multi_indices[1:] > 0  # (P-1, d)
        only = nz & (nz.sum(axis=1, keepdims=True) == 1)
        shape = (self.joint.dim, *c.shape[1:])
        first, total = np.zeros(shape), np.zeros(shape)
        for j in range(self.joint.dim):
            first[j] = np.tensordot(only[:, j].astype(float), c2, axes=1)
            total[j] = np.tensordot(nz[:, j].astype(float), c2, axes=1)
        v = self.variance
        with np.errstate(divide="ignore", invalid="ignore"):
            self.sobol_first = np.where(v > 0, first / v, 0.0)
            self.sobol_total = np.where(v > 0, total / v, 0.0)

    @property
    def std(self) -> np.ndarray:
        """Standard deviation from the coefficients, shape ``(...)``."""
        return np.sqrt(self.variance)

    @property
    def n_evaluations(self) -> int:
        """Number of model evaluations of the fit (the validation points not included)."""
        return int(self.inputs.shape[0])

    @property
    def n_validation(self) -> int:
        """Number of independent model evaluations behind :attr:`validation_error` (0 for a
        corrected leave-one-out estimate)."""
        return 0 if self.validation_inputs is None else int(self.validation_inputs.shape[0])

    @property
    def n_terms(self) -> int:
        """Number of basis terms P."""
        return int(self.multi_indices.shape[0])

    def predict_germ(self, xi: Any) -> np.ndarray:
        """Evaluate the expansion at germ points ``xi`` (m, d): shape ``(m, ...)``."""
        xi = self.joint._cols(xi, "xi")
        phi = _basis_matrix(xi, self.multi_indices, self.germ)
        return np.tensordot(phi, self.coefficients, axes=1)

    def predict(self, x: Any) -> np.ndarray:
        """Evaluate the surrogate at physical inputs ``x`` (m, d): shape ``(m, ...)``."""
        x = self.joint._cols(x, "x")
        return self.predict_germ(_physical_to_germ(self.joint, self.germ, x))

    def response_samples(self, n: int, rng: Any = None) -> np.ndarray:
        """``n`` output samples ``(n, ...)`` of the surrogate at random germ draws (``rng``)."""
        n = check_count("n", n, lo=1)
        u = as_rng(rng).random((n, self.joint.dim))
        return self.predict_germ(_germ_inv(self.germ, u))


def _auto_regression_degree(n: int, d: int, oversampling: float) -> int:
    """The largest degree p with ``oversampling`` x P(p) <= n and P(p) < n."""
    p = 0
    while n_terms(p + 1, d) * oversampling <= n and n_terms(p + 1, d) < n:
        p += 1
    return p


#: Pooled corrected LOO errors closer than this to the least count as equal when the
#: regression degree is chosen (relative squared errors at the floor of double precision:
#: an expansion that is exact from some degree on takes that degree, not a higher one).
DEGREE_ERROR_TIE: float = 1e-16


def _multi_indices(degree: int, d: int) -> np.ndarray:
    return np.asarray(chaospy.glexindex(0, int(degree) + 1, d, graded=True, reverse=True),
                      dtype=int).reshape(-1, d)


def select_regression_degree(xi: np.ndarray, y2: np.ndarray, germ: str, max_degree: int,
                             criterion: Callable[[np.ndarray, np.ndarray], float] | None = None,
                             out_shape: tuple[int, ...] | None = None
                             ) -> tuple[int, dict[int, float]]:
    """The degree of least corrected leave-one-out error, and every candidate's.

    Every total degree ``0..max_degree`` with fewer terms than points is fitted by least
    squares to the same evaluations ``y2`` (n, k) at germ points ``xi`` (n, d); its error
    is the corrected LOO of :func:`loo_errors`, by default pooled over the outputs (sum of
    the corrected mean squared LOO residuals over the sum of the output variances), else
    ``criterion(per-output corrected LOO errors, output variances)`` with both arrays of
    ``out_shape`` (e.g. pooled within each response and the worst response taken, where
    the outputs have different units). The least one wins; errors within
    :data:`DEGREE_ERROR_TIE` of it count as equal and the lowest such degree is taken.

    This is the degree-adaptive least-squares PCE of UQLab and OpenTURNS: the correction
    factor grows fast with the number of terms for a given sample, so a degree the points
    cannot support is not chosen (nor reported: a figure that means nothing, as the
    corrected LOO of a degree-9 fit on 20 Hermite points, 1e8 times the plain LOO).
    """
    n, d = xi.shape
    errors: dict[int, float] = {}
    for p in range(int(max_degree) + 1):
        multi = _multi_indices(p, d)
        if multi.shape[0] >= n:
            break
        mse, var, _, per_c, t = loo_errors(_basis_matrix(xi, multi, germ), y2)
        if criterion is None:
            errors[p] = _relative(mse * t, var)[1]
        else:
            shape = out_shape if out_shape is not None else per_c.shape
            errors[p] = float(criterion(per_c.reshape(shape), var.reshape(shape)))
    finite = [e for e in errors.values() if math.isfinite(e)]
    if not finite:
        return 0, errors
    best = min(finite)
    chosen = min(p for p, e in errors.items() if math.isfinite(e) and e <= best + DEGREE_ERROR_TIE)
    return chosen, errors


def pce(
    model: Model,
    dists: Any,
    n: int | None = None,
    *,
    degree: int | None = None,
    fit: str = "quadrature",
    germ: str = "normal",
    rng: Any = None,
    sampler: str = "sobol",
    oversampling: float = 2.0,
    sparse: bool = False,
    n_validation: int | None = None,
    degree_criterion: Callable[[np.ndarray, np.ndarray], float] | None = None,
) -> PCEResult:
    """Polynomial chaos expansion of ``model`` on a standard germ, with an honest error figure.

    Degree and evaluations:

    - ``fit="quadrature"``: Gauss nodes of the germ (tensor grid, or Smolyak with
      ``sparse=True``), coefficients by pseudo-spectral projection. Without ``degree``,
      q = floor(n^(1/d)) nodes per input and degree q - 1 (d = 1: n nodes, degree n - 1).
      With ``degree``, (degree + 1)^d nodes; more than ``n`` (if given) is an error.
    - ``fit="regression"``: ``n`` points (``sampler`` "random"/"sobol"/"halton" drawn with
      ``rng`` and mapped by the chaospy germ's ``inv``), least squares. Without ``degree``,
      degree-adaptive (as UQLab and OpenTURNS): every degree up to the largest p with
      ``oversampling`` x P(p) <= n is fitted to the same points and the one of least
      pooled corrected leave-one-out error is kept (:func:`select_regression_degree`;
      :attr:`PCEResult.degree_errors` lists them); a ``degree`` needs n > P(p) =
      C(p + d, d).

    The error figure, :attr:`PCEResult.validation_error`, estimates the relative
    generalisation error ``E[(y - y_hat)^2] / Var[y]`` over the input distribution:

    - quadrature: from ``n_validation`` (default 20) *independent* model evaluations at
      inputs drawn from the input distribution with ``rng`` (after any regression points),
      ``sum (y_i - y_hat_i)^2 / sum (y_i - mean y)^2``. This costs evaluations beyond the
      ``n`` of the fit, but it is the estimate that is honest here: a Gauss rule puts its
      outer nodes where the input has almost no probability (a 20-node Gauss-Hermite rule
      reaches 7.6 sigma with weights of 1e-13), so a leave-one-out average over the nodes is
      either weighted by the quadrature weights (then blind to the nodes where the fit is
      poor) or unweighted (then dominated by extrapolation to 7 sigma); and the change from
      degree p to p + 1 needs a whole new rule (Gauss nodes do not nest), as expensive as
      validation points, while it underestimates slowly converging expansions. The estimate
      is unbiased, its spread shrinks as 1 / sqrt(m): with the default 20 points it is
      within about a factor 3 of the truth where the error is spread over the inputs, but
      an error confined to a region the points rarely visit (beyond 3 sigma of a normal
      input, a narrow kink) is underestimated: raise ``n_validation`` there.
    - regression: the corrected leave-one-out error (:func:`loo_errors`, free: no extra
      evaluations); the standard relative LOO error is reported beside it as
      :attr:`PCEResult.loo_error`. With ``n_validation > 0``, the independent estimate as
      for quadrature instead (both LOO figures are still reported). On a bounded (uniform)
      germ the corrected LOO is within a factor 2 of the truth in busuq's tests. On a
      normal germ the regression points do not reach the tails where a high-degree
      least-squares fit may diverge; the plain LOO cannot see that (it underestimates by
      10-100x there), the correction factor does, and grows without bound with the degree
      at a given sample (about 1e8 for degree 9 on 20 Hermite points), which is why the
      degree-adaptive choice keeps a degree whose corrected figure is still meaningful.

    Args:
        model: ``(n, d) -> (n, ...)``.
        dists: a Distribution, a sequence of them, or a Joint.
        n: evaluation budget of the fit (required for regression).
        degree: total degree (>= 0); default from ``n``.
        fit, germ, rng, sampler, oversampling, sparse: see above.
        n_validation: independent evaluations for ``validation_error`` (quadrature: >= 2,
            default 20; regression: default 0, the corrected LOO, or >= 2).
        degree_criterion: regression without ``degree``: how the per-output corrected LOO
            errors (and the output variances) of a candidate degree are reduced to the one
            number the degree is chosen by (default: pooled, as ``validation_error``); see
            :func:`select_regression_degree`.

    Returns:
        A :class:`PCEResult` (mean, variance, validation error, Sobol indices, surrogate).

    Raises:
        ValueError: degree too high for the sample count, bad options.
    """
    j = as_joint(dists)
    d = j.dim
    if germ not in _GERMS:
        raise ValueError(f"germ={germ!r} is not one of {_GERMS}")
    if fit not in _FITS:
        raise ValueError(f"fit={fit!r} is not one of {_FITS}")
    if degree is not None and (isinstance(degree, bool) or not isinstance(
            degree, (int, np.integer)) or degree < 0):
        raise ValueError(f"degree={degree!r} is outside the allowed range [0, inf)")
    if n_validation is None:
        n_validation = DEFAULT_N_VALIDATION if fit == "quadrature" else 0
    lowest = 2 if fit == "quadrature" else 0
    if (isinstance(n_validation, bool) or not isinstance(n_validation, (int, np.integer))
            or n_validation < lowest or n_validation == 1):
        raise ValueError(f"n_validation={n_validation!r} evaluations is outside the allowed "
                         f"range {'[2' if lowest else '0 or [2'}, inf) for fit={fit!r}")
    g = as_rng(rng)
    gd = chaospy.Iid(_germ_dist(germ), d) if d > 1 else _germ_dist(germ)
    selection = "given"
    if fit == "quadrature":
        if degree is None:
            selection = "budget"
            if n is None:
                raise ValueError("pce: give n (evaluations) or degree")
            n = check_count("n", n, lo=2 ** d)
            q = int(math.floor(n ** (1.0 / d) + 1e-9))
            degree = q - 1
        elif n is not None and not sparse and (degree + 1) ** d > n:
            raise ValueError(
                f"degree={degree} needs (degree + 1)^d = {(degree + 1) ** d} quadrature "
                f"evaluations for d={d} inputs; n={n} is too few (allowed degree <= "
                f"{int(math.floor(n ** (1.0 / d) + 1e-9)) - 1})"
            )
        nodes, weights = chaospy.generate_quadrature(int(degree), gd, rule="gaussian",
                                                     sparse=sparse)
        xi = from_chaospy(nodes)
        w = np.asarray(weights, dtype=float)
        if sparse and n is not None and xi.shape[0] > n:
            raise ValueError(f"degree={degree} needs {xi.shape[0]} sparse-grid evaluations "
                             f"for d={d}; n={n} is too few")
    else:
        if n is None:
            raise ValueError("pce: fit='regression' needs n (the number of evaluations)")
        n = check_count("n", n, lo=2)
        if degree is None:
            selection = "corrected_loo"
        elif n_terms(degree, d) >= n:
            raise ValueError(
                f"degree={degree} has P={n_terms(degree, d)} terms for d={d} inputs; "
                f"regression needs n > P evaluations, got n={n} (allowed degree <= "
                f"{_auto_regression_degree(n, d, 1.0)})"
            )
        xi = _germ_inv(germ, uniform_points(n, d, sampler, g))
        w = np.full(n, 1.0 / n)

    x = _germ_to_physical(j, germ, xi)
    y = _evaluate(model, x)
    out_shape = y.shape[1:]
    y2 = y.reshape(y.shape[0], -1)
    degree_errors = None
    if selection == "corrected_loo":
        degree, degree_errors = select_regression_degree(
            xi, y2, germ, _auto_regression_degree(n, d, float(oversampling)),
            degree_criterion, out_shape)
    multi = _multi_indices(int(degree), d)
    phi = _basis_matrix(xi, multi, germ)
    if fit == "quadrature":
        coef = phi.T @ (w[:, None] * y2)
    else:
        coef, *_ = np.linalg.lstsq(phi, y2, rcond=None)
    coefficients = coef.reshape((multi.shape[0], *out_shape))
    loo: dict[str, Any] = {}
    if fit == "regression":
        loo_mse, loo_var, per, per_c, t = loo_errors(phi, y2)
        loo = {"loo_error": _relative(loo_mse, loo_var)[1],
               "loo_error_output": per.reshape(out_shape),
               "corrected_loo_error": _relative(loo_mse * t, loo_var)[1],
               "corrected_loo_error_output": per_c.reshape(out_shape)}
    if n_validation:
        xi_v = _germ_inv(germ, g.random((int(n_validation), d)))
        x_v = _germ_to_physical(j, germ, xi_v)
        y_v = _evaluate(model, x_v)
        yv2 = y_v.reshape(y_v.shape[0], -1)
        pred = _basis_matrix(xi_v, multi, germ) @ coef
        per_v, pooled_v = _relative(np.mean((yv2 - pred) ** 2, axis=0),
                                    np.var(yv2, axis=0, ddof=1))
        validation = {"validation_error": pooled_v,
                      "validation_error_output": per_v.reshape(out_shape),
                      "validation_method": "independent", "validation_inputs": x_v,
                      "validation_outputs": y_v}
    else:
        validation = {"validation_error": loo["corrected_loo_error"],
                      "validation_error_output": loo["corrected_loo_error_output"],
                      "validation_method": "corrected_loo"}
    return PCEResult(
        fit=fit, germ=germ, degree=int(degree), multi_indices=multi, coefficients=coefficients,
        germ_nodes=xi, inputs=x, outputs=y, weights=w, joint=j, **validation, **loo,
        degree_selection=selection, degree_errors=degree_errors,
    )


@dataclass
class StratifiedSobol:
    """Moments and Sobol indices of ``y(x, k)`` with a discrete input ``k`` and one PCE of
    the continuous inputs ``x`` per level of ``k`` (:func:`stratified_sobol`).

    Attributes:
        mean, variance: of ``y`` over ``x`` and ``k``, shape ``(...)``.
        sobol_first, sobol_total: shape ``(d + 1, ...)``: the ``d`` continuous inputs in
            the order of the expansions' Joint, then the discrete input (0 where the
            variance is 0).
        level_means: ``E[y | k]`` per level, shape ``(levels, ...)``.
    """

    mean: np.ndarray
    variance: np.ndarray
    sobol_first: np.ndarray
    sobol_total: np.ndarray
    level_means: np.ndarray


def stratified_sobol(results: Any, weights: Any) -> StratifiedSobol:
    """Sobol indices of a model with one discrete input, from one PCE per level.

    ``results[k]`` expands ``y(x, k)`` over the continuous inputs ``x`` (the same Joint and
    germ at every level); level ``k`` has probability ``weights[k]``. With the levels'
    coefficients on one orthonormal basis (the union of their multi-indices, absent terms
    0), ``c^k_a``, and their average ``cbar_a = sum_k w_k c^k_a``, the exact variance
    decomposition of the expansion in ``(x, k)`` is

    - ``V = sum_k w_k sum_a (c^k_a)^2 - mean^2``, ``mean = cbar_0``;
    - input ``j`` of ``x``: first order ``sum_{a only j} cbar_a^2 / V`` (the variance of
      ``E[y | x_j]``), total ``sum_k w_k sum_{a: a_j > 0} (c^k_a)^2 / V``;
    - the discrete input: first order ``sum_k w_k (c^k_0 - mean)^2 / V`` (the variance of
      ``E[y | k]``), total ``1 - sum_{a != 0} cbar_a^2 / V`` (one minus the variance of
      ``E[y | x]``).

    This is what one expansion in ``(x, k)`` with a complete basis in ``k`` (a discrete
    input of L levels is spanned by polynomials of degree < L on them) would give, so an
    integer input keeps the polynomial chaos exact in it instead of fitting a step.

    Example:
        >>> import numpy as np
        >>> from busuq.uq import FromScipy, pce, stratified_sobol
        >>> from scipy import stats
        >>> u = [FromScipy(stats.uniform(0.0, 1.0))]
        >>> fits = [pce(lambda x, k=k: x[:, 0] + k, u, 5, fit="regression", germ="uniform",
        ...             degree=1, rng=0) for k in (0, 1)]
        >>> r = stratified_sobol(fits, [0.5, 0.5])   # Var x = 1/12, Var k = 1/4
        >>> [round(float(v), 12) for v in (r.mean, r.variance, *r.sobol_first)]
        [1.0, 0.333333333333, 0.25, 0.75]
    """
    res = list(results)
    w = np.asarray(weights, dtype=float)
    if not res or w.shape != (len(res),):
        raise ValueError(f"weights of shape {w.shape}: expected one per expansion "
                         f"({len(res)})")
    if np.any(w < 0) or not math.isclose(float(w.sum()), 1.0, rel_tol=1e-12):
        raise ValueError(f"weights={w.tolist()} must be non-negative and sum to 1")
    d = res[0].joint.dim
    if any(r.joint.dim != d or r.germ != res[0].germ for r in res):
        raise ValueError("stratified_sobol: every expansion needs the same inputs and germ")
    terms = sorted({tuple(int(v) for v in m) for r in res for m in r.multi_indices},
                   key=lambda m: (sum(m), tuple(-v for v in m)))
    index = {m: i for i, m in enumerate(terms)}
    shape = res[0].coefficients.shape[1:]
    c = np.zeros((len(res), len(terms), *shape))
    for k, r in enumerate(res):
        for m, coef in zip(r.multi_indices, r.coefficients, strict=True):
            c[k, index[tuple(int(v) for v in m)]] = coef
    multi = np.asarray(terms, dtype=int).reshape(len(terms), d)
    zero = index[(0,) * d]
    cbar = np.tensordot(w, c, axes=1)  # (P, ...)
    mean = cbar[zero]
    second = np.tensordot(w, np.sum(c**2, axis=1), axes=1)
    variance = second - mean**2
    nz = multi > 0
    only = nz & (nz.sum(axis=1, keepdims=True) == 1)
    first = np.zeros((d + 1, *shape))
    total = np.zeros((d + 1, *shape))
    c2w = np.tensordot(w, c**2, axes=1)  # (P, ...): sum_k w_k (c^k_a)^2
    for j in range(d):
        first[j] = np.tensordot(only[:, j].astype(float), cbar**2, axes=1)
        total[j] = np.tensordot(nz[:, j].astype(float), c2w, axes=1)
    first[d] = np.tensordot(w, (c[:, zero] - mean) ** 2, axes=1)
    explained = np.tensordot(nz.any(axis=1).astype(float), cbar**2, axes=1)
    total[d] = variance - explained
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = variance > 0
        first = np.where(pos, first / np.where(pos, variance, 1.0), 0.0)
        total = np.where(pos, total / np.where(pos, variance, 1.0), 0.0)
    return StratifiedSobol(mean=mean, variance=variance, sobol_first=first,
                           sobol_total=total, level_means=c[:, zero].copy())


def propagate(model: Model, dists: Any, method: str = "mc", n: int | None = None,
              rng: Any = None, **options: Any) -> SampleResult | PCEResult:
    """Propagate input uncertainty through ``model`` with ``method`` "mc", "qmc" or "pce".

    ``options`` go to :func:`quasi_monte_carlo` (``sequence``) or :func:`pce` (``degree``,
    ``fit``, ``germ``, ``sampler``, ``oversampling``, ``sparse``). Every result has
    ``mean``, ``variance``, ``std``, ``n_evaluations`` and ``response_samples(n, rng)``.

    Example:
        >>> import numpy as np
        >>> from busuq.uq import Normal, propagate
        >>> r = propagate(lambda x: 2.0 * x[:, 0], Normal(1.0, 0.5), "pce", n=3)
        >>> [round(float(v), 12) for v in (r.mean, r.variance)]
        [2.0, 1.0]
    """
    if method == "mc":
        return monte_carlo(model, dists, n, rng, **options)
    if method == "qmc":
        return quasi_monte_carlo(model, dists, n, rng, **options)
    if method == "pce":
        return pce(model, dists, n, rng=rng, **options)
    raise ValueError(f"method={method!r} is not one of {PROPAGATION_METHODS}")
