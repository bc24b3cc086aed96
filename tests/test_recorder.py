"""The recorder as a real process against a real router on loopback.

A client session of the test process publishes typed messages; the recorder writes them
to MCAP; the files are read back with `stare.services.mcap_io.reader` and `stare recording`.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgspec
import pytest
import zenoh_fixtures
from mcap.reader import make_reader
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.cli.main import main
from stare.schemas import codec, keys
from stare.schemas.messages import (
    AttentionDecision,
    BeliefsDone,
    Heartbeat,
    ServiceStats,
    StepTracks,
    TrackBox,
)
from stare.services.mcap_io.reader import info, iter_messages, scan
from stare.services.runtime.session import publisher_options

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

CAMERA = "rec-test"


def _start(router: str, out: Path, instance: str, *flags: str) -> subprocess.Popen:
    log = out.parent / f"{instance}.log"
    with log.open("w") as stream:
        return subprocess.Popen(
            [sys.executable, "-m", "stare.services.recorder", "--connect", router, "--out",
             str(out), "--instance", instance, "--stats-interval", "0.5", *flags],
            cwd=ROOT, env=child_env(), stdout=stream, stderr=subprocess.STDOUT)


def _wait_live(zsession, proc: subprocess.Popen, instance: str) -> None:
    def live() -> bool:
        assert proc.poll() is None, "the recorder exited early"
        replies = zsession.liveliness().get(keys.liveliness("recorder", instance),
                                            timeout=0.5)
        return any(r.ok is not None for r in replies)

    wait_for(live, 10, "the recorder's liveliness token")
    time.sleep(0.3)  # its subscriptions reach the router with the token; a margin anyway


class Publisher:
    def __init__(self, session) -> None:
        self.session = session
        self.pubs: dict[str, object] = {}
        self.sent: list[tuple[str, object, float]] = []  # (key, msg, wall time)

    def put(self, key: str, msg) -> None:
        pub = self.pubs.get(key)
        if pub is None:
            pub = self.pubs[key] = self.session.declare_publisher(key,
                                                                  **publisher_options(key))
        pub.put(codec.encode(msg))
        self.sent.append((key, msg, time.time()))

    def close(self) -> None:
        for pub in self.pubs.values():
            pub.undeclare()


def _tracks(step: int) -> StepTracks:
    return StepTracks(camera_id=CAMERA, step=step, t_ns=1_000_000 + step, frame_start=step,
                      frame_end=step + 1, tracks=[TrackBox(track_id=1,
                                                           bbox_xywh_px=(1.0, 2.0, 3.0, 4.0))])


def _recorded(files) -> list[tuple[str, object]]:
    out = []
    for path in files:
        for topic, m in iter_messages(path):
            out.append((topic, codec.decode_for_key(topic, m.data)))
    return out


def _by_key(pairs, only=None) -> dict[str, list]:
    """Messages per key, in order (Zenoh keeps the order per key, not across priorities)."""
    out: dict[str, list] = {}
    for k, m in pairs:
        if only is None or k in only:
            out.setdefault(k, []).append(m)
    return out


def test_records_typed_messages_and_finishes_on_sigterm(router, zsession, tmp_path, capsys):
    out = tmp_path / "rec"
    proc = _start(router, out, "rec-a")
    pub = Publisher(zsession)
    try:
        _wait_live(zsession, proc, "rec-a")
        for step in range(5):
            pub.put(keys.tracks(CAMERA), _tracks(step))
            pub.put(keys.attention(CAMERA), AttentionDecision(
                camera_id=CAMERA, step=step, t_ns=2_000_000 + step, policy="mmia", budget=1,
                chosen_track_ids=[1]))
        for shard in range(2):
            pub.put(keys.beliefs_done(CAMERA), BeliefsDone(
                camera_id=CAMERA, step=4, t_ns=3_000_000 + shard, shard=shard, n_shards=2))
        pub.put(keys.heartbeat("fake", "fake-1"), Heartbeat(
            service="fake", instance="fake-1", t_ns=4_000_000, pid=7, step=4))
        time.sleep(0.5)
    finally:
        pub.close()
        assert stop_process(proc) == 0, (tmp_path / "rec-a.log").read_text()
    files = sorted(out.glob("stare-*.mcap"))
    assert len(files) == 1, files
    with files[0].open("rb") as f:
        summary = make_reader(f).get_summary()  # finished: summary and statistics
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count >= 13 and summary.chunk_indexes
    rec = info(files[0])
    assert rec.whole
    channels = {c.topic: c for c in rec.channels}
    assert (channels[keys.tracks(CAMERA)].messages, channels[keys.tracks(CAMERA)].schema) \
        == (5, "StepTracks")
    assert channels[keys.attention(CAMERA)].messages == 5
    assert channels[keys.beliefs_done(CAMERA)].schema == "BeliefsDone"
    assert channels[keys.beliefs_done(CAMERA)].messages == 2
    assert channels[keys.heartbeat("fake", "fake-1")].schema == "Heartbeat"
    assert all(c.schema_encoding == "jsonschema" and c.message_encoding == "msgpack"
               for c in rec.channels)
    # the recorder's own stats and heartbeats are recorded too (own subscriptions for @)
    assert keys.stats("recorder", "rec-a") in channels
    sent = _by_key((k, m) for k, m, _ in pub.sent)
    assert _by_key(_recorded(files), set(sent)) == sent
    stamps = {m.publish_time for t, m in iter_messages(files[0])
              if t == keys.tracks(CAMERA)}
    assert stamps == {1_000_000 + s for s in range(5)}
    assert main(["recording", "info", str(files[0])]) == 0
    text = capsys.readouterr().out
    assert keys.tracks(CAMERA) in text and "StepTracks (jsonschema)" in text
    assert main(["recording", "check", str(files[0])]) == 0


def test_sigkill_loses_at_most_the_last_second(router, zsession, tmp_path, capsys):
    out = tmp_path / "rec"
    proc = _start(router, out, "rec-k")  # the default --flush-interval: 1 s
    pub = Publisher(zsession)
    try:
        _wait_live(zsession, proc, "rec-k")
        start = time.monotonic()
        step = 0
        while time.monotonic() - start < 2.5:
            pub.put(keys.tracks(CAMERA), _tracks(step))
            step += 1
            time.sleep(0.02)
        killed_at = time.time()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
    finally:
        pub.close()
        stop_process(proc)
    files = sorted(out.glob("stare-*.mcap"))
    assert len(files) == 1
    rec = scan(files[0])
    assert not rec.whole
    got = {m.step for k, m in _recorded(files) if k == keys.tracks(CAMERA)}
    old = {m.step for _, m, t in pub.sent if t < killed_at - 1.0}
    assert len(old) > 50
    assert old <= got
    assert main(["recording", "check", str(files[0])]) == 1
    text = capsys.readouterr().out
    assert "recovered:" in text and "the last good record ends at byte" in text


def test_rotation_by_max_bytes_keeps_every_message(router, zsession, tmp_path):
    out = tmp_path / "rec"
    proc = _start(router, out, "rec-r", "--max-bytes", "16384", "--keys",
                  keys.camera_all(CAMERA))
    pub = Publisher(zsession)
    try:
        _wait_live(zsession, proc, "rec-r")
        for step in range(200):
            pub.put(keys.tracks(CAMERA), _tracks(step))
            if step % 20 == 0:
                time.sleep(0.01)
        time.sleep(0.5)
    finally:
        pub.close()
        assert stop_process(proc) == 0, (tmp_path / "rec-r.log").read_text()
    files = sorted(out.glob("stare-*.mcap"))
    assert len(files) >= 3, files
    for path in files:
        assert scan(path).whole
        # The recorder over-estimates what a file will be, summary included, so a file
        # ends at most one message past the limit however the flushes fall.
        assert path.stat().st_size <= 16384 + 512, (path, path.stat().st_size)
    got = _recorded(files)
    assert got == [(k, m) for k, m, _ in pub.sent]  # in order, nothing lost or doubled


def test_rotation_by_max_seconds(router, zsession, tmp_path):
    out = tmp_path / "rec"
    proc = _start(router, out, "rec-s", "--max-seconds", "0.5", "--keys",
                  keys.tracks(CAMERA))
    pub = Publisher(zsession)
    try:
        _wait_live(zsession, proc, "rec-s")
        start = time.monotonic()
        step = 0
        while time.monotonic() - start < 1.8:
            pub.put(keys.tracks(CAMERA), _tracks(step))
            step += 1
            time.sleep(0.02)
        time.sleep(0.3)
    finally:
        pub.close()
        assert stop_process(proc) == 0, (tmp_path / "rec-s.log").read_text()
    files = sorted(out.glob("stare-*.mcap"))
    assert len(files) >= 3, files
    assert all(scan(path).whole for path in files)
    assert _recorded(files) == [(k, m) for k, m, _ in pub.sent]


@pytest.mark.parametrize("flags", [["--flush-interval", "0"], ["--max-bytes", "-1"]])
def test_bad_settings_exit_2(flags):
    proc = subprocess.run([sys.executable, "-m", "stare.services.recorder", *flags], cwd=ROOT,
                          env=child_env(), capture_output=True, text=True, timeout=20)
    assert proc.returncode == 2 and "error" in proc.stderr


def test_file_names_and_publish_times(tmp_path):
    from stare.services.recorder import file_name, publish_time, schema_for

    t = 1_797_137_100_000_000_000  # 2026-12-13T04:45:00Z
    first = file_name(tmp_path, t)
    assert first.name == "stare-20261213T044500Z.mcap"
    first.touch()
    second = file_name(tmp_path, t)
    assert second.name == "stare-20261213T044500Z_001.mcap"
    assert sorted([second, first]) == [first, second]
    assert publish_time(codec.encode(_tracks(3)), 99) == 1_000_003
    assert publish_time(b"\x81\xa1x\x01", 99) == 99  # a map without t_ns
    assert publish_time(b"\xc1", 99) is None  # not msgpack
    name, data = schema_for(keys.tracks(CAMERA))
    assert name == "StepTracks" and b'"$defs"' in data
    assert schema_for("stare/@live/x/y") is None and schema_for("other/key") is None


def _limit_file_size(limit: int):
    """In the child, before exec: files may grow to ``limit`` bytes, and past it a write
    fails with EFBIG (SIGXFSZ ignored), as on a full disk."""
    def apply() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    return apply


def test_a_full_disk_stops_the_recording_not_the_recorder(router, zsession, tmp_path):
    out = tmp_path / "rec"
    out.mkdir()
    log = tmp_path / "rec-full.log"
    with log.open("w") as stream:
        proc = subprocess.Popen(
            [sys.executable, "-m", "stare.services.recorder", "--connect", router, "--out",
             str(out), "--instance", "rec-full", "--stats-interval", "0.5",
             "--flush-interval", "0.05", "--keys", keys.tracks(CAMERA)],
            cwd=ROOT, env=child_env(), stdout=stream, stderr=subprocess.STDOUT,
            preexec_fn=_limit_file_size(48 * 1024))
    pub = Publisher(zsession)
    try:
        _wait_live(zsession, proc, "rec-full")
        for step in range(3000):
            pub.put(keys.tracks(CAMERA), _tracks(step))
            if step % 50 == 0:
                time.sleep(0.02)
        wait_for(lambda: "recording stopped after" in log.read_text(), 20,
                 "the recorder to notice the disk is full")
        arrived = zsession.declare_subscriber(keys.stats("recorder", "rec-full"))
        try:
            def all_arrived() -> bool:
                while (sample := arrived.try_recv()) is not None:
                    stats = codec.decode(sample.payload, ServiceStats)
                    if stats.extra.get("arrived") == len(pub.sent):
                        return True
                return False

            wait_for(all_arrived, 20, "every message at the recorder")
        finally:
            arrived.undeclare()
        assert proc.poll() is None, log.read_text()  # it fails alone: still running
    finally:
        pub.close()
        status = stop_process(proc)
    text = log.read_text()
    assert status == 0, text
    lost = [line for line in text.splitlines() if "message(s) not recorded" in line]
    assert lost, text
    unrecorded = int(re.search(r"(\d+) message\(s\) not recorded", lost[-1]).group(1))
    readable = sum(1 for path in sorted(out.glob("stare-*.mcap")) for _ in iter_messages(path))
    assert unrecorded > 0 and readable > 0
    # every message is either in the file or counted as not recorded, never both
    assert readable + unrecorded == len(pub.sent), (readable, unrecorded, len(pub.sent))


def test_reading_a_full_disks_file_back_does_not_hold_up_the_loop(router, tmp_path,
                                                                  monkeypatch):
    """On a full disk the recorder reads its cut-off file back (to count what the file
    lost) on a thread of its own: the service thread comes back at once and goes on
    taking (and counting) messages, its heartbeats with it; a whole file's read-back
    (1.7 s at start-up's first import under load, far more for a big file) used to
    stop them long enough for the launcher to kill the recorder as hung."""
    import errno
    import threading

    from stare.schemas.header import Origin
    from stare.services import recorder as recorder_module
    from stare.services.runtime.shell import Service

    caller = threading.current_thread()
    readers: list[threading.Thread] = []
    reading, release = threading.Event(), threading.Event()
    real = recorder_module.iter_messages

    def held(path):  # the read-back waits until the test has seen the loop go on
        readers.append(threading.current_thread())
        reading.set()
        release.wait(10)
        yield from real(path)

    monkeypatch.setattr(recorder_module, "iter_messages", held)
    config = recorder_module.RecorderConfig(
        connect=(router,), instance="rec-held", out=str(tmp_path / "rec"),
        stats_interval=60.0, drain_timeout=0.0)
    key = keys.tracks(CAMERA)
    with Service("recorder", config, signals=False) as svc:
        recorder = recorder_module.Recorder(svc, config)
        recorder.start()
        def sent(step: int) -> bytes:
            origin = Origin(publisher="tracker/t", epoch=1, seq=step)
            return codec.encode(msgspec.structs.replace(_tracks(step), origin=origin))

        for step in range(5):
            recorder.write(key, sent(step), time.time_ns())
        recorder._fail(OSError(errno.EFBIG, "File too large"))
        assert reading.wait(10)
        assert readers[0] is not caller  # not on the loop's thread: `_fail` came back
        recorder.write(key, sent(5), time.time_ns())  # counted at once
        assert recorder.unrecorded == 1
        release.set()
        recorder.close()  # waits for the read-back: the final counts hold it
    readable = sum(1 for path in (tmp_path / "rec").glob("*.mcap") for _ in real(path))
    assert readable == 5 and recorder.unrecorded == 1
    assert svc.extra["unrecorded"] == 1 and svc.extra["arrived"] == 6
    # the unwritten one arrived all the same: the ledger has it, so the launcher's report
    # counts it once (unrecorded), not a second time as never received
    assert [(x.stream, x.next_seq) for x in svc.ledger.seen()] == [(keys.stream(key), 6)]
