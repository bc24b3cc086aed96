"""Reading the recorder's MCAP files: what is in one (`info`) and how much survived (`check`).

`info` reads the summary section (statistics, channels, schemas) of a finished file once
its framing checks out (the leading magic and header, the data section's CRC when the
writer stored one) and falls back to a sequential `scan` otherwise (a recorder killed
mid-session, a damaged file). `scan` reads every record in order through
`stare.services.mcap_io.walk`: within size limits (a chunk that would expand past them is
refused before it is decompressed), past damage (reading resumes at the next good
chunk), each damaged stretch noted; it never raises for bad data, only for a missing
file. `iter_messages` iterates the messages that can be read, with their channel topic;
`read_tracks` hands them to `stare.evaluation.recording` (``stare eval --recording``).

No zenoh here: these work offline, on any machine with the file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mcap.records import Channel, Header, Message, Schema

from stare.services.mcap_io.walk import MAGIC, Damage, Limits, WalkState, read_summary, walk

if TYPE_CHECKING:  # the evaluation pulls in the grammars (scipy): 1.5 s, see read_tracks
    from stare.evaluation.recording import RecordedTracks


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    schema: str  # the schema's name ("" without one)
    schema_encoding: str
    message_encoding: str
    messages: int


@dataclass
class Recording:
    """What `info` and `scan` learn about one file."""

    path: str
    channels: list[ChannelInfo] = field(default_factory=list)
    messages: int = 0
    start_ns: int | None = None  # log times of the first and last message
    end_ns: int | None = None
    whole: bool = True  # read to the footer undamaged (scan), or summary present (info)
    error: str | None = None  # the first damage, or "no footer"
    stopped_at: int | None = None  # where the last good record ends
    size: int = 0
    damage: list[Damage] = field(default_factory=list)  # every damaged stretch, in order
    unknown_channel: int = 0  # messages whose channel record was lost with a chunk
    footer: bool = False

    def damage_lines(self) -> list[str]:
        """What was lost, one line each (empty for a whole file)."""
        lines = [str(d) for d in self.damage]
        if not self.footer:
            lines.append(f"no footer: the file ends at byte {self.size} "
                         f"(the last good record ends at byte {self.stopped_at})")
        if self.unknown_channel:
            lines.append(f"{self.unknown_channel} messages left out: their channel was "
                         "defined in a lost chunk")
        return lines

    def damaged_text(self) -> str:
        return "; ".join(self.damage_lines())

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


def _channel_infos(channels: dict[int, Channel], schemas: dict[int, Schema],
                   counts: dict[int, int]) -> list[ChannelInfo]:
    out = []
    for cid, ch in sorted(channels.items(), key=lambda kv: kv[1].topic):
        schema = schemas.get(ch.schema_id)
        out.append(ChannelInfo(ch.topic, schema.name if schema else "",
                               schema.encoding if schema else "", ch.message_encoding,
                               counts.get(cid, 0)))
    return out


def info(path: str | Path) -> Recording:
    """Channels, counts and time range from the summary; `scan` if the file has none."""
    path = Path(path)
    size = path.stat().st_size
    try:
        with path.open("rb") as f:
            framed = _framing_ok(f, size)
        summary = read_summary(path, Limits.from_environment()) if framed else None
    except OSError:
        raise
    except Exception:  # truncated or damaged: no usable summary
        summary = None
    if summary is None or summary.statistics is None:
        return scan(path)
    stats = summary.statistics
    rec = Recording(str(path), messages=stats.message_count, size=size, stopped_at=size,
                    footer=True)
    if stats.message_count:
        rec.start_ns, rec.end_ns = stats.message_start_time, stats.message_end_time
    rec.channels = _channel_infos(summary.channels, summary.schemas,
                                  dict(stats.channel_message_counts))
    return rec


_CHUNK_BYTES = 1 << 20


def _framing_ok(f, size: int) -> bool:
    """The leading magic and header record parse, and the data section's CRC (if the
    writer stored one) matches: a summary is trusted only then, since it alone cannot
    tell that a byte before it changed."""
    import struct
    import zlib
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.records import DataEnd, Footer

    head = f.read(len(MAGIC) + 9)
    if len(head) < len(MAGIC) + 9 or head[:len(MAGIC)] != MAGIC or head[len(MAGIC)] != 1:
        return False
    (length,) = struct.unpack_from("<Q", head, len(MAGIC) + 1)
    if length > min(size, 1 << 20):
        return False
    try:
        Header.read(ReadDataStream(BytesIO(f.read(length))))
        f.seek(size - len(MAGIC) - 20)
        footer = Footer.read(ReadDataStream(f))
        if footer.summary_start == 0:
            return True  # no summary: the caller scans anyway
        # the data end record sits just before the summary (13 bytes: opcode, length, crc)
        f.seek(footer.summary_start - 13)
        if f.read(9) != bytes([0x0F]) + struct.pack("<Q", 4):
            return False
        data_end = DataEnd.read(ReadDataStream(f))
    except Exception:
        return False
    if not data_end.data_section_crc:
        return True
    f.seek(0)
    crc, left = 0, footer.summary_start - 13
    while left > 0:
        piece = f.read(min(left, _CHUNK_BYTES))
        if not piece:
            return False
        crc, left = zlib.crc32(piece, crc), left - len(piece)
    return crc == data_end.data_section_crc


def _records(path: Path, rec: Recording) -> Iterator[Any]:
    """Records in file order, past damage (noted in ``rec``)."""
    state = WalkState(limits=Limits.from_environment())
    rec.damage = state.damage  # the same list: iter_messages looks at it as it goes
    try:
        yield from walk(path, state)
    finally:
        rec.size, rec.damage, rec.footer = state.size, state.damage, state.footer
        rec.stopped_at = state.good_end
        rec.whole = state.footer and not state.damage
        if state.damage:
            rec.error = state.damage[0].reason
        elif not state.footer:
            rec.error = "no footer (truncated, or the recorder was stopped)"


def _fallback_channels(path: Path) -> dict[int, Channel]:
    """The summary's channels, for messages whose chunk of channel records was lost; {}
    without a readable summary."""
    try:
        summary = read_summary(path, Limits.from_environment())
    except (OSError, ValueError):
        return {}
    return dict(summary.channels) if summary is not None else {}


def iter_messages(path: str | Path, rec: Recording | None = None
                  ) -> Iterator[tuple[str, Message]]:
    """(topic, message) of every readable message, in file order; the details of where
    reading stopped go to ``rec`` if given."""
    path = Path(path)
    rec = rec if rec is not None else Recording(str(path))
    channels: dict[int, Channel] = {}
    fallback: dict[int, Channel] | None = None
    for record in _records(path, rec):
        if isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None and rec.damage:  # its channel record may have been lost
                fallback = _fallback_channels(path) if fallback is None else fallback
                channel = fallback.get(record.channel_id)
            if channel is None:
                rec.unknown_channel += 1
                continue
            yield channel.topic, record


def scan(path: str | Path) -> Recording:
    """Read ``path`` as far as it goes: channels, counts, time range, where it stopped."""
    path = Path(path)
    rec = Recording(str(path))
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    counts: dict[int, int] = {}
    for record in _records(path, rec):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            rec.messages += 1
            t = record.log_time
            rec.start_ns = t if rec.start_ns is None else min(rec.start_ns, t)
            rec.end_ns = t if rec.end_ns is None else max(rec.end_ns, t)
    if rec.damage:  # channel records lost with a chunk: the summary may still name them
        for cid, channel in _fallback_channels(path).items():
            channels.setdefault(cid, channel)
    rec.channels = _channel_infos(channels, schemas, counts)
    return rec


def format_ns(t_ns: int | None) -> str:
    if t_ns is None:
        return "-"
    import datetime

    t = datetime.datetime.fromtimestamp(t_ns / 1e9, tz=datetime.UTC)
    return t.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def read_tracks(path: str | Path, camera: str | None = None) -> RecordedTracks:
    """The recorded tracks of ``path`` (the one tracks key, or ``camera``'s) for
    `stare.evaluation.recording.evaluate_recording`; FileNotFoundError if there is no
    such file, `stare.evaluation.inputs.EvaluationError` if it holds no usable tracks."""
    # Imported here: reading a file back (the recorder's full disk, the launcher's report)
    # must not cost the 1.5 s import of the grammars' scipy.
    from stare.evaluation.recording import collect_tracks

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such recording: {path}")
    rec = Recording(str(path))
    pairs = ((topic, message.data) for topic, message in iter_messages(path, rec))
    recorded = collect_tracks(str(path), pairs, camera)
    if rec.whole:
        return recorded
    return dataclasses.replace(recorded, damaged=rec.damaged_text())
