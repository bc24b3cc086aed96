"""The recorder: writes every message on the network to MCAP files, in its wire encoding.

::

    python -m stare.services.recorder --out DIR [--keys KEY_EXPR ...] [--flush-interval 1.0]
        [--max-bytes N] [--max-seconds S] [--connect ...]

Reads:  `keys.everything()` (``stare/**`` plus the ``@stats``/``@heartbeat`` keys, which
        wildcards never match), or the ``--keys`` expressions.
Writes: ``DIR/stare-YYYYmmddTHHMMSSZ.mcap`` (the file's start time, UTC; ``_001``,
        ``_002``... appended when that name is taken).

Raw payloads: `Service.subscribe` always hands decoded objects to its handlers, so the
recorder declares plain Zenoh subscribers on `Service.session` and queues
``(key, payload bytes, receive time)`` in its own `Inbox` (the runtime's bounded queues:
one per kind of key, droppable kinds drop their oldest item, reliable kinds refuse new
ones, both counted). The kinds in ``--lossless`` (preview, crops, frames) are never
dropped: their queue waits for room (counted in ``waited_<kind>``), which holds up the
recorder's Zenoh session and, through the router, a publisher that sends those kinds
losslessly too (the same ``lossless`` setting: reliable, blocking congestion control).
Payloads are written as received; they are decoded only far enough to read ``t_ns`` (a
payload that does not decode is still written, and counted in ``undecodable``).

MCAP layout: one channel per key (topic = the key), message encoding ``msgpack``, the
key's message type registered as the channel schema (``schemas/json/{Type}.json``,
encoding ``jsonschema``; no schema for keys outside `stare.schemas.keys`), zstd chunks,
``log_time`` = receive time (ns since the epoch), ``publish_time`` = the message's
``t_ns`` (receive time when it has none).

Long sessions: the chunk in progress is finished and flushed to the OS at least every
``--flush-interval`` seconds, so a SIGKILL loses at most that much; a new file is started
once the current one reaches ``--max-bytes`` or ``--max-seconds`` (0: no limit). On
SIGINT/SIGTERM the recorder first takes in what is still on its way to it, until the
publishers' final counts show it has everything (or nothing came for
``--drain-timeout`` s: `stare.services.recorder_drain`), then finishes the file
(summary, statistics, indexes).

The MCAP writing (channels, schemas, chunks, sizes) is `stare.services.mcap_io.writer`.
"""

from __future__ import annotations

import errno
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from stare.schemas import keys
from stare.services.mcap_io.reader import iter_messages  # at start-up, not on a full disk

# The file side's names stay importable from here.
from stare.services.mcap_io.writer import (  # noqa: F401
    MESSAGE_ENCODING,
    PROFILE,
    SCHEMA_DIR,
    SCHEMA_ENCODING,
    McapFile,
    _schema_data,
    _Stamp,
    _time_of,
    file_name,
    publish_time,
    read_stamp,
    schema_for,
)
from stare.services.recorder_drain import FinalCounts, drain
from stare.services.runtime.accounting import checked
from stare.services.runtime.config import setting
from stare.services.runtime.loop import Inbox, Queue
from stare.services.runtime.shell import (
    Service,
    ServiceConfig,
    SessionError,
    config_or_exit,
    configure_logging,
)

log = logging.getLogger("stare.services.recorder")

NAME = "recorder"
_TICK_S = 0.05
#: Chunks are finished this much (at most a tenth of the interval) before they are due.
_FLUSH_MARGIN_S = 0.05


@dataclass(frozen=True, kw_only=True)
class RecorderConfig(ServiceConfig):
    out: str = setting("recordings", "directory the .mcap files are written to")
    keys: tuple[str, ...] = setting(
        (), "key expressions to record (repeatable; default: everything)")
    flush_interval: float = setting(
        1.0, "seconds between chunk flushes (at most this much is lost on a crash)",
        min=0.01, max=3600.0)
    max_bytes: int = setting(
        0, "start a new file before one grows past this many bytes, summary included (0: "
           "no limit; a file may exceed it by its last message)",
        min=0, max=2**62)
    max_seconds: float = setting(
        0.0, "start a new file after this many seconds (0: no limit)", min=0.0, max=10**7)
    chunk_bytes: int = setting(
        1024 * 1024, "uncompressed chunk size that finishes a chunk early (at most 128 MiB: "
        "readers refuse chunks past 256 MiB, stare.services.mcap_io.walk)",
        min=1024, max=128 * 1024 * 1024)
    queue_droppable: int = setting(
        256, "queue length per droppable kind of key (oldest dropped when full)",
        min=1, max=100_000)
    drain_timeout: float = setting(
        2.0, "on stop, the recorder takes in what is still on its way until the "
             "publishers' final counts show the recording complete, or nothing came for "
             "this many seconds (0: stop at once)",
        min=0.0, max=60.0)


