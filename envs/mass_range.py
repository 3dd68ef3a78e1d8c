"""The bus's physical mass range.

A bus weighs between its empty mass and its fully laden mass
(:attr:`busuq.envs.params.BusParams.mass_range_kg`, 12,200-20,000 kg for Table 1); the
model itself is valid over the wider :data:`~busuq.envs.params.MASS_RANGE_KG`
(5,000-40,000 kg). A mass distribution fitted or assumed without that bound (a normal, the
paper's skew normal) puts some probability on buses that cannot exist: the env and the
design study truncate it to the physical range by default (:func:`busuq.uq.restrict`), the
UQ study reports how much (:func:`busuq.uq.outside_probability`).

Example:
    >>> from busuq.uq import load_distribution, outside_probability
    >>> lo, hi = physical_mass_range()
    >>> lo, hi
    (12200.0, 20000.0)
    >>> round(outside_probability(load_distribution("real"), lo, hi), 4)
    0.0356
"""

from __future__ import annotations

from collections.abc import Sequence

from busuq.envs.params import MASS_RANGE_KG, BusParams
from busuq.utils.validation import check_number

__all__ = ["physical_mass_range"]


def physical_mass_range(mass_range_kg: Sequence[float] | None = None,
                        params: BusParams | None = None,
                        name: str = "mass_range_kg") -> tuple[float, float]:
    """The mass range ``(lo, hi)`` in kg: ``mass_range_kg`` validated, or the bus's own.

    Args:
        mass_range_kg: ``(lo, hi)`` in kg, inside the model's validity
            :data:`~busuq.envs.params.MASS_RANGE_KG`, lo < hi; None: ``params``'s
            ``mass_range_kg`` (empty to fully laden).
        params: the bus (default: Table 1).
        name: the argument's name in error messages.

    Raises:
        ValueError: not a pair, a bound outside [5,000, 40,000] kg, or lo >= hi.
    """
    if mass_range_kg is None:
        return (params or BusParams()).mass_range_kg
    if isinstance(mass_range_kg, (str, bytes)) or not isinstance(mass_range_kg, Sequence) \
            or len(mass_range_kg) != 2:
        raise ValueError(f"{name}={mass_range_kg!r} must be a pair (lo, hi) in kg")
    lo_m, hi_m = MASS_RANGE_KG
    lo = check_number(f"{name}[0]", mass_range_kg[0], "kg", lo_m, hi_m)
    hi = check_number(f"{name}[1]", mass_range_kg[1], "kg", lo_m, hi_m)
    if not lo < hi:
        raise ValueError(f"{name}=({lo:g}, {hi:g}) kg: the lower bound must be below the "
                         "upper one")
    return (lo, hi)
