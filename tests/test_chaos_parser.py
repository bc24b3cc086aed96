"""Chaos: a parser stalled past the Zenoh lease resynchronises and says which tracks'
beliefs it touched.

A real parser service (2 s lease, tests/chaos_helpers.py) on a router of its own; the test
plays the source and the attention (StepTracks numbered like a stare source's, a decision
per step choosing nobody). The parser is SIGSTOPped; once the router has dropped its
session (its liveliness token is gone) the test publishes 97 steps, which never reach
it; then SIGCONT, and once it is back (its token again), two more steps. Each wait is for
a condition, none for a time.

Then: the step after the gap (98 past the newest the parser took, more than its clock's
64) is taken, not refused as "future", since its sequence number moved as far; the
parser finishes it and the final one; every track it knew is marked ``reinitialised``,
the one that went on is stepped over the lost steps (its step count is the stream's),
the one that ended in a lost step is ended, the one that first came in the lost steps is
marked too (its start was missed); and its final counts give the gap (97 tracks messages
from the source) and ``skipped_steps``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import zenoh_fixtures
from chaos_helpers import LEASE
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import (
    AttentionDecision,
    BeliefsDone,
    Origin,
    ServiceStats,
    StepTracks,
    TrackBox,
    TrackEnded,
)

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

CAMERA = "cam0"
SOURCE = Origin("annotations/chaos", 1, 0)
LOST = range(3, 100)  # the steps published while the parser's session is gone
FINAL = 101


def _tracks(step: int) -> StepTracks:
    """Track 1 all along; track 2 in steps 0-49 (its end is said in step 50, lost);
    track 4 from step 60 (lost: the parser first meets it at step 100)."""
    ids = [1] + ([2] if step < 50 else []) + ([4] if step >= 60 else [])
    return StepTracks(camera_id=CAMERA, step=step, t_ns=time.time_ns(),
                      frame_start=15 * step, frame_end=15 * step + 15, start=step == 0,
                      final=step == FINAL, ended_track_ids=[2] if step == 50 else [],
                      tracks=[TrackBox(track_id=i, bbox_xywh_px=(0, 0, 9, 9)) for i in ids],
                      origin=Origin(SOURCE.publisher, SOURCE.epoch, step))


def _publish(publishers: dict, step: int) -> None:
    publishers["tracks"].put(codec.encode(_tracks(step)))
    publishers["attention"].put(codec.encode(AttentionDecision(
        camera_id=CAMERA, step=step, t_ns=time.time_ns(), policy="test", budget=1,
        chosen_track_ids=[])))


def _alive(session) -> bool:
    replies = session.liveliness().get(keys.liveliness("parser", "parser-cam0-0"),
                                       timeout=0.5)
    return any(r.ok is not None for r in replies)


def test_a_parser_stalled_past_the_lease_resynchronises_and_names_the_tracks(
        router, zsession, tmp_path):
    lease = tmp_path / "lease.json5"
    lease.write_text(LEASE)
    lock = threading.Lock()
    done: list[int] = []
    ended: dict[int, TrackEnded] = {}
    final: list[ServiceStats] = []

    def on_stats(sample) -> None:
        msg = codec.decode(sample.payload, ServiceStats)
        if msg.service == "parser" and msg.final:
            with lock:
                final.append(msg)

    def on_ended(sample) -> None:
        msg = codec.decode(sample.payload, TrackEnded)
        with lock:
            ended[msg.track_id] = msg

    subs = [zsession.declare_subscriber(keys.beliefs_done(CAMERA), lambda s: done.append(
                codec.decode(s.payload, BeliefsDone).step)),
            zsession.declare_subscriber(keys.track_ended(CAMERA), on_ended),
            zsession.declare_subscriber(keys.stats_all(), on_stats)]
    from stare.services.runtime.session import publisher_options

    # the keys' own QoS: tracks and decisions are reliable, as a source sends them
    pubs = {name: zsession.declare_publisher(key, **publisher_options(key))
            for name, key in (("tracks", keys.tracks(CAMERA)),
                              ("attention", keys.attention(CAMERA)))}
    log = tmp_path / "parser.log"
    with log.open("w") as out:
        parser = subprocess.Popen(
            [sys.executable, "-m", "stare.services.parser", "--connect", router, "--camera",
             CAMERA, "--grammars", str(ROOT / "pipelines" / "virat" / "grammars"),
             "--stats-interval", "0.2"],
            cwd=ROOT, env=child_env(STARE_ZENOH_CONFIG=str(lease)), stdout=out,
            stderr=subprocess.STDOUT)
    try:
        wait_for(lambda: _alive(zsession), 60, "the parser's liveliness token")
        for step in range(LOST[0]):
            _publish(pubs, step)
        wait_for(lambda: LOST[0] - 1 in done, 30, "the parser's first steps")
        os.kill(parser.pid, signal.SIGSTOP)
        try:
            wait_for(lambda: not _alive(zsession), 30, "the router dropping the parser")
            for step in LOST:
                _publish(pubs, step)
        finally:
            os.kill(parser.pid, signal.SIGCONT)
        wait_for(lambda: _alive(zsession), 60, "the parser's session back")
        for step in (LOST[-1] + 1, FINAL):
            _publish(pubs, step)
        wait_for(lambda: FINAL in done, 30, "the final step finished")
        wait_for(lambda: len(ended) == 3, 30, "the three tracks ended")
        assert stop_process(parser) == 0
        wait_for(lambda: final, 30, "the parser's final stats")
    finally:
        stop_process(parser)
        for sub in [*subs, *pubs.values()]:
            sub.undeclare()
    text = log.read_text()
    assert done == [0, 1, 2, 100, 101], (done, text)
    assert "steps 3..99 never came" in text, text
    assert "refused" not in text, text
    assert all(m.reinitialised for m in ended.values()), ended
    assert (ended[1].n_steps, ended[1].step) == (FINAL + 1, FINAL)  # the stream's time kept
    assert (ended[2].n_steps, ended[2].step) == (3, 2)  # the last step the parser saw it in
    assert ended[4].n_steps == 2
    (stats,) = final
    assert stats.extra["skipped_steps"] == len(LOST)
    gaps = [(loss.missed, loss.gaps) for loss in stats.losses
            if (loss.stream, loss.publisher) == (keys.tracks(CAMERA), SOURCE.publisher)]
    assert gaps == [(len(LOST), 1)], stats.losses