#: Errors of a disk that takes no more (full, over quota, file too large): the recorder
#: stops recording and goes on (`Recorder._fail`) rather than stopping the loop.
_DISK_FULL = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})


class Recorder:
    """Queues raw samples from Zenoh callbacks; writes them on the service thread."""

    def __init__(self, svc: Service, config: RecorderConfig) -> None:
        self.svc = svc
        self.config = config
        self.out = Path(config.out)
        self.inbox = Inbox()
        self._queues: dict[str, Queue] = {}
        self._lock = threading.Lock()
        self._subscribers: list[Any] = []
        self.file: McapFile | None = None
        self._last_flush = time.monotonic()
        self.failed: str | None = None  # why recording stopped (a full disk), if it did
        self.unrecorded = 0
        self._readback: threading.Thread | None = None  # `_fail`'s count of the file
        self.final_counts: FinalCounts | None = None

    def start(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)  # a bad --out is a settings error
        try:
            self._open()
        except OSError as exc:
            if exc.errno not in _DISK_FULL:
                raise
            self._fail(exc)
        if self.config.drain_timeout:
            self.final_counts = FinalCounts(self.svc.session, self.svc.stamper.publisher)
        for key_expr in self.config.keys or keys.everything():
            self._subscribers.append(
                self.svc.session.declare_subscriber(key_expr, self._on_sample))
            self.svc.subscribed.append(key_expr)
        log.info("%s: recording %s into %s", NAME,
                 ", ".join(self.config.keys or keys.everything()), self.out)

    def _queue(self, key: str) -> Queue:
        """The queue of ``key``'s kind (one per kind, not per key: track ids come and go)."""
        try:
            kind: str = keys.parse(key).kind
        except ValueError:
            kind = "other"
        queue = self._queues.get(kind)
        if queue is None:
            with self._lock:
                queue = self._queues.get(kind)
                if queue is None:
                    drop = kind != "other" and keys.QOS[keys.Kind(kind)].droppable
                    size = (self.config.queue_droppable if drop
                            else self.config.queue_reliable)
                    queue = self._queues[kind] = self.inbox.queue(
                        kind, size, drop, blocking=kind in self.config.lossless)
        return queue

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh callback thread: copy and queue, never block, never raise."""
        received = time.time_ns()
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            key = str(sample.key_expr)
            queue = self._queue(key)
            outcome = self.inbox.put(queue, (key, sample.payload.to_bytes(), received))
            if outcome == "dropped_oldest":
                self.svc.count("queue_dropped")
                self.svc.count(f"dropped_{queue.name}")
            elif outcome == "overflow":
                self.svc.count("overflow")
            elif outcome == "waited":  # a lossless kind's full queue held Zenoh back
                self.svc.count(f"waited_{queue.name}")
        except Exception:  # must not escape into Zenoh's thread
            log.exception("%s: error in subscriber callback", NAME)

    def _open(self) -> None:
        path = file_name(self.out, time.time_ns())
        self.file = McapFile(path, self.config.chunk_bytes)
        self._last_flush = time.monotonic()
        log.info("%s: writing %s", NAME, path)

    def _close(self) -> None:
        if self.file is not None:
            current, self.file = self.file, None
            current.finish()
            log.info("%s: finished %s (%d messages)", NAME, current.path, current.messages)

    def _fail(self, exc: OSError) -> None:
        """The disk took no more (full, quota, I/O error): stop recording, keep running.

        The recorder fails alone: it goes on taking messages off the network, so nothing
        waits on it, and counts each one it cannot write (``unrecorded``); the launcher's
        report and this service's last line say how many."""
        self.failed = f"{type(exc).__name__}: {exc}"
        current, self.file = self.file, None
        if current is not None:
            try:
                current.finish()  # a finished file is readable; it may not fit any more
            except OSError:
                pass
        # Read back on a thread: the whole file may take longer than the launcher's hang
        # timeout, and the loop's heartbeats go on meanwhile (failing is not hanging).
        self._readback = threading.Thread(target=self._read_back, args=(current,),
                                          name="recorder-readback", daemon=True)
        self._readback.start()

    def _read_back(self, current: McapFile | None) -> None:
        """What a cut-off chunk held is lost: count what the file gives back, so that the
        recorded and unrecorded messages add up to what arrived."""
        written = 0
        if current is not None:
            try:
                written = sum(1 for _ in iter_messages(current.path))
            except Exception:  # unreadable: the count below then misses what it lost
                log.exception("%s: cannot read %s back", NAME, current.path)
                written = current.messages
            self._add_unrecorded(current.messages - written)
        log.error("%s: cannot write to %s (%s): recording stopped after %d message(s) in "
                  "this file; the loop goes on and every later message is counted as "
                  "unrecorded", NAME, self.out, self.failed, written)

    def _add_unrecorded(self, n: int) -> None:
        with self._lock:  # the loop's count and the read-back's
            self.unrecorded += n
        self.svc.count("unrecorded", n)

    def write(self, key: str, data: bytes, received: int) -> None:
        self.svc.count("arrived")  # = what the file gives back + unrecorded, at the end
        # Arrival is accounted whether or not the disk takes it: the report's "received"
        # must not count an unwritten message a second time, as never received.
        stamp = self._account(key, data, received)
        if self.failed is not None:
            self._add_unrecorded(1)
            return
        try:
            self._write(key, data, received, stamp)
        except OSError as exc:
            self._fail(exc)
            self._add_unrecorded(1)

    def _account(self, key: str, data: bytes, received: int) -> int:
        """The `Ledger` check of one arrival (network gaps and queue drops alike); the
        time the file stamps it with."""
        header = read_stamp(data)
        if header is None:
            self.svc.count("undecodable")
            return received
        if checked(key):
            step = header.step if isinstance(header.step, int) else None
            self.svc.account(key, header.origin, step)
        return _time_of(header, received)

    def _write(self, key: str, data: bytes, received: int, stamp: int) -> None:
        if self.file is None:
            self._open()
        assert self.file is not None
        self.file.write(key, data, received, stamp)
        self.svc.count("recorded")
        if self.config.max_bytes and self.file.size >= self.config.max_bytes:
            self.rotate()

    def rotate(self) -> None:
        self._close()
        self._open()
        self.svc.count("files")

    @property
    def flush_due(self) -> float:
        """When the chunk in progress is to be finished (monotonic time): a little before
        ``flush_interval`` is up, so that it is never longer than that."""
        if self.file is None:  # nothing to flush (recording stopped): never due
            return math.inf
        interval = self.config.flush_interval
        return self._last_flush + interval - min(_FLUSH_MARGIN_S, interval / 10)

    def tick(self) -> None:
        """Flush and rotate by time."""
        if self.file is None:
            return
        try:
            self._tick()
        except OSError as exc:
            self._fail(exc)

    def _tick(self) -> None:
        now = time.monotonic()
        if self.file is None:
            return
        if self.config.max_seconds and now - self.file.started >= self.config.max_seconds:
            if self.file.messages:
                self.rotate()
            else:  # nothing recorded yet: keep this file rather than leave empty ones
                self.file.started = now
        elif now >= self.flush_due:
            self.file.flush()
            self._last_flush = now

    def run(self) -> None:
        while not self.svc.stopping:
            self.svc.poll(0.0)  # heartbeats and stats
            deadline = min(time.monotonic() + _TICK_S, self.flush_due)
            while time.monotonic() < deadline and not self.svc.stopping:
                got = self.inbox.get(max(0.0, deadline - time.monotonic()))
                if got is None:
                    break
                self.svc.fault_delay()  # the STARE_FAULT test hook (a slow disk); else nothing
                self.write(*got[1])
            self.tick()

    def close(self) -> None:
        """Stop listening, write what is queued, finish the file."""
        self.inbox.release()  # a callback waiting for room must not hold up the undeclare
        drain(self)  # what is still on its way (stare.services.recorder_drain)
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except Exception:  # already gone with the session
                pass
        self._subscribers.clear()
        try:
            while (got := self.inbox.get(0.0)) is not None:
                self.write(*got[1])
        finally:
            self.inbox.close()
            try:
                self._close()
            except OSError as exc:
                self._fail(exc)
            if self._readback is not None:  # the final counts must hold its count
                self._readback.join()
            if self.failed is not None:
                log.error("%s: %d message(s) not recorded (%s)", NAME, self.unrecorded,
                          self.failed)


def main(config: RecorderConfig) -> int:
    configure_logging(config.log_level)
    try:
        with Service(NAME, config) as svc:
            recorder = Recorder(svc, config)
            try:
                recorder.start()
                recorder.run()
            finally:
                recorder.close()
    except SessionError as exc:
        log.error("%s: %s", NAME, exc)
        return 1
    except OSError as exc:
        log.error("%s: %s", NAME, exc)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main(config_or_exit(RecorderConfig, prog="python -m stare.services.recorder")))
