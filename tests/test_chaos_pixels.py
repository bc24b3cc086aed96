"""Chaos in the pixel pipeline: a recorder slowed down or stalled under a real ``stare
run pipelines/virat-synthetic.yaml``, and the final report checked against the recording.

The pipeline as shipped (ingest, tracker, attention, ePTZ cropper, SVM detector, two parser
shards, recorder; no viewer) on a rendered 4 s clip at 640x360 (8 steps), in real time
and lockstep, loopback only, with the 2 s lease of tests/chaos_helpers.py; the
recorder records everything, full frames included (``recorder.keys=[stare/**]``, the
README journey). A session of the test (`chaos_helpers.Observer`, which the ingest waits
for) receives every message of the camera as a healthy consumer would.

* **Slowed** (item 3 of issue 17: a pixel recording used to drop frames and crops
  silently): the recorder takes 10 ms more per message (the ``STARE_FAULT`` hook, a slow
  disk) with queues of one message, so its lossless queues of previews, crops and frames
  wait for room (checked: ``waited_*`` in its final stats; the back-pressure reaches the
  ingest and the cropper) and nothing is dropped, nor lost at the stop (the recorder
  takes in what is still on its way: services/recorder_drain.py):
  the run exits 0 saying "nothing lost", the recording holds every preview, crop and frame
  the observer got (per publisher, by sequence number) and the launcher's "recorded
  (received of sent)" line gives what the file holds. A replay of that recording into
  the same pipeline (`stare run --replay`: the cropper live on the recorded frames)
  decides as the live run did step for step, with the same beliefs.
* **Stalled past the lease**: the recorder SIGSTOPped until the router has dropped its
  session (its liveliness token gone: a condition, not a time; the router closes the
  blocked link within half the lease, `block_wait_under_lease`), then SIGCONTed. What it
  lost is not silent: the run exits 3, and for every stream and publisher what the
  recording holds plus what the report says the recorder lost is exactly what the
  observer got; nobody else, the observer included, lost anything (the frozen lossless
  subscriber held the others back, it did not rob them).
"""

from __future__ import annotations

import os
import re
import signal

import pytest
from chaos_helpers import CAMERA, Observer, Run, count_origins, recorded, reported_lost
from zenoh_fixtures import ROOT, wait_for

from stare.schemas import keys
from stare.schemas.messages import ActivityBelief, AttentionDecision

PIPELINE = ROOT / "pipelines" / "virat-synthetic.yaml"
CLIP = "synth:seed=2,seconds=4,size=640x360,fps=30"
WAIT_FOR = "[tracker,eptz,detector,parser,attention,recorder,observer]"
PIXELS = (keys.preview(CAMERA), keys.frames(CAMERA), keys.stream(keys.crops(CAMERA, 0)))
RECORDER = "recorder/recorder-cam0"
DELAY_MS = 10  # per message: the recorder keeps up on average, not with a step's burst


def _pixel_run(tmp, *, fault: str | None = None, stall: bool = False):
    """(the finished Run, the observer) of the pixel pipeline recording into tmp/rec;
    ``stall``: the recorder SIGSTOPped once step 1 is done, until the router has dropped
    its session."""
    run = Run(tmp, PIPELINE, "--without", "viewer", "--hang-timeout", "0",
              "--set", f"ingest.source={CLIP}",
              "--set", f"ingest.wait_for={WAIT_FOR}",
              "--set", f"recorder.out={tmp / 'rec'}", "--set", "recorder.keys=[stare/**]",
              "--set", "recorder.flush_interval=0.2",
              *(("--set", "recorder.queue_droppable=1") if fault else ()), fault=fault)
    observer = None
    try:
        observer = Observer(run.endpoint())
        if stall:
            wait_for(lambda: 1 in observer.done, 120, "the BeliefsDone of step 1")
            recorder = run.pid("recorder")
            os.kill(recorder, signal.SIGSTOP)
            try:
                wait_for(lambda: not observer.alive("recorder", "recorder-cam0"), 60,
                         "the router dropping the stalled recorder")
            finally:
                os.kill(recorder, signal.SIGCONT)
        run.wait(240)
    finally:
        if observer is not None:
            observer.close()
        run.close()
    return run, observer


