"""The ePTZ cropper's state (stare.loop.cropper.Cropper), driven without Zenoh."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stare.loop.cropper import Cropper
from stare.schemas import codec, keys
from stare.schemas.messages import AttentionDecision, Image, StepTracks, TrackBox
from stare.services.eptz import EptzConfig

CAM = "cam0"
W, H = 640, 360


class Sink:
    def __init__(self) -> None:
        self.sent: list[tuple[str, Image]] = []
        self.counts: dict[str, float] = {}

    def publish(self, key: str, msg: Image) -> None:
        codec.validate(msg)
        self.sent.append((key, msg))

    def count(self, name: str, n: float = 1) -> None:
        self.counts[name] = self.counts.get(name, 0) + n


def _cropper(**config) -> tuple[Cropper, Sink]:
    sink = Sink()
    return Cropper(EptzConfig(**config), sink.publish, sink.count), sink


def _frame(index: int, boxes=(), encoding: str = "bgr8") -> Image:
    image = np.zeros((H, W, 3), np.uint8)
    for x, y, w, h in boxes:
        image[y : y + h, x : x + w] = 255
    data = image.tobytes()
    if encoding == "jpeg":
        data = cv2.imencode(".jpg", image)[1].tobytes()
    return Image(camera_id=CAM, step=index // 15, t_ns=1, frame_index=index,
                 region_xywh_px=(0, 0, W, H), width_px=W, height_px=H, encoding=encoding,
                 data=data, zoom=1.0)


def _tracks(step: int, boxes: dict[int, tuple], std: float = 0.0, ended=()) -> StepTracks:
    return StepTracks(camera_id=CAM, step=step, t_ns=1, frame_start=15 * step,
                      frame_end=15 * step + 15, ended_track_ids=list(ended),
                      tracks=[TrackBox(track_id=i, bbox_xywh_px=b, position_std_px=std)
                              for i, b in boxes.items()])


def _decision(step: int, chosen) -> AttentionDecision:
    return AttentionDecision(camera_id=CAM, step=step, t_ns=1, policy="test",
                             budget=max(1, len(chosen)), chosen_track_ids=list(chosen))


def test_only_the_chosen_track_is_cropped_every_kth_frame():
    cropper, sink = _cropper(crop_every=5)
    for i in range(15):
        cropper.on_frame(_frame(i, [(100, 100, 30, 80), (400, 150, 30, 80)]))
    assert len(cropper.frames) == 3  # only frames 0, 5, 10 are kept
    cropper.on_tracks(_tracks(0, {1: (100, 100, 30, 80), 2: (400, 150, 30, 80)}))
    assert sink.sent == []  # no decision yet
    cropper.on_decision(_decision(0, [2]))
    assert [(k, m.frame_index) for k, m in sink.sent] == [
        (keys.crops(CAM, 2), 0), (keys.crops(CAM, 2), 5), (keys.crops(CAM, 2), 10)]
    crop = sink.sent[0][1]
    assert (crop.track_id, crop.width_px, crop.height_px, crop.encoding) == (2, 128, 128, "jpeg")
    x, y, w, h = crop.region_xywh_px
    assert x <= 400 and x + w >= 430 and y <= 150 and y + h >= 230
    assert crop.zoom == pytest.approx(128 / h)
    pixels = cv2.imdecode(np.frombuffer(crop.data, np.uint8), cv2.IMREAD_COLOR)
    assert pixels[64, 64].min() > 200  # the person is in the middle
    assert cropper.frames == {} and sink.counts["windows"] == 2


def test_decision_first_and_frames_after_it_are_cropped_on_arrival():
    cropper, sink = _cropper(crop_encoding="bgr8")
    cropper.on_frame(_frame(0))  # the frame size is known from here
    cropper.on_decision(_decision(0, [1]))
    cropper.on_tracks(_tracks(0, {1: (10, 10, 20, 40)}))
    assert [m.frame_index for _, m in sink.sent] == [0]
    cropper.on_frame(_frame(1))
    cropper.on_frame(_frame(20))  # the next step's: kept for later
    assert [m.frame_index for _, m in sink.sent] == [0, 1]
    assert len(sink.sent[1][1].data) == 128 * 128 * 3
    assert list(cropper.frames) == [20]


def test_unknown_chosen_tracks_late_and_evicted_frames_are_counted():
    cropper, sink = _cropper(max_buffer_frames=4)
    for i in range(30, 40):
        cropper.on_frame(_frame(i))
    assert list(cropper.frames) == [36, 37, 38, 39] and sink.counts["frames_evicted"] == 6
    cropper.on_tracks(_tracks(2, {5: (300, 100, 20, 50)}))
    cropper.on_decision(_decision(2, [5, 9]))
    assert sink.counts["chosen_unknown"] == 1
    assert [m.frame_index for _, m in sink.sent] == [36, 37, 38, 39]
    cropper.on_tracks(_tracks(3, {5: (300, 100, 20, 50)}))
    cropper.on_decision(_decision(3, []))
    cropper.on_frame(_frame(50))  # step 3: handled, nothing chosen: costs nothing
    cropper.on_frame(_frame(12))  # step 0: never decided, already past
    assert len(sink.sent) == 4 and sink.counts["frames_late"] == 1


def test_window_follows_the_person_between_steps():
    cropper, sink = _cropper(margin=0.0, std_gain=0.0)
    cropper.on_frame(_frame(14))
    cropper.on_tracks(_tracks(0, {1: (100, 100, 20, 150)}))
    cropper.on_decision(_decision(0, []))
    frames = [_frame(i) for i in range(15, 30)]
    for frame in frames:
        cropper.on_frame(frame)
    cropper.on_tracks(_tracks(1, {1: (240, 100, 20, 150)}))  # moved 140 px in 15 frames
    cropper.on_decision(_decision(1, [1]))
    centres = [m.region_xywh_px[0] + m.region_xywh_px[2] / 2 for _, m in sink.sent]
    assert centres[0] == pytest.approx(110 + 140 / 15, abs=1)  # frame 15: just after 14
    assert centres[-1] == pytest.approx(250, abs=1)  # frame 29: the step's box
    assert centres == sorted(centres)


def test_a_new_stream_resets_the_state():
    cropper, sink = _cropper()
    cropper.on_frame(_frame(0))
    cropper.on_tracks(_tracks(0, {1: (10, 10, 20, 40)}))
    cropper.on_decision(_decision(0, [1]))
    cropper.on_tracks(_tracks(1, {1: (10, 10, 20, 40)}))
    cropper.on_frame(_frame(16))
    cropper.on_tracks(_tracks(0, {1: (10, 10, 20, 40)}))  # step 0 again
    assert cropper.frames == {} and not cropper.active and not cropper.last_boxes


def test_unusable_frames_and_jpeg_frames():
    cropper, sink = _cropper()
    bad = Image(camera_id=CAM, step=0, t_ns=1, frame_index=0, region_xywh_px=(0, 0, W, H),
                width_px=W, height_px=H, encoding="jpeg", data=b"not a jpeg")
    cropper.on_frame(bad)
    assert sink.counts["frames_unusable"] == 1 and cropper.frames == {}
    cropper.on_frame(_frame(1, [(200, 100, 30, 60)], encoding="jpeg"))
    cropper.on_tracks(_tracks(0, {3: (200, 100, 30, 60)}))
    cropper.on_decision(_decision(0, [3]))
    assert [m.frame_index for _, m in sink.sent] == [1]


def test_rates_compare_the_crops_with_every_track_and_the_full_frame():
    cropper, sink = _cropper()
    for i in range(15):
        cropper.on_frame(_frame(i))
    boxes = {i: (40 * i, 100, 20, 50) for i in range(1, 5)}
    cropper.on_tracks(_tracks(0, boxes))
    cropper.on_decision(_decision(0, [2]))
    rates = cropper.rates()
    assert rates["crops"] == 15
    assert rates["bytes_vs_all_tracks"] == pytest.approx(0.25)
    sent = sum(len(m.data) for _, m in sink.sent)
    assert rates["bytes_vs_full_frame"] == pytest.approx(sent / (15 * W * H * 3))
    assert rates["all_tracks_bytes_per_s"] == pytest.approx(4 * rates["crop_bytes_per_s"])


def test_crop_size_setting():
    assert EptzConfig(crop_size="96x64").out_size_wh == (96, 64)
    cropper, sink = _cropper(crop_size="96x64")
    cropper.on_frame(_frame(0))
    cropper.on_tracks(_tracks(0, {1: (10, 10, 20, 40)}))
    cropper.on_decision(_decision(0, [1]))
    assert (sink.sent[0][1].width_px, sink.sent[0][1].height_px) == (96, 64)
