"""The shared integer check: bools and floats refused by name, bounds named."""

import pytest

from stare._integers import checked_int


def test_an_int_within_bounds_is_returned_as_an_int():
    assert checked_int(3, "n") == 3
    assert checked_int(0, "n") == 0
    assert checked_int(5, "n", minimum=5, maximum=5) == 5


@pytest.mark.parametrize("value", [True, 3.0, "3", None])
def test_what_is_not_an_integer_is_refused_by_name(value):
    with pytest.raises(ValueError, match="^n must be a non-negative integer, got "):
        checked_int(value, "n")


def test_the_bound_is_named_in_the_callers_error_type():
    class Mine(Exception):
        pass

    with pytest.raises(Mine, match="^k must be a positive integer, got 0$"):
        checked_int(0, "k", minimum=1, error=Mine)
    with pytest.raises(Mine, match=r"^k must be an integer >= 2, got 1$"):
        checked_int(1, "k", minimum=2, error=Mine)
    with pytest.raises(Mine, match=r"^k must be in \[0, 9\], got 10$"):
        checked_int(10, "k", maximum=9, error=Mine)


def test_a_separate_type_error_keeps_range_errors_as_value_errors():
    with pytest.raises(TypeError, match="got 1.5"):
        checked_int(1.5, "seed", type_error=TypeError)
    with pytest.raises(ValueError, match="got -1"):
        checked_int(-1, "seed", type_error=TypeError)
