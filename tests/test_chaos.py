"""Chaos under ``stare run``: a hostile tester's faults, and the final report checked
against what really happened.

One run of the lockstep annotation pipeline plus a recorder (chaos_helpers: loopback
only, a 2 s Zenoh lease, a 120-step synthetic clip), during which the test

* publishes two well-formed forged ``StepTracks`` from a session of its own (no
  `Origin`, no ``start``): step 100000 (which used to stall the loop) and step 0 (which
  used to wipe every belief);
* SIGSTOPs the recorder for twice the lease, then SIGCONTs it (which used to lose
  messages silently: "nothing lost", status 0).

Then: the run ends with status 3 (finished, lost messages); the parser and the attention
each report the two forged messages refused as foreign, by publisher (and, with the
recorder and the detector, as two messages without a sequence number); for every stream
and publisher, what the recording holds plus what the report says the recorder lost is
exactly what a session of the test (never stalled) received (from the recorder's final
counts or, when they never came, from its files read back); nothing else is reported lost;
and the tracks' final results equal those of the in-process loop on the same clip
(`stare.evaluation.annotations.run_clip`, the reference `stare eval` uses): the
forgeries changed nothing.
"""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import pytest
from chaos_helpers import CAMERA, Run, count_origins, pipeline, recorded, reported_lost
from zenoh_fixtures import ROOT, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import BeliefsDone, StepTracks, TrackBox, TrackEnded

STALL_S = 4.0  # twice the lease
FREEZE_S = 5.0  # with the 2 s before it is noticed: past the lease and the hang timeout
#: The full disk: reached about a fifth into the 120 steps (66 messages, start-up's
#: heartbeats included), so that the router's freeze comes long before the end of the
#: run. (Much less, and the router cannot create its shared-memory segment.)
FILE_LIMIT = 16 * 1024


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=60.0, seed=0)
    return out


def _forged(step: int) -> bytes:
    return codec.encode(StepTracks(camera_id=CAMERA, step=step, t_ns=time.time_ns(),
                                   frame_start=0, frame_end=15,
                                   tracks=[TrackBox(track_id=1, bbox_xywh_px=(0, 0, 9, 9))]))


def _reference(clip_dir: Path) -> dict[int, tuple[str, int, int]]:
    """track -> (best, n_steps, n_observed) of the in-process loop with the pipeline's
    settings (mmia, budget 1, seed 0, the detector's confusion, report observations)."""
    from stare.evaluation.annotations import run_clip
    from stare.loop.inputs import load_grammars
    from stare.loop.simdetector import detector_confusion
    from stare.virat import TERMINALS, load_clip

    compiled = load_grammars(str(ROOT / "pipelines" / "virat" / "grammars"), TERMINALS)
    clip = load_clip(clip_dir)
    results, _ = run_clip(clip, 0, compiled, "mmia", 0, observation="report",
                          confusion=detector_confusion(compiled[0].alphabet, 0.2))
    return {r.track_id: (r.best, r.n_steps, r.n_observed) for r in results}


