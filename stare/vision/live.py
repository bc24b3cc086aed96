"""Frame sources that read on a thread: live cameras and streams, and read-ahead.

`CameraSource` reads a camera device or stream URL on a daemon thread, so that a capture
stuck inside OpenCV cannot hang the caller (`SourceTimeout` instead); `Prefetch` decodes
any `stare.vision.video.FrameSource` ahead on a thread (OpenCV releases the GIL while it
decodes, so the next frame is decoded while the caller works on the current one).
`stare.vision.video.open_source` returns a `CameraSource` for camera indices and URLs.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from stare.vision.video import Frame, FrameSource, SourceError, SourceTimeout

__all__ = ["CameraSource", "Prefetch"]

log = logging.getLogger("stare.vision.video")


class CameraSource(FrameSource):
    """A camera device index or stream URL through ``cv2.VideoCapture``.

    A daemon thread reads the capture into a queue of ``buffer`` frames (the oldest are
    dropped when the consumer is slower: a live camera does not wait, and the dropped
    frames still take their index). `read` raises `SourceTimeout` when no frame came for
    ``timeout_s``; a capture that reports its end is the end of the stream.
    ``open_capture`` makes the capture (tests pass fakes).
    """

    def __init__(self, source: int | str, *, timeout_s: float = 5.0, fps: float | None = None,
                 buffer: int = 2, open_capture: Callable[[int | str], Any] | None = None):
        what = f"camera device {source}" if isinstance(source, int) else f"stream {source!r}"
        if not timeout_s > 0:
            raise SourceError(f"{what}: timeout_s must be > 0, got {timeout_s!r}")
        self.timeout_s = float(timeout_s)
        self._cap = (open_capture or self._open)(source)
        if not self._cap.isOpened():
            self._cap.release()
            raise SourceError(f"cannot open {what}: no such device, unreachable, or no "
                              f"answer within {self.timeout_s:g} s")
        native = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        super().__init__(what, fps or (native if 0 < native < 1000 else 30.0))
        self._queue: queue.Queue[tuple[int, np.ndarray | None]] = queue.Queue(max(1, buffer))
        self._stop = threading.Event()
        self._captured = 0
        self._thread = threading.Thread(target=self._pump, name=f"capture {what}", daemon=True)
        self._thread.start()

    def _open(self, source: int | str) -> Any:
        if isinstance(source, int):
            return cv2.VideoCapture(source)
        # FFmpeg's own timeouts, so that opening an unresponsive stream gives up too
        ms = max(1, round(self.timeout_s * 1000))
        return cv2.VideoCapture(source, cv2.CAP_FFMPEG, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms,
                                                         cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms])

    def _pump(self) -> None:
        while not self._stop.is_set():
            try:
                ok, image = self._cap.read()
            except cv2.error as exc:
                log.warning("%s: read failed: %s", self.name, exc)
                ok, image = False, None
            item = (self._captured, image if ok else None)
            self._captured += 1
            while True:
                try:
                    self._queue.put_nowait(item)
                    break
                except queue.Full:
                    try:
                        self._queue.get_nowait()  # drop the oldest: live sources do not wait
                    except queue.Empty:
                        pass
            if not ok:
                return

    def _next(self) -> Any:
        try:
            position, image = self._queue.get(timeout=self.timeout_s)
        except queue.Empty:
            raise SourceTimeout(f"{self.name} delivered no frame for {self.timeout_s:g} s "
                                "(disconnected or stalled?)") from None
        self._index = position  # frames dropped by the queue still take their index
        return image

    def _release(self) -> None:
        self._stop.set()
        self._thread.join(timeout=0.5)  # a read stuck inside OpenCV stays on its daemon
        self._cap.release()


class Prefetch:
    """Reads ``source`` on a daemon thread, up to ``depth`` frames ahead; the same `read`
    (an error of the source is raised by the `read` that reaches it), ``name``, ``fps``,
    ``skipped``, ``loops`` and ``next_index`` (of the frames handed out) as ``source``.
    `close` closes the source."""

    def __init__(self, source: FrameSource, depth: int = 4) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self.source = source
        self.name, self.fps = source.name, source.fps
        self._queue: queue.Queue[Frame | None | BaseException] = queue.Queue(depth)
        self._stop = threading.Event()
        self._done = False
        self._next_index = 0
        self._thread = threading.Thread(target=self._pump, name=f"prefetch {source.name}",
                                        daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while not self._stop.is_set():
            try:
                item: Frame | None | BaseException = self.source.read()
            except BaseException as exc:  # handed to the reader
                item = exc
            while not self._stop.is_set():
                try:
                    self._queue.put(item, timeout=0.05)
                    break
                except queue.Full:
                    continue
            if not isinstance(item, Frame):
                return

    def read(self) -> Frame | None:
        if self._done:
            return None
        item = self._queue.get()
        if isinstance(item, BaseException):
            self._done = True
            raise item
        if item is None:
            self._done = True
            self._next_index = self.source.next_index
            return None
        self._next_index = item.index + 1
        return item

    @property
    def skipped(self) -> int:
        return self.source.skipped

    @property
    def loops(self) -> int:
        return self.source.loops

    @property
    def next_index(self) -> int:
        return self._next_index

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.source.close()

    def __enter__(self) -> Prefetch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
