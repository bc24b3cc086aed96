"""The viewer draws each step's boxes over the preview they were tracked on
(`ViewerLog`): once tracks flow, a step's last preview is held until the step's tracks
and logged with them; newer previews never sit under older boxes."""

from __future__ import annotations

import pytest

from stare.schemas.messages import Image, StepTracks, TrackBox
from stare.services import viewer_log
from stare.services.viewer_log import CAMERA, PREVIEW, ViewerLog


class FakeRecording:
    """What `ViewerLog` logs, as (step, path, what): previews by their frame index."""

    def __init__(self) -> None:
        self.step = None
        self.logged: list[tuple[int, str, object]] = []

    def set_time(self, timeline, *, sequence):
        self.step = sequence

    def log(self, path, archetype, **kwargs):
        self.logged.append((self.step, path, archetype))


def _preview(step: int, frame: int) -> Image:
    return Image(camera_id="c", step=step, t_ns=0, frame_index=frame,
                 region_xywh_px=(0.0, 0.0, 4.0, 2.0), width_px=4, height_px=2,
                 encoding="mono8", data=bytes(8))


def _tracks(step: int) -> StepTracks:
    return StepTracks(camera_id="c", step=step, t_ns=0, frame_start=15 * step,
                      frame_end=15 * step + 15,
                      tracks=[TrackBox(track_id=1, bbox_xywh_px=(0.0, 0.0, 1.0, 1.0))])


@pytest.fixture()
def viewer(monkeypatch):
    monkeypatch.setattr(viewer_log, "image_archetype", lambda msg: ("frame", msg.frame_index))
    rec = FakeRecording()
    return ViewerLog(rec), rec


def _camera(rec: FakeRecording) -> list[tuple[int, object]]:
    return [(step, what if path == PREVIEW else "boxes") for step, path, what in rec.logged
            if path == CAMERA or (path == PREVIEW and isinstance(what, tuple))]


def test_each_steps_boxes_come_with_the_preview_they_were_tracked_on(viewer):
    log, rec = viewer
    for frame in (0, 2, 14):  # before any tracks: shown as they come
        log.on_image(_preview(0, frame))
    log.on_tracks(_tracks(0))
    for frame in (16, 18, 28):  # step 1: held back ...
        log.on_image(_preview(1, frame))
    log.on_image(_preview(2, 30))  # ... and the next step's first, too
    assert _camera(rec)[-1] == (0, "boxes")
    log.on_tracks(_tracks(1))  # ... until its tracks: its last preview, then its boxes
    log.on_image(_preview(1, 29))  # late: after its step's boxes, never shown
    log.on_tracks(_tracks(2))
    assert _camera(rec) == [(0, ("frame", 0)), (0, ("frame", 2)), (0, ("frame", 14)),
                            (0, "boxes"), (1, ("frame", 28)), (1, "boxes"),
                            (2, ("frame", 30)), (2, "boxes")]
    assert log.previews_skipped == 1


def test_a_stalled_tracker_does_not_grow_the_held_previews(viewer):
    log, _ = viewer
    log.on_tracks(_tracks(0))
    for step in range(1, 40):
        log.on_image(_preview(step, 15 * step))
    assert sorted(log.held) == list(range(40 - viewer_log.HELD_STEPS, 40))
