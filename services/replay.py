"""The replay: publishes a recording back onto Zenoh, timed or in lockstep with the loop.

::

    python -m stare.services.replay --recording FILE.mcap [--recording NEXT.mcap ...]
        [--keys KEY_EXPR ...] [--speed X | --speed max | --lockstep] [--parser-shards 1]
        [--connect ...] [--camera cam0]
    stare replay FILE.mcap [NEXT.mcap ...] [same flags]

Reads:  the recorder's MCAP files (in the order given: rotated files one after another);
        ``keys.beliefs_done(camera)`` (`BeliefsDone`, lockstep); the liveliness tokens
        ``keys.liveliness_all(service)`` of ``--wait-for``.
Writes: every selected message on its recorded key, payload bytes as recorded (the
        messages keep their own ``t_ns``).

Selection: by default the source side of the loop only, ``keys.tracks``, ``keys.preview``
and ``keys.frames`` of every camera, so that the rest of the pipeline (attention,
detector, parser...) runs live and may be another policy or detector than the recorded
one. ``--keys`` replaces that by Zenoh key expressions (``stare/cam0/**``); with a
live tracker, replay only the pixels (``--keys stare/cam0/preview --keys
stare/cam0/frames``) or its tracks would be published twice.

Timing: ``--speed X`` replays at X times the recorded pace (the messages' receive times,
``log_time``; default 1), ``--speed max`` as fast as the network takes them.
``--lockstep`` waits, before the tracks of a later step, until every parser
shard's ``BeliefsDone`` of the step just replayed is in (or ``--step-timeout`` s, logged
and counted): the loop's own lockstep (`stare.services.annotations`), with the recording as
the source. In every mode the replay first waits for the ``--wait-for`` services (as the
annotation source does; by default the loop services whose heartbeats the recording holds
for the camera, so a pixel recording waits for eptz and detector, not for a simdetector)
and, when a parser is among them, for the last step's ``BeliefsDone`` before it exits 0.

No silent loss: every key is published reliably with ``CongestionControl.BLOCK``, frames
and previews included (unlike their live publishers, which drop): a replay is paced by
its slowest subscriber instead of losing data. Whatever cannot be sent is counted: a
payload that does not decode as its key's message type (``undecodable``; not sent, the
live services would drop it), a put that fails (``failed``). The end of the run prints
``replay: sent N ... dropped D`` on stdout (and logs it); the counters are also in the
final `ServiceStats` (``extra``: sent, failed, undecodable, skipped, step_timeouts). A
damaged or truncated file is replayed as far as it can be read and said so. Exit status:
0 when everything selected was sent, 1 when something was dropped or a file was damaged,
2 for bad settings or an unreadable file.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh

from stare.schemas import codec, keys
from stare.schemas.messages import BeliefsDone, StepTracks
from stare.services.replay_input import Selection, check_recordings, recorded, recorded_services
from stare.services.runtime.config import setting
from stare.services.runtime.shell import (
    Service,
    ServiceConfig,
    config_or_exit,
    run_program,
)

log = logging.getLogger("stare.services.replay")

NAME = "replay"
_SPEED = r"max|[0-9]+(\.[0-9]*)?|\.[0-9]+"
#: Sleeps shorter than this are skipped (timing is kept against the start, not per gap).
_MIN_SLEEP_S = 0.0005


@dataclass(frozen=True, kw_only=True)
class ReplayConfig(ServiceConfig):
    recording: tuple[str, ...] = setting(
        (), "MCAP file to replay (repeatable: played one after another)")
    keys: tuple[str, ...] = setting(
        (), "key expressions to replay (repeatable; default: tracks, preview and frames)")
    speed: str | None = setting(
        None, "times the recorded pace, or 'max' (default 1; not with --lockstep)",
        pattern=_SPEED)
    lockstep: bool = setting(
        False, "wait for every parser shard's BeliefsDone of a step before the next step")
    parser_shards: int = setting(1, "number of parser shards to wait for", min=1, max=1024)
    step_timeout: float = setting(
        10.0, "seconds to wait for a step's BeliefsDone before going on", min=0.01,
        max=3600.0)
    start_timeout: float = setting(
        10.0, "seconds to wait for the --wait-for services at start-up", min=0.0,
        max=3600.0)
    wait_for: tuple[str, ...] = setting(
        (), "services that must be live before the first message (repeatable; '' for none; "
            "default: the loop's services that were live in the recording)")

    def __post_init__(self) -> None:
        if not self.recording:
            raise ValueError("--recording is required (the recorder's .mcap file)")
        if self.lockstep and self.speed is not None:
            raise ValueError("give either --speed or --lockstep, not both")
        if self.speed is not None and self.speed != "max" and not float(self.speed) > 0:
            raise ValueError(f"--speed must be > 0 or 'max', got {self.speed!r}")
        for expr in self.keys:
            try:
                zenoh.KeyExpr(expr)
            except zenoh.ZError as exc:
                raise ValueError(f"--keys {expr!r} is not a key expression: "
                                 f"{str(exc).splitlines()[0]}") from None

    @property
    def factor(self) -> float | None:
        """Recorded seconds per replayed second; None: no timing (max or lockstep)."""
        if self.lockstep or self.speed == "max":
            return None
        return float(self.speed) if self.speed is not None else 1.0


@dataclass
class Report:
    """What a replay did (the figures of the last line)."""

    sent: int = 0
    failed: int = 0
    undecodable: int = 0
    skipped: int = 0  # messages on keys not selected
    step_timeouts: int = 0
    bytes_sent: int = 0
    per_kind: dict[str, int] = field(default_factory=dict)
    damaged: list[str] = field(default_factory=list)  # one line per damaged file
    seconds: float = 0.0

    @property
    def dropped(self) -> int:
        return self.failed + self.undecodable

    def line(self) -> str:
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(self.per_kind.items())) or "nothing"
        rate = self.sent / self.seconds if self.seconds > 0 else 0.0
        text = (f"{NAME}: sent {self.sent} messages ({kinds}; {self.bytes_sent} bytes) in "
                f"{self.seconds:.3f} s ({rate:.0f} msg/s); dropped {self.dropped} "
                f"(failed {self.failed}, undecodable {self.undecodable}); skipped "
                f"{self.skipped} on other keys; step timeouts {self.step_timeouts}")
        for damage in self.damaged:
            text += f"\n{NAME}: {damage}"
        return text


class Replayer:
    """Publishes the selected messages of the recording (see the module docstring)."""

    def __init__(self, svc: Service, config: ReplayConfig) -> None:
        self.svc = svc
        self.config = config
        self.report = Report()
        self.select = Selection(config.keys)
        self._publishers: dict[str, Any] = {}
        self._done: dict[int, set[int]] = {}
        self._pending: int | None = None  # the step whose BeliefsDone lockstep awaits
        self._last_step: int | None = None

    def _publisher(self, topic: str):
        pub = self._publishers.get(topic)
        if pub is None:
            try:
                priority = getattr(zenoh.Priority, keys.qos_for(topic).priority.upper())
            except ValueError:
                priority = zenoh.Priority.DATA
            pub = self._publishers[topic] = self.svc.session.declare_publisher(
                topic, priority=priority, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE)
        return pub

    def _on_done(self, msg: BeliefsDone) -> None:
        self._done.setdefault(msg.step, set()).add(msg.shard)

    def _await_done(self, step: int) -> None:
        """Until every shard's BeliefsDone(step) is in, or the step timeout."""
        deadline = time.monotonic() + self.config.step_timeout
        shards = self.config.parser_shards
        while len(self._done.get(step, ())) < shards and not self.svc.stopping:
            if time.monotonic() > deadline:
                self.report.step_timeouts += 1
                self.svc.count("step_timeouts")
                log.warning("%s: no BeliefsDone(%d) from %d of %d parser shard(s) within "
                            "%g s; going on", NAME, step, shards - len(self._done.get(step, ())),
                            shards, self.config.step_timeout)
                break
            self.svc.poll(0.005)
        self._done.pop(step, None)

    def _send(self, topic: str, data: bytes) -> bool:
        try:
            msg = codec.decode_for_key(topic, data, max_bytes=self.config.max_payload_bytes)
        except (codec.DecodeError, ValueError) as exc:
            self.report.undecodable += 1
            self.svc.count("undecodable")
            log.warning("%s: not sent: a payload on %s does not decode: %s", NAME, topic, exc)
            return False
        step = getattr(msg, "step", None)
        # Only the tracks pace a lockstep replay, as the tracker paces the live loop: the
        # frames and previews of the next steps were recorded before this step's tracks
        # (the ingest runs ahead) and are sent in that order, without waiting.
        if self.config.lockstep and isinstance(msg, StepTracks):
            if self._pending is not None and step != self._pending:
                self._await_done(self._pending)
            self._pending = step
        try:
            self._publisher(topic).put(data)
        except zenoh.ZError as exc:
            self.report.failed += 1
            self.svc.count("failed")
            log.error("%s: could not send a message on %s: %s", NAME, topic, exc)
            return False
        self.report.sent += 1
        self.report.bytes_sent += len(data)
        kind = keys.parse(topic).kind.value
        self.report.per_kind[kind] = self.report.per_kind.get(kind, 0) + 1
        self.svc.count("sent")
        if isinstance(step, int):
            self._last_step = step
            self.svc.progress(step)
        return True

    def run(self) -> Report:
        from stare.services.annotations import _wait_for_peers

        config = self.config
        lockstep_key = keys.beliefs_done(config.camera)
        self.svc.subscribe(lockstep_key, self._on_done)
        topics = check_recordings(config, self.select)
        if not topics:
            log.warning("%s: nothing to replay: no recorded key is selected", NAME)
        messages = recorded(config.recording, self.report.damaged)
        if not config.wait_for:
            config = dataclasses.replace(
                config, wait_for=recorded_services(config.recording, config.camera))
        _wait_for_peers(self.svc, config)
        factor = config.factor
        log.info("%s: replaying %s (%s)", NAME, ", ".join(config.recording),
                 "lockstep" if config.lockstep else
                 "as fast as possible" if factor is None else f"speed {factor:g}")
        started = time.monotonic()
        first_log: int | None = None
        for topic, message in messages:
            if self.svc.stopping:
                break
            if not self.select(topic):
                self.report.skipped += 1
                continue
            if factor is not None:
                first_log = message.log_time if first_log is None else first_log
                due = started + (message.log_time - first_log) / 1e9 / factor
                while not self.svc.stopping and (wait := due - time.monotonic()) > _MIN_SLEEP_S:
                    self.svc.poll(min(wait, 0.05))
            else:
                self.svc.poll(0.0)  # heartbeats, stats, BeliefsDone
            self._send(topic, message.data)
        last = self._pending if config.lockstep else self._last_step
        if last is not None and "parser" in config.wait_for and not self.svc.stopping:
            self._await_done(last)
        self.report.seconds = time.monotonic() - started
        return self.report


def main(config: ReplayConfig) -> int:
    from stare.services.annotations import with_instance

    config = with_instance(config, NAME)

    def body(svc) -> int:
        report = Replayer(svc, config).run()
        print(report.line(), flush=True)
        log.info("%s", report.line())
        return 1 if report.dropped or report.damaged else 0

    return run_program(NAME, config, body)


if __name__ == "__main__":
    sys.exit(main(config_or_exit(ReplayConfig, prog="python -m stare.services.replay")))
