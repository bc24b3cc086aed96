"""`open_source`: the frame source a name stands for (a camera index, a stream URL, a frame
directory or a video file; see `stare.vision.video`).

Apart from `stare.vision.video` because cameras (`stare.vision.live`) build on its types.
"""

from __future__ import annotations

import re
from pathlib import Path

from stare.vision.live import CameraSource
from stare.vision.video import DirectorySource, FrameSource, SourceError, VideoFileSource

__all__ = ["open_source"]

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


def open_source(spec: str | int | Path, *, loop: bool = False, fps: float | None = None,
                timeout_s: float = 5.0, decode_threads: int | None = None) -> FrameSource:
    """The source named by ``spec`` (see the module docstring); ``fps`` overrides the
    source's own rate (the default for directories is 30); ``decode_threads``: video
    files' `VideoFileSource` ``threads``."""
    if isinstance(spec, bool):
        raise TypeError(f"not a video source: {spec!r}")
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        if loop:
            raise SourceError(f"camera device {spec} cannot loop")
        return CameraSource(int(spec), timeout_s=timeout_s, fps=fps)
    text = str(spec)
    if _URL.match(text) and not text.startswith("file://"):
        if loop:
            raise SourceError(f"stream {text!r} cannot loop")
        return CameraSource(text, timeout_s=timeout_s, fps=fps)
    path = Path(text.removeprefix("file://"))
    if path.is_dir():
        return DirectorySource(path, fps=fps or 30.0, loop=loop)
    if path.exists():
        return VideoFileSource(path, loop=loop, fps=fps, threads=decode_threads)
    raise FileNotFoundError(f"video source {text!r} does not exist (expected a video file, "
                            "a frame directory, a camera index or an rtsp/http URL)")
