"""Frame sources (stare.vision.video, stare.vision.live): files, directories, generators, cameras,
read-ahead, pacing."""

from __future__ import annotations

import logging
import socket
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from stare.vision.live import CameraSource, Prefetch
from stare.vision.sources import open_source
from stare.vision.video import (
    DirectorySource,
    GeneratorSource,
    Pacer,
    SourceError,
    SourceTimeout,
    VideoFileSource,
    step_of,
)

W, H = 64, 48


def _frame(i: int) -> np.ndarray:
    image = np.full((H, W, 3), (i * 20) % 250, np.uint8)
    cv2.putText(image, str(i), (5, 40), cv2.FONT_HERSHEY_SIMPLEX, 1, (255, 255, 255), 2)
    return image


def _brightness(image: np.ndarray) -> int:
    """The background level, which encodes the frame number (see `_frame`)."""
    return int(np.median(image[:, :, 0]))


def _write_video(path: Path, n: int, fourcc: str = "MJPG") -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30, (W, H))
    for i in range(n):
        writer.write(_frame(i))
    writer.release()
    return path


def _corrupt_jpeg_frame(path: Path, which: int) -> None:
    """Zero the JPEG data of frame ``which`` of an MJPG file (the container stays valid)."""
    data = bytearray(path.read_bytes())
    starts = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]
    start, end = starts[which], starts[which + 1]
    data[start : end - 8] = bytes(end - 8 - start)
    path.write_bytes(bytes(data))


def test_video_file_frames_in_order_then_end(tmp_path):
    with open_source(_write_video(tmp_path / "clip.avi", 5)) as source:
        assert isinstance(source, VideoFileSource)
        assert source.fps == pytest.approx(30)
        frames = list(source)
        assert [f.index for f in frames] == [0, 1, 2, 3, 4]
        assert [abs(_brightness(f.image) - 20 * f.index) <= 3 for f in frames] == [True] * 5
        assert frames[0].size_wh == (W, H)
        assert source.read() is None and source.read() is None


def test_mp4_file(tmp_path):
    source = open_source(_write_video(tmp_path / "clip.mp4", 4, "mp4v"))
    try:
        assert [f.image.shape for f in source] == [(H, W, 3)] * 4
    finally:
        source.close()
        source.close()  # idempotent


def test_decoding_threads_give_the_same_frames_and_survive_a_rewind(tmp_path):
    path = _write_video(tmp_path / "clip.mp4", 6, "mp4v")
    with VideoFileSource(path) as default:
        expected = [f.image for f in default]
    for threads in (1, 2, 0):
        with open_source(path, loop=True, decode_threads=threads) as source:
            got = [source.read() for _ in range(12)]
        assert [f.index for f in got] == list(range(12))
        for f in got:
            assert np.array_equal(f.image, expected[f.index % 6])
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads must be None or an integer"):
            VideoFileSource(path, threads=bad)


def test_corrupt_frame_in_a_video_is_skipped_and_keeps_its_index(tmp_path, caplog):
    path = _write_video(tmp_path / "clip.avi", 8)
    _corrupt_jpeg_frame(path, 3)
    with caplog.at_level(logging.WARNING, "stare.vision.video"), open_source(path) as source:
        frames = list(source)
    assert [f.index for f in frames] == [0, 1, 2, 4, 5, 6, 7]
    assert abs(_brightness(frames[3].image) - 80) <= 3  # frame 4's content at index 4
    assert source.skipped == 1
    assert "skipped frame 3" in caplog.text and "clip.avi" in caplog.text


