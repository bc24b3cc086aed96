"""The live tracker with the SSDLite pedestrian network (``--detector ssd``) on real
footage: TUD-Stadtmitte (MOTChallenge 2015, ``../shared/data/mot15``; skipped where that
folder is absent).

The thresholds sit a little below what was measured (docs/tracking.md, 16 Dec and
again 24 Dec with merges off: MOTA 0.798, IDF1 0.733, precision 0.958, recall 0.845, 11
ID switches, 9 track ids for 10 people): they catch a tracker that stops finding people
or starts tracking clutter.
"""

from __future__ import annotations

from pathlib import Path

import pytest

SEQUENCE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mot15" \
    / "TUD-Stadtmitte"


@pytest.fixture(scope="module")
def stadtmitte():
    if not (SEQUENCE / "seqinfo.ini").is_file():
        pytest.skip(f"real footage absent: {SEQUENCE.resolve()} (MOTChallenge TUD-Stadtmitte, "
                    f"../shared/data/mot15 from the project root)")
    from stare.cli.track import track_clip
    from stare.evaluation.mot import summarize
    from stare.vision.tracking import LiveTrackerConfig

    run = track_clip(SEQUENCE, preview_scale=1.0,
                     config=LiveTrackerConfig.for_detector("ssd", preview_scale=1.0))
    return run, summarize({"seq": run["accumulator"]}, overall=False)["seq"]


def test_most_people_are_found_with_few_false_boxes(stadtmitte):
    run, scores = stadtmitte
    assert scores.frames == 179 and scores.unique_objects == 10
    assert scores.recall >= 0.80
    assert scores.precision >= 0.93
    assert scores.mota >= 0.76


def test_few_false_or_broken_tracks(stadtmitte):
    run, scores = stadtmitte
    assert scores.idf1 >= 0.70
    # 10 people: a tracker that breaks each person into many ids, or tracks static
    # clutter (shop windows, posters, parked bicycles), makes far more
    assert run["track_ids"] <= 12
    assert scores.id_switches <= 14
