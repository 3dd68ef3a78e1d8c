"""busuq.validation and the doctests of the small shared utilities."""

from __future__ import annotations

import doctest

import pytest

import busuq.atomic
import busuq.textio
import busuq.validation
from busuq.validation import check_number


@pytest.mark.parametrize("module", [busuq.atomic, busuq.textio, busuq.validation])
def test_doctests(module) -> None:
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize(("value", "kwargs", "needle"), [
    (float("nan"), {}, "x_m=nan m is outside the allowed range [0, 1] m"),
    (True, {}, "x_m=True m is not a number; allowed range [0, 1] m"),
    ("abc", {}, "x_m='abc' m is not a number"),
    (0.0, {"lo_open": True}, "outside the allowed range (0, 1] m"),
    (1.0, {"hi_open": True}, "outside the allowed range [0, 1) m"),
])
def test_check_number_errors(value, kwargs, needle) -> None:
    with pytest.raises(ValueError) as info:
        check_number("x_m", value, "m", 0.0, 1.0, **kwargs)
    assert needle in str(info.value)


def test_check_number_accepts_the_closed_ends() -> None:
    assert check_number("x_m", 0, "m", 0.0, 1.0) == 0.0
    assert check_number("x_m", "1", "m", 0.0, 1.0) == 1.0
