"""One number validator for every busuq package: errors name field, value, unit and range.

Example:
    >>> check_number("speed_mps", 12, "m/s", 0.0, 100.0, lo_open=True)
    12.0
    >>> check_number("speed_mps", -1, "m/s", 0.0, 100.0, lo_open=True)
    Traceback (most recent call last):
    ...
    ValueError: speed_mps=-1.0 m/s is outside the allowed range (0, 100] m/s
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["check_number"]


def check_number(field: str, value: Any, unit: str, lo: float, hi: float, *,
                 lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``value`` as a finite float within the range, else raise ``ValueError``.

    Args:
        field: the parameter's name as the user wrote it (e.g. ``"amplitude_m"``).
        value: the value (a bool or a non-number is refused).
        unit: unit for the message (may be empty).
        lo, hi: the range; ``lo_open`` / ``hi_open`` exclude the ends.
    """
    lb = "(" if lo_open else "["
    rb = ")" if hi_open else "]"
    allowed = f"{lb}{lo:g}, {hi:g}{rb} {unit}".rstrip()
    if isinstance(value, bool):
        raise ValueError(f"{field}={value!r} {unit} is not a number; allowed range {allowed}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{field}={value!r} {unit} is not a number; allowed range {allowed}") from None
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open
                                                                     else v <= hi)
    if not ok:
        raise ValueError(f"{field}={v!r} {unit} is outside the allowed range {allowed}")
    return v
