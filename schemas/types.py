"""Constrained field types shared by every message, and the checks they cannot express.

msgspec checks the ``Meta`` constraints below in C while it decodes, so a message
that arrives with a negative count, a NaN, or a camera id with a ``/`` in it fails
before any service sees it. Constructing a Struct in Python does *not* check them
(msgspec validates on decode only); ``stare.schemas.codec.validate`` does, for producers
and tests.

Floats are finite everywhere: the bounds ``±FLOAT_MAX`` reject NaN and ±inf, which
msgpack could carry but JSON cannot. A natural log that may be minus infinity
(probability zero) is sent as ``None``; ``log_to_wire``/``log_from_wire`` convert.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Sequence
from typing import Annotated

from msgspec import Meta

#: One key-expression chunk: camera ids, service and instance names. The lookahead stops
#: Python's ``$`` from accepting a trailing newline (msgspec uses ``re.search``); it is a
#: no-op in JSON Schema's ECMA dialect.
NAME_PATTERN = r"^[A-Za-z0-9_-]+$(?!\n)"
NAME_MAX_LENGTH = 64
FLOAT_MAX = sys.float_info.max
#: Tolerance on "sums to one" for probability vectors.
PROBABILITY_SUM_TOLERANCE = 1e-6

Name = Annotated[
    str,
    Meta(
        pattern=NAME_PATTERN,
        min_length=1,
        max_length=NAME_MAX_LENGTH,
        description="Key-expression-safe name: [A-Za-z0-9_-]+",
    ),
]
Label = Annotated[
    str, Meta(min_length=1, max_length=256, description="Non-empty label (grammar, terminal)")
]
Text = Annotated[str, Meta(max_length=1024)]
Count = Annotated[int, Meta(ge=0)]
TrackId = Annotated[int, Meta(ge=0, description="Tracker-assigned id, unique per camera")]
Step = Annotated[int, Meta(ge=0, description="Step index of the attention loop, from 0")]
TimeNs = Annotated[int, Meta(ge=0, description="UNIX epoch time in nanoseconds")]
Finite = Annotated[float, Meta(ge=-FLOAT_MAX, le=FLOAT_MAX, description="Finite float")]
NonNegative = Annotated[float, Meta(ge=0.0, le=FLOAT_MAX, description="Finite float >= 0")]
Bits = Annotated[float, Meta(ge=0.0, le=FLOAT_MAX, description="Information in bits, >= 0")]
Probability = Annotated[float, Meta(ge=0.0, le=1.0)]
#: A natural log that may be minus infinity: ``None`` stands for -inf.
LogValue = Finite | None
#: (x, y) of the top-left corner, then width and height, in full-frame pixels.
BBox = tuple[Finite, Finite, NonNegative, NonNegative]


def log_to_wire(value: float) -> float | None:
    """A natural log as sent: ``None`` for -inf; NaN and +inf are refused."""
    if value == -math.inf:
        return None
    if not math.isfinite(value):
        raise ValueError(f"log value must be finite or -inf, got {value!r}")
    return float(value)


def log_from_wire(value: float | None) -> float:
    """Inverse of `log_to_wire`: ``None`` becomes -inf."""
    return -math.inf if value is None else value


# Cross-field checks, called from ``__post_init__`` (msgspec runs it on decode too and
# turns the ValueError into a ValidationError).


def check_unique(name: str, values: Iterable[object]) -> None:
    seen: set[object] = set()
    for value in values:
        if value in seen:
            raise ValueError(f"`{name}` has duplicate entry {value!r}")
        seen.add(value)


def check_same_length(name: str, values: Sequence[object], of: str, other: Sequence[object]):
    if len(values) != len(other):
        raise ValueError(
            f"`{name}` has {len(values)} entries but `{of}` has {len(other)}; they must match"
        )


def check_distribution(name: str, values: Sequence[float]) -> None:
    """Entries are already in [0, 1] (Meta); a non-empty vector must also sum to one."""
    if values and abs(math.fsum(values) - 1.0) > PROBABILITY_SUM_TOLERANCE:
        raise ValueError(f"`{name}` sums to {math.fsum(values)!r}, not 1")
