"""Frame sources behind one interface: video files, cameras and streams, frame directories,
and generated scenes.

`stare.vision.sources.open_source` picks the source for a spec: a camera device index (``0``), an
``rtsp://``/``http(s)://`` URL, a directory of ``.png``/``.jpg`` frames (sorted by name),
or a video file. `GeneratorSource` wraps any iterator of frames (the scene generator's
``render_frames``). Every source is read with `FrameSource.read`, one `Frame` per call and
``None`` at the end of the stream (and on every call after it); sources are context
managers and `FrameSource.close` is idempotent.

The step clock is the frame index: it counts every frame position of the stream, so a
frame that cannot be decoded is skipped (logged, counted in ``skipped``) but still takes
its index, and a looping source (``loop=True``) keeps counting across rewinds. Step ``t``
of a source with ``step_frames`` frames per step is frames
``[t * step_frames, (t + 1) * step_frames)`` (`step_of`).

Errors: a missing source raises FileNotFoundError naming it, an unreadable one
`SourceError`; a camera or stream that stops delivering raises `SourceTimeout` after
``timeout_s`` instead of blocking (`stare.vision.live.CameraSource` reads on a daemon
thread, so a capture that is stuck inside OpenCV cannot hang the caller).
`stare.vision.live.Prefetch` decodes any source ahead on a thread.

`Pacer` paces file playback at the source's frame rate (``rate="realtime"``) or not at all
(``"max"``): it only computes how long to wait, the caller does the waiting.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

__all__ = [
    "DirectorySource", "Frame", "FrameSource", "GeneratorSource", "Pacer", "SourceError",
    "SourceTimeout", "VideoFileSource", "step_of",
]

log = logging.getLogger("stare.vision.video")

FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")
RATES = ("realtime", "max")
#: A file whose reads keep failing this many times in a row has ended (or is unreadable).
_MAX_CONSECUTIVE_FAILURES = 25

class SourceError(RuntimeError):
    """A source that cannot be opened or read; the message names it."""


class SourceTimeout(SourceError):
    """A live source delivered no frame within its timeout."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame: ``index`` on the step clock (from 0), BGR uint8 pixels (H, W, 3)."""

    index: int
    image: np.ndarray

    @property
    def size_wh(self) -> tuple[int, int]:
        return (self.image.shape[1], self.image.shape[0])


def step_of(frame_index: int, step_frames: int) -> int:
    """The step a frame belongs to."""
    if step_frames < 1:
        raise ValueError(f"step_frames must be >= 1, got {step_frames}")
    return frame_index // step_frames


class FrameSource:
    """Base of every source: `read` frames until ``None``.

    Subclasses implement ``_next() -> np.ndarray | None | SKIP`` (one stream position) and,
    if they can loop, ``_rewind() -> bool``. ``name`` identifies the source in messages;
    ``fps`` is its nominal frame rate (used for pacing).
    """

    SKIP: Any = object()

    def __init__(self, name: str, fps: float, *, loop: bool = False) -> None:
        if not (math.isfinite(fps) and fps > 0):
            raise SourceError(f"{name}: frame rate must be > 0, got {fps!r}")
        self.name = name
        self.fps = float(fps)
        self.loop = loop
        self.skipped = 0
        self.loops = 0
        self._index = 0
        self._ended = False
        self._closed = False

    def read(self) -> Frame | None:
        """The next frame, or ``None`` at the end of the stream."""
        if self._closed:
            raise SourceError(f"{self.name}: read after close")
        rewound_empty = False
        while not self._ended:
            image = self._next()
            if image is None:
                if self.loop and not rewound_empty and self._rewind():
                    self.loops += 1
                    rewound_empty = True  # a rewind that yields nothing twice: stop
                    continue
                self._ended = True
                break
            index = self._index
            self._index += 1
            if image is FrameSource.SKIP:
                self.skipped += 1
                continue
            rewound_empty = False
            return Frame(index, image)
        return None

    def __iter__(self) -> Iterator[Frame]:
        while (frame := self.read()) is not None:
            yield frame

    @property
    def next_index(self) -> int:
        """Index the next frame would have (= frames so far, skipped ones included)."""
        return self._index

    def _next(self) -> Any:
        raise NotImplementedError

    def _rewind(self) -> bool:
        raise SourceError(f"{self.name}: this source cannot loop")

    def close(self) -> None:
        self._closed = True
        self._release()

    def _release(self) -> None:
        pass

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _skip(name: str, position: int, why: str) -> Any:
    log.warning("%s: skipped frame %d: %s", name, position, why)
    return FrameSource.SKIP