def test_directory_sorted_with_a_corrupt_and_a_mismatched_frame_skipped(tmp_path, caplog):
    for i in (0, 1, 2, 4):
        cv2.imwrite(str(tmp_path / f"f{i:03d}.png"), _frame(i))
    (tmp_path / "f003.png").write_bytes(b"not a png at all")
    cv2.imwrite(str(tmp_path / "f005.jpg"), np.zeros((10, 10, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "f006.jpg"), _frame(6))
    (tmp_path / "notes.txt").write_text("ignored")
    with caplog.at_level(logging.WARNING, "stare.vision.video"):
        source = open_source(tmp_path, fps=12.5)
        assert isinstance(source, DirectorySource) and source.fps == 12.5
        frames = list(source)
    assert [f.index for f in frames] == [0, 1, 2, 4, 6]
    assert source.skipped == 2
    assert "f003.png cannot be decoded" in caplog.text
    assert "f005.jpg is 10x10, not 64x48" in caplog.text


def test_loop_keeps_counting_the_step_clock(tmp_path):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{i}.png"), _frame(i))
    source = open_source(tmp_path, loop=True)
    frames = [source.read() for _ in range(7)]
    assert [f.index for f in frames] == list(range(7))
    assert [abs(_brightness(f.image) - 20 * (f.index % 3)) <= 3 for f in frames] == [True] * 7
    assert source.loops == 2
    video = open_source(_write_video(tmp_path / "v.avi", 2), loop=True)
    assert [video.read().index for _ in range(5)] == [0, 1, 2, 3, 4]


def test_missing_and_unreadable_sources_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.mp4"):
        open_source(tmp_path / "nowhere.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 1000)
    with pytest.raises(SourceError, match="cannot open video file .*bad.mp4"):
        open_source(bad)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SourceError, match="has no .png"):
        open_source(tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match="frame directory"):
        DirectorySource(tmp_path / "nodir")


def test_a_camera_that_cannot_be_opened_is_a_clear_error():
    class Closed:
        def isOpened(self):  # noqa: N802 - cv2's name
            return False

        def release(self):
            pass

    with pytest.raises(SourceError, match="cannot open camera device 7"):
        CameraSource(7, open_capture=lambda _: Closed())
    with pytest.raises(SourceError, match="cannot loop"):
        open_source(0, loop=True)


class _StallingCapture:
    """A capture that delivers ``n`` frames, then blocks in read() until released."""

    def __init__(self, n: int):
        self.n = n
        self.released = threading.Event()

    def isOpened(self):  # noqa: N802 - cv2's name
        return True

    def get(self, _prop):
        return 25.0

    def read(self):
        if self.n > 0:
            self.n -= 1
            return True, _frame(self.n)
        self.released.wait()
        return False, None

    def release(self):
        self.released.set()


def test_a_camera_that_stops_delivering_times_out_instead_of_hanging():
    capture = _StallingCapture(3)
    source = CameraSource("rtsp://cam.invalid/stream", timeout_s=0.3, buffer=8,
                          open_capture=lambda _: capture)
    try:
        assert source.fps == 25.0
        got = [source.read() for _ in range(3)]
        assert [f.index for f in got] == [0, 1, 2]
        started = time.monotonic()
        with pytest.raises(SourceTimeout, match="stream 'rtsp://cam.invalid/stream' delivered "
                                                "no frame for 0.3 s"):
            source.read()
        assert time.monotonic() - started < 2.0
    finally:
        source.close()
    assert capture.released.is_set()


def test_a_stream_that_never_answers_fails_within_its_timeout():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    url = f"http://127.0.0.1:{server.getsockname()[1]}/stream.mjpg"
    try:
        started = time.monotonic()
        with pytest.raises(SourceError, match="cannot open stream .*no answer within 0.5 s"):
            open_source(url, timeout_s=0.5)
        assert time.monotonic() - started < 5.0
    finally:
        server.close()


def test_camera_source_on_a_real_capture_reaches_the_end(tmp_path):
    path = _write_video(tmp_path / "clip.avi", 4)
    # A buffer for every frame and the end: with the default 2 the reader thread may drop
    # the oldest frames (as it should for a live camera) before the test reads them.
    source = CameraSource(str(path), timeout_s=5.0, buffer=8)
    try:
        frames = list(source)
    finally:
        source.close()
    assert [f.index for f in frames] == [0, 1, 2, 3]


def test_generator_source_and_bad_items():
    items = [_frame(0), np.zeros((4, 4), np.uint8), _frame(2)]
    source = GeneratorSource(items, fps=10, name="synth")
    assert [f.index for f in source] == [0, 2]
    assert source.skipped == 1
    looping = GeneratorSource(lambda: iter([_frame(0), _frame(1)]), loop=True)
    assert [looping.read().index for _ in range(5)] == [0, 1, 2, 3, 4]
    with pytest.raises(SourceError, match="factory"):
        GeneratorSource(iter(items), loop=True)


def test_prefetch_hands_out_the_same_frames_and_raises_the_source_error(tmp_path):
    path = _write_video(tmp_path / "clip.avi", 6)
    _corrupt_jpeg_frame(path, 2)
    with Prefetch(open_source(path), depth=2) as ahead:
        assert (ahead.name, ahead.fps) == (str(path), pytest.approx(30))
        frames = list(iter(ahead.read, None))
        assert ahead.read() is None
        assert (ahead.skipped, ahead.next_index) == (1, 6)
    assert [f.index for f in frames] == [0, 1, 3, 4, 5]

    def broken():
        yield _frame(0)
        raise OSError("the generator broke")

    ahead = Prefetch(GeneratorSource(broken()))
    try:
        assert ahead.read().index == 0 and ahead.next_index == 1
        with pytest.raises(OSError, match="the generator broke"):
            ahead.read()
        assert ahead.read() is None
    finally:
        ahead.close()


def test_pacer_realtime_and_max():
    now = [100.0]
    pacer = Pacer(10.0, "realtime", clock=lambda: now[0])
    assert pacer.delay(0) == 0.0
    now[0] = 100.05
    assert pacer.delay(1) == pytest.approx(0.05)
    now[0] = 105.0  # a stall: no rush through the backlog
    assert pacer.delay(2) == 0.0
    assert pacer.delay(3) == pytest.approx(0.1)
    assert Pacer(10.0, "max").delay(50) == 0.0
    with pytest.raises(ValueError, match="rate must be one of realtime, max"):
        Pacer(10.0, "fast")


def test_step_of():
    assert [step_of(i, 15) for i in (0, 14, 15, 29, 30)] == [0, 0, 1, 1, 2]
    with pytest.raises(ValueError, match="step_frames"):
        step_of(3, 0)
