"""busuq.utils.validation and the doctests of the small shared utilities."""

from __future__ import annotations

import doctest

import pytest

import busuq.utils.atomic
import busuq.utils.textio
import busuq.utils.validation
from busuq.utils.validation import check_choice, check_count, check_number, check_pair


@pytest.mark.parametrize("module", [busuq.utils.atomic, busuq.utils.textio, busuq.utils.validation])
def test_doctests(module) -> None:
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize(("value", "kwargs", "needle"), [
    (float("nan"), {}, "x_m=nan m is not finite; allowed range [0, 1] m"),
    (True, {}, "x_m=True m is not a number (a bool); allowed range [0, 1] m"),
    ("abc", {}, "x_m='abc' m is not a number (a str)"),
    # a number written as text (a JSON string, a keyword argument) is not a number
    ("1", {}, "x_m='1' m is not a number (a str); allowed range [0, 1] m"),
    ("0.5", {}, "x_m='0.5' m is not a number (a str)"),
    (None, {}, "x_m=None m is not a number (None)"),
    ([0.5], {}, "x_m=[0.5] m is not a number (a list)"),
    (0.0, {"lo_open": True}, "outside the allowed range (0, 1] m"),
    (1.0, {"hi_open": True}, "outside the allowed range [0, 1) m"),
])
def test_check_number_errors(value, kwargs, needle) -> None:
    with pytest.raises(ValueError) as info:
        check_number("x_m", value, "m", 0.0, 1.0, **kwargs)
    assert needle in str(info.value)


def test_check_number_accepts_the_closed_ends_and_numpy_numbers() -> None:
    import numpy as np

    assert check_number("x_m", 0, "m", 0.0, 1.0) == 0.0
    assert check_number("x_m", 1, "m", 0.0, 1.0) == 1.0
    assert check_number("x_m", np.float32(0.5), "m", 0.0, 1.0) == 0.5
    assert check_number("x_m", np.int64(1), "m", 0.0, 1.0) == 1.0
    assert check_number("x_m", np.array(0.25), "m", 0.0, 1.0) == 0.25
    with pytest.raises(ValueError, match="not a number"):
        check_number("x_m", np.bool_(True), "m", 0.0, 1.0)


@pytest.mark.parametrize(("value", "kwargs", "needle"), [
    (0, {}, "n=0 is outside the allowed range [1, inf)"),
    (True, {}, "n=True is not an integer"),
    (3.0, {}, "n=3.0 is not an integer"),
    ("3", {}, "n='3' is not an integer"),
    (None, {}, "n=None is not an integer"),
    (11, {"lo": 0, "hi": 10}, "n=11 is outside the allowed range [0, 10]"),
    (-1, {"lo": 0}, "n=-1 is outside the allowed range [0, inf)"),
])
def test_check_count_errors(value, kwargs, needle) -> None:
    with pytest.raises(ValueError) as info:
        check_count("n", value, **kwargs)
    assert needle in str(info.value)


def test_check_count_accepts_numpy_integers_and_the_ends() -> None:
    import numpy as np

    assert check_count("n", np.int64(5)) == 5 and type(check_count("n", np.int64(5))) is int
    assert check_count("n", 0, lo=0, hi=0) == 0
    assert check_count("n", 10**20) == 10**20


def test_check_choice() -> None:
    assert check_choice("side", "left", ("both", "left")) == "left"
    with pytest.raises(ValueError, match=r"side='up' is not one of the allowed values "
                                         r"\['both', 'left'\]"):
        check_choice("side", "up", ("both", "left"))
    with pytest.raises(ValueError, match="side=\\[1\\]"):
        check_choice("side", [1], {"both", "left"})  # unhashable: refused, not a TypeError


@pytest.mark.parametrize(("value", "kwargs", "needle"), [
    ((5, 1), {}, "max 1 is below min 5"),
    ((2, 2), {"strict": True}, "max 2 is not above min 2"),
    ((0, 50), {}, "r_m[1]=50.0 m is outside the allowed range [0, 10] m"),
    ("ab", {}, "must be a pair (min, max) in m"),
    ((1, 2, 3), {}, "must be a pair"),
    (3.0, {}, "must be a pair"),
    (("8", 20), {}, "r_m[0]='8' m is not a number (a str)"),
])
def test_check_pair_errors(value, kwargs, needle) -> None:
    with pytest.raises(ValueError) as info:
        check_pair("r_m", value, "m", 0.0, 10.0, **kwargs)
    assert needle in str(info.value)


def test_check_pair_accepts_equal_ends_unless_strict() -> None:
    assert check_pair("r_m", [2, 2], "m", 0.0, 10.0) == (2.0, 2.0)
    assert check_pair("r_m", (0, 10), "m", 0.0, 10.0, strict=True) == (0.0, 10.0)
