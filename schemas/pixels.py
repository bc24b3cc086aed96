"""Pixels on the wire: full frames, previews and crops (provisional: the frame, preview
and crop publishers refine these).

They follow the conventions of ``stare.schemas.messages``, which re-exports them.
"""

from __future__ import annotations

from typing import Annotated, Literal

from msgspec import Meta

from stare.schemas.header import Message
from stare.schemas.types import BBox, Count, Name, Step, TimeNs, TrackId

#: Encoded formats, or raw 8-bit pixels row-major with no padding.
ImageEncoding = Literal["jpeg", "png", "mono8", "rgb8", "bgr8"]
_RAW_CHANNELS = {"mono8": 1, "rgb8": 3, "bgr8": 3}


class Image(Message, kw_only=True):
    """A full frame, a preview, or a crop around ``track_id``.

    ``region_xywh_px`` is the part of the full frame shown (the whole frame for frames and
    previews), scaled to ``width_px`` x ``height_px``.

    ``zoom`` is output px per full-frame px, never above 1 (nothing is upsampled): the
    preview scale, 1 for full frames, the ePTZ window's zoom for crops (the window is
    resized with its aspect kept and padded, see `stare.vision.windows`); ``None`` if unknown.
    ``final`` marks the ingest's end of stream on ``keys.preview``: no pixels (jpeg with
    empty ``data``), ``frame_index`` = the stream's frame count, ``step`` its last step.
    """

    camera_id: Name
    step: Step
    t_ns: TimeNs
    frame_index: Count
    region_xywh_px: BBox
    width_px: Annotated[int, Meta(ge=1)]
    height_px: Annotated[int, Meta(ge=1)]
    encoding: ImageEncoding
    data: bytes
    track_id: TrackId | None = None
    zoom: Annotated[float, Meta(gt=0.0, le=1.0)] | None = None
    final: bool = False

    def __post_init__(self):
        channels = _RAW_CHANNELS.get(self.encoding)
        if channels is not None:
            expected = self.width_px * self.height_px * channels
            if len(self.data) != expected:
                raise ValueError(
                    f"{self.encoding} {self.width_px}x{self.height_px} needs {expected} bytes, "
                    f"got {len(self.data)}"
                )
