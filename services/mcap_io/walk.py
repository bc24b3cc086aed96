"""Walking an MCAP file's records within limits, past damage (`stare.services.mcap_io.reader`).

mcap's own `StreamReader` trusts every length it reads: a 33 KB file whose one zstd chunk
claims (and expands to) 1 GiB is decompressed whole, and the first bad byte ends the
read. `walk` reads the file through a memory map instead and

- refuses a record longer than ``limits.record_bytes`` and a chunk whose records would
  expand past ``limits.chunk_bytes`` *before* reading or decompressing it (the zstd
  stream is read at most one byte past the size its header claims);
- checks every chunk's CRC and every record's framing, and on damage scans on for the
  next good chunk (the chunk opcode, a length that fits, a consistent header and a
  matching CRC) or the footer, so one flipped bit costs one chunk, not the rest of the
  file;
- notes each damaged stretch as a `Damage` (where, why, where reading resumed).

The limits default to 256 MiB, above anything the recorder writes (its chunk_bytes is at
most 128 MiB, plus one message); ``STARE_MCAP_MAX_BYTES`` raises both for a file from
another writer.
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
DEFAULT_MAX_BYTES = 256 * 1024 * 1024
LIMIT_VARIABLE = "STARE_MCAP_MAX_BYTES"
_PREFIX = struct.Struct("<BQ")  # opcode, record length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_FOOTER_LENGTH = 20
_COMPRESSIONS = ("", "zstd", "lz4")

_READERS = {
    Opcode.ATTACHMENT: Attachment.read, Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.CHANNEL: Channel.read, Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.DATA_END: DataEnd.read, Opcode.FOOTER: Footer.read, Opcode.HEADER: Header.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read, Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read, Opcode.SCHEMA: Schema.read,
    Opcode.STATISTICS: Statistics.read, Opcode.SUMMARY_OFFSET: SummaryOffset.read,
}


@dataclass(frozen=True)
class Limits:
    record_bytes: int = DEFAULT_MAX_BYTES  # one record as stored
    chunk_bytes: int = DEFAULT_MAX_BYTES  # one chunk's records, decompressed

    @classmethod
    def from_environment(cls) -> Limits:
        text = os.environ.get(LIMIT_VARIABLE, "").strip()
        if not text:
            return cls()
        try:
            value = int(text)
        except ValueError:
            raise ValueError(f"{LIMIT_VARIABLE}={text!r}: not a number of bytes") from None
        if value < 1:
            raise ValueError(f"{LIMIT_VARIABLE}={text!r}: must be at least 1")
        return cls(value, value)


@dataclass(frozen=True)
class Damage:
    """Bytes ``start``..``end`` could not be read because of ``reason``; reading resumed
    at ``end`` (at a good chunk or the footer) unless ``end`` is the file's size."""

    start: int
    end: int
    reason: str
    resumed: bool  # a good chunk or the footer was found at ``end``
    skipped: bool = True  # False: a finding about these bytes, nothing left out

    def __str__(self) -> str:
        if not self.skipped:
            return f"bytes {self.start}..{self.end}: {self.reason}"
        where = (f"bytes {self.start}..{self.end} skipped, resumed at the next good record"
                 if self.resumed else f"nothing readable from byte {self.start} to the end")
        return f"{where}: {self.reason}"


class _Bad(Exception):
    """One damaged record: its reason."""


@dataclass
class WalkState:
    """What a walk found, filled in as it goes."""

    size: int = 0
    damage: list[Damage] = field(default_factory=list)
    footer: bool = False  # read the footer and the closing magic
    good_end: int = 0  # where the last good record ends
    magic: bool = True  # the leading magic was there
    limits: Limits = field(default_factory=Limits)