class VideoFileSource(FrameSource):
    """A video file decoded by OpenCV. A read that fails before the file's frame count is a
    corrupt frame (skipped); after it, or after many failures in a row, the end.

    ``threads``: FFmpeg's decoding threads (None or 0: OpenCV's default, one per CPU). On
    the generated 1280x720 clips one thread decodes nearly as fast for less CPU time
    (`stare bench frontend`, ``decode/1``), which a front end sharing a small machine
    with its tracker needs more.
    """

    def __init__(self, path: str | Path, *, loop: bool = False, fps: float | None = None,
                 threads: int | None = None):
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"video file {str(path)!r} does not exist")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int)
                                    or threads < 0):
            raise ValueError(f"threads must be None or an integer >= 0, got {threads!r}")
        self.path = path
        self._threads = threads
        self._cap = self._open()
        if not self._cap.isOpened():
            self._cap.release()
            raise SourceError(f"cannot open video file {str(path)!r}: OpenCV cannot decode it")
        native = self._cap.get(cv2.CAP_PROP_FPS)
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self._position = 0
        super().__init__(str(path), fps or (native if native > 0 else 30.0), loop=loop)

    def _next(self) -> Any:
        failures = 0
        while True:
            ok, image = self._cap.read()
            position = self._position
            self._position += 1
            if ok and image is not None:
                return image
            failures += 1
            if position >= self.frame_count or failures >= _MAX_CONSECUTIVE_FAILURES:
                return None
            if failures == 1:
                return _skip(self.name, position, "cannot be decoded")

    def _open(self) -> cv2.VideoCapture:
        if self._threads is None:
            return cv2.VideoCapture(str(self.path))
        return cv2.VideoCapture(str(self.path), cv2.CAP_ANY,
                                [cv2.CAP_PROP_N_THREADS, self._threads])

    def _rewind(self) -> bool:
        self._cap.release()
        self._cap = self._open()
        self._position = 0
        return self._cap.isOpened()

    def _release(self) -> None:
        self._cap.release()


class DirectorySource(FrameSource):
    """The ``.png``/``.jpg`` files of a directory, sorted by name, at ``fps``. A file that
    does not decode, or whose size differs from the first frame's, is skipped."""

    def __init__(self, directory: str | Path, *, fps: float = 30.0, loop: bool = False):
        directory = Path(directory)
        if not directory.is_dir():
            raise FileNotFoundError(f"frame directory {str(directory)!r} does not exist")
        self.files = sorted(p for p in directory.iterdir()
                            if p.suffix.lower() in FRAME_SUFFIXES and p.is_file())
        if not self.files:
            raise SourceError(f"frame directory {str(directory)!r} has no "
                              f"{'/'.join(FRAME_SUFFIXES)} files")
        self._position = 0
        self._size: tuple[int, ...] | None = None
        super().__init__(str(directory), fps, loop=loop)

    def _next(self) -> Any:
        if self._position >= len(self.files):
            return None
        path = self.files[self._position]
        self._position += 1
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            return _skip(self.name, self._position - 1, f"{path.name} cannot be decoded")
        if self._size is None:
            self._size = image.shape
        elif image.shape != self._size:
            return _skip(self.name, self._position - 1, f"{path.name} is "
                         f"{image.shape[1]}x{image.shape[0]}, not {self._size[1]}x{self._size[0]}")
        return image

    def _rewind(self) -> bool:
        self._position = 0
        return True


class GeneratorSource(FrameSource):
    """Frames from an iterable of BGR uint8 arrays (e.g. ``stare.synth.render_frames``).
    ``factory`` (called again on rewind) makes looping possible."""

    def __init__(self, frames: Iterable[np.ndarray] | Callable[[], Iterable[np.ndarray]], *,
                 fps: float = 30.0, name: str = "generator", loop: bool = False):
        self._factory = frames if callable(frames) else None
        if loop and self._factory is None:
            raise SourceError(f"{name}: looping needs a factory of frame iterators")
        self._frames = iter(self._factory() if self._factory else frames)
        super().__init__(name, fps, loop=loop)

    def _next(self) -> Any:
        image = next(self._frames, None)
        if image is None:
            return None
        if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3
                and image.dtype == np.uint8):
            return _skip(self.name, self._index, "not an H x W x 3 uint8 array")
        return image

    def _rewind(self) -> bool:
        if self._factory is None:
            return False
        self._frames = iter(self._factory())
        return True


class Pacer:
    """How long to wait before frame ``index`` so playback runs at ``fps`` (``rate``
    ``"realtime"``) or as fast as possible (``"max"``: always 0). The schedule starts at the
    first frame asked for; after a stall it resumes from the late frame instead of
    rushing through the backlog."""

    def __init__(self, fps: float, rate: str = "realtime",
                 clock: Callable[[], float] = time.monotonic) -> None:
        if rate not in RATES:
            raise ValueError(f"rate must be one of {', '.join(RATES)}, got {rate!r}")
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be > 0, got {fps!r}")
        self.fps = float(fps)
        self.rate = rate
        self._clock = clock
        self._origin: tuple[float, int] | None = None

    def delay(self, index: int) -> float:
        """Seconds to wait before showing frame ``index`` (>= 0)."""
        if self.rate == "max":
            return 0.0
        now = self._clock()
        if self._origin is None:
            self._origin = (now, index)
        start, first = self._origin
        due = start + (index - first) / self.fps
        if now - due > 1.0:  # more than a second behind: restart the schedule here
            self._origin = (now, index)
            return 0.0
        return max(0.0, due - now)
