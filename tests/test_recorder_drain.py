"""`FinalCounts.behind`: what a stopping recorder still waits for, from the publishers'
final counts and the services that were live (no Zenoh: the state is set directly)."""

from __future__ import annotations

import threading

from stare.schemas.messages import StreamSeen
from stare.services.recorder_drain import FinalCounts

TRACKS, CROPS = "stare/cam0/tracks", "stare/cam0/crops/*"


def _counts(final: dict, live: set[str]) -> FinalCounts:
    counts = FinalCounts.__new__(FinalCounts)
    counts._own, counts._lock = "recorder/recorder-cam0", threading.Lock()
    counts._final, counts._live = final, live
    return counts


def test_it_waits_until_every_final_count_is_covered():
    counts = _counts({"tracker/t": (7, {TRACKS: 3}), "eptz/e": (5, {CROPS: 2})},
                     {"tracker/t", "eptz/e"})
    subscribed = ["stare/cam0/tracks", "stare/cam0/crops/*"]
    assert counts.behind([StreamSeen(TRACKS, "tracker/t", 7, 2)], subscribed) == [
        "eptz/e stare/cam0/crops/*", "tracker/t stare/cam0/tracks"]
    assert counts.behind([StreamSeen(TRACKS, "tracker/t", 7, 3),
                          StreamSeen(CROPS, "eptz/e", 5, 2)], subscribed) == []
    # an older incarnation's messages do not cover the new one's count
    assert counts.behind([StreamSeen(TRACKS, "tracker/t", 6, 9),
                          StreamSeen(CROPS, "eptz/e", 5, 2)], subscribed) == [
        "tracker/t stare/cam0/tracks"]
    # streams it does not record are not waited for
    assert counts.behind([StreamSeen(TRACKS, "tracker/t", 7, 3)], [TRACKS]) == []


def test_it_waits_for_the_final_counts_of_live_senders_only():
    counts = _counts({}, {"parser/p", "recorder/recorder-cam0"})
    seen = [StreamSeen(TRACKS, "parser/p", 1, 4), StreamSeen(TRACKS, "tracker/gone", 1, 4)]
    # a replayed recording's publisher was never live here: nothing more comes from it
    assert counts.behind(seen, ["stare/**"]) == ["parser/p (final counts)"]