def _too_long(what: str, offset: int, n: int, limit: int) -> _Bad:
    return _Bad(f"{what} at byte {offset} declares {n} bytes, more than the limit of "
                f"{limit} bytes (a damaged or hostile file; if it is genuine, set "
                f"{LIMIT_VARIABLE} to a larger number of bytes)")


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """At most ``size`` + 1 bytes of the chunk's records: never more than it claims."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        # a frame header may ask for a window up to zstd's default limit (128 MiB)
        # whatever the chunk's size: allow none larger than the size it claims
        window = 1 << min(max(10, size.bit_length()), 31)
        out = bytearray()
        with zstandard.ZstdDecompressor(max_window_size=window).stream_reader(data) as reader:
            while len(out) <= size:  # in pieces: read(n) allocates n bytes up front
                piece = reader.read(min(size + 1 - len(out), 1 << 20))
                if not piece:
                    break
                out += piece
        return bytes(out)
    try:
        import lz4.frame
    except ImportError:
        raise _Bad("an lz4 chunk, and the lz4 package is not installed") from None
    return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)


def _chunk_records(body: memoryview, offset: int, limits: Limits) -> list[Any]:
    """The records of the chunk whose body (after opcode and length) is ``body``."""
    if len(body) < _CHUNK_HEAD.size:
        raise _Bad(f"chunk at byte {offset}: {len(body)} bytes, too short for its header")
    _start, _end, size, crc, clen = _CHUNK_HEAD.unpack_from(body)
    pos = _CHUNK_HEAD.size
    if clen > 16 or pos + clen + 8 > len(body):
        raise _Bad(f"chunk at byte {offset}: a compression name of {clen} bytes")
    compression = bytes(body[pos:pos + clen]).decode("ascii", "replace")
    if compression not in _COMPRESSIONS:
        raise _Bad(f"chunk at byte {offset}: unknown compression {compression!r}")
    (dlen,) = struct.unpack_from("<Q", body, pos + clen)
    pos += clen + 8
    if pos + dlen != len(body):
        raise _Bad(f"chunk at byte {offset}: its data ({dlen} bytes) does not fill the "
                   f"record ({len(body) - pos} bytes)")
    if size > limits.chunk_bytes:
        raise _too_long("chunk (its records, decompressed)", offset, size,
                        limits.chunk_bytes)
    try:
        data = _decompress(compression, bytes(body[pos:]), size)
    except _Bad:
        raise
    except Exception as exc:  # zstd/lz4 errors: garbage where compressed data should be
        raise _Bad(f"chunk at byte {offset}: cannot decompress ({exc})") from None
    if len(data) != size:
        raise _Bad(f"chunk at byte {offset}: decompresses to "
                   f"{'more than ' if len(data) > size else ''}{len(data)} bytes, its "
                   f"header says {size}")
    if crc and zlib.crc32(data) != crc:
        raise _Bad(f"chunk at byte {offset}: CRC mismatch (the data is corrupted)")
    records = []
    view, pos = memoryview(data), 0
    while pos < len(data):
        if pos + _PREFIX.size > len(data):
            raise _Bad(f"chunk at byte {offset}: a partial record at its end")
        opcode, length = _PREFIX.unpack_from(view, pos)
        pos += _PREFIX.size
        if pos + length > len(data):
            raise _Bad(f"chunk at byte {offset}: a record of {length} bytes past its end")
        record = _parse(opcode, view[pos:pos + length], offset)
        pos += length
        if record is not None:
            records.append(record)
    return records


def _parse(opcode: int, body: memoryview, offset: int) -> Any:
    """One record (not a chunk) from its body; None for an unknown opcode (skipped, as the
    MCAP specification says)."""
    stream = ReadDataStream(BytesIO(body))
    try:
        if opcode == Opcode.MESSAGE:
            if len(body) < 22:
                raise _Bad(f"a message of {len(body)} bytes in the record at byte {offset}")
            return Message.read(stream, len(body))
        reader = _READERS.get(opcode)
        return reader(stream) if reader is not None else None
    except _Bad:
        raise
    except Exception as exc:  # short or garbled fields
        raise _Bad(f"record at byte {offset} (opcode 0x{opcode:02x}) is garbled "
                   f"({type(exc).__name__})") from None


def _record_at(mm: mmap.mmap, pos: int, limits: Limits) -> tuple[int, int, list[Any]]:
    """(opcode, end, records) of the record at ``pos``; `_Bad` if it is damaged. A
    chunk gives its records; the footer's end includes the closing magic."""
    size = len(mm)
    if pos + _PREFIX.size > size:
        raise _Bad(f"the end of the file inside the record at byte {pos} (truncated)")
    opcode, length = _PREFIX.unpack_from(mm, pos)
    if length > limits.record_bytes:
        raise _too_long(f"record (opcode 0x{opcode:02x})", pos, length, limits.record_bytes)
    end = pos + _PREFIX.size + length
    if end > size:
        raise _Bad(f"the end of the file: the record at byte {pos} declares {length} "
                   f"bytes, {size - pos - _PREFIX.size} are left (truncated)")
    body = memoryview(mm)[pos + _PREFIX.size:end]
    if opcode == Opcode.CHUNK:
        return opcode, end, _chunk_records(body, pos, limits)
    record = _parse(opcode, body, pos)
    if opcode == Opcode.FOOTER:
        if mm[end:end + len(MAGIC)] != MAGIC:
            raise _Bad(f"no closing magic after the footer at byte {pos}")
        end += len(MAGIC)
    return opcode, end, [] if record is None else [record]


