"""stare.services.tracker: preview Images of a moving-rectangle video through a real router to
the tracker process; StepTracks come back with stable ids; bad payloads are counted."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh_fixtures
from test_tracking import RECTANGLES, moving_rectangles, write_rectangles_clip
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import BeliefsDone, Image, ServiceStats, StepTracks

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

STEP = 10
N_FRAMES = 100


def _preview(camera: str, frame: np.ndarray, index: int, final: bool = False) -> Image:
    small = cv2.resize(frame, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    h, w = frame.shape[:2]
    return Image(camera_id=camera, step=index // STEP, t_ns=time.time_ns(), frame_index=index,
                 region_xywh_px=(0.0, 0.0, float(w), float(h)), width_px=small.shape[1],
                 height_px=small.shape[0], encoding="jpeg", data=jpeg.tobytes())


def _end(camera: str, n_frames: int) -> Image:
    return Image(camera_id=camera, step=(n_frames - 1) // STEP, t_ns=time.time_ns(),
                 frame_index=n_frames, region_xywh_px=(0.0, 0.0, 640.0, 360.0), width_px=1,
                 height_px=1, encoding="jpeg", data=b"", final=True)


class Collector:
    def __init__(self, session, key: str, type_) -> None:
        self.items: list = []
        self._lock = threading.Lock()
        self._type = type_
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        with self._lock:
            self.items.append(codec.decode(sample.payload, self._type))

    def snapshot(self) -> list:
        with self._lock:
            return list(self.items)

    def close(self) -> None:
        self._sub.undeclare()


#: Room for every preview of the longest clip here (N_FRAMES, a bad one and the end
#: marker): a tracker slowed down by load falls behind but drops nothing.
PREVIEW_QUEUE = 2 * N_FRAMES
#: Deadlines of conditions (start-up, the final step): generous, for a loaded machine.
START_S = 60.0
END_S = 60.0
EXIT_S = 30.0


def _start(router: str, log: Path, camera: str, *flags: str,
           lockstep: str = "--no-lockstep") -> subprocess.Popen:
    with log.open("w") as out:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(
            [sys.executable, "-m", "stare.services.tracker", "--connect", router, "--camera",
             camera, "--step-frames", str(STEP), lockstep, "--wait-for", "",
             "--stats-interval", "0.2", "--preview-queue", str(PREVIEW_QUEUE), *flags],
            cwd=ROOT, env=child_env(), stdout=out, stderr=subprocess.STDOUT)


def _preview_publisher(zsession, camera: str):
    """A publisher of previews as a service with ``lossless: [preview]`` declares it:
    reliable and blocking, so neither this process nor the router drops a preview when a
    loaded machine holds up their sending (a plain publisher drops under congestion, and
    every test here depends on the last frame and the end marker arriving)."""
    from stare.services.runtime.session import publisher_options

    key = keys.preview(camera)
    return zsession.declare_publisher(key, **publisher_options(key, ("preview",)))


def _wait_live(zsession, camera: str) -> None:
    live = keys.liveliness("tracker", f"tracker-{camera}")
    wait_for(lambda: list(zsession.liveliness().get(live, timeout=0.5)), START_S, "the tracker")


def _play(zsession, camera: str, tracks: Collector, frames, bad: bool = False) -> None:
    _wait_live(zsession, camera)
    pub = _preview_publisher(zsession, camera)
    try:
        for i, frame in enumerate(frames):
            if bad and i == 20:
                pub.put(b"\x93not msgpack")  # undecodable payload
                bogus = _preview(camera, frame, i)
                pub.put(codec.encode(Image(  # decodes as a message, not as a JPEG
                    camera_id=camera, step=bogus.step, t_ns=bogus.t_ns, frame_index=i,
                    region_xywh_px=bogus.region_xywh_px, width_px=bogus.width_px,
                    height_px=bogus.height_px, encoding="jpeg", data=b"garbage")))
                continue
            pub.put(codec.encode(_preview(camera, frame, i)))
        pub.put(codec.encode(_end(camera, len(frames))))
        wait_for(lambda: any(m.final for m in tracks.snapshot()), END_S, "the final StepTracks")
    finally:
        pub.undeclare()


def test_live_tracker_service_keeps_ids_and_counts_bad_payloads(router, zsession, tmp_path):
    camera = "trk1"
    frames = [f for f, _ in moving_rectangles(N_FRAMES)]
    tracks = Collector(zsession, keys.tracks(camera), StepTracks)
    stats = Collector(zsession, keys.stats("tracker", f"tracker-{camera}"), ServiceStats)
    # rectangles, not people: the blobs' boxes are the detections
    proc = _start(router, tmp_path / "tracker.log", camera, "--person-model", "none")
    try:
        _play(zsession, camera, tracks, frames, bad=True)
        assert proc.wait(EXIT_S) == 0
    finally:
        stop_process(proc)
        tracks.close()
        stats.close()
    log = (tmp_path / "tracker.log").read_text()
    steps = sorted(tracks.snapshot(), key=lambda m: m.step)
    assert [m.step for m in steps] == list(range(N_FRAMES // STEP)), log
    assert steps[-1].final and not any(m.final for m in steps[:-1])
    assert all(m.frame_start == m.step * STEP for m in steps)
    ids_per_step = [{t.track_id for t in m.tracks} for m in steps]
    assert ids_per_step[-1] == {1, 2}, ids_per_step
    # From the step both are reported until the end: the same two ids, through the crossing.
    first = next(i for i, ids in enumerate(ids_per_step) if ids == {1, 2})
    assert first <= 3 and all(ids == {1, 2} for ids in ids_per_step[first:]), ids_per_step
    assert not any(m.ended_track_ids for m in steps)
    # The boxes are in full-resolution pixels: rectangle 1 is 32 px wide, 80 tall.
    final_boxes = {t.track_id: t for t in steps[-1].tracks}
    assert all(60 < t.bbox_xywh_px[3] < 100 and t.position_std_px > 0
               for t in final_boxes.values())
    xs = sorted(t.bbox_xywh_px[0] for t in final_boxes.values())
    expected = sorted(x0 + vx * (N_FRAMES - 1) for _, x0, vx, _, _ in RECTANGLES)
    np.testing.assert_allclose(xs, expected, atol=8)
    last = wait_for(lambda: stats.snapshot(), 5, "tracker stats")[-1]
    assert last.decode_errors == 1 and last.extra.get("bad_images") == 1, last
    assert last.extra.get("frames") == N_FRAMES - 1


def test_groundtruth_mode_publishes_the_annotations_at_the_ingest_frames(
        router, zsession, tmp_path):
    camera = "trk2"
    write_rectangles_clip(tmp_path / "RECT_000", n_frames=40)
    frames = [f for f, _ in moving_rectangles(40)]
    tracks = Collector(zsession, keys.tracks(camera), StepTracks)
    proc = _start(router, tmp_path / "tracker.log", camera, "--tracking", "groundtruth",
                  "--annotations", str(tmp_path / "RECT_000"))
    try:
        _play(zsession, camera, tracks, frames)
        assert proc.wait(EXIT_S) == 0
    finally:
        stop_process(proc)
        tracks.close()
    steps = sorted(tracks.snapshot(), key=lambda m: m.step)
    assert [m.step for m in steps] == [0, 1, 2, 3] and steps[-1].final
    truth = dict(next(iter(t for i, (_, t) in enumerate(moving_rectangles(40)) if i == 39)))
    got = {t.track_id: t.bbox_xywh_px for t in steps[-1].tracks}
    assert got == {i: tuple(float(v) for v in b) for i, b in truth.items()}
    assert all(t.position_std_px == 0 for m in steps for t in m.tracks)


def test_lockstep_waits_for_beliefs_done_before_the_next_step(router, zsession, tmp_path):
    camera = "trk3"
    frames = [f for f, _ in moving_rectangles(30)]
    tracks = Collector(zsession, keys.tracks(camera), StepTracks)
    proc = _start(router, tmp_path / "tracker.log", camera, "--tracking", "groundtruth",
                  "--annotations", str(write_rectangles_clip(tmp_path / "R", 30))[:-4],
                  "--step-timeout", "60", lockstep="--lockstep")
    done = zsession.declare_publisher(keys.beliefs_done(camera))
    try:
        _wait_live(zsession, camera)
        pub = _preview_publisher(zsession, camera)
        try:
            for i, frame in enumerate(frames):  # every frame at once: 3 steps are complete
                pub.put(codec.encode(_preview(camera, frame, i)))
                time.sleep(0.005)
            pub.put(codec.encode(_end(camera, len(frames))))
        finally:
            pub.undeclare()
        for step in range(3):
            wait_for(lambda s=step: len(tracks.snapshot()) > s, END_S, f"StepTracks({step})")
            time.sleep(0.5)  # the next step must not come before its BeliefsDone
            assert [m.step for m in tracks.snapshot()] == list(range(step + 1))
            done.put(codec.encode(BeliefsDone(camera_id=camera, step=step, t_ns=time.time_ns())))
        assert proc.wait(EXIT_S) == 0
    finally:
        done.undeclare()
        stop_process(proc)
        tracks.close()
    assert [m.final for m in tracks.snapshot()] == [False, False, True]


def test_bad_settings_exit_2(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "stare.services.tracker", "--tracking", "groundtruth"], cwd=ROOT,
        env=child_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "--annotations" in result.stderr


@pytest.mark.parametrize("encoding", ["bgr8", "mono8"])
def test_decode_raw_previews(encoding):
    from stare.services.tracker import decode_preview

    channels = 3 if encoding == "bgr8" else 1
    pixels = np.arange(4 * 6 * channels, dtype=np.uint8).reshape(
        (4, 6, channels) if channels > 1 else (4, 6))
    msg = Image(camera_id="c", step=0, t_ns=0, frame_index=0, region_xywh_px=(0, 0, 12, 8),
                width_px=6, height_px=4, encoding=encoding, data=pixels.tobytes())
    np.testing.assert_array_equal(decode_preview(msg), pixels)


def test_a_missing_person_model_is_an_error_naming_it(router, tmp_path):
    proc = _start(router, tmp_path / "tracker.log", "trk9", "--person-model",
                  str(tmp_path / "no-model"))
    try:
        assert proc.wait(30) == 2
    finally:
        stop_process(proc)
    log = (tmp_path / "tracker.log").read_text()
    assert f"{tmp_path / 'no-model' / 'model.json'}: no such file" in log, log
