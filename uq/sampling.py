"""Sampling: acceptance-rejection of arbitrary densities, inverse-CDF, and scipy QMC.

Example:
    >>> import numpy as np
    >>> from busuq.uq import rejection_sample
    >>> res = rejection_sample(lambda x: x * (1 - x) ** 4, 1000, rng=0, lower=0.0, upper=1.0)
    >>> res.samples.shape, bool(0.0 <= res.samples.min() and res.samples.max() <= 1.0)
    ((1000,), True)
    >>> bool(abs(res.acceptance_rate - res.theoretical_rate) < 0.05)
    True
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import integrate
from scipy.stats import qmc

from busuq.uq.distributions import (
    Distribution,
    Joint,
    Normal,
    as_joint,
    as_rng,
    check_density_values,
)
from busuq.utils.validation import check_count

__all__ = [
    "RejectionResult",
    "rejection_sample",
    "inverse_cdf_sample",
    "uniform_points",
    "sample_inputs",
    "SAMPLING_METHODS",
]

#: Point sets accepted by :func:`uniform_points` / :func:`sample_inputs`.
SAMPLING_METHODS = ("random", "sobol", "halton")


@dataclass(frozen=True)
class RejectionResult:
    """Outcome of :func:`rejection_sample`.

    Attributes:
        samples: accepted samples, shape ``(n,)``.
        acceptance_rate: accepted / proposed over all proposals drawn.
        theoretical_rate: 1/M, M = envelope area / density mass (the expected rate).
        M: bound of (normalised density) / (proposal density).
        mass: integral of the (unnormalised) density on the grid (Simpson).
        n_proposed: number of proposals drawn.
        n_accepted: number accepted (>= n; the surplus of the last batch is dropped).
        envelope: ``"piecewise"``, ``"uniform"``, ``"normal"`` or ``"proposal"``.
        violations: proposals where the density exceeded the envelope (should be 0; if not,
            the envelope was too tight and the samples are slightly biased: raise ``safety``).
    """

    samples: np.ndarray
    acceptance_rate: float
    theoretical_rate: float
    M: float
    mass: float
    n_proposed: int
    n_accepted: int
    envelope: str
    violations: int


def _eval_density(f: Callable[[np.ndarray], Any], x: np.ndarray, where: str) -> np.ndarray:
    v = np.asarray(f(x), dtype=float)
    if v.shape != x.shape:
        raise ValueError(f"{where}: density returned shape {v.shape} for input shape {x.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{where}: density is not finite at x={x[~np.isfinite(v)][0]!r}")
    if np.any(v < 0.0):
        raise ValueError(f"{where}: density is negative at x={x[v < 0.0][0]!r}; must be >= 0")
    return v


def rejection_sample(
    density: Callable[[np.ndarray], Any] | Distribution,
    n: int,
    rng: np.random.Generator | int | None = None,
    *,
    lower: float | None = None,
    upper: float | None = None,
    proposal: str | Distribution = "auto",
    n_cells: int = 512,
    points_per_cell: int = 9,
    safety: float = 1.05,
    max_proposals: int = 100_000_000,
) -> RejectionResult:
    """Acceptance-rejection sampling of an arbitrary, possibly unnormalised 1-D density.

    The envelope is built from the density itself (never hand-set):

    - ``"piecewise"`` (default on a finite interval): ``n_cells`` equal cells; each cell's
      height is ``safety`` times the density's maximum over ``points_per_cell`` points of
      the cell (ends included).
    - ``"uniform"``: one cell (a uniform proposal, M from the maximum on the grid).
    - ``"normal"`` (default on an infinite interval; needs ``density`` to be a Distribution
      or a ``proposal`` to find the region of mass): a normal proposal with the density's
      mean and 1.5 times its std, M = ``safety`` x max(f/g) on a wide grid.
    - a :class:`Distribution`: that proposal, M = ``safety`` x max(f/g) on a grid spanning
      its 1e-9 and 1 - 1e-9 quantiles.

    The density is validated on the grid: negative, non-finite values or zero mass raise.

    Args:
        density: callable mapping an array ``(m,)`` to density values ``(m,)``, or a
            Distribution (its ``pdf`` and support are used).
        n: number of samples.
        rng: Generator or seed.
        lower, upper: interval (default: the Distribution's support, else required).
        proposal: see above.
        n_cells, points_per_cell: envelope grid.
        safety: factor (>= 1) applied to the grid maximum.
        max_proposals: abort (ValueError) past this many proposals.

    Returns:
        A :class:`RejectionResult`.

    Raises:
        ValueError: invalid density, interval or options.
    """
    n = check_count("n", n, lo=0)
    g = as_rng(rng)
    if not (isinstance(safety, (int, float)) and safety >= 1.0):
        raise ValueError(f"safety={safety!r} is outside the allowed range [1, inf)")
    if n_cells < 1 or points_per_cell < 2:
        raise ValueError(f"n_cells={n_cells} must be >= 1 and points_per_cell="
                         f"{points_per_cell} >= 2")
    dist = density if isinstance(density, Distribution) else None
    if dist is not None and dist.atoms:
        raise ValueError(f"density {type(dist).__name__} has point masses "
                         f"{[v for v, _ in dist.atoms]}: acceptance-rejection on its density "
                         "would drop them; sample it by inverse CDF (dist.sample / ppf)")
    f = dist.pdf if dist is not None else density
    if not callable(f):
        raise ValueError(f"density={density!r} is neither callable nor a Distribution")
    lo = lower if lower is not None else (dist.support[0] if dist is not None else -math.inf)
    hi = upper if upper is not None else (dist.support[1] if dist is not None else math.inf)
    lo, hi = float(lo), float(hi)
    if not lo < hi:
        raise ValueError(f"lower={lo}, upper={hi}: need lower < upper")
    finite = math.isfinite(lo) and math.isfinite(hi)
    mode = proposal if isinstance(proposal, str) else "proposal"
    if mode == "auto":
        mode = "piecewise" if finite else "normal"
    if mode not in ("piecewise", "uniform", "normal", "proposal"):
        raise ValueError(f"proposal={proposal!r} is not 'auto', 'piecewise', 'uniform', "
                         "'normal' or a Distribution")
    if mode in ("piecewise", "uniform") and not finite:
        raise ValueError(f"proposal={mode!r} needs a finite interval; got [{lo}, {hi}]")

    # ---- grid bounds and density check -------------------------------------------------
    if finite:
        glo, ghi = lo, hi
    elif isinstance(proposal, Distribution):
        glo, ghi = (float(v) for v in proposal.ppf(np.array([1e-9, 1 - 1e-9])))
        glo, ghi = max(glo, lo), min(ghi, hi)
    elif dist is not None:
        glo, ghi = (float(v) for v in dist.ppf(np.array([1e-12, 1 - 1e-12])))
        glo, ghi = max(glo, lo), min(ghi, hi)
    else:
        raise ValueError(
            f"density on the infinite interval [{lo}, {hi}]: give finite lower/upper, a "
            "Distribution as density, or a proposal Distribution"
        )
    cells = 1 if mode == "uniform" else n_cells
    edges = np.linspace(glo, ghi, cells + 1)
    sub = np.linspace(0.0, 1.0, points_per_cell)
    grid = (edges[:-1, None] + np.diff(edges)[:, None] * sub[None, :])  # (cells, p)
    fine = np.linspace(glo, ghi, 8 * max(n_cells, 64) + 1)
    f_fine = _eval_density(f, fine, "rejection_sample")
    check_density_values(f_fine, "rejection_sample: density")
    mass = float(integrate.simpson(f_fine, x=fine))
    if not mass > 0.0:
        raise ValueError("rejection_sample: density has zero mass on the interval")

    if mode in ("piecewise", "uniform"):
        f_grid = _eval_density(f, grid.ravel(), "rejection_sample").reshape(grid.shape)
        if mode == "uniform":
            f_grid = np.concatenate([f_grid.ravel(), f_fine])[None, :]
        heights = safety * f_grid.max(axis=1)
        areas = heights * np.diff(edges)
        area = float(areas.sum())
        cum = np.cumsum(areas) / area

        def propose(m: int) -> tuple[np.ndarray, np.ndarray]:
            k = np.minimum(np.searchsorted(cum, g.random(m), side="right"), cells - 1)
            x = edges[k] + (edges[k + 1] - edges[k]) * g.random(m)
            return x, heights[k]

    else:
        if mode == "normal":
            m1 = float(integrate.simpson(fine * f_fine, x=fine)) / mass
            sd = math.sqrt(float(integrate.simpson((fine - m1) ** 2 * f_fine, x=fine)) / mass)
            prop: Distribution = Normal(m1, 1.5 * sd)
            wide = np.linspace(max(lo, m1 - 15 * sd), min(hi, m1 + 15 * sd), 16 * n_cells + 1)
        else:
            prop = proposal  # type: ignore[assignment]
            wide = np.union1d(np.linspace(glo, ghi, 16 * n_cells + 1), fine)
        fw = _eval_density(f, wide, "rejection_sample")
        gw = prop.pdf(wide)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(fw > 0, fw / gw, 0.0)
        if not np.all(np.isfinite(ratio)):
            raise ValueError("rejection_sample: the density is positive where the proposal "
                             "density is 0; choose a proposal covering the support")
        rmax = float(ratio.max())
        if mode == "normal" and max(ratio[0], ratio[-1]) > 1e-3 * rmax and (
                math.isinf(lo) or math.isinf(hi)):
            raise ValueError("rejection_sample: density tails are heavier than the automatic "
                             "normal proposal; give finite lower/upper or a proposal")
        Mp = safety * rmax
        area = Mp

        def propose(m: int) -> tuple[np.ndarray, np.ndarray]:
            x = prop.sample(m, g)
            inside = (x >= lo) & (x <= hi)
            env = np.where(inside, Mp * prop.pdf(x), np.inf)  # outside: always rejected
            return x, env

    M = area / mass
    out: list[np.ndarray] = []
    n_prop = n_acc = viol = 0
    while n_acc < n:
        m = min(int(math.ceil((n - n_acc) * M * 1.2)) + 64, 2_000_000)
        x, env = propose(m)
        fx = _eval_density(f, x, "rejection_sample")
        viol += int(np.sum(fx > env))
        acc = g.random(m) * env < fx
        out.append(x[acc])
        n_prop += m
        n_acc += int(acc.sum())
        if n_prop > max_proposals:
            raise ValueError(f"rejection_sample: more than max_proposals={max_proposals} "
                             f"proposals for n={n} (acceptance rate {n_acc / n_prop:.3g})")
    if viol:
        warnings.warn(f"rejection_sample: density exceeded the envelope at {viol} of {n_prop} "
                      "proposals; increase safety or n_cells", UserWarning, stacklevel=2)
    samples = np.concatenate(out)[:n] if out else np.empty(0)
    return RejectionResult(samples, n_acc / n_prop if n_prop else math.nan, 1.0 / M, M, mass,
                           n_prop, n_acc, mode, viol)


def inverse_cdf_sample(
    dists: Distribution | Joint | Any, n: int, rng: np.random.Generator | int | None = None
) -> np.ndarray:
    """Inverse-CDF samples: ``ppf(rng.random(...))``.

    Returns:
        shape ``(n,)`` for one Distribution, ``(n, d)`` for a Joint or a sequence.
    """
    n = check_count("n", n, lo=0)
    if isinstance(dists, Distribution):
        return dists.ppf(as_rng(rng).random(n))
    return as_joint(dists).ppf(as_rng(rng).random((n, as_joint(dists).dim)))


def uniform_points(
    n: int,
    d: int,
    method: str = "random",
    rng: np.random.Generator | int | None = None,
    *,
    scramble: bool = True,
) -> np.ndarray:
    """``n`` points in the open unit cube (0, 1)^d, shape ``(n, d)``.

    Args:
        method: ``"random"`` (``rng.random``), ``"sobol"`` or ``"halton"``
            (``scipy.stats.qmc``, scrambled with ``rng`` unless ``scramble=False``; a
            Sobol ``n`` that is not a power of two loses the balance properties, and scipy's
            warning about it is silenced).
        rng: Generator or seed.

    Points are clipped to [1e-12, 1 - 1e-12] so that an unscrambled point at 0 maps to a
    finite quantile.
    """
    n = check_count("n", n, lo=0)
    d = check_count("d", d, lo=1)
    g = as_rng(rng)
    if method == "random":
        u = g.random((n, int(d)))
    elif method in ("sobol", "halton"):
        eng = (qmc.Sobol if method == "sobol" else qmc.Halton)(int(d), scramble=scramble, rng=g)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*balance properties.*")
            u = eng.random(n)
    else:
        raise ValueError(f"method={method!r} is not one of {SAMPLING_METHODS}")
    return np.clip(u, 1e-12, 1.0 - 1e-12)


def sample_inputs(
    dists: Distribution | Joint | Any,
    n: int,
    method: str = "random",
    rng: np.random.Generator | int | None = None,
    *,
    scramble: bool = True,
) -> np.ndarray:
    """Physical input samples ``(n, d)`` from :func:`uniform_points` mapped by inverse CDF.

    Example:
        >>> from busuq.uq import Normal, sample_inputs
        >>> x = sample_inputs([Normal(0.0, 1.0), Normal(5.0, 2.0)], 8, "sobol", rng=1)
        >>> x.shape
        (8, 2)
    """
    j = as_joint(dists)
    return j.ppf(uniform_points(n, j.dim, method, rng, scramble=scramble))