def _good_chunk_at(mm: mmap.mmap, pos: int, limits: Limits) -> bool:
    if pos + _PREFIX.size > len(mm) or mm[pos] != Opcode.CHUNK:
        return False
    try:
        _record_at(mm, pos, limits)
    except _Bad:
        return False
    return True


def _footer_at(mm: mmap.mmap, pos: int) -> bool:
    return (pos >= 0 and mm[len(mm) - len(MAGIC):] == MAGIC
            and _PREFIX.unpack_from(mm, pos) == (Opcode.FOOTER, _FOOTER_LENGTH))


def _resync(mm: mmap.mmap, start: int, limits: Limits) -> int:
    """The first offset after ``start`` holding a good chunk (its CRC checked) or the
    footer; ``len(mm)`` if there is none."""
    footer = len(mm) - len(MAGIC) - _FOOTER_LENGTH - _PREFIX.size
    pos = start
    while True:
        pos = mm.find(bytes([Opcode.CHUNK]), pos + 1)
        if pos < 0 or pos >= footer:
            return footer if start < footer and _footer_at(mm, footer) else len(mm)
        if _good_chunk_at(mm, pos, limits):
            return pos


def walk(path: str | Path, state: WalkState) -> Iterator[Any]:
    """Every readable record of ``path`` in file order, chunks opened (their records in
    place of the chunk); damage, the footer and where reading ended go to ``state``.
    Raises OSError only (no such file, unreadable); never for the file's content."""
    with Path(path).open("rb") as f:
        state.size = os.fstat(f.fileno()).st_size
        if state.size < len(MAGIC):
            state.magic = False
            state.damage.append(Damage(0, state.size, "too short for an MCAP file", False))
            return
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            yield from _walk(mm, state)


def _walk(mm: mmap.mmap, state: WalkState) -> Iterator[Any]:
    limits, size = state.limits, len(mm)
    pos = state.good_end = len(MAGIC)
    if mm[:len(MAGIC)] != MAGIC:
        state.magic, state.good_end = False, 0
        pos = _resync(mm, -1, limits)
        state.damage.append(Damage(0, pos, "no leading MCAP magic", pos < size))
    while pos < size:
        try:
            opcode, end, records = _record_at(mm, pos, limits)
        except _Bad as bad:
            resumed = _resync(mm, pos, limits)
            state.damage.append(Damage(pos, resumed, str(bad), resumed < size))
            pos = resumed
            continue
        if opcode == Opcode.DATA_END and not state.damage:  # else the damage explains it
            _check_data_crc(mm, pos, records[0], state)
        yield from records
        pos = state.good_end = end
        if opcode == Opcode.FOOTER:
            state.footer = True
            break
    if state.footer and pos < size:
        state.damage.append(Damage(pos, size, f"{size - pos} bytes after the end magic",
                                   False, skipped=False))


@dataclass
class Summary:
    """What a finished file's summary section lists."""

    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    statistics: Statistics | None = None


def read_summary(path: str | Path, limits: Limits) -> Summary | None:
    """The summary section of ``path`` read within ``limits``, or None if there is no
    well-formed one. mcap's own reader trusts the footer's offsets and every length in
    the summary, and ``f.read(n)`` allocates ``n`` bytes before reading: a cut file whose
    last bytes happen to look like a footer could ask for gigabytes."""
    with Path(path).open("rb") as f:
        size = os.fstat(f.fileno()).st_size
        footer_at = size - len(MAGIC) - _FOOTER_LENGTH - _PREFIX.size
        if footer_at < len(MAGIC):
            return None
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            if not _footer_at(mm, footer_at):
                return None
            start = struct.unpack_from("<Q", mm, footer_at + _PREFIX.size)[0]
            if not len(MAGIC) <= start <= footer_at:
                return None
            summary, pos = Summary(), start
            try:
                while pos < footer_at:
                    opcode, pos, records = _record_at(mm, pos, limits)
                    for record in records:
                        if isinstance(record, Channel):
                            summary.channels[record.id] = record
                        elif isinstance(record, Schema):
                            summary.schemas[record.id] = record
                        elif isinstance(record, Statistics):
                            summary.statistics = record
            except _Bad:
                return None
            return summary if pos == footer_at else None


def _check_data_crc(mm: mmap.mmap, pos: int, data_end: DataEnd, state: WalkState) -> None:
    """The data section's CRC (the recorder writes one): catches a changed byte in
    records that parse, a corrupted header for one."""
    expected = data_end.data_section_crc
    if expected and zlib.crc32(memoryview(mm)[:pos]) != expected:
        state.damage.append(Damage(0, pos, "the data section's CRC does not match (a byte "
                                   "before the data end changed; the header, a message "
                                   "index or a chunk)", True, skipped=False))
