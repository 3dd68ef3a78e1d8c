"""One-dimensional input distributions in physical units.

Every distribution exposes the same vectorised interface (:class:`Distribution`): ``pdf``,
``logpdf``, ``cdf``, ``ppf`` (any array shape), the moments ``mean``/``std``/``skewness``, the
``support`` and ``sample(n, rng)``, and serialises to the ``busuq.distribution`` JSON object
with ``to_dict`` (see :mod:`busuq.uq.io`).

Example:
    >>> import numpy as np
    >>> from busuq.uq import Normal, SkewNormal, Truncated
    >>> d = Normal(15100.0, 1510.0)
    >>> round(float(d.cdf(15100.0)), 3)
    0.5
    >>> s = SkewNormal.from_moments(15742.0, 1773.0, -0.3667)
    >>> round(s.mean()), round(s.std()), round(s.skewness(), 4)
    (15742, 1773, -0.3667)
    >>> t = Truncated(Normal(0.0, 1.0), 0.0, np.inf)
    >>> round(t.mean(), 6)  # sqrt(2/pi)
    0.797885
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import integrate, special, stats

from busuq.utils.validation import check_count, check_number

__all__ = [
    "Distribution",
    "Normal",
    "SkewNormal",
    "Truncated",
    "KDE",
    "Histogram",
    "BoundedKDE",
    "Empirical",
    "PointMass",
    "Mixture",
    "FromScipy",
    "Joint",
    "as_joint",
    "as_rng",
    "check_density_values",
    "outside_probability",
    "restrict",
]

_SQRT2 = math.sqrt(2.0)
_SQRT2PI = math.sqrt(2.0 * math.pi)


def as_rng(rng: np.random.Generator | int | np.random.SeedSequence | None) -> np.random.Generator:
    """Return a ``numpy.random.Generator`` from a Generator, a seed or ``None``.

    A Generator is returned as is (it is *not* copied), so successive calls advance it.
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer, np.random.SeedSequence)):
        return np.random.default_rng(rng)
    raise ValueError(
        f"rng={rng!r} is not a numpy Generator, an integer seed or None"
    )


def _samples_1d(samples: Any, name: str = "samples", min_n: int = 2) -> np.ndarray:
    x = np.asarray(samples, dtype=float)
    if x.ndim != 1:
        x = x.ravel()
    if x.size < min_n:
        raise ValueError(f"{name} has {x.size} values; at least {min_n} are needed")
    if not np.all(np.isfinite(x)):
        bad = x[~np.isfinite(x)][0]
        raise ValueError(f"{name} contains a non-finite value ({bad}); all must be finite")
    return x


def check_density_values(values: np.ndarray, where: str = "density") -> None:
    """Raise ``ValueError`` if density values are negative, not finite, or all zero.

    Args:
        values: density values on a grid covering the support, any shape.
        where: a label used in the error message.
    """
    v = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{where} is not finite at {int(np.sum(~np.isfinite(v)))} grid points")
    if np.any(v < 0.0):
        raise ValueError(f"{where} is negative (min {float(v.min()):.6g}); a density must be >= 0")
    if not np.any(v > 0.0):
        raise ValueError(f"{where} has zero mass on its support (it is 0 at every grid point)")


