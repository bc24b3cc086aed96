"""What the launcher watches on the router: heartbeats (progress) and lost parser state.

`Progress` is one client session of the launcher (the same router as its nodes) with two
subscriptions:

* ``keys.heartbeat_all()``: the last `Heartbeat` of each process, by pid (the launcher
  starts each node as its own process, so the pid names the node and its incarnation).
  A service publishes its heartbeat from its loop, idle or not (`stare.services.runtime.shell`), so
  an old heartbeat from a live process means the loop is blocked: hung;
* ``keys.kind_all(TRACK_ENDED)``: every track's final result, for the run's summary
  (`summary_lines`), and the tracks that ended ``reinitialised`` (a parser met them
  without state: it was restarted, or missed their start), for the final report;
* ``keys.stats_all()``: the latest `ServiceStats` of every process incarnation (by
  service, instance and the `Origin` epoch), whose loss counts make the final report
  (`stare.services.launcher.report`).

The session reconnects by itself after a router restart, like the services'.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from stare.schemas import codec, keys
from stare.schemas.messages import Heartbeat, ServiceStats, TrackEnded
from stare.services.runtime.config import SessionConfig
from stare.services.runtime.session import open_session

log = logging.getLogger("stare.services.launcher.run")


@dataclass(frozen=True)
class Beat:
    at: float  # time.monotonic() of arrival
    step: int | None
    service: str
    instance: str


class Progress:
    """Heartbeats by pid and re-initialised tracks, from a session of its own.

    The samples wait in Zenoh's own channels until `poll` (called by the launcher's
    loop) reads them: no Python callback runs on Zenoh's threads, so none can be caught
    half-way by the interpreter's exit."""

    def __init__(self, config: SessionConfig, since_ns: int = 0) -> None:
        # stats of processes started before `since_ns` (a replayed recording's, another
        # run's on a shared router) are not this run's: left out
        self._since_ns = since_ns
        self._beats: dict[int, Beat] = {}
        self.newest_beat: float | None = None  # monotonic arrival of the newest, any pid
        self.reinitialised: set[tuple[str, int]] = set()  # (camera, track)
        self.ended: dict[tuple[str, int], TrackEnded] = {}
        self.recorder_stats: dict[str, ServiceStats] = {}  # instance -> its latest
        # (service, instance, epoch) -> the latest stats of that incarnation
        self.stats: dict[tuple[str, str, int], ServiceStats] = {}
        self._session = open_session(config)
        try:
            self._beat_sub = self._session.declare_subscriber(keys.heartbeat_all())
            self._ended_sub = self._session.declare_subscriber(
                keys.kind_all(keys.Kind.TRACK_ENDED))
            self._stats_sub = self._session.declare_subscriber(keys.stats_all())
        except BaseException:
            self._session.close()
            raise

    def poll(self) -> None:
        """Read what arrived since the last call."""
        now = time.monotonic()
        while (sample := self._beat_sub.try_recv()) is not None:
            try:
                msg = codec.decode(sample.payload, Heartbeat)
            except codec.DecodeError:
                continue
            self._beats[msg.pid] = Beat(now, msg.step, msg.service, msg.instance)
            self.newest_beat = now
        while (sample := self._ended_sub.try_recv()) is not None:
            try:
                msg = codec.decode(sample.payload, TrackEnded)
            except codec.DecodeError:
                continue
            self.ended[(msg.camera_id, msg.track_id)] = msg
            if msg.reinitialised:
                self.reinitialised.add((msg.camera_id, msg.track_id))
        while (sample := self._stats_sub.try_recv()) is not None:
            try:
                stats = codec.decode(sample.payload, ServiceStats)
            except codec.DecodeError:
                continue
            epoch = stats.origin.epoch if stats.origin is not None else 0
            if epoch < self._since_ns:
                continue
            self.stats[(stats.service, stats.instance, epoch)] = stats
            if stats.service == "recorder":
                self.recorder_stats[stats.instance] = stats

    def settle(self, quiet_s: float = 0.2, limit_s: float = 1.0) -> None:
        """Poll until nothing new arrived for ``quiet_s`` (at most ``limit_s``): the last
        step's results are in flight when the source ends the run."""
        start = last = time.monotonic()
        count = self._count()
        while (now := time.monotonic()) - last < quiet_s and now - start < limit_s:
            time.sleep(0.02)
            self.poll()
            if self._count() != count:
                count, last = self._count(), time.monotonic()

    def _count(self) -> tuple[int, int]:
        return len(self.ended), sum(s.final for s in self.stats.values())

    def wait_final(self, names: set[tuple[str, str]], limit_s: float = 3.0) -> None:
        """Poll until a ``final`` `ServiceStats` of each (service, instance) in ``names``
        arrived (they are sent as the processes stop), at most ``limit_s``."""
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            self.poll()
            have = {(s.service, s.instance) for s in self.stats.values() if s.final}
            if names <= have:
                return
            time.sleep(0.02)

    def beat(self, pid: int) -> Beat | None:
        """The last heartbeat of process ``pid`` (as of the last `poll`); None before its
        first."""
        return self._beats.get(pid)

    def reinitialised_tracks(self) -> list[tuple[str, int]]:
        self.poll()
        return sorted(self.reinitialised)

    def close(self) -> None:
        for sub in (self._beat_sub, self._ended_sub, self._stats_sub):
            try:
                sub.undeclare()
            except Exception:  # already gone with the session
                pass
        self._session.close()


