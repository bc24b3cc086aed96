"""A recorder's account read back from its files, when its own final counts never came.

A recorder stalled past the Zenoh lease may still be reconnecting when the run stops it;
its final `ServiceStats` then go nowhere and what it received is not known from its
counts. Its files say what it recorded, though: `readback_lines` reads the run's
recordings (files written since the run started) and counts, per publisher's stream,
the distinct sequence numbers of the publisher's newest incarnation, against what the
publisher says it sent (`ServiceStats.sent`). What the recording misses is then known
exactly, and reported as a loss like any consumer's; a recording that holds everything
proves it.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

from stare.schemas import keys
from stare.schemas.messages import ServiceStats
from stare.services.runtime.accounting import checked

Incarnation = tuple[str, str, int]  # (service, instance, epoch), as in `report`


def _newest(stats: Mapping[Incarnation, ServiceStats]) -> dict[str, ServiceStats]:
    """``service/instance`` -> the stats of its newest incarnation."""
    return {f"{service}/{instance}": s for (service, instance, _epoch), s
            in sorted(stats.items(), key=lambda kv: kv[0])}


def _recorded(out: Path, epochs: Mapping[str, int], since_ns: int
              ) -> tuple[dict[tuple[str, str], set[int]], int]:
    """(stream, publisher) -> the sequence numbers of ``epochs``' incarnations in the
    recordings of ``out`` modified since ``since_ns``; and how many files were read."""
    from stare.services.mcap_io.reader import iter_messages
    from stare.services.recorder import read_stamp

    seqs: dict[tuple[str, str], set[int]] = defaultdict(set)
    files = [p for p in sorted(out.glob("*.mcap")) if p.stat().st_mtime_ns >= since_ns]
    for path in files:
        for topic, record in iter_messages(path):
            if not checked(topic):
                continue
            stamp = read_stamp(record.data)
            origin = None if stamp is None else stamp.origin
            if origin is not None and epochs.get(origin.publisher) == origin.epoch:
                seqs[(keys.stream(topic), origin.publisher)].add(origin.seq)
    return seqs, len(files)


def readback_lines(who: str, out: str | Path, stats: Mapping[Incarnation, ServiceStats],
                   since_ns: int = 0) -> list[str]:
    """Loss lines of the recorder ``who`` (service/instance) from what its files in
    ``out`` hold: for every stream a publisher sent on (its newest incarnation's
    `ServiceStats.sent`, telemetry left out) that the recorder subscribed to (its last
    stats' ``subscribed``; every stream if it sent none), the messages the recording
    misses. Empty when it misses none."""
    from stare.services.pipeline import keys_intersect

    newest = _newest(stats)
    senders = {p: s for p, s in newest.items() if p != who and s.origin is not None}
    subscribed = newest[who].subscribed if who in newest else []
    seqs, n_files = _recorded(Path(out), {p: s.origin.epoch for p, s in senders.items()},
                              since_ns)
    lines = []
    for publisher, sender in sorted(senders.items()):
        for stream, n in sorted(sender.sent.items()):
            if subscribed and not any(keys_intersect(sub, stream) for sub in subscribed):
                continue
            got = len({q for q in seqs.get((stream, publisher), ()) if q < n})
            if got < n:
                lines.append(f"{who}: the recording misses {n - got} of {n} message(s) of "
                             f"{stream} from {publisher} (read back from {n_files} file(s) "
                             f"in {out}: its final counts never came)")
    return lines
