"""Reading the recorder's MCAP files: what is in one (`info`) and how much survived (`check`).

`info` reads the summary section (statistics, channels, schemas) of a finished file and
falls back to a sequential `scan` when there is none (a recorder killed mid-session).
`scan` reads records in order with the non-seeking reader and stops at the first damaged
or missing byte, saying where; it never raises for bad data, only for a missing file.
`iter_messages` iterates the messages that can be read, with their channel topic;
`read_tracks` hands them to `stare.evaluation.recording` (``stare eval --recording``).

No zenoh here: these work offline, on any machine with the file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from stare.evaluation.recording import RecordedTracks, collect_tracks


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
    whole: bool = True  # read to the footer (scan), or summary present (info)
    error: str | None = None  # why reading stopped, when it did
    stopped_at: int | None = None  # bytes read successfully
    size: int = 0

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
            summary = make_reader(f).get_summary()
    except Exception:  # truncated or damaged: no usable summary
        summary = None
    if summary is None or summary.statistics is None:
        return scan(path)
    stats = summary.statistics
    rec = Recording(str(path), messages=stats.message_count, size=size, stopped_at=size)
    if stats.message_count:
        rec.start_ns, rec.end_ns = stats.message_start_time, stats.message_end_time
    rec.channels = _channel_infos(summary.channels, summary.schemas,
                                  dict(stats.channel_message_counts))
    return rec


def _records(path: Path, rec: Recording) -> Iterator[Any]:
    """Records in file order, stopping quietly (noted in ``rec``) at the first bad byte."""
    rec.size = path.stat().st_size
    with path.open("rb") as f:
        reader = StreamReader(f, validate_crcs=True)
        records = reader.records
        rec.stopped_at = 0
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except EndOfFile:
                rec.whole = False
                rec.error = "the end of the file (truncated: no footer)"
                return
            except Exception as exc:  # bad CRC, garbage: what we have is it
                rec.whole = False
                rec.error = f"{type(exc).__name__}: {exc}".rstrip(": ")
                return
            rec.stopped_at = f.tell()
            yield record
        rec.stopped_at = f.tell()
        if rec.stopped_at != rec.size:
            rec.whole = False
            rec.error = f"{rec.size - rec.stopped_at} bytes after the end magic"


def iter_messages(path: str | Path, rec: Recording | None = None
                  ) -> Iterator[tuple[str, Message]]:
    """(topic, message) of every readable message, in file order; the details of where
    reading stopped go to ``rec`` if given."""
    path = Path(path)
    rec = rec if rec is not None else Recording(str(path))
    channels: dict[int, Channel] = {}
    for record in _records(path, rec):
        if isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is not None:
                yield channel.topic, record


def scan(path: str | Path) -> Recording:
    """Read ``path`` as far as it goes: channels, counts, time range, where it stopped."""
    path = Path(path)
    rec = Recording(str(path))
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    counts: dict[int, int] = {}
    saw_footer = False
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
        elif isinstance(record, Footer):
            saw_footer = True
    if not saw_footer and rec.whole:
        rec.whole = False
        rec.error = "no footer"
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
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such recording: {path}")
    rec = Recording(str(path))
    pairs = ((topic, message.data) for topic, message in iter_messages(path, rec))
    recorded = collect_tracks(str(path), pairs, camera)
    if rec.whole:
        return recorded
    return dataclasses.replace(recorded, damaged=f"read up to byte {rec.stopped_at}: {rec.error}")
