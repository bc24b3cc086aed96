"""Faults under ``stare run``: the parser process is SIGKILLed mid-run.

``stare run pipelines/virat-annotations.yaml --connect ROUTER`` plays a tiny synthetic
clip (32 steps, 6 tracks) live at 4 steps a second against a router of this module on
127.0.0.1; once the parser has published the beliefs of a few steps, the test kills it
(its pid from /proc: the launcher's child running ``stare.services.parser`` connected to this
router). The launcher restarts it, the run ends with status 0, and the tracks whose
parser state was lost carry ``reinitialised`` in their `TrackEnded`.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh_fixtures
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import ActivityBelief, TrackEnded

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

PIPELINE = ROOT / "pipelines" / "virat-annotations.yaml"
CAMERA = "cam0"  # the pipeline file's camera; the router is this module's own
KILL_AFTER_STEP = 5


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=16.0, seed=0)
    return out


def _children(parent: int) -> list[tuple[int, list[str]]]:
    """(pid, argv) of the live child processes of ``parent``, from /proc."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) "
        if fields[0] != "Z" and int(fields[1]) == parent:
            out.append((int(entry.name), [a.decode(errors="replace") for a in argv if a]))
    return out


def _parser_pid(launcher_pid: int, endpoint: str) -> int | None:
    """The pid of the launcher's ``stare.services.parser`` child connected to ``endpoint``."""
    found = [pid for pid, argv in _children(launcher_pid)
             if "stare.services.parser" in argv and endpoint in argv]
    return found[0] if len(found) == 1 else None


class _Collector:
    def __init__(self, session) -> None:
        self.lock = threading.Lock()
        self.beliefs: list[ActivityBelief] = []
        self.ended: list[TrackEnded] = []
        self.subs = [session.declare_subscriber(keys.belief_all(CAMERA), self._belief),
                     session.declare_subscriber(keys.track_ended(CAMERA), self._ended)]

    def _belief(self, sample) -> None:
        msg = codec.decode(sample.payload, ActivityBelief)
        with self.lock:
            self.beliefs.append(msg)

    def _ended(self, sample) -> None:
        msg = codec.decode(sample.payload, TrackEnded)
        with self.lock:
            self.ended.append(msg)

    def snapshot(self) -> tuple[list[ActivityBelief], list[TrackEnded]]:
        with self.lock:
            return list(self.beliefs), list(self.ended)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def test_a_killed_parser_is_restarted_and_its_tracks_are_marked_reinitialised(
        router, zsession, clip_dir):
    from stare.loop.handlers import AnnotationSourceHandler
    from stare.services.annotations import load_source_clip

    source = AnnotationSourceHandler(load_source_clip(str(clip_dir)), CAMERA)
    collector = _Collector(zsession)
    lines: list[str] = []
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "run", str(PIPELINE), "--connect", router,
         "--set", f"annotations.annotations={clip_dir}", "--set", "annotations.lockstep=false",
         "--set", "annotations.rate_hz=4", "--set", "annotations.step_timeout=5"],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    started = time.monotonic()
    try:
        wait_for(lambda: any(b.step >= KILL_AFTER_STEP for b in collector.snapshot()[0]), 20,
                 f"the beliefs of step {KILL_AFTER_STEP}")
        pid = wait_for(lambda: _parser_pid(proc.pid, router), 5, "the parser's pid")
        before, ended_before = collector.snapshot()
        os.kill(pid, signal.SIGKILL)
        rc = proc.wait(30)
        reader.join(5)
        text = "".join(lines)
        # the restarted parser missed the messages sent before it came: status 3, named
        assert rc == 3, text
        assert "report: parser/parser-cam0-0 (incarnation 2): missed" in text, text
        assert time.monotonic() - started < 40
        assert "parser exited with -9; restart in 0.5 s" in text, text
        assert "restarting parser (1/3)" in text, text
        assert "annotations finished: end of stream" in text, text
        wait_for(lambda: any(e.step == source.n_steps - 1 for e in collector.snapshot()[1]),
                 10, "the TrackEnded of the last step")
    finally:
        stop_process(proc)
        if proc.stdout:
            proc.stdout.close()
        collector.close()

    beliefs, ended = collector.snapshot()
    assert not any(b.reinitialised for b in before)
    assert not any(e.reinitialised for e in ended_before)
    # The parser was down for a few steps: the first step after that gap is the first one
    # the restarted parser finished (track 3 is live in every step, so no other gaps).
    steps = sorted({b.step for b in beliefs})
    gaps = [s for s in steps if s > KILL_AFTER_STEP and s - 1 not in steps]
    assert len(gaps) == 1, steps
    first = gaps[0]
    assert not any(b.reinitialised for b in beliefs if b.step < first)
    # Every track it met in its first step had lost its state; later tracks are fresh.
    for b in beliefs:
        if b.step >= first:
            span = source.spans[b.track_id]
            assert b.reinitialised == (span.first_step <= first), (b.track_id, b.step, first)
    late = [e for e in ended if e.step >= first]
    assert sorted(e.track_id for e in late) == sorted(
        i for i, s in source.spans.items() if s.last_step >= first)
    lost = {e.track_id for e in late if e.reinitialised}
    assert lost == {i for i, s in source.spans.items() if s.first_step <= first <= s.last_step}
    assert 3 in lost  # track 3 is live throughout
    assert {e.track_id for e in late if not e.reinitialised} == {
        i for i, s in source.spans.items() if s.first_step > first}
    assert not any(e.reinitialised for e in ended if e.step < first)