class Silence:
    """No heartbeat from any of two or more live nodes for ``limit_s``: the router (or the
    network) is unreachable, not every node hung (a frozen router, a cut cable). The
    launcher then pauses its hang checks and waits; `spans` are the silences, for the
    report."""

    def __init__(self, limit_s: float) -> None:
        self.limit_s = limit_s
        self.since: float | None = None  # silent since (monotonic), while it lasts
        self._ended: list[float] = []

    def others_beat(self, now: float, newest: float | None) -> bool:
        """Whether heartbeats still come from someone (only then can one node be hung)."""
        return self.since is None and newest is not None and now - newest <= self.limit_s

    def tick(self, now: float, newest: float | None, armed: int) -> str | None:
        """Update from the newest heartbeat's arrival; a line to say when a silence
        starts or ends."""
        if self.since is not None:
            if newest is not None and newest > self.since:
                silence, self.since = now - self.since, None
                self._ended.append(silence)
                return (f"heartbeats are back after {silence:.1f} s of silence from every "
                        "node: resuming hang checks")
            return None
        if armed >= 2 and newest is not None and now - newest > self.limit_s:
            self.since = newest
            return (f"no heartbeat from any of {armed} nodes for {now - newest:.1f} s: the "
                    "router is unreachable (frozen or cut off), not every node hung; "
                    "waiting for it")
        return None

    def spans(self, now: float) -> list[float]:
        """Every silence so far, in seconds (one still going on included)."""
        return [*self._ended, *([now - self.since] if self.since is not None else [])]


def summary_lines(ended: Iterable[TrackEnded], limit: int = 20) -> list[str]:
    """What the run recognised: a count per best activity, then one line per track
    (its best activity and posterior, the observations it cost), the first ``limit``."""
    results = sorted(ended, key=lambda m: (m.camera_id, m.track_id))
    if not results:
        return ["no track ended (no parser results reached the launcher)"]
    counts = Counter(m.best for m in results)
    observed = sum(m.n_observed for m in results)
    steps = sum(m.n_steps for m in results)
    lines = [f"{len(results)} track(s): " + ", ".join(f"{a} {n}" for a, n in
                                                      sorted(counts.items()))
             + f"; {observed} of {steps} track-steps observed"]
    for m in results[:limit]:
        p = m.final_posterior[m.grammars.index(m.best)]
        note = " (re-initialised)" if m.reinitialised else ""
        lines.append(f"  {m.camera_id}/{m.track_id}: {m.best} {p:.2f}, observed "
                     f"{m.n_observed} of {m.n_steps} steps{note}")
    if len(results) > limit:
        lines.append(f"  ... and {len(results) - limit} more")
    return lines


#: A recorder's counters of messages that did not reach its file.
RECORDING_LOSSES = ("unrecorded", "queue_dropped", "overflow")


def recording_losses(stats: Iterable[ServiceStats]) -> list[str]:
    """One line per recorder whose last stats count messages it did not record."""
    lines = []
    for s in sorted(stats, key=lambda s: s.instance):
        lost = {name: int(s.extra.get(name, 0)) for name in RECORDING_LOSSES}
        if any(lost.values()):
            what = ", ".join(f"{n} {name.replace('_', ' ')}" for name, n in lost.items() if n)
            lines.append(f"recorder {s.instance}: {what}: the recording misses them")
    return lines
