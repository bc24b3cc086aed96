"""What a replay reads: which recorded topics it sends, the checks before it starts, the
services it waits for, and the recorded messages in order (`stare.services.replay`)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Protocol

import zenoh

from stare.schemas import keys

#: The kinds replayed by default: the loop's input, not what the live services compute.
SOURCE_KINDS = frozenset({keys.Kind.TRACKS, keys.Kind.PREVIEW, keys.Kind.FRAMES})


class ReplaySettings(Protocol):
    """The settings these checks read (`stare.services.replay.ReplayConfig` has them)."""

    recording: tuple[str, ...]
    lockstep: bool
    camera: str


class Selection:
    """Which recorded topics are replayed (decided once per topic)."""

    def __init__(self, exprs: tuple[str, ...]) -> None:
        self.exprs = [zenoh.KeyExpr(e) for e in exprs]
        self._cache: dict[str, bool] = {}

    def __call__(self, topic: str) -> bool:
        chosen = self._cache.get(topic)
        if chosen is None:
            if self.exprs:
                try:
                    key = zenoh.KeyExpr(topic)
                except zenoh.ZError:
                    chosen = False
                else:
                    chosen = any(e.intersects(key) for e in self.exprs)
            else:
                try:
                    chosen = keys.parse(topic).kind in SOURCE_KINDS
                except ValueError:
                    chosen = False
            self._cache[topic] = chosen
        return chosen


def check_recordings(config: ReplaySettings, select: Selection) -> set[str]:
    """The topics of ``config.recording`` that ``select`` replays; FileNotFoundError for a
    missing file, ValueError when lockstep cannot work (another camera's keys)."""
    from stare.services.mcap_io.reader import info

    topics: set[str] = set()
    for path in config.recording:
        if not Path(path).is_file():
            raise FileNotFoundError(f"no such recording: {path}")
        topics |= {c.topic for c in info(path).channels if select(c.topic)}
    if config.lockstep:
        cameras = set()
        for topic in topics:
            with contextlib.suppress(ValueError):
                cameras.add(keys.parse(topic).fields.get("camera"))
        others = sorted(c for c in cameras if isinstance(c, str) and c != config.camera)
        if others:
            raise ValueError(f"--lockstep waits for camera {config.camera}'s BeliefsDone but "
                             f"the replayed keys are on camera {', '.join(others)}: pass "
                             f"--camera {others[0]}")
    return topics


#: Services a replay stands in for or that only watch: never waited for by default.
_NOT_AWAITED = frozenset({"annotations", "ingest", "tracker", "replay", "recorder", "viewer"})
#: What a replay waits for when the recording names no service (the annotation loop's).
_FALLBACK_WAIT = ("attention", "simdetector", "parser")


def recorded_services(paths: tuple[str, ...], camera: str) -> tuple[str, ...]:
    """The loop services that published heartbeats for ``camera`` in the recordings
    (instances named ``SERVICE-CAMERA``, parser shards ``...-N``), sources and observers
    left out: what a replay into the same pipeline waits for. `_FALLBACK_WAIT` when the
    recording holds no heartbeats (recorded with ``--keys``)."""
    from stare.services.mcap_io.reader import info

    found: set[str] = set()
    for path in paths:
        for channel in info(path).channels:
            try:
                parsed = keys.parse(channel.topic)
            except ValueError:
                continue
            service, instance = parsed.fields.get("service"), parsed.fields.get("instance")
            if parsed.kind != keys.Kind.HEARTBEAT or not isinstance(instance, str):
                continue
            if instance == f"{service}-{camera}" or instance.startswith(f"{service}-{camera}-"):
                found.add(str(service))
    return tuple(sorted(found - _NOT_AWAITED)) or _FALLBACK_WAIT


def recorded(paths: tuple[str, ...], damaged: list[str]) -> Iterator[tuple[str, Any]]:
    """(topic, mcap message) of every readable message of ``paths`` in order; a line per
    damaged file is appended to ``damaged``."""
    from stare.services.mcap_io.reader import Recording, iter_messages

    for path in paths:
        rec = Recording(path)
        yield from iter_messages(path, rec)
        if not rec.whole:
            damaged.append(f"{path} is damaged ({rec.size} bytes): "
                                  f"{rec.damaged_text()}")
