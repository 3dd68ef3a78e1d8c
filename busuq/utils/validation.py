"""One validator set for every busuq package: errors name field, value, unit and range.

Library errors name the argument as the caller wrote it (``episodes``, ``speed_mps``), never
a command-line flag; the CLI passes its own names where it validates its options.

Example:
    >>> check_number("speed_mps", 12, "m/s", 0.0, 100.0, lo_open=True)
    12.0
    >>> check_number("speed_mps", -1, "m/s", 0.0, 100.0, lo_open=True)
    Traceback (most recent call last):
    ...
    ValueError: speed_mps=-1.0 m/s is outside the allowed range (0, 100] m/s
    >>> check_number("preview_distance_m", "6", "m", 0.0, 50.0)
    Traceback (most recent call last):
    ...
    ValueError: preview_distance_m='6' m is not a number (a str); allowed range [0, 50] m
    >>> check_count("episodes", 32)
    32
    >>> check_count("episodes", 2.5)
    Traceback (most recent call last):
    ...
    ValueError: episodes=2.5 is not an integer; allowed range [1, inf)
    >>> check_choice("side", "left", ("both", "left", "right"))
    'left'
    >>> check_pair("speed_range_mps", (8, 20), "m/s", 1.0, 40.0)
    (8.0, 20.0)
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Collection, Sequence
from typing import Any

__all__ = ["MASS_RANGE_KG", "check_choice", "check_count", "check_number", "check_pair"]

#: Bus masses every busuq package accepts, kg: the range over which the bus model, the
#: simulators and the estimators are valid (a city bus of any size, empty to overloaded).
#: The bus's own physical range (empty to fully laden) is ``BusParams.mass_range_kg``.
MASS_RANGE_KG: tuple[float, float] = (5_000.0, 40_000.0)


def check_number(field: str, value: Any, unit: str, lo: float, hi: float, *,
                 lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``value`` as a finite float within the range, else raise ``ValueError``.

    Args:
        field: the parameter's name as the user wrote it (e.g. ``"amplitude_m"``).
        value: the value: an int, a float or a NumPy number (a string such as ``"6"``,
            a bool, None or any other object is refused, so a number typed as text in a
            JSON file or a keyword argument is an error naming the field, not a
            ``TypeError`` later).
        unit: unit for the message (may be empty).
        lo, hi: the range; ``lo_open`` / ``hi_open`` exclude the ends.
    """
    lb = "(" if lo_open else "["
    rb = ")" if hi_open else "]"
    allowed = f"{lb}{lo:g}, {hi:g}{rb} {unit}".rstrip()
    if not _is_number(value):
        raise ValueError(f"{field}={value!r} {unit} is not a number "
                         f"({_kind(value)}); allowed range {allowed}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field}={value!r} {unit} is not a number "
                         f"({_kind(value)}); allowed range {allowed}") from None
    if not math.isfinite(v):
        raise ValueError(f"{field}={v!r} {unit} is not finite; allowed range {allowed}")
    ok = (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        raise ValueError(f"{field}={v!r} {unit} is outside the allowed range {allowed}")
    return v


def _is_number(value: Any) -> bool:
    """True for a real number (int, float, a NumPy number or 0-d array); False for a bool,
    a string, bytes, None and anything else."""
    if isinstance(value, (bool, str, bytes)) or value is None:
        return False
    if isinstance(value, numbers.Real):
        return True
    # a 0-d array or another numeric scalar type (not a sequence: a list is not a number)
    kind = getattr(getattr(value, "dtype", None), "kind", None)
    return getattr(value, "ndim", None) == 0 and kind in ("i", "u", "f")


def _kind(value: Any) -> str:
    """The type of ``value`` for a message (``a str``, ``None``)."""
    return "None" if value is None else f"a {type(value).__name__}"


def check_count(field: str, value: Any, lo: int = 1, hi: int | None = None) -> int:
    """Return ``value`` as an ``int`` in ``[lo, hi]`` (``hi=None``: no upper bound).

    Integers of any kind (``int``, ``numpy.int64``) are accepted; a bool, a float (even
    ``3.0``) or anything else is refused, so nothing is silently truncated.

    Args:
        field: the parameter's name as the user wrote it (e.g. ``"episodes"``).
        value: the value.
        lo, hi: the inclusive range.
    """
    allowed = f"[{lo}, {'inf)' if hi is None else f'{hi}]'}"
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{field}={value!r} is not an integer; allowed range {allowed}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        raise ValueError(f"{field}={v!r} is outside the allowed range {allowed}")
    return v


def check_choice(field: str, value: Any, allowed: Collection[Any]) -> Any:
    """Return ``value`` if it is one of ``allowed``, else raise ``ValueError`` listing them."""
    try:
        ok = value in allowed
    except TypeError:  # an unhashable value against a set or dict
        ok = False
    if not ok:
        raise ValueError(f"{field}={value!r} is not one of the allowed values {list(allowed)}")
    return value


def check_pair(field: str, value: Any, unit: str, lo: float, hi: float, *,
               strict: bool = False) -> tuple[float, float]:
    """Return a ``(min, max)`` pair of finite floats within ``[lo, hi]`` with ``min <= max``.

    Args:
        field: the parameter's name; the entries are named ``field[0]``, ``field[1]``.
        value: a sequence of two numbers (not a string).
        unit: unit for the message.
        lo, hi: the closed range of both entries.
        strict: require ``min < max``.
    """
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ValueError(f"{field}={value!r} must be a pair (min, max) in {unit}")
    a = check_number(f"{field}[0]", value[0], unit, lo, hi)
    b = check_number(f"{field}[1]", value[1], unit, lo, hi)
    if b < a or (strict and b == a):
        rel = "not above" if strict else "below"
        raise ValueError(f"{field}={value!r} {unit}: max {b:g} is {rel} min {a:g}")
    return a, b
