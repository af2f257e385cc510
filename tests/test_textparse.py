"""auvjax.textparse: the NAME=VALUE, LO:HI and number forms every option shares."""

import math

import pytest

from auvjax.errors import UserError
from auvjax.textparse import NotANumber, NotFinite, assignment, finite_number, interval


def test_finite_number_reads_numbers_and_names_what_is_wrong():
    assert finite_number(" 1.5 ") == 1.5 and finite_number("-2e3") == -2000.0
    with pytest.raises(NotANumber, match=r"^'abc' is not a number$"):
        finite_number("abc")
    for bad in ("nan", "inf", "-inf"):
        with pytest.raises(NotFinite, match="^must be finite$"):
            finite_number(bad)
    assert issubclass(NotANumber, ValueError) and issubclass(NotFinite, ValueError)


def test_assignment_splits_at_the_first_equals_sign():
    assert assignment("a=b=c", "--x", "NAME=VALUE") == ("a", "b=c")
    assert assignment(" a = 1 ", "--x", "NAME=VALUE") == (" a ", " 1 ")  # as written
    assert assignment("=1", "--x", "NAME=VALUE") == ("", "1")
    with pytest.raises(UserError, match=r"^--set 'x': expected PATH=VALUE$"):
        assignment("x", "--set", "PATH=VALUE", UserError)


def test_interval_closed_and_open_ended():
    assert interval("0:1") == (0.0, 1.0)
    assert interval(":1", open_ends=True) == (None, 1.0)
    assert interval(" 2 : ", open_ends=True) == (2.0, None)
    with pytest.raises(ValueError, match=r"^expected LOWER:UPPER$"):
        interval("1")
    with pytest.raises(ValueError, match=r"\(either side may be empty\)$"):
        interval("1", open_ends=True)
    with pytest.raises(ValueError, match="^must be finite$"):
        interval("0:inf")
    with pytest.raises(ValueError, match="is not a number"):
        interval(":x", open_ends=True)
    assert not math.isnan(interval("-1:1")[0])