@pytest.fixture(scope="module")
def slowed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("slowed")
    run, observer = _pixel_run(tmp, fault=f"recorder:delay_ms:{DELAY_MS}")
    return tmp, run, observer


def _received_of_sent(text: str) -> dict[str, tuple[int, int]]:
    """stream -> (received, sent) of the launcher's line for the recorder."""
    line = re.search(rf"recorded \(received of sent\): {RECORDER}: (.*)", text)
    assert line, text[-3000:]
    return {m[1]: (int(m[2]), int(m[3]))
            for m in re.finditer(r"(\S+) (\d+) of (\d+)", line[1])}


def _by_stream(counts: dict[tuple[str, str], int]) -> dict[str, int]:
    out: dict[str, int] = {}
    for (stream, _publisher), n in counts.items():
        out[stream] = out.get(stream, 0) + n
    return out


def test_a_slowed_recorder_holds_the_loop_back_and_records_every_pixel(slowed):
    tmp, run, observer = slowed
    text = run.text
    assert run.proc.returncode == 0, text[-4000:]
    assert "report: nothing lost" in text, run.report()
    waited = {k: v for k, v in observer.stats[RECORDER].extra.items()
              if k.startswith("waited_")}
    assert sum(waited.values()) > 0, ("the slow recorder never filled a queue: no fault",
                                      observer.stats[RECORDER].extra)
    got, _ = count_origins(recorded(tmp / "rec"))
    sent, _ = count_origins(observer.truth)
    assert got == sent
    assert all(_by_stream(sent).get(stream, 0) > 0 for stream in PIXELS), sent
    said = _received_of_sent(text)
    assert {s: r for s, (r, _) in said.items()} == _by_stream(got), said
    assert all(r == n for r, n in said.values()), said


def _decisions_and_beliefs(items):
    decisions = {m.step: list(m.chosen_track_ids) for key, m in items
                 if isinstance(m, AttentionDecision)}
    beliefs = {(m.track_id, m.step): (m.posterior, m.next_symbol, m.observed) for key, m in items
               if isinstance(m, ActivityBelief)}
    return decisions, beliefs


def test_the_replay_of_the_slowed_recording_decides_as_the_live_run(slowed, tmp_path):
    tmp, live, _ = slowed
    files = sorted(str(p) for p in (tmp / "rec").glob("*.mcap"))
    run = Run(tmp_path, PIPELINE, "--replay", *files, "--without", "viewer",
              "--set", f"recorder.out={tmp_path / 'rec'}")
    try:
        rc = run.wait(240)
    finally:
        run.close()
    assert rc == 0, run.text[-4000:]
    decisions, beliefs = _decisions_and_beliefs(recorded(tmp / "rec"))
    assert decisions and any(decisions.values()), decisions  # someone was looked at
    assert _decisions_and_beliefs(recorded(tmp_path / "rec")) == (decisions, beliefs)

    def summary(text: str) -> list[str]:
        return [line.split("summary:", 1)[1] for line in text.splitlines()
                if line.startswith("launcher") and "summary:" in line]

    assert summary(run.text) == summary(live.text) != []


def test_a_recorder_stalled_past_the_lease_says_exactly_what_it_lost(tmp_path):
    run, observer = _pixel_run(tmp_path, stall=True)
    report = run.report()
    assert run.proc.returncode == 3, run.text[-4000:]
    got, _ = count_origins(recorded(tmp_path / "rec"))
    sent, _ = count_origins(observer.truth)
    lost = reported_lost(report, RECORDER)
    assert lost, ("the stall lost nothing: it was not past the lease", report)
    assert {pair: got.get(pair, 0) + lost.get(pair, 0) for pair in sent} == sent, (
        report, got, sent)
    assert set(lost) <= set(sent), (report, sent)
    others = [line for line in report if not line.startswith(RECORDER)]
    assert others == [], report
