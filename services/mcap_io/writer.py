"""The recorder's MCAP files (`stare.services.recorder`): `McapFile` writes one recording
(a channel per key with its message type's JSON Schema, zstd chunks, sizes over-estimated
for rotation), `read_stamp`/`publish_time` read just the ``t_ns``, origin and step of any
payload, `schema_for` and `file_name` name a key's schema and a new file.

Re-exported by `stare.services.recorder`; this module does not import zenoh.
"""

from __future__ import annotations

import time
from functools import cache
from pathlib import Path
from typing import IO

import msgspec
from mcap.writer import CompressionType, Writer

from stare.schemas import keys
from stare.schemas.messages import Origin

SCHEMA_DIR = Path(keys.__file__).resolve().parent / "json"  # the stare.schemas package
MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
PROFILE = "stare"


class _Stamp(msgspec.Struct):
    """Just the ``t_ns``, `Origin` and ``step`` of any message, every other field ignored."""

    t_ns: int | None = None
    origin: Origin | None = None
    step: int | None = None


_stamp_decoder = msgspec.msgpack.Decoder(_Stamp)


def read_stamp(data: bytes) -> _Stamp | None:
    """The stamp of a msgpack message; None if it does not decode (a bad origin
    included: such a message is recorded, and counted as undecodable)."""
    try:
        return _stamp_decoder.decode(data)
    except (msgspec.DecodeError, RecursionError):
        return None


def publish_time(data: bytes, default: int) -> int | None:
    """The ``t_ns`` in a msgpack message, ``default`` if it has none; None if it does
    not decode."""
    stamp = read_stamp(data)
    return None if stamp is None else _time_of(stamp, default)


def _time_of(stamp: _Stamp, default: int) -> int:
    t_ns = stamp.t_ns
    return t_ns if isinstance(t_ns, int) and 0 <= t_ns < 2**64 else default


@cache
def _schema_data(type_name: str) -> bytes:
    return (SCHEMA_DIR / f"{type_name}.json").read_bytes()


def schema_for(key: str) -> tuple[str, bytes] | None:
    """(type name, JSON Schema bytes) of the messages on ``key``, None if unknown."""
    try:
        type_ = keys.message_type_for(key)
    except ValueError:
        return None
    if type_ is None:
        return None
    return type_.__name__, _schema_data(type_.__name__)


def file_name(out: Path, start_ns: int) -> Path:
    """``out/stare-YYYYmmddTHHMMSSZ.mcap`` for ``start_ns``, made unique with ``_NNN``."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(start_ns / 1e9))
    path = out / f"stare-{stamp}.mcap"
    n = 0
    while path.exists():
        n += 1
        path = out / f"stare-{stamp}_{n:03d}.mcap"
    return path


#: Upper bounds of MCAP record sizes beyond their variable fields, for `McapFile.size`:
#: one record (opcode, length, ids, times, a message's index entry), a chunk's own records
#: (the chunk header, its index in the summary) and per channel in a chunk (a message
#: index record, an offset in the chunk index), the summary's fixed part (statistics,
#: offsets, footer, data end, magic).
_RECORD_OVERHEAD = 64
_CHUNK_OVERHEAD = 256
_CHANNEL_PER_CHUNK = 32
_SUMMARY_FIXED = 512


class McapFile:
    """One open recording: channels and schemas registered on first use."""

    def __init__(self, path: Path, chunk_bytes: int) -> None:
        self.path = path
        self.started = time.monotonic()
        self._stream: IO[bytes] = path.open("xb")
        # the data section's CRC lets `recording info` tell a changed byte (a corrupted
        # header, say) from a whole file without decompressing every chunk
        self._writer = Writer(self._stream, chunk_size=chunk_bytes,
                              compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(profile=PROFILE)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.messages = 0
        self._pending = 0  # payload bytes since the last flush
        self._chunk_bytes = chunk_bytes
        self._chunks = 1  # chunks started, the open one included
        self._summary = _SUMMARY_FIXED  # what `finish` will append, over-estimated

    def _channel(self, key: str) -> int:
        channel = self._channels.get(key)
        if channel is None:
            schema_id = 0
            schema = schema_for(key)
            if schema is not None:
                name, data = schema
                schema_id = self._schemas.get(name, 0)
                if not schema_id:
                    schema_id = self._schemas[name] = self._writer.register_schema(
                        name=name, encoding=SCHEMA_ENCODING, data=data)
                    # written into the chunk and again into the summary
                    self._pending += len(data) + len(name) + _RECORD_OVERHEAD
                    self._summary += len(data) + len(name) + _RECORD_OVERHEAD
            channel = self._channels[key] = self._writer.register_channel(
                topic=key, message_encoding=MESSAGE_ENCODING, schema_id=schema_id)
            self._pending += len(key) + _RECORD_OVERHEAD
            self._summary += len(key) + _RECORD_OVERHEAD
        return channel

    def write(self, key: str, data: bytes, log_time: int, publish_time: int) -> None:
        self._writer.add_message(self._channel(key), log_time=log_time, data=data,
                                 publish_time=publish_time, sequence=self.messages)
        self.messages += 1
        self._pending += len(data) + _RECORD_OVERHEAD
        # the writer closes a chunk by itself once it holds chunk_bytes
        self._chunks = max(self._chunks, 1 + self._pending // self._chunk_bytes)

    @property
    def size(self) -> int:
        """What the file will be once finished, over-estimated: the bytes on disk, those
        not flushed yet (uncompressed), each chunk's records and the summary section (its
        copies of the schemas and channels, statistics, chunk indexes, footer)."""
        per_chunk = _CHUNK_OVERHEAD + _CHANNEL_PER_CHUNK * len(self._channels)
        return self._stream.tell() + self._pending + self._summary + self._chunks * per_chunk

    def flush(self) -> None:
        self._writer.flush()
        self._pending = 0
        self._chunks += 1

    def finish(self) -> None:
        try:
            self._writer.finish()
        finally:
            self._stream.close()

