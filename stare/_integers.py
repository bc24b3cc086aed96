"""One check for "an integer, within bounds" that the layers share.

``True`` is an ``int`` to Python and ``3.0`` is not; a setting or a record field given as
either is a mistake the user should hear about, so both are refused with the field's
name. Each caller keeps its own error type (an `AttentionError`, an `EvaluationError`, a
``ValueError`` for a file reader) and its own wording of the bound.
"""

from __future__ import annotations

import operator


def checked_int(value: object, what: str, *, minimum: int = 0, maximum: int | None = None,
                error: type[Exception] = ValueError,
                type_error: type[Exception] | None = None) -> int:
    """``value`` as an int in ``[minimum, maximum]``, else ``error`` naming ``what``.

    ``type_error`` (default: ``error``) is raised for a value that is not an integer at
    all (a bool, a float, a string), so a caller can keep ``TypeError`` for those.
    """
    expected = _expected(minimum, maximum)
    if isinstance(value, bool):
        raise (type_error or error)(f"{what} must be {expected}, got {value!r}")
    try:
        number = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise (type_error or error)(f"{what} must be {expected}, got {value!r}") from None
    if number < minimum or (maximum is not None and number > maximum):
        bound = expected if maximum is None else f"in [{minimum}, {maximum}]"
        raise error(f"{what} must be {bound}, got {number}")
    return number


def _expected(minimum: int, maximum: int | None) -> str:
    if maximum is not None:
        return "an integer"
    if minimum == 0:
        return "a non-negative integer"
    if minimum == 1:
        return "a positive integer"
    return f"an integer >= {minimum}"
