"""stare.services.runtime: the bounded inbox, latency and log limits, and real services
(the configuration: tests/test_runtime_config.py).

The service tests run `tests/svc_probe.py` as a subprocess connected to a real
``stare router`` on a loopback port, and talk to it from a client session of the test
process: typed messages, bad payloads, stats, liveliness, SIGTERM, and drop policy.
"""

from __future__ import annotations

import json
import logging
import signal
import subprocess
import sys
import threading
import time

import msgspec
import pytest
import zenoh_fixtures
from zenoh_fixtures import ROOT, TESTS, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import Image, ServiceStats, StepTracks
from stare.services.runtime.config import ServiceConfig
from stare.services.runtime.loop import Inbox, LatencyWindow, RateLimitedLog

# The shared fixtures: a real `stare router` and a client session of this process.
router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession


# --- the inbox, latency and log limits --------------------------------------------------


def test_inbox_droppable_drops_oldest_reliable_refuses_newest():
    inbox = Inbox()
    frames = inbox.queue("frames", 2, droppable=True)
    tracks = inbox.queue("tracks", 2, droppable=False)
    assert [inbox.put(frames, i) for i in range(4)] == ["queued", "queued", "dropped_oldest",
                                                        "dropped_oldest"]
    assert [inbox.put(tracks, i) for i in range(3)] == ["queued", "queued", "overflow"]
    assert len(inbox) == 4
    got = [inbox.get() for _ in range(5)]
    assert [(q.name, item) for q, item in got[:4]] == [
        ("frames", 2), ("frames", 3), ("tracks", 0), ("tracks", 1)]
    assert got[4] is None


def test_inbox_keeps_arrival_order_across_queues_and_closes():
    inbox = Inbox()
    a, b = inbox.queue("a", 10, False), inbox.queue("b", 10, True)
    for i, q in enumerate([a, b, b, a, b]):
        inbox.put(q, i)
    assert [inbox.get()[1] for _ in range(5)] == [0, 1, 2, 3, 4]
    timer = threading.Timer(0.05, inbox.put, (a, "late"))
    timer.start()
    assert inbox.get(timeout=2.0)[1] == "late"  # a waiting consumer is woken
    timer.join()
    inbox.put(a, 1)
    assert inbox.close() == 1 and inbox.put(a, 2) == "closed" and inbox.get(0.01) is None
    with pytest.raises(ValueError):
        inbox.queue("c", 0, True)


def test_a_blocking_queue_waits_for_room_and_release_ends_the_wait():
    inbox = Inbox()
    crops = inbox.queue("crops", 1, droppable=True, blocking=True)
    assert inbox.put(crops, 0) == "queued"
    outcomes: list[str] = []
    waiter = threading.Thread(target=lambda: outcomes.append(inbox.put(crops, 1)))
    waiter.start()
    deadline = time.monotonic() + 10
    while not inbox._space._waiters and time.monotonic() < deadline:  # it is waiting
        time.sleep(0.001)
    assert inbox._space._waiters and not outcomes
    # the waiter holds until the consumer takes the first item; nothing is dropped
    assert inbox.get(timeout=2.0)[1] == 0
    waiter.join(10)
    assert outcomes == ["waited"] and inbox.get()[1] == 1
    inbox.put(crops, 2)
    inbox.release()  # at close: no more waiting, items past the capacity are kept
    assert inbox.put(crops, 3) == "waited" and len(inbox) == 2


def test_latency_window_percentiles():
    window = LatencyWindow(size=100)
    assert window.percentiles() == (None, None)
    for ms in range(1, 201):  # only the last 100 count: 101..200
        window.add(float(ms))
    assert window.percentiles() == (150.0, 199.0)


def test_rate_limited_log_once_per_key_then_with_counts(caplog):
    now = [0.0]
    limited = RateLimitedLog(logging.getLogger("test.limit"), 10.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="test.limit"):
        assert limited("k", logging.WARNING, "bad %s", "one")
        assert not limited("k", logging.WARNING, "bad %s", "two")
        assert limited("other", logging.WARNING, "bad %s", "three")
        now[0] = 11.0
        assert limited("k", logging.WARNING, "bad %s", "four")
    assert [r.getMessage() for r in caplog.records] == [
        "bad one", "bad three", "bad four (1 more since the last report)"]


# --- a real service behind a real router ------------------------------------------------


def tracks_msg(step: int, camera: str = "cam0") -> StepTracks:
    return StepTracks(camera_id=camera, step=step, t_ns=time.time_ns(), frame_start=step,
                      frame_end=step + 1, tracks=[])