class Distribution(ABC):
    """Base class of the 1-D distributions (physical units, e.g. kg).

    Subclasses implement ``_pdf``, ``_cdf``, ``_ppf`` and ``_moments`` and may override the
    rest. Public methods accept scalars or arrays of any shape and return float arrays of the
    same shape (0-d arrays for scalars).

    Attributes:
        name: optional label (``"real"``, ``"ass1"``...).
        unit: unit of the variable, e.g. ``"kg"``.
        provenance: free text: where the numbers come from.
    """

    kind: str = "base"
    #: number of fitted parameters (for AIC/BIC).
    n_params: int = 0

    def __init__(self, *, name: str | None = None, unit: str = "kg", provenance: str = ""):
        self.name = name
        self.unit = unit
        self.provenance = provenance

    # -- interface -------------------------------------------------------------------------
    def pdf(self, x: Any) -> np.ndarray:
        """Probability density at ``x`` (per unit), same shape as ``x``."""
        return self._pdf(np.asarray(x, dtype=float))

    def logpdf(self, x: Any) -> np.ndarray:
        """Log density at ``x``; ``-inf`` outside the support."""
        with np.errstate(divide="ignore"):
            return np.log(self.pdf(x))

    def cdf(self, x: Any) -> np.ndarray:
        """Cumulative distribution function at ``x``."""
        return self._cdf(np.asarray(x, dtype=float))

    def ppf(self, u: Any) -> np.ndarray:
        """Quantile function (inverse CDF) at probabilities ``u`` in [0, 1]."""
        u = np.asarray(u, dtype=float)
        if np.any((u < 0.0) | (u > 1.0)) or np.any(np.isnan(u)):
            raise ValueError("ppf: probabilities u must lie in [0, 1]")
        return self._ppf(u)

    def mean(self) -> float:
        """Mean in ``unit``."""
        return self._moments()[0]

    def std(self) -> float:
        """Standard deviation in ``unit``."""
        return self._moments()[1]

    def var(self) -> float:
        """Variance in ``unit``**2."""
        return self._moments()[1] ** 2

    def skewness(self) -> float:
        """Third standardised moment (dimensionless)."""
        return self._moments()[2]

    @property
    def support(self) -> tuple[float, float]:
        """``(lo, hi)`` of the support, possibly infinite."""
        return (-math.inf, math.inf)

    @property
    def atoms(self) -> tuple[tuple[float, float], ...]:
        """``((value, probability), ...)``: the point masses (none for a density)."""
        return ()

    def continuous_part(self) -> tuple[Distribution | None, float]:
        """The distribution without its atoms, and the probability it holds.

        ``(c, w)`` with ``self = w c + sum_i p_i delta(v_i)`` over :attr:`atoms`
        (``w = 1 - sum_i p_i``); ``c`` is normalised and has no atoms, ``None`` when
        ``w = 0`` (all probability in atoms). A distribution without atoms is its own
        continuous part.
        """
        return self, 1.0

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Draw ``n`` samples, shape ``(n,)``, by inverse-CDF on ``rng.random(n)``."""
        n = check_count("n", n, lo=0)
        return self._ppf(as_rng(rng).random(n))

    def from_normal_germ(self, xi: Any) -> np.ndarray:
        """Map standard-normal values ``xi`` to this distribution: ``ppf(Phi(xi))``.

        The upper half uses the survival side (``isf(Phi(-xi))``) to keep precision in the
        upper tail.
        """
        xi = np.asarray(xi, dtype=float)
        lo = self._ppf(special.ndtr(np.minimum(xi, 0.0)))
        hi = self._isf(special.ndtr(-np.maximum(xi, 0.0)))
        return np.where(xi <= 0.0, lo, hi)

    def to_normal_germ(self, x: Any) -> np.ndarray:
        """Inverse of :meth:`from_normal_germ`: ``Phi^-1(cdf(x))`` (tails kept precise)."""
        x = np.asarray(x, dtype=float)
        c = self._cdf(x)
        with np.errstate(divide="ignore"):
            lo = special.ndtri(np.clip(c, 0.0, 1.0))
            hi = -special.ndtri(np.clip(self._sf(x), 0.0, 1.0))
        return np.where(c <= 0.5, lo, hi)

    def _isf(self, q: np.ndarray) -> np.ndarray:
        return self._ppf(np.clip(1.0 - q, 0.0, 1.0))

    def _sf(self, x: np.ndarray) -> np.ndarray:
        return 1.0 - self._cdf(x)

    def to_dict(self) -> dict[str, Any]:
        """The ``busuq.distribution`` JSON object (version 1) of this distribution."""
        lo, hi = self.support
        d: dict[str, Any] = {
            "format": "busuq.distribution",
            "version": 1,
            "name": self.name,
            "kind": self.kind,
            "unit": self.unit,
            "params": self._params(),
        }
        samples = self._samples_for_json()
        if samples is not None:
            d["samples"] = [float(v) for v in samples]
        d["support"] = (
            None
            if (math.isinf(lo) and math.isinf(hi))
            else [None if math.isinf(lo) else lo, None if math.isinf(hi) else hi]
        )
        m, s, g = self._moments()
        d["summary"] = {"mean": m, "std": s, "skewness": g}
        d["provenance"] = self.provenance
        return d

    def __repr__(self) -> str:
        p = ", ".join(f"{k}={v!r}" for k, v in self._params().items() if k != "base")
        return f"{type(self).__name__}({p}, name={self.name!r}, unit={self.unit!r})"

    # -- to implement ----------------------------------------------------------------------
    @abstractmethod
    def _pdf(self, x: np.ndarray) -> np.ndarray:
        """Density at ``x`` (float array)."""

    @abstractmethod
    def _cdf(self, x: np.ndarray) -> np.ndarray:
        """Cumulative probability at ``x``."""

    @abstractmethod
    def _ppf(self, u: np.ndarray) -> np.ndarray:
        """Quantile at probabilities ``u`` in [0, 1]."""

    @abstractmethod
    def _moments(self) -> tuple[float, float, float]:
        """``(mean, std, skewness)``."""

    def _params(self) -> dict[str, Any]:
        return {}

    def _samples_for_json(self) -> np.ndarray | None:
        return None


class Normal(Distribution):
    """Normal distribution N(mean, std**2).

    Args:
        mean: mean in ``unit``.
        std: standard deviation in ``unit`` (> 0).
    """

    kind = "normal"
    n_params = 2

    def __init__(self, mean: float, std: float, **meta: Any):
        super().__init__(**meta)
        self.mu = check_number("mean", mean, self.unit, -math.inf, math.inf)
        self.sigma = check_number("std", std, self.unit, 0.0, math.inf, lo_open=True)

    def _pdf(self, x):
        z = (x - self.mu) / self.sigma
        return np.exp(-0.5 * z * z) / (_SQRT2PI * self.sigma)

    def logpdf(self, x):
        z = (np.asarray(x, dtype=float) - self.mu) / self.sigma
        return -0.5 * z * z - math.log(_SQRT2PI * self.sigma)

    def _cdf(self, x):
        return special.ndtr((x - self.mu) / self.sigma)

    def _ppf(self, u):
        return self.mu + self.sigma * special.ndtri(u)

    def _moments(self):
        return (self.mu, self.sigma, 0.0)

    def from_normal_germ(self, xi):
        return self.mu + self.sigma * np.asarray(xi, dtype=float)

    def to_normal_germ(self, x):
        return (np.asarray(x, dtype=float) - self.mu) / self.sigma

    def sample(self, n, rng=None):
        return self.mu + self.sigma * as_rng(rng).standard_normal(check_count("n", n, lo=0))

    def _params(self):
        return {"mean": self.mu, "std": self.sigma}


class _FrozenScipy:
    """Density, CDF, quantiles and tails delegated to ``self.frozen`` (a frozen scipy law)."""

    frozen: Any

    def _pdf(self, x):
        return self.frozen.pdf(x)

    def logpdf(self, x):
        return self.frozen.logpdf(np.asarray(x, dtype=float))

    def _cdf(self, x):
        return self.frozen.cdf(x)

    def _ppf(self, u):
        return self.frozen.ppf(u)

    def _isf(self, q):
        return self.frozen.isf(q)

    def _sf(self, x):
        return self.frozen.sf(x)


class SkewNormal(_FrozenScipy, Distribution):
    """Skew-normal distribution (Azzalini), scipy's ``skewnorm(a=shape, loc, scale)``.

    pdf(x) = 2/scale * phi(z) * Phi(shape * z), z = (x - loc) / scale.

    Args:
        loc: location xi in ``unit``.
        scale: scale omega in ``unit`` (> 0).
        shape: shape alpha (dimensionless); negative = left-skewed.
    """

    kind = "skewnorm"
    n_params = 3

    def __init__(self, loc: float, scale: float, shape: float, **meta: Any):
        super().__init__(**meta)
        self.loc = check_number("loc", loc, self.unit, -math.inf, math.inf)
        self.scale = check_number("scale", scale, self.unit, 0.0, math.inf, lo_open=True)
        self.shape = check_number("shape", shape, "", -math.inf, math.inf)
        self.frozen = stats.skewnorm(self.shape, loc=self.loc, scale=self.scale)

    @classmethod
    def from_moments(cls, mean: float, std: float, skewness: float, **meta: Any) -> SkewNormal:
        """Method-of-moments skew normal with the given mean, std and skewness.

        delta = sign(g) sqrt(pi/2 |g|^(2/3) / (|g|^(2/3) + ((4 - pi)/2)^(2/3))),
        shape = delta / sqrt(1 - delta^2), scale = std / sqrt(1 - 2 delta^2/pi),
        loc = mean - scale delta sqrt(2/pi).

        Raises:
            ValueError: if |skewness| >= 0.99527 (the skew normal's limit).
        """
        mean = check_number("mean", mean, meta.get("unit", ""), -math.inf, math.inf)
        std = check_number("std", std, meta.get("unit", ""), 0.0, math.inf, lo_open=True)
        g = check_number("skewness", skewness, "", -math.inf, math.inf)
        gmax = math.sqrt(2.0) * (4.0 - math.pi) / (math.pi - 2.0) ** 1.5
        if abs(g) >= gmax:
            raise ValueError(
                f"skewness={g} is outside the skew normal's allowed range "
                f"(-{gmax:.5f}, {gmax:.5f})"
            )
        a = abs(g) ** (2.0 / 3.0)
        delta = math.copysign(
            math.sqrt(math.pi / 2.0 * a / (a + ((4.0 - math.pi) / 2.0) ** (2.0 / 3.0))), g
        )
        shape = delta / math.sqrt(1.0 - delta * delta)
        scale = std / math.sqrt(1.0 - 2.0 * delta * delta / math.pi)
        loc = mean - scale * delta * math.sqrt(2.0 / math.pi)
        return cls(loc, scale, shape, **meta)

    def _moments(self):
        delta = self.shape / math.sqrt(1.0 + self.shape**2)
        b = delta * math.sqrt(2.0 / math.pi)
        mean = self.loc + self.scale * b
        std = self.scale * math.sqrt(1.0 - b * b)
        skew = (4.0 - math.pi) / 2.0 * b**3 / (1.0 - b * b) ** 1.5
        return (mean, std, skew)

    def _params(self):
        return {"loc": self.loc, "scale": self.scale, "shape": self.shape}


def _integrated_moments(
    pdf: Callable[[np.ndarray], np.ndarray] | None, lo: float, hi: float, mass: float,
    atoms: tuple[tuple[float, float], ...] = (),
) -> tuple[float, float, float]:
    """Mean, std, skewness of ``pdf`` on [lo, hi] (possibly infinite) plus ``atoms``.

    The measure is ``(pdf(x) dx + sum_i p_i delta(v_i)) / mass`` (``pdf`` None: atoms
    only); the density part by adaptive quadrature, the atoms exactly.
    """

    def q(f):
        if pdf is None or not lo < hi:
            return 0.0
        return integrate.quad(lambda t: float(f(t) * pdf(np.asarray(t))), lo, hi, limit=200,
                              epsabs=0.0, epsrel=1e-11)[0]

    def moment(f):
        return (q(f) + sum(p * f(v) for v, p in atoms)) / mass

    m = moment(lambda t: t)
    v = moment(lambda t: (t - m) ** 2)
    m3 = moment(lambda t: (t - m) ** 3)
    s = math.sqrt(max(v, 0.0))
    return (m, s, m3 / s**3 if s > 0 else 0.0)


class Truncated(Distribution):
    """A distribution restricted to [lower, upper] and renormalised; its atoms are kept.

    With ``F`` the base's CDF and ``F(lower-)`` its left limit at ``lower`` (an atom at
    ``lower`` is inside the range)::

        mass   = F(upper) - F(lower-)
        cdf(x) = (F(x) - F(lower-)) / mass   for lower <= x <= upper (0 below, 1 above)
        pdf(x) = base.pdf(x) / mass          on [lower, upper] (the continuous part)

    and every atom of the base in [lower, upper] is an atom of probability ``p / mass``.
    The moments include the atoms.

    Args:
        base: the distribution to truncate.
        lower: lower bound in ``unit`` (may be ``-inf``).
        upper: upper bound in ``unit`` (may be ``inf``), > lower.

    Raises:
        ValueError: if the bounds are not ordered or the base has zero mass between them.

    Example:
        >>> m = Mixture([PointMass(12200.0), Normal(16000.0, 2500.0)], [0.3, 0.7])
        >>> t = Truncated(m, 12200.0, 20000.0)
        >>> [(v, round(p, 4)) for v, p in t.atoms]
        [(12200.0, 0.3273)]
        >>> round(float(t.cdf(12200.0)), 4), float(t.ppf(0.2))
        (0.3273, 12200.0)
    """

    kind = "truncated"

    def __init__(self, base: Distribution, lower: float, upper: float, **meta: Any):
        meta.setdefault("unit", base.unit)
        super().__init__(**meta)
        if not isinstance(base, Distribution):
            raise ValueError(f"base={base!r} is not a busuq.uq Distribution")
        lower, upper = float(lower), float(upper)
        if math.isnan(lower) or math.isnan(upper) or not lower < upper:
            raise ValueError(
                f"lower={lower} {self.unit}, upper={upper} {self.unit}: need lower < upper"
            )
        self.base = base
        self.lower, self.upper = lower, upper
        at_lower = sum(p for v, p in base.atoms if v == lower)
        self._flo = float(base.cdf(lower)) - at_lower  # F(lower-)
        self._fhi = float(base.cdf(upper))
        self.mass = self._fhi - self._flo
        if not self.mass > 0.0:
            raise ValueError(
                f"Truncated: base {type(base).__name__} has zero mass on "
                f"[{lower}, {upper}] {self.unit}"
            )
        self._atoms = tuple((v, p / self.mass) for v, p in base.atoms
                            if lower <= v <= upper and p > 0.0)
        self.n_params = base.n_params
        self._mom: tuple[float, float, float] | None = None
        self._cont: tuple[Distribution | None, float] | None = None

    @property
    def support(self):
        blo, bhi = self.base.support
        return (max(self.lower, blo), min(self.upper, bhi))

    @property
    def atoms(self):
        return self._atoms

    def continuous_part(self):
        if not self._atoms and not self.base.atoms:
            return self, 1.0
        if self._cont is None:
            cont, w = self.base.continuous_part()
            inside = (0.0 if cont is None or w <= 0.0
                      else w * float(cont.cdf(self.upper) - cont.cdf(self.lower)))
            self._cont = ((Truncated(cont, self.lower, self.upper, unit=self.unit),
                           min(inside / self.mass, 1.0)) if inside > 0.0 else (None, 0.0))
        return self._cont

    def _pdf(self, x):
        inside = (x >= self.lower) & (x <= self.upper)
        return np.where(inside, self.base.pdf(x), 0.0) / self.mass

    def _cdf(self, x):
        c = (self.base.cdf(np.clip(x, self.lower, self.upper)) - self._flo) / self.mass
        return np.where(x < self.lower, 0.0, np.clip(c, 0.0, 1.0))

    def _ppf(self, u):
        return np.clip(self.base.ppf(np.clip(self._flo + u * self.mass, 0.0, 1.0)),
                       self.lower, self.upper)

    def _moments(self):
        if self._mom is None:
            if isinstance(self.base, Normal):
                a = (self.lower - self.base.mu) / self.base.sigma
                b = (self.upper - self.base.mu) / self.base.sigma
                m, v, s = stats.truncnorm.stats(a, b, moments="mvs")
                self._mom = (self.base.mu + self.base.sigma * float(m),
                             self.base.sigma * math.sqrt(float(v)), float(s))
            else:
                lo, hi = self.support
                cont, w = self.base.continuous_part()
                pdf = None if cont is None or w <= 0.0 else self.base.pdf
                self._mom = _integrated_moments(pdf, lo, hi, self.mass,
                                                tuple((v, p * self.mass)
                                                      for v, p in self._atoms))
        return self._mom

    def _params(self):
        return {
            "base": self.base.to_dict(),
            "lower": None if math.isinf(self.lower) else self.lower,
            "upper": None if math.isinf(self.upper) else self.upper,
        }


_BW_RULES = ("scott", "silverman")


class KDE(Distribution):
    """Gaussian kernel density estimate of 1-D samples.

    pdf(x) = 1/n sum_i phi((x - x_i)/h) / h. The moments are exact for this mixture:
    mean = mean(x_i), var = var0(x_i) + h^2, third central moment = that of the samples.

    Args:
        samples: data, shape ``(n,)``, n >= 2, in ``unit``.
        bandwidth: ``"scott"`` (h = 1.06 s n^-1/5, s = sample std with ddof=1, as
            ``scipy.stats.gaussian_kde``), ``"silverman"`` (h = s (3n/4)^-1/5), or a float:
            the kernel standard deviation h in ``unit`` (> 0).
    """

    kind = "kde"

    def __init__(self, samples: Any, bandwidth: str | float = "scott", **meta: Any):
        super().__init__(**meta)
        x = _samples_1d(samples)
        self.samples = np.sort(x)
        n = x.size
        s = float(np.std(x, ddof=1))
        if isinstance(bandwidth, str):
            if bandwidth not in _BW_RULES:
                raise ValueError(f"bandwidth={bandwidth!r} is not one of {_BW_RULES} or a float")
            if s == 0.0:
                raise ValueError("KDE: samples have zero spread; give bandwidth as a float")
            factor = n ** (-0.2) if bandwidth == "scott" else (0.75 * n) ** (-0.2)
            self.bandwidth = s * factor
            self.bandwidth_rule = bandwidth
        else:
            self.bandwidth = check_number("bandwidth", bandwidth, self.unit, 0.0, math.inf,
                                      lo_open=True)
            self.bandwidth_rule = "fixed"
        self.n_params = 1

    def _over_kernels(self, x: np.ndarray, reduce: Any) -> np.ndarray:
        """``reduce(z)`` over the samples for every point of ``x``, ``z = (x - s_j) / h``
        of shape ``(m, n_samples)``, in blocks of ~2e6 entries (bounded memory)."""
        flat = x.reshape(-1)
        out = np.empty(flat.shape)
        step = max(1, 2_000_000 // self.samples.size)
        for i in range(0, flat.size, step):
            out[i:i + step] = reduce((flat[i:i + step, None] - self.samples[None, :])
                                     / self.bandwidth)
        return out.reshape(x.shape)

    def _pdf(self, x):
        norm = self.samples.size * self.bandwidth * _SQRT2PI
        return self._over_kernels(x, lambda z: np.exp(-0.5 * z * z).sum(axis=1) / norm)

    def _cdf(self, x):
        return self._over_kernels(x, lambda z: special.ndtr(z).mean(axis=1))

    def _sf(self, x):
        return self._over_kernels(x, lambda z: special.ndtr(-z).mean(axis=1))

    def _bisect(self, target: np.ndarray, upper_tail: bool) -> np.ndarray:
        # Vectorised bisection on a bracket that holds all the mass to double precision;
        # on the cdf (increasing) or, for the upper tail, on the sf (decreasing).
        h = self.bandwidth
        flat = target.reshape(-1)
        lo = np.full(flat.shape, self.samples[0] - 40.0 * h)
        hi = np.full(flat.shape, self.samples[-1] + 40.0 * h)
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            left = self._sf(mid) > flat if upper_tail else self._cdf(mid) < flat
            lo = np.where(left, mid, lo)
            hi = np.where(left, hi, mid)
            if np.all(hi - lo <= 1e-12 * np.maximum(1.0, np.abs(hi))):
                break
        out = 0.5 * (lo + hi)
        low_end, high_end = (flat >= 1.0, flat <= 0.0) if upper_tail else (flat <= 0.0,
                                                                           flat >= 1.0)
        out = np.where(low_end, -np.inf, np.where(high_end, np.inf, out))
        return out.reshape(target.shape)

    def _ppf(self, u):
        return self._bisect(u, upper_tail=False)

    def _isf(self, q):
        return self._bisect(q, upper_tail=True)

    def sample(self, n, rng=None):
        """Draw ``n`` samples exactly: a random data point plus kernel noise."""
        g = as_rng(rng)
        n = check_count("n", n, lo=0)
        idx = g.integers(0, self.samples.size, size=n)
        return self.samples[idx] + self.bandwidth * g.standard_normal(n)

    def _moments(self):
        x = self.samples
        m = float(x.mean())
        v0 = float(np.mean((x - m) ** 2))
        m3 = float(np.mean((x - m) ** 3))
        v = v0 + self.bandwidth**2
        return (m, math.sqrt(v), m3 / v**1.5)

    def _params(self):
        return {"bandwidth": self.bandwidth, "bandwidth_rule": self.bandwidth_rule}

    def _samples_for_json(self):
        return self.samples


class Histogram(Distribution):
    """Piecewise-constant density from bin edges and counts.

    pdf(x) = counts[i] / (sum(counts) * (edges[i+1] - edges[i])) on bin i; the CDF is
    piecewise linear and the moments are exact for this density.

    Args:
        edges: bin edges in ``unit``, strictly increasing, shape ``(k + 1,)``.
        counts: non-negative, finite weights per bin, shape ``(k,)``, not all zero.
    """

    kind = "histogram"

    def __init__(self, edges: Any, counts: Any, **meta: Any):
        super().__init__(**meta)
        e = np.asarray(edges, dtype=float).ravel()
        c = np.asarray(counts, dtype=float).ravel()
        if e.size < 2 or c.size != e.size - 1:
            raise ValueError(
                f"Histogram: edges has {e.size} values and counts {c.size}; "
                "need len(edges) == len(counts) + 1 >= 2"
            )
        if not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0):
            raise ValueError("Histogram: edges must be finite and strictly increasing")
        check_density_values(c, "Histogram counts")
        self.edges, self.counts = e, c
        self.widths = np.diff(e)
        self.probs = c / c.sum()
        self.heights = self.probs / self.widths
        self._cum = np.concatenate([[0.0], np.cumsum(self.probs)])
        self._cum[-1] = 1.0
        self.n_params = c.size - 1

    @property
    def support(self):
        return (float(self.edges[0]), float(self.edges[-1]))

    def _bin(self, x):
        return np.clip(np.searchsorted(self.edges, x, side="right") - 1, 0, self.counts.size - 1)

    def _pdf(self, x):
        inside = (x >= self.edges[0]) & (x <= self.edges[-1])
        return np.where(inside, self.heights[self._bin(x)], 0.0)

    def _cdf(self, x):
        i = self._bin(x)
        c = self._cum[i] + self.heights[i] * (np.clip(x, self.edges[0], self.edges[-1])
                                              - self.edges[i])
        return np.clip(c, 0.0, 1.0)

    def _ppf(self, u):
        i = np.clip(np.searchsorted(self._cum, u, side="right") - 1, 0, self.counts.size - 1)
        # skip empty bins: searchsorted(side=right) already lands on the last bin with cum <= u
        h = self.heights[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = self.edges[i] + np.where(h > 0, (u - self._cum[i]) / h, 0.0)
        return np.clip(x, self.edges[0], self.edges[-1])

    def _moments(self):
        a, b, p = self.edges[:-1], self.edges[1:], self.probs
        m1 = float(np.sum(p * (a + b) / 2.0))
        # central moments about m1 of the uniform pieces
        a0, b0 = a - m1, b - m1
        m2 = float(np.sum(p * (a0**2 + a0 * b0 + b0**2) / 3.0))
        m3 = float(np.sum(p * (a0**3 + a0**2 * b0 + a0 * b0**2 + b0**3) / 4.0))
        s = math.sqrt(m2)
        return (m1, s, m3 / s**3)

    def _params(self):
        return {"edges": [float(v) for v in self.edges], "counts": [float(v) for v in self.counts]}


def _normal_partial_moments(c: np.ndarray, h: float, a: float, b: float) -> np.ndarray:
    """``int_a^b x^k phi((x - c)/h)/h dx`` for k = 0..3, shape ``(4,) + c.shape``.

    With ``z = (x - c)/h``, ``alpha = (a - c)/h``, ``beta = (b - c)/h``: J0 = Phi(beta) -
    Phi(alpha), J1 = phi(alpha) - phi(beta), J2 = J0 + alpha phi(alpha) - beta phi(beta),
    J3 = (alpha^2 + 2) phi(alpha) - (beta^2 + 2) phi(beta), and x^k = (c + h z)^k expanded.
    """
    c = np.asarray(c, dtype=float)
    al, be = (a - c) / h, (b - c) / h

    def phi(z):
        return np.where(np.isfinite(z), np.exp(-0.5 * np.where(np.isfinite(z), z, 0.0) ** 2)
                        / _SQRT2PI, 0.0)

    def zpow_phi(z, k):  # z^k phi(z), 0 at +-inf
        zf = np.where(np.isfinite(z), z, 0.0)
        return np.where(np.isfinite(z), zf**k * phi(z), 0.0)

    j0 = special.ndtr(be) - special.ndtr(al)
    j1 = phi(al) - phi(be)
    j2 = j0 + zpow_phi(al, 1) - zpow_phi(be, 1)
    j3 = zpow_phi(al, 2) + 2.0 * phi(al) - zpow_phi(be, 2) - 2.0 * phi(be)
    return np.stack([
        j0,
        c * j0 + h * j1,
        c**2 * j0 + 2.0 * c * h * j1 + h**2 * j2,
        c**3 * j0 + 3.0 * c**2 * h * j1 + 3.0 * c * h**2 * j2 + h**3 * j3,
    ])


class BoundedKDE(Distribution):
    """Weighted Gaussian kernel density on [lower, upper], boundary-corrected by reflection.

    Each kernel is reflected at both bounds and renormalised, so every kernel puts all its
    probability inside [a, b] = [lower, upper] and the density does not leak past a bound::

        pdf(x) = sum_i w_i [phi_h(x - p_i) + phi_h(x + p_i - 2a) + phi_h(x + p_i - 2b)] / Z_i
        Z_i    = Phi((2b - a - p_i)/h) - Phi((2a - b - p_i)/h)

    for a <= x <= b (0 outside), phi_h the N(0, h^2) density. The CDF is closed-form, the
    moments are exact (partial moments of the reflected normal pieces), the quantile is a
    bisection on [a, b].

    Args:
        points: kernel centres in ``unit``, shape ``(n,)``, inside [lower, upper].
        bandwidth: kernel standard deviation h in ``unit`` (> 0).
        lower, upper: the finite bounds of the support, lower < upper.
        weights: non-negative kernel weights (default equal), normalised to sum 1.
    """

    kind = "bounded_kde"

    def __init__(self, points: Any, bandwidth: float, lower: float, upper: float,
                 weights: Any = None, **meta: Any):
        super().__init__(**meta)
        p = _samples_1d(points, "points", min_n=1)
        self.lower = check_number("lower", lower, self.unit, -math.inf, math.inf)
        self.upper = check_number("upper", upper, self.unit, -math.inf, math.inf)
        if not self.lower < self.upper:
            raise ValueError(f"lower={self.lower} {self.unit}, upper={self.upper} {self.unit}: "
                             "need lower < upper")
        if np.any((p < self.lower) | (p > self.upper)):
            bad = p[(p < self.lower) | (p > self.upper)][0]
            raise ValueError(f"points: {bad} {self.unit} is outside the allowed range "
                             f"[{self.lower}, {self.upper}] {self.unit}")
        self.bandwidth = check_number("bandwidth", bandwidth, self.unit, 0.0, math.inf,
                                      lo_open=True)
        if weights is None:
            w = np.ones(p.size)
        else:
            w = np.asarray(weights, dtype=float).ravel()
            if w.size != p.size:
                raise ValueError(f"weights has {w.size} values for {p.size} points")
            check_density_values(w, "BoundedKDE weights")
        order = np.argsort(p, kind="stable")
        self.points = p[order]
        self.weights = w[order] / w.sum()
        a, b, h = self.lower, self.upper, self.bandwidth
        self._z = special.ndtr((2 * b - a - self.points) / h) - special.ndtr(
            (2 * a - b - self.points) / h)
        self._coef = self.weights / self._z
        self.n_params = 1
        self._mom: tuple[float, float, float] | None = None

    @property
    def support(self):
        return (self.lower, self.upper)

    def _blocks(self, x: np.ndarray, fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """``fn(x_block[:, None])`` summed with the kernel coefficients, in bounded blocks."""
        flat = x.reshape(-1)
        out = np.empty(flat.shape)
        step = max(1, 2_000_000 // self.points.size)
        for i in range(0, flat.size, step):
            out[i:i + step] = fn(flat[i:i + step, None]) @ self._coef
        return out.reshape(x.shape)

    def _pdf(self, x):
        a, b, h, p = self.lower, self.upper, self.bandwidth, self.points

        def k(t):
            z = np.stack([(t - p) / h, (t + p - 2 * a) / h, (t + p - 2 * b) / h])
            return np.exp(-0.5 * z * z).sum(axis=0) / (h * _SQRT2PI)

        inside = (x >= a) & (x <= b)
        return np.where(inside, self._blocks(np.where(inside, x, a), k), 0.0)

    def _kernel_cdf(self, t: np.ndarray) -> np.ndarray:
        """Unnormalised CDF of every reflected kernel at ``t`` (m, 1): shape (m, n_points)."""
        a, b, h, p = self.lower, self.upper, self.bandwidth, self.points
        nd = special.ndtr
        return ((nd((t - p) / h) - nd((a - p) / h))
                + (nd((t + p - 2 * a) / h) - nd((p - a) / h))
                + (nd((t + p - 2 * b) / h) - nd((a + p - 2 * b) / h)))

    def kernel_cdfs(self, x: Any) -> np.ndarray:
        """CDF of each (renormalised) kernel at ``x`` (m,): shape (m, n_points), columns in
        the order of :attr:`points`; ``cdf(x) = kernel_cdfs(x) @ weights``."""
        x = np.clip(np.asarray(x, dtype=float).reshape(-1), self.lower, self.upper)
        return np.clip(self._kernel_cdf(x[:, None]) / self._z, 0.0, 1.0)

    def _cdf(self, x):
        a, b = self.lower, self.upper
        inside = np.clip(self._blocks(np.clip(x, a, b), self._kernel_cdf), 0.0, 1.0)
        # exactly 0 below the support and 1 at its top, whatever the summation order
        return np.where(x >= b, 1.0, np.where(x < a, 0.0, inside))

    def _ppf(self, u):
        return _bisect_cdf(self._cdf, u, self.lower, self.upper)

    def _moments(self):
        if self._mom is None:
            a, b, h, p = self.lower, self.upper, self.bandwidth, self.points
            ref = 0.5 * (a + b)
            a0, b0 = a - ref, b - ref
            raw = np.zeros(4)
            for c in (p - ref, 2 * a0 - (p - ref), 2 * b0 - (p - ref)):
                raw += _normal_partial_moments(c, h, a0, b0) @ self._coef
            raw /= raw[0]
            m = raw[1]
            var = raw[2] - m * m
            m3 = raw[3] - 3 * m * raw[2] + 2 * m**3
            s = math.sqrt(max(var, 0.0))
            self._mom = (ref + m, s, m3 / s**3 if s > 0 else 0.0)
        return self._mom

    def _params(self):
        return {"bandwidth": self.bandwidth, "lower": self.lower, "upper": self.upper,
                "weights": [float(v) for v in self.weights]}

    def _samples_for_json(self):
        return self.points


def _bisect_cdf(cdf: Callable[[np.ndarray], np.ndarray], u: np.ndarray, lo: Any, hi: Any,
                atoms: tuple[float, ...] = ()) -> np.ndarray:
    """Smallest x in [lo, hi] with ``cdf(x) >= u`` (vectorised bisection, ~1e-12 relative).

    ``lo``/``hi`` are finite brackets (scalars or arrays like ``u``) with the answer inside;
    a result within the final bracket of one of ``atoms`` is snapped onto it.
    """
    flat = np.asarray(u, dtype=float).reshape(-1)
    lo = np.broadcast_to(np.asarray(lo, dtype=float), np.shape(u)).reshape(-1).copy()
    hi = np.broadcast_to(np.asarray(hi, dtype=float), np.shape(u)).reshape(-1).copy()
    lo0 = lo.copy()
    done = cdf(lo) >= flat  # the lower bracket already reaches u
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        below = cdf(mid) < flat
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
        if np.all(hi - lo <= 1e-12 * np.maximum(1.0, np.abs(hi))):
            break
    out = np.where(done, lo0, hi)
    for v in atoms:
        snap = (~done) & (lo < v) & (v <= hi + 1e-12 * max(1.0, abs(v)))
        out = np.where(snap, v, out)
    return out.reshape(np.shape(u))


class Empirical(Distribution):
    """The empirical (discrete) distribution of samples: bootstrap resampling.

    cdf is the empirical step CDF, ppf its left-continuous inverse, moments are the sample's
    (ddof = 0). A discrete distribution has no density: ``pdf``/``logpdf`` raise
    ``ValueError`` (use :class:`KDE` or :class:`Histogram` for a density).

    Args:
        samples: data, shape ``(n,)``, n >= 1, in ``unit``.
    """

    kind = "empirical"

    def __init__(self, samples: Any, **meta: Any):
        super().__init__(**meta)
        self.samples = np.sort(_samples_1d(samples, min_n=1))

    @property
    def support(self):
        return (float(self.samples[0]), float(self.samples[-1]))

    def _pdf(self, x):
        raise ValueError(
            "Empirical is a discrete distribution and has no density; "
            "use KDE(samples) or Histogram for a pdf"
        )

    def _cdf(self, x):
        return np.searchsorted(self.samples, x, side="right") / self.samples.size

    def _ppf(self, u):
        n = self.samples.size
        i = np.clip(np.ceil(u * n).astype(int) - 1, 0, n - 1)
        return self.samples[i]

    def sample(self, n, rng=None):
        """Resample ``n`` values with replacement."""
        size = check_count("n", n, lo=0)
        return self.samples[as_rng(rng).integers(0, self.samples.size, size=size)]

    def _moments(self):
        x = self.samples
        m = float(x.mean())
        s = float(x.std())
        return (m, s, float(np.mean((x - m) ** 3)) / s**3 if s > 0 else 0.0)

    def _samples_for_json(self):
        return self.samples


class FromScipy(_FrozenScipy, Distribution):
    """Wrap any continuous frozen ``scipy.stats`` distribution, e.g. ``stats.gamma(2.0)``.

    Serialised as ``{"name": <scipy name>, "args": [...], "kwds": {...}}``.
    """

    kind = "scipy"

    def __init__(self, frozen: Any, **meta: Any):
        super().__init__(**meta)
        if not hasattr(frozen, "dist") or not hasattr(frozen, "ppf"):
            raise ValueError(f"frozen={frozen!r} is not a frozen scipy.stats distribution")
        if not hasattr(frozen.dist, "_pdf") and not hasattr(frozen, "pdf"):
            raise ValueError("FromScipy needs a continuous scipy distribution")
        self.frozen = frozen
        self.n_params = len(frozen.args) + len(frozen.kwds)

    @property
    def support(self):
        lo, hi = self.frozen.support()
        return (float(lo), float(hi))

    def _moments(self):
        m, v, s = self.frozen.stats(moments="mvs")
        return (float(m), math.sqrt(float(v)), float(s))

    def _params(self):
        return {
            "name": self.frozen.dist.name,
            "args": [float(a) for a in self.frozen.args],
            "kwds": {k: float(v) for k, v in self.frozen.kwds.items()},
        }


class PointMass(Distribution):
    """All probability at one value (an atom), e.g. a bus that is exactly empty.

    cdf is the step at ``value``, ppf is ``value`` everywhere, the moments are (value, 0, 0).
    A point mass has no density: ``pdf``/``logpdf`` raise ``ValueError``; inside a
    :class:`Mixture` it is an atom beside the components that have one.

    Args:
        value: the value in ``unit``.
    """

    kind = "point"

    def __init__(self, value: float, **meta: Any):
        super().__init__(**meta)
        self.value = check_number("value", value, self.unit, -math.inf, math.inf)

    @property
    def support(self):
        return (self.value, self.value)

    @property
    def atoms(self):
        return ((self.value, 1.0),)

    def continuous_part(self):
        return None, 0.0

    def _pdf(self, x):
        raise ValueError(f"PointMass at {self.value} {self.unit} has no density; use it in a "
                         "Mixture beside a continuous component")

    def _cdf(self, x):
        return (x >= self.value).astype(float)

    def _ppf(self, u):
        return np.full(np.shape(u), self.value)

    def sample(self, n, rng=None):
        """``n`` copies of the value (the generator is not advanced)."""
        return np.full(check_count("n", n, lo=0), self.value)

    def _moments(self):
        return (self.value, 0.0, 0.0)

    def _params(self):
        return {"value": self.value}


class Mixture(Distribution):
    """A finite mixture ``sum_i w_i F_i`` of distributions, point masses allowed.

    cdf = sum_i w_i cdf_i; the moments are exact from the components' (mean, std, skewness);
    ppf is the smallest x with cdf(x) >= u, by bisection between the components' quantiles
    (an atom's own value is returned exactly). ``pdf`` is the density of the continuous
    part (the sum over components that have a density); the point masses are in
    :attr:`atoms`. Components may not be :class:`Empirical` (use its samples as a
    :class:`KDE`).

    Args:
        components: the distributions, in the same unit.
        weights: non-negative, finite, not all zero; normalised to sum 1.
    """

    kind = "mixture"

    def __init__(self, components: Any, weights: Any, **meta: Any):
        super().__init__(**meta)
        comps = list(components) if not isinstance(components, Distribution) else [components]
        if not comps or not all(isinstance(c, Distribution) for c in comps):
            raise ValueError("Mixture needs a non-empty list of busuq.uq Distribution objects")
        if any(isinstance(c, Empirical) for c in comps):
            raise ValueError("Mixture: an Empirical component has no density; use KDE(samples)")
        w = np.asarray(weights, dtype=float).ravel()
        if w.size != len(comps):
            raise ValueError(f"Mixture: weights has {w.size} values for {len(comps)} components")
        check_density_values(w, "Mixture weights")
        self.components: list[Distribution] = comps
        self.weights = w / w.sum()
        self.n_params = int(sum(c.n_params for c in comps)) + len(comps) - 1
        self._live = [i for i, v in enumerate(self.weights) if v > 0.0]
        #: live components with a density (not atoms only)
        self._dense = [i for i in self._live if comps[i].continuous_part()[0] is not None]

    @property
    def support(self):
        sup = [self.components[i].support for i in self._live]
        return (min(s[0] for s in sup), max(s[1] for s in sup))

    @property
    def atoms(self):
        out: dict[float, float] = {}
        for i in self._live:
            for v, p in self.components[i].atoms:
                out[v] = out.get(v, 0.0) + float(self.weights[i]) * p
        return tuple(sorted(out.items()))

    def continuous_part(self):
        parts, ws = [], []
        for i in self._live:
            c, w = self.components[i].continuous_part()
            if c is not None and w > 0.0:
                parts.append(c)
                ws.append(float(self.weights[i]) * w)
        total = float(sum(ws))
        if not parts or not total > 0.0:
            return None, 0.0
        cont = parts[0] if len(parts) == 1 else Mixture(parts, ws, unit=self.unit)
        return cont, min(total, 1.0)

    def _pdf(self, x):
        out = np.zeros(np.shape(x))
        for i in self._dense:
            out = out + self.weights[i] * self.components[i].pdf(x)
        return out

    def _cdf(self, x):
        out = np.zeros(np.shape(x))
        for i in self._live:
            out = out + self.weights[i] * self.components[i].cdf(x)
        lo, hi = self.support
        return np.where(x >= hi, 1.0, np.where(x < lo, 0.0, np.clip(out, 0.0, 1.0)))

    def _ppf(self, u):
        u = np.asarray(u, dtype=float)
        lo_s, hi_s = self.support
        uc = np.clip(u, 1e-15, 1.0 - 1e-15)
        qs = np.stack([np.asarray(self.components[i].ppf(uc), dtype=float)
                       for i in self._live])
        lo = np.clip(qs.min(axis=0), lo_s, hi_s)
        hi = np.clip(qs.max(axis=0), lo_s, hi_s)
        out = _bisect_cdf(self._cdf, u, lo, hi, tuple(v for v, _ in self.atoms))
        out = np.where(u <= 0.0, lo_s, np.where(u >= 1.0, hi_s, out))
        return np.clip(out, lo_s, hi_s)

    def _moments(self):
        w = self.weights[self._live]
        mom = np.array([self.components[i]._moments() for i in self._live])
        m_i, s_i, g_i = mom[:, 0], mom[:, 1], mom[:, 2]
        m = float(w @ m_i)
        d = m_i - m
        var = float(w @ (s_i**2 + d**2))
        m3 = float(w @ (g_i * s_i**3 + 3.0 * s_i**2 * d + d**3))
        s = math.sqrt(max(var, 0.0))
        return (m, s, m3 / s**3 if s > 0 else 0.0)

    def _params(self):
        return {"components": [c.to_dict() for c in self.components],
                "weights": [float(v) for v in self.weights]}

    def __repr__(self) -> str:
        parts = ", ".join(f"{w:.4g} {type(c).__name__}" for c, w in
                          zip(self.components, self.weights, strict=True))
        return f"Mixture({parts}, name={self.name!r}, unit={self.unit!r})"


class Joint:
    """Independent joint distribution of several 1-D distributions (the inputs of a model).

    Arrays of joint values have shape ``(n, d)`` (one row per sample). Sampling maps
    uniforms with each marginal's inverse CDF, so Monte Carlo and QMC share one code path and
    a sample does not depend on how the ``n`` rows are later chunked.

    Args:
        marginals: the d distributions, in column order.
        names: optional column names (default: each marginal's ``name`` or ``"x{j}"``).

    Example:
        >>> j = Joint([Normal(0.0, 1.0), Normal(10.0, 2.0)])
        >>> j.ppf([[0.5, 0.5]]).tolist()
        [[0.0, 10.0]]
    """

    def __init__(self, marginals: Any, names: list[str] | None = None):
        if isinstance(marginals, Distribution):
            marginals = [marginals]
        marginals = list(marginals)
        if not marginals or not all(isinstance(m, Distribution) for m in marginals):
            raise ValueError("Joint needs a non-empty list of busuq.uq Distribution objects")
        self.marginals: list[Distribution] = marginals
        if names is None:
            names = [m.name or f"x{j}" for j, m in enumerate(marginals)]
        if len(names) != len(marginals):
            raise ValueError(f"names has {len(names)} entries for {len(marginals)} marginals")
        self.names = list(names)

    @property
    def dim(self) -> int:
        """Number of inputs d."""
        return len(self.marginals)

    def _cols(self, a: Any, what: str) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        if a.ndim == 1 and self.dim == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[1] != self.dim:
            raise ValueError(f"{what} has shape {a.shape}; expected (n, {self.dim})")
        return a

    def ppf(self, u: Any) -> np.ndarray:
        """Map uniforms ``u`` (n, d) to physical inputs (n, d)."""
        u = self._cols(u, "u")
        return np.column_stack([m.ppf(u[:, j]) for j, m in enumerate(self.marginals)])

    def cdf(self, x: Any) -> np.ndarray:
        """Marginal CDFs of ``x`` (n, d), shape (n, d)."""
        x = self._cols(x, "x")
        return np.column_stack([m.cdf(x[:, j]) for j, m in enumerate(self.marginals)])

    def pdf(self, x: Any) -> np.ndarray:
        """Joint density (product of marginals) of ``x`` (n, d), shape (n,)."""
        x = self._cols(x, "x")
        return np.prod([m.pdf(x[:, j]) for j, m in enumerate(self.marginals)], axis=0)

    def from_normal_germ(self, xi: Any) -> np.ndarray:
        """Map independent standard normals ``xi`` (n, d) to physical inputs (n, d)."""
        xi = self._cols(xi, "xi")
        return np.column_stack(
            [m.from_normal_germ(xi[:, j]) for j, m in enumerate(self.marginals)])

    def to_normal_germ(self, x: Any) -> np.ndarray:
        """Inverse of :meth:`from_normal_germ`, shape (n, d)."""
        x = self._cols(x, "x")
        return np.column_stack([m.to_normal_germ(x[:, j]) for j, m in enumerate(self.marginals)])

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """``n`` independent samples, shape (n, d): ``ppf(rng.random((n, d)))``."""
        return self.ppf(as_rng(rng).random((check_count("n", n, lo=0), self.dim)))

    def mean(self) -> np.ndarray:
        """Marginal means, shape (d,)."""
        return np.array([m.mean() for m in self.marginals])

    def std(self) -> np.ndarray:
        """Marginal standard deviations, shape (d,)."""
        return np.array([m.std() for m in self.marginals])


def as_joint(dists: Any) -> Joint:
    """A :class:`Joint` from a Joint, one Distribution or a sequence of Distributions."""
    return dists if isinstance(dists, Joint) else Joint(dists)


def outside_probability(dist: Distribution, lower: float, upper: float) -> float:
    """The probability ``dist`` puts outside [lower, upper]: ``F(lower-) + 1 - F(upper)``
    (an atom at a bound is inside)."""
    lo, hi = float(lower), float(upper)
    below = float(dist.cdf(lo)) - sum(p for v, p in dist.atoms if v == lo)
    return max(0.0, below) + max(0.0, 1.0 - float(dist.cdf(hi)))


def restrict(dist: Distribution, lower: float, upper: float,
             what: str = "distribution") -> tuple[Distribution, float]:
    """``dist`` restricted to [lower, upper], and the probability it puts outside.

    A distribution whose support already lies inside [lower, upper] is returned as is (and
    0.0); otherwise a renormalised :class:`Truncated`, which keeps the atoms inside the
    range (those at a bound included): the probability outside is
    ``F(lower-) + 1 - F(upper)``.

    Args:
        dist: the distribution.
        lower, upper: the interval in ``dist.unit``, lower < upper (finite or infinite).
        what: how to name ``dist`` in error messages.

    Raises:
        ValueError: unordered bounds, or no probability in [lower, upper].
    """
    lo = float(lower)
    hi = float(upper)
    if math.isnan(lo) or math.isnan(hi) or not lo < hi:
        raise ValueError(f"range=[{lower}, {upper}] {dist.unit}: need lower < upper")
    s_lo, s_hi = dist.support
    if s_lo >= lo and s_hi <= hi:
        return dist, 0.0
    outside = outside_probability(dist, lo, hi)
    if outside >= 1.0 - 1e-12 or s_hi < lo or s_lo > hi:
        raise ValueError(f"{what} puts no probability in the range [{lo:g}, {hi:g}] "
                         f"{dist.unit} (its support is [{s_lo:g}, {s_hi:g}] {dist.unit})")
    t = Truncated(dist, lo, hi, name=dist.name, unit=dist.unit,
                  provenance=f"{dist.provenance} Truncated to [{lo:g}, {hi:g}] {dist.unit} "
                             f"(cut probability {outside:.4g}).".strip())
    return t, outside