def test_forged_steps_and_a_stalled_recorder_are_refused_counted_and_reported(
        clip_dir, tmp_path):
    from stare.services.annotations import instance_for
    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import open_session

    run = Run(tmp_path, pipeline(tmp_path, clip_dir, wait_also=("observer",)),
              "--hang-timeout", "0")
    done: set[int] = set()
    ended: dict[int, TrackEnded] = {}
    truth: list = []  # (key, message) of every data message, as a healthy consumer got it
    try:
        endpoint = run.endpoint()
        with open_session(SessionConfig(connect=(endpoint,), connect_timeout=5.0)) as s:
            subs = [s.declare_subscriber(keys.beliefs_done(CAMERA), lambda x: done.add(
                        codec.decode(x.payload, BeliefsDone).step)),
                    s.declare_subscriber(keys.track_ended(CAMERA), lambda x: ended.setdefault(
                        codec.decode(x.payload, TrackEnded).track_id,
                        codec.decode(x.payload, TrackEnded))),
                    s.declare_subscriber(keys.camera_all(CAMERA), lambda x: truth.append(
                        (str(x.key_expr), codec.decode_for_key(str(x.key_expr), x.payload))))]
            # the source waits for this token: the observer is subscribed before step 0
            token = s.liveliness().declare_token(
                keys.liveliness("observer", instance_for("observer", CAMERA)))
            wait_for(lambda: max(done, default=-1) >= 5, 90, "the BeliefsDone of step 5")
            s.put(keys.tracks(CAMERA), _forged(100_000))
            s.put(keys.tracks(CAMERA), _forged(0))
            wait_for(lambda: max(done, default=-1) >= 10, 60, "the BeliefsDone of step 10")
            recorder = run.pid("recorder")
            os.kill(recorder, signal.SIGSTOP)
            try:
                time.sleep(STALL_S)  # the fault itself: a stall past the lease
            finally:
                os.kill(recorder, signal.SIGCONT)
            rc = run.wait(120)
            token.undeclare()
            for sub in subs:
                sub.undeclare()
    finally:
        run.close()
    text = run.text
    report = run.report()
    assert rc == 3, text
    assert "every service is live" in text, text  # step 0 was not kept waiting
    assert "exit status 3: the run finished but lost messages" in text, text
    assert done == set(range(120)), sorted(set(range(120)) - done)  # the loop never stalled
    for who in ("parser/parser-cam0-0", "attention/attention-cam0"):
        assert sum(line.startswith(f"{who}: refused 2 (foreign) of stare/cam0/tracks from "
                                   "unknown") for line in report) == 1, report
    got, unsequenced = count_origins(recorded(tmp_path / "rec"))
    sent, _ = count_origins(truth)
    lost = reported_lost(report, "recorder/recorder")
    # How far the stalled recorder gets depends on the machine's speed: its session may
    # be back before the run ends (it reports the gap, "missed", and its final counts) or
    # not (the lost tail, "never received the last"), or, when it is back too late to send
    # its final counts, the launcher reads its files back ("the recording misses").
    # Whichever: for every stream, recorded + reported lost is exactly what was sent.
    assert lost, ("the stall lost nothing: it was not past the lease", report)
    assert not [line for line in report if "no final counts" in line], report
    total = {pair: got.get(pair, 0) + lost.get(pair, 0) for pair in sent}
    assert total == sent, (report, got, sent)
    assert set(lost) <= set(sent), (report, sent)
    assert unsequenced <= 2  # the forged messages, recorded as they came (if before the stall)
    unchecked = [line for line in report if "without a sequence number" in line]
    named = sorted(line.split(":")[0] for line in unchecked)
    assert [n for n in named if n != "recorder/recorder"] == [
        "attention/attention-cam0", "parser/parser-cam0-0", "simdetector/simdetector-cam0"
    ], report
    # (the recorder's own count is its last stats': the final ones, or older ones)
    assert all(": 2 message(s) without" in line for line in unchecked
               if not line.startswith("recorder/")), report
    others = [line for line in report if not line.startswith((
                  "recorder/recorder: missed", "recorder/recorder: never received",
                  "recorder/recorder: received none", "recorder/recorder: the recording"))
              and "(foreign)" not in line and line not in unchecked]
    assert others == [], report
    results = {t: (m.best, m.n_steps, m.n_observed) for t, m in ended.items()}
    assert results == _reference(clip_dir)


def test_a_full_disk_and_a_frozen_router_do_not_stop_the_loop(clip_dir, tmp_path):
    """The recorder's disk takes no more after 16 KB (a file-size limit: EFBIG, as a full
    disk's ENOSPC): it stops recording, says how many messages its file holds (what the
    file gives back) and goes on; then the router SIGSTOPped past both the lease and the
    hang timeout, then SIGCONTed: the launcher says the router is unreachable and kills
    nobody; the sessions come back and the run goes on to its end of stream (nothing
    restarted: one recording); the report gives the silence, the recorder's unrecorded
    messages and what the consumers counted lost."""
    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import open_session

    run = Run(tmp_path, pipeline(tmp_path, clip_dir, step_timeout=3.0), "--hang-timeout", "3",
              file_limit=FILE_LIMIT)
    done: set[int] = set()
    try:
        endpoint = run.endpoint()
        with open_session(SessionConfig(connect=(endpoint,), connect_timeout=5.0)) as s:
            sub = s.declare_subscriber(keys.beliefs_done(CAMERA), lambda x: done.add(
                codec.decode(x.payload, BeliefsDone).step))
            wait_for(lambda: max(done, default=-1) >= 10, 90, "the BeliefsDone of step 10")
            sub.undeclare()
        stopped = wait_for(lambda: re.search(r"recording stopped after (\d+) message",
                                             run.text), 60, "the recorder's full disk")
        router = run.pid("router")
        os.kill(router, signal.SIGSTOP)
        try:
            wait_for(lambda: "the router is unreachable" in run.text, 30,
                     "the launcher noticing the silence")
            time.sleep(FREEZE_S)  # the fault itself: past the lease and the hang timeout
        finally:
            os.kill(router, signal.SIGCONT)
        rc = run.wait(180)
    finally:
        run.close()
    text = run.text
    report = run.report()
    assert "every service is live" in text, text  # step 0 was not kept waiting
    assert "alive but hung" not in text and "exit(s)" not in text, text
    assert "heartbeats are back after" in text, text
    assert "annotations finished: end of stream" in text, text
    silence = [line for line in report if line.startswith("router unreachable")]
    assert len(silence) == 1 and "1 time(s)" in silence[0], report
    files = list((tmp_path / "rec").glob("*.mcap"))
    assert len(files) == 1  # no restart, no second file
    assert "recorder exited" not in text, text  # it failed alone
    assert len(recorded(tmp_path / "rec")) == int(stopped[1])  # what it said the file holds
    unrecorded = [line for line in report if line.startswith("recorder recorder: ")]
    assert len(unrecorded) == 1 and " unrecorded" in unrecorded[0], report
    # what arrived but was not written is counted once, as unrecorded, not again as a tail
    # that never arrived
    assert not [line for line in report if line.startswith("recorder/recorder: never")], report
    assert rc == 3, (rc, report)