def frame_msg(step: int) -> Image:
    return Image(camera_id="cam0", step=step, t_ns=time.time_ns(), frame_index=step,
                 region_xywh_px=(0.0, 0.0, 4.0, 4.0), width_px=4, height_px=4,
                 encoding="mono8", data=bytes(16))


class Probe:
    """`svc_probe.py` as a subprocess, plus what the test session sees of it."""

    def __init__(self, session, router: str, instance: str, *flags: str):
        self.session = session
        self.instance = instance
        self.stats: list[ServiceStats] = []
        self.echoes: list[tuple[float, StepTracks]] = []
        self._subs = [
            session.declare_subscriber(keys.stats("probe", instance), self._on_stats),
            session.declare_subscriber(keys.tracks(f"echo-{instance}"), self._on_echo),
        ]
        self.proc = subprocess.Popen(
            [sys.executable, str(TESTS / "svc_probe.py"), "--connect", router,
             "--instance", instance, "--echo-camera", f"echo-{instance}",
             "--stats-interval", "0.1", "--heartbeat-interval", "0.1", *flags],
            cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        wait_for(self._live, 10, f"the liveliness token of probe/{instance}")
        self.tracks = session.declare_publisher(keys.tracks("cam0"))

    def _live(self) -> bool:
        if self.proc.poll() is not None:
            pytest.fail(f"probe exited early: {self.proc.communicate()}")
        replies = self.session.liveliness().get(keys.liveliness("probe", self.instance),
                                                timeout=0.5)
        return any(r.ok is not None for r in replies)

    def _on_stats(self, sample) -> None:
        self.stats.append(codec.decode(sample.payload, ServiceStats))

    def _on_echo(self, sample) -> None:
        self.echoes.append((time.monotonic(), codec.decode(sample.payload, StepTracks)))

    def latest(self, pred, timeout: float = 5.0, what: str = "stats") -> ServiceStats:
        """Wait until the latest stats satisfy ``pred``; return them."""
        return wait_for(lambda: self.stats and pred(self.stats[-1]) and self.stats[-1],
                        timeout, what)

    def stop(self) -> tuple[int, float, str]:
        """SIGTERM; (exit status, seconds to exit, stderr)."""
        for sub in self._subs:
            sub.undeclare()
        self.tracks.undeclare()
        start = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            stop_process(self.proc)
            pytest.fail("the probe did not exit within 5 s of SIGTERM")
        return self.proc.returncode, time.monotonic() - start, err

    def kill(self) -> None:
        if self.proc.poll() is None:
            stop_process(self.proc)
            self.proc.communicate()


@pytest.fixture
def probe_factory(zsession, router):
    started: list[Probe] = []

    def start(instance: str, *flags: str) -> Probe:
        started.append(Probe(zsession, router, instance, *flags))
        return started[-1]

    yield start
    for probe in started:
        probe.kill()


def test_service_decodes_counts_bad_payloads_and_keeps_working(probe_factory, router):
    probe = probe_factory("p1", "--max-payload-bytes", "4096")
    probe.tracks.put(codec.encode(tracks_msg(1)))
    for _ in range(3):  # malformed: logged once, counted thrice
        probe.tracks.put(b"\xc1 not msgpack")
    newer = msgspec.to_builtins(tracks_msg(2))
    newer.update(schema=2, added_in_v2=True)
    probe.tracks.put(msgspec.msgpack.encode(newer))
    probe.tracks.put(b"\x90" * 5000)  # oversized (limit 4096)
    probe.tracks.put(codec.encode(tracks_msg(3)))

    wait_for(lambda: len(probe.echoes) == 2, 5, "two echoed tracks")
    assert [m.step for _, m in probe.echoes] == [1, 3]
    assert all(m.camera_id == "echo-p1" for _, m in probe.echoes)
    stats = probe.latest(lambda s: s.received == 7 and s.last_step == 3)
    assert (stats.decode_errors, stats.dropped, stats.published) == (5, 0, 2)
    assert stats.extra["decode_malformed"] == 3
    assert stats.extra["decode_version"] == 1
    assert stats.extra["decode_oversized"] == 1
    assert stats.extra["tracks"] == 2
    assert stats.camera_id == "cam0" and stats.instance == "p1"
    assert stats.latency_ms_p50 is not None and stats.latency_ms_p99 >= stats.latency_ms_p50

    status = subprocess.run([sys.executable, "-m", "stare", "status", "--connect", router,
                             "--json"], cwd=ROOT, env=child_env(), capture_output=True,
                            text=True, timeout=20)
    assert status.returncode == 0, status.stderr
    rows = {r["instance"]: r for r in json.loads(status.stdout) if r["service"] == "probe"}
    assert rows["p1"]["step"] == 3 and rows["p1"]["heartbeat_age_s"] < 2.0
    assert rows["p1"]["pid"] == probe.proc.pid

    code, seconds, err = probe.stop()
    assert code == 0 and seconds < 2.0, err
    lines = [line for line in err.splitlines() if "dropped payload on stare/cam0/tracks" in line]
    assert [line.split("(")[1].split(")")[0] for line in lines] == [
        "malformed", "version", "oversized"], err
    assert "SIGTERM, stopping" in err and "Traceback" not in err


def test_slow_droppable_handler_drops_instead_of_stalling_reliable(probe_factory, zsession):
    probe = probe_factory("p2", "--slow-s", "0.05", "--queue-droppable", "2")
    frames = zsession.declare_publisher(keys.frames("cam0"))
    sent: dict[int, float] = {}
    try:
        for i in range(100):
            frames.put(codec.encode(frame_msg(i)))
            if i % 10 == 9:
                sent[i] = time.monotonic()
                probe.tracks.put(codec.encode(tracks_msg(i)))
            time.sleep(0.002)
    finally:
        frames.undeclare()
    wait_for(lambda: len(probe.echoes) == 10, 5, "all ten echoed tracks")
    delays = [t - sent[m.step] for t, m in probe.echoes]
    assert [m.step for _, m in probe.echoes] == sorted(sent)
    # Behind a backlog of 100 frames x 50 ms each a track would wait seconds; it waits at
    # most for the two queued frames (and the one being handled).
    assert max(delays) < 1.0, delays
    stats = probe.latest(lambda s: s.extra.get("queued") == 0 and s.received >= 100)
    assert stats.dropped > 0 and stats.extra.get("frames", 0) < 100
    assert stats.extra.get("frames", 0) + stats.dropped == stats.received - 10
    assert "overflow" not in stats.extra and stats.decode_errors == 0
    code, seconds, err = probe.stop()
    assert code == 0 and seconds < 2.0, err


def test_sigterm_exits_promptly_even_mid_handler(probe_factory):
    probe = probe_factory("p3", "--slow-s", "0.5")
    frames = probe.session.declare_publisher(keys.frames("cam0"))
    try:
        for i in range(3):
            frames.put(codec.encode(frame_msg(i)))
        # Stats go out between handlers: after the first frame, the second one is sleeping.
        probe.latest(lambda s: s.extra.get("frames") == 1, what="the first slow frame")
    finally:
        frames.undeclare()
    code, seconds, err = probe.stop()
    assert code == 0 and seconds < 2.0, err


def test_service_in_process_handler_errors_and_publish_checks(zsession, router):
    from stare.services.runtime.shell import Service

    config = ServiceConfig(connect=(router,), instance="inproc", stats_interval=60.0)
    seen = []

    def handler(msg):
        if msg.step == 1:
            raise RuntimeError("boom")
        seen.append(msg.step)

    with Service("probe", config, signals=False) as svc:
        svc.subscribe(keys.tracks("inproc"), handler)
        ticks = []
        svc.every(0.01, lambda: ticks.append(svc.last_step))
        with pytest.raises(ValueError, match="carries no messages"):
            svc.subscribe(keys.liveliness("probe", "x"), handler)
        with pytest.raises(ValueError, match="spans several kinds"):
            svc.subscribe(keys.camera_all("inproc"), handler)
        with pytest.raises(TypeError, match="carries StepTracks, not Image"):
            svc.publish(keys.tracks("inproc"), frame_msg(0))
        svc.poll(0)  # announce: token, first heartbeat
        # Seeing the token (declared after the subscriber) means the router knows both.
        wait_for(lambda: any(r.ok is not None for r in zsession.liveliness().get(
            keys.liveliness("probe", "inproc"), timeout=0.5)), 5, "the in-process token")
        publisher = zsession.declare_publisher(keys.tracks("inproc"))
        try:
            for step in (1, 2):
                publisher.put(codec.encode(tracks_msg(step, "inproc")))
            deadline = time.monotonic() + 5
            while not (seen and ticks) and time.monotonic() < deadline:
                svc.poll(0.05)
        finally:
            publisher.undeclare()
        stats = svc.stats()
        assert seen == [2] and stats.extra["handler_errors"] == 1 and stats.last_step == 2
        assert stats.received == 2 and stats.published == 0 and ticks
    assert svc.session.is_closed()


