"""msgpack on the wire, one error type for every bad payload.

``decode`` raises only `DecodeError` for bad bytes (malformed or truncated msgpack, the
wrong shape, out-of-range or inconsistent fields, unknown fields, a newer schema version,
an oversized payload), so a subscriber can write::

    try:
        msg = codec.decode(sample.payload, StepTracks)
    except codec.DecodeError:
        stats.decode_errors += 1   # and drop it

Passing something that is not a message type, or not bytes, is a programming error
(TypeError), not a DecodeError. Encoders and per-type decoders are built once and reused.
"""

from __future__ import annotations

import functools
from typing import Any, Literal, TypeVar

import msgspec

from stare.schemas import keys
from stare.schemas.messages import SCHEMA_VERSION, Message
from stare.schemas.types import FLOAT_MAX

MAX_PAYLOAD_BYTES = 16 * 1024 * 1024

M = TypeVar("M", bound=Message)
Reason = Literal["oversized", "malformed", "invalid", "version"]


class DecodeError(ValueError):
    """A payload that is not a valid ``type_name``; ``reason`` says which way it failed."""

    def __init__(self, type_name: str, reason: Reason, problem: str):
        super().__init__(f"cannot decode {type_name}: {problem}")
        self.type_name = type_name
        self.reason = reason
        self.problem = problem

    def __reduce__(self):  # picklable across processes despite the custom signature
        return type(self), (self.type_name, self.reason, self.problem)


class _Version(msgspec.Struct):
    """Reads just the version of any message, ignoring every other field."""

    schema: int | None = None


_encoder = msgspec.msgpack.Encoder()
_version_decoder = msgspec.msgpack.Decoder(_Version)


@functools.cache
def _decoder(type_: type[Message]) -> msgspec.msgpack.Decoder:
    return msgspec.msgpack.Decoder(type_)


def _check_type(type_: object) -> None:
    if not (isinstance(type_, type) and issubclass(type_, Message)):
        raise TypeError(f"expected a schemas message type, got {type_!r}")


def encode(msg: Message) -> bytes:
    """msgpack bytes of ``msg``. Ranges are not checked here: see `validate`."""
    if not isinstance(msg, Message):
        raise TypeError(f"expected a schemas message, got {type(msg).__name__}")
    return _encoder.encode(msg)


def decode(data: Any, type_: type[M], *, max_bytes: int = MAX_PAYLOAD_BYTES) -> M:
    """Decode and validate one ``type_`` from ``data``.

    ``data`` is bytes-like, or has ``to_bytes()`` (a ``zenoh.ZBytes`` payload).
    """
    _check_type(type_)
    if not isinstance(data, bytes | bytearray | memoryview):
        to_bytes = getattr(data, "to_bytes", None)
        if isinstance(data, int) or not callable(to_bytes):
            raise TypeError(f"expected bytes or a zenoh payload, got {type(data).__name__}")
        data = to_bytes()
    size = memoryview(data).nbytes
    if size > max_bytes:
        raise DecodeError(
            type_.__name__, "oversized", f"payload of {size} bytes exceeds limit {max_bytes}"
        )
    try:
        return _decoder(type_).decode(data)
    except msgspec.ValidationError as exc:
        try:
            schema = _version_decoder.decode(data).schema
        except (msgspec.DecodeError, RecursionError):  # msgspec's own depth limit
            schema = None
        raise _invalid(type_, schema, exc) from exc
    except (msgspec.DecodeError, RecursionError) as exc:
        raise DecodeError(type_.__name__, "malformed", str(exc)) from exc


def _invalid(type_: type, schema: Any, exc: msgspec.ValidationError) -> DecodeError:
    """The error for a well-formed payload that failed validation.

    A newer writer's message usually fails on a field it added before its version is seen,
    so the version is read separately and reported first.
    """
    if type(schema) is int and schema > SCHEMA_VERSION:
        problem = f"schema version {schema} is newer than this reader's {SCHEMA_VERSION}"
        return DecodeError(type_.__name__, "version", problem)
    text = str(exc)
    # The ±FLOAT_MAX bounds stand for "finite": say so instead of quoting them.
    for bound in (f">= {-FLOAT_MAX!r}", f"<= {FLOAT_MAX!r}"):
        text = text.replace(f"`float` {bound}", "a finite `float`")
    return DecodeError(type_.__name__, "invalid", text)


def validate(msg: M) -> M:
    """Check ``msg`` as a receiver would (ranges included); raise `DecodeError` if invalid.

    Construction only runs the cross-field checks, so producers and tests call this to
    catch, say, a negative count before it reaches the wire.
    """
    return decode(encode(msg), type(msg))


def to_builtins(msg: Message) -> dict[str, Any]:
    """Plain JSON-compatible data (dicts, lists, str, numbers; bytes as base64)."""
    if not isinstance(msg, Message):
        raise TypeError(f"expected a schemas message, got {type(msg).__name__}")
    return msgspec.to_builtins(msg)


def from_builtins(obj: Any, type_: type[M]) -> M:
    """Inverse of `to_builtins` (e.g. a message read back from JSON), validated."""
    _check_type(type_)
    try:
        return msgspec.convert(obj, type_)
    except msgspec.ValidationError as exc:
        schema = obj.get("schema") if isinstance(obj, dict) else None
        raise _invalid(type_, schema, exc) from exc


def decode_for_key(key: str, data: Any, *, max_bytes: int = MAX_PAYLOAD_BYTES) -> Message:
    """Decode a sample by its key (recorders, inspectors); ValueError for unknown keys."""
    type_ = keys.message_type_for(key)
    if type_ is None:
        raise ValueError(f"key {key!r} carries no message payload")
    return decode(data, type_, max_bytes=max_bytes)
