"""Back-pressure: a slow viewer and a slow recorder must not slow the loop down.

The four loop services play a small clip in lockstep twice through one real router,
while the test publishes camera frames at 100 Hz (a droppable kind) all along: once with
no other subscriber, once with a viewer and a recorder made slow by the runtime's test
hook (``STARE_FAULT=viewer:delay_ms:40``, ``recorder:delay_ms:10``: a sleep before each
message they handle). Compared in the same test run, the loop's steps/s with the slow
subscribers must stay near the rate without them (a generous ratio: this is a shared
machine, not a benchmark). The slow services drop and count it per kind
(``dropped_<kind>``): the recorder on droppable kinds only (frames, stats, heartbeats),
the viewer on any (all its queues are droppable: it only shows). Decisions are never
dropped: the loop services drop nothing and the recording holds every step's
`AttentionDecision`.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh_fixtures
from test_fuzz_services import Watch
from test_schemas import _EXAMPLES
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import AttentionDecision, BeliefsDone

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"
MIN_RATIO = 0.5


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=30.0, seed=0)
    return out


def _spawn(argv: list[str], log: Path, **env: str) -> subprocess.Popen:
    with log.open("w") as out:
        return subprocess.Popen([sys.executable, "-m", *argv], cwd=ROOT, env=child_env(**env),
                                stdout=out, stderr=subprocess.STDOUT)


class Frames(threading.Thread):
    """Publishes an `Image` on ``keys.frames(cam)`` every 10 ms until stopped."""

    def __init__(self, session, cam: str) -> None:
        super().__init__(daemon=True)
        self.pub = session.declare_publisher(keys.frames(cam))
        self.payload = codec.encode(_EXAMPLES[keys.message_type_for(keys.frames(cam))])
        self.halt = threading.Event()

    def run(self) -> None:
        while not self.halt.wait(0.01):
            self.pub.put(self.payload)

    def stop(self) -> None:
        self.halt.set()
        self.join(5)
        self.pub.undeclare()


def _play(router: str, zsession, clip_dir: Path, work: Path, cam: str,
          slow: bool) -> tuple[float, dict[str, subprocess.Popen]]:
    """Run the loop once on camera ``cam``; (steps/s, the slow services' processes)."""
    work.mkdir()
    done: dict[int, float] = {}
    sub = zsession.declare_subscriber(
        keys.beliefs_done(cam),
        lambda s: done.setdefault(codec.decode(s.payload, BeliefsDone).step, time.monotonic()))
    common = ["--connect", router, "--camera", cam]
    procs: dict[str, subprocess.Popen] = {}
    slow_procs: dict[str, subprocess.Popen] = {}
    frames = Frames(zsession, cam)
    frames.start()
    try:
        if slow:
            slow_procs["viewer"] = _spawn(
                ["stare.services.viewer", *common, "--save", str(work / "v.rrd"),
                 "--queue-droppable", "4", "--stats-interval", "0.2"], work / "viewer.log",
                STARE_FAULT="viewer:delay_ms:40")
            slow_procs["recorder"] = _spawn(
                ["stare.services.recorder", *common, "--out", str(work / "rec"), "--keys",
                 keys.camera_all(cam), "--queue-droppable", "4", "--stats-interval", "0.2",
                 "--instance", f"recorder-{cam}"],
                work / "recorder.log", STARE_FAULT="recorder:delay_ms:10")
        for name, flags in (("parser", ["--grammars", str(GRAMMARS)]), ("attention", []),
                            ("simdetector", ["--annotations", str(clip_dir)])):
            procs[name] = _spawn([f"stare.services.{name}", *common, "--stats-interval", "0.2",
                                  *flags], work / f"{name}.log")
        wait_for_slow = ["--wait-for", "viewer", "--wait-for", "recorder"] if slow else []
        source = _spawn(["stare.services.annotations", *common, "--annotations", str(clip_dir),
                         "--lockstep", "--start-timeout", "60", "--wait-for", "parser",
                         "--wait-for", "attention", "--wait-for", "simdetector",
                         *wait_for_slow], work / "annotations.log")
        assert source.wait(120) == 0, (work / "annotations.log").read_text()
    finally:
        frames.stop()
        for proc in procs.values():
            stop_process(proc)
        sub.undeclare()
    steps = sorted(done)
    assert steps == list(range(len(steps))) and len(steps) >= 50, steps
    return (len(steps) - 1) / (done[steps[-1]] - done[steps[0]]), slow_procs


def test_slow_viewer_and_recorder_drop_droppable_kinds_and_do_not_stall_the_loop(
        router, zsession, clip_dir, tmp_path):
    from mcap.reader import make_reader

    watch = Watch(zsession)
    try:
        base, _ = _play(router, zsession, clip_dir, tmp_path / "alone", "bp-alone", False)
        rate, slow = _play(router, zsession, clip_dir, tmp_path / "slow", "bp-slow", True)
        viewer = wait_for(lambda: watch.get("viewer-bp-slow")[0], 10, "the viewer's stats")
        for proc in slow.values():
            assert stop_process(proc, timeout=20) == 0
        recorder = wait_for(lambda: watch.get("recorder-bp-slow")[0], 10, "the recorder's stats")
        loop = {s: watch.get(i)[0] for s, i in (("parser", "parser-bp-slow-0"),
                                                ("simdetector", "simdetector-bp-slow"),
                                                ("attention", "attention-bp-slow"))}
    finally:
        watch.close()
    print(f"steps/s alone {base:.1f}, with slow viewer+recorder {rate:.1f}: "
          f"ratio {rate / base:.2f}")
    assert rate >= MIN_RATIO * base, (base, rate)
    # The slow ones dropped, and said what: droppable kinds only.
    assert viewer.dropped > 0, viewer
    assert recorder.extra.get("dropped_frames", 0) > 0, recorder.extra
    assert recorder.extra.get("overflow", 0) == 0, recorder.extra
    droppable = {k.value for k in keys.Kind if keys.MESSAGE_TYPE[k] and keys.QOS[k].droppable}
    kinds = {k.removeprefix("dropped_") for k in recorder.extra if k.startswith("dropped_")}
    assert kinds and kinds <= droppable, recorder.extra
    # The viewer only shows: it subscribes to everything with droppable queues, by design.
    kinds = {k.removeprefix("dropped_") for k in viewer.extra if k.startswith("dropped_")}
    assert kinds and sum(viewer.extra[f"dropped_{k}"] for k in kinds) == viewer.dropped
    # The loop itself lost nothing, and every decision was recorded.
    for name, stats in loop.items():
        assert stats is not None and stats.dropped == 0, (name, stats)
    decisions = set()
    for path in (tmp_path / "slow" / "rec").glob("*.mcap"):
        with path.open("rb") as f:
            for _, _, message in make_reader(f).iter_messages(
                    topics=[keys.attention("bp-slow")]):
                decisions.add(codec.decode(message.data, AttentionDecision).step)
    assert decisions == set(range(len(decisions))) and len(decisions) >= 50
