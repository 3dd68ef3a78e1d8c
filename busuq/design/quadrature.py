"""Quadrature over the sprung mass: expectations exact to well below 1e-4 relative.

The fleet's mass distribution, truncated to the bus's physical range, enters the design as
expectations ``E[g(M)]`` of smooth responses ``g``. Three Gauss rules, each of them the
quadrature of a polynomial chaos on a germ (:mod:`busuq.uq.propagation`):

- ``"gauss"`` (default): the Gauss rule of the mass distribution itself, the ``n`` nodes and
  weights that integrate every polynomial in ``M`` of degree ``< 2 n`` exactly under the
  (truncated) distribution. Its three-term recurrence is computed by the discretised
  Stieltjes procedure (Gautschi 2004, Sec. 2.2.3) on the measure discretised by 2,048
  composite Gauss-Legendre points of its density (or, for a discrete distribution without
  one, its inverse CDF at Gauss-Legendre points of the uniform germ); its eigenvalue
  problem is Golub-Welsch. These are the
  orthogonal polynomials a generalised PCE uses for a non-standard input (chaospy builds
  them the same way). For the smooth responses of the bus, 12 nodes give the mean to
  ~1e-7 and the standard deviation to ~1e-5 relative for ``real``, ``ass1`` and ``ass2``.
- ``"legendre"``: Gauss-Legendre nodes of the uniform germ mapped by ``F^-1`` (the PCE's
  ``germ="uniform"``). Converges more slowly where the truncated density is small at an end
  of the range (the map ``F^-1`` has a steep boundary layer there): ``ass1``, with 0.44 %
  of its probability in the last 1,000 kg below 20 t, needs ~24 nodes for 1e-4.
- ``"hermite"``: Gauss-Hermite nodes of the standard normal germ mapped by
  ``F^-1(Phi(xi))`` (the PCE's ``germ="normal"``).

- ``"grid"``: the brute-force baseline, composite Simpson weights times the density on
  ``n`` equally spaced masses over the support (``n`` odd, up to 4001).

A distribution with atoms (a fleet file's point mass at the empty bus) is split into its
continuous part and its atoms (:meth:`busuq.uq.Distribution.continuous_part`): the rule is
built on the continuous part, its weights scaled by the probability that part holds, and
every atom is one more node carrying its own probability. Every polynomial the rule
integrates exactly on the continuous part is then integrated exactly on the whole
distribution.

All of them converge to the same expectations (tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from busuq.uq.distributions import Distribution
from busuq.utils.validation import check_choice, check_count

__all__ = ["MASS_RULES", "MassRule", "discretised_measure", "mass_rule"]

#: The quadrature rules :func:`mass_rule` knows.
MASS_RULES: tuple[str, ...] = ("gauss", "legendre", "hermite", "grid")
#: Panels and Gauss-Legendre nodes per panel that discretise the mass measure for Stieltjes.
STIELTJES_PANELS: int = 128
STIELTJES_NODES: int = 16


@dataclass(frozen=True)
class MassRule:
    """Nodes (kg) and weights (summing to 1) of a quadrature over the mass distribution."""

    mass_kg: NDArray[np.float64]
    weight: NDArray[np.float64]
    rule: str

    def mean(self, values: NDArray) -> NDArray:
        """``E[g]`` from ``g`` at the nodes (first axis)."""
        return np.tensordot(self.weight, values, axes=(0, 0))

    def std(self, values: NDArray) -> NDArray:
        """Standard deviation of ``g`` over the distribution."""
        mu = self.mean(values)
        return np.sqrt(np.maximum(np.tensordot(self.weight, (values - mu) ** 2, axes=(0, 0)),
                                  0.0))


def _stieltjes_gauss(x: NDArray, w: NDArray, n: int) -> tuple[NDArray, NDArray]:
    """n-point Gauss rule of the discrete measure ``sum w_i delta(x_i)`` (x scaled ~[-1, 1]).

    Discretised Stieltjes procedure for the recurrence coefficients, then Golub-Welsch.
    """
    a = np.zeros(n)
    b = np.zeros(n)
    p_prev = np.zeros_like(x)
    p = np.ones_like(x)
    norm_prev = 1.0
    for k in range(n):
        norm = float(w @ (p * p))
        a[k] = float(w @ (x * p * p)) / norm
        if k > 0:
            b[k] = norm / norm_prev
        p_next = (x - a[k]) * p - (b[k] * p_prev if k > 0 else 0.0)
        p_prev, p, norm_prev = p, p_next, norm
    jac = np.diag(a) + np.diag(np.sqrt(b[1:]), 1) + np.diag(np.sqrt(b[1:]), -1)
    nodes, vec = np.linalg.eigh(jac)
    return nodes, vec[0] ** 2


def _composite(a: float, b: float) -> tuple[NDArray, NDArray]:
    """Composite Gauss-Legendre points and weights on [a, b] (the Stieltjes panels)."""
    x, w = np.polynomial.legendre.leggauss(STIELTJES_NODES)
    edges = np.linspace(a, b, STIELTJES_PANELS + 1)
    half = 0.5 * np.diff(edges)
    pts = (0.5 * (edges[1:] + edges[:-1]))[:, None] + half[:, None] * x[None, :]
    return pts.ravel(), (half[:, None] * w[None, :]).ravel()


def _continuous_measure(cont: Distribution) -> tuple[NDArray, NDArray]:
    """Points and weights (summing to 1) discretising an atomless distribution."""
    lo, hi = (float(v) for v in cont.support)
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise ValueError("rule='gauss' needs a distribution with a finite, non-degenerate "
                         "support (truncate it to the bus's mass range)")
    try:
        m, wm = _composite(lo, hi)
        wm = wm * np.asarray(cont.pdf(m), dtype=float)
    except ValueError:  # no density: the uniform germ mapped by the inverse CDF
        u, wm = _composite(0.0, 1.0)
        m = np.asarray(cont.ppf(u), dtype=float)
    if not (np.all(np.isfinite(wm)) and wm.sum() > 0):
        raise ValueError("the mass distribution has no probability on its support")
    return m, wm / wm.sum()


def discretised_measure(dist: Distribution) -> tuple[NDArray, NDArray]:
    """Points and weights (summing to 1) that discretise ``dist`` on its finite support.

    The continuous part: composite Gauss-Legendre in the mass, :data:`STIELTJES_PANELS`
    panels of :data:`STIELTJES_NODES` nodes, weights ``w_i pdf(m_i)``; without a density (an
    empirical, discrete distribution) the inverse CDF at the same composite points of the
    uniform germ on [0, 1]. Its weights sum to the probability of the continuous part;
    every atom is one more point with its probability.
    """
    lo, hi = (float(v) for v in dist.support)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError("rule='gauss' needs a distribution with a finite, non-degenerate "
                         "support (truncate it to the bus's mass range)")
    cont, w_cont = dist.continuous_part()
    parts_m, parts_w = [], []
    if cont is not None and w_cont > 0.0:
        m, w = _continuous_measure(cont)
        parts_m.append(m)
        parts_w.append(w_cont * w)
    atoms = dist.atoms
    if atoms:
        parts_m.append(np.array([v for v, _ in atoms], float))
        parts_w.append(np.array([p for _, p in atoms], float))
    if not parts_m:
        raise ValueError("the mass distribution has no probability on its support")
    m, w = np.concatenate(parts_m), np.concatenate(parts_w)
    return m, w / w.sum()


def _continuous_rule(cont: Distribution, n: int, rule: str) -> tuple[NDArray, NDArray]:
    """Nodes and weights (summing to 1) of ``rule`` on an atomless distribution."""
    if rule == "grid":
        lo, hi = (float(v) for v in cont.support)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError("rule='grid' needs a distribution with a finite support")
        m = np.linspace(lo, hi, n)
        w = np.ones(n)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        w = w * np.asarray(cont.pdf(m), dtype=float)
    elif rule == "legendre":
        xi, w = np.polynomial.legendre.leggauss(n)
        m = cont.ppf(0.5 * (xi + 1.0))
        w = 0.5 * w
    elif rule == "hermite":
        xi, w = np.polynomial.hermite_e.hermegauss(n)
        m = cont.from_normal_germ(xi)
        w = w / math.sqrt(2.0 * math.pi)
    else:
        mu, wu = _continuous_measure(cont)
        lo, hi = float(mu.min()), float(mu.max())
        c, h = 0.5 * (hi + lo), 0.5 * (hi - lo)
        t, w = _stieltjes_gauss((mu - c) / h, wu, n)
        m = c + h * t
    m = np.asarray(m, dtype=float)
    w = np.asarray(w, dtype=float)
    order = np.argsort(m)
    m, w = m[order], w[order]
    # (germ rules may map far-tail nodes onto the same end of a truncated range: valid)
    repeated = rule == "gauss" and n > 1 and np.any(np.diff(m) <= 0)
    if not (np.all(np.isfinite(m)) and np.all(w >= 0)) or repeated or not w.sum() > 0:
        raise ValueError(f"the {rule} rule of {n} nodes has repeated or invalid nodes for this "
                         "distribution (it has too few distinct masses); use fewer nodes")
    return m, w / w.sum()


def mass_rule(dist: Distribution, n: int = 12, rule: str = "gauss") -> MassRule:
    """Quadrature of ``n`` nodes over the mass distribution ``dist``, plus one per atom.

    Args:
        dist: the (truncated) mass distribution, kg; must have a finite support for
            ``"gauss"`` and ``"grid"`` (truncate it to the bus's range first).
        n: number of nodes of the continuous part (1-200; grid: odd, 3-4001).
        rule: one of :data:`MASS_RULES`.

    Returns:
        :class:`MassRule` with nodes sorted by mass: the rule of the continuous part
        (weights scaled by its probability) and every atom with its probability (a node
        that coincides with an atom, e.g. the grid's end at an atom on the bound, is one
        node carrying both weights).

    Raises:
        ValueError: an unknown rule, a bad ``n``, or a distribution whose nodes collapse
            (fewer distinct support points than ``n``).
    """
    check_choice("rule", rule, MASS_RULES)
    n = check_count("n", n, 1, 4001 if rule == "grid" else 200)
    if rule == "grid" and (n < 3 or n % 2 == 0):
        raise ValueError(f"n={n!r} nodes: the grid rule needs an odd n >= 3 (Simpson)")
    cont, w_cont = dist.continuous_part()
    parts_m, parts_w = [], []
    if cont is not None and w_cont > 0.0:
        m, w = _continuous_rule(cont, n, rule)
        parts_m.append(m)
        parts_w.append(w_cont * w)
    atoms = dist.atoms
    if atoms:
        parts_m.append(np.array([v for v, _ in atoms], float))
        parts_w.append(np.array([p for _, p in atoms], float))
    if not parts_m:
        raise ValueError("the mass distribution has no probability on its support")
    m_all, w_all = np.concatenate(parts_m), np.concatenate(parts_w)
    m, inv = np.unique(m_all, return_inverse=True)
    w = np.bincount(inv, weights=w_all, minlength=m.size)
    return MassRule(mass_kg=m, weight=w / w.sum(), rule=rule)
