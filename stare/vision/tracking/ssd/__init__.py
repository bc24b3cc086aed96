"""People found by the SSDLite pedestrian network, in the tiles of a frame where people are.

`SsdPeople.find(frame, regions, scale, tracks)` splits the frame into ``tiles``
(columns x rows, overlapping by ``overlap`` of a tile) and runs the network
(`model.SsdNetwork`) on each tile that holds a foreground region or a track's
predicted box, all of them in one batch; the whole frame's tiles when ``regions`` is
None. The network squeezes each tile to 300 x 300: a tile instead of the whole frame
gives a small person more input pixels. Detections scoring at least ``min_score`` go
through one greedy non-maximum suppression (``nms_iou``) and are kept within
``[min_height_px, max_height_px]``. The network's boxes are the person's own extent
(it was trained on person boxes), so no calibration is needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stare.vision.tracking.hog import _nms
from stare.vision.tracking.ssd.engines import BACKENDS
from stare.vision.tracking.ssd.model import SsdNetwork


@dataclass(frozen=True)
class SsdConfig:
    """Settings of `SsdPeople` (heights in full-resolution pixels).

    ``every``: the network runs on every k-th tracked frame; the Kalman filters carry
    the tracks in between. ``min_score``: a detection's score (sigmoid of the pedestrian
    logit). ``nms_iou``: detections overlapping more than this are one person.
    ``tiles``: (columns, rows) the frame is cut into, ``overlap``: share of a tile's
    width / height shared with its neighbour (a person on a seam is whole in one).
    ``min_height_px`` / ``max_height_px``: the person heights the view has.
    ``min_foreground``: a detection with less than this share of foreground pixels
    starts no track and updates none but a track it overlaps (`LiveTracker`): a poster or
    a parked car's shape the network takes for a person never moves. ``whole_frame``:
    run on every tile while the background model is still being learnt.
    ``graph``: the frozen graph (None: the one in the installed wheel). ``backend``: the
    engine that runs it, ``openvino`` or ``opencv`` (`engines`: the same boxes,
    OpenVINO at about half the CPU time); ``threads``: its CPU threads (0: its default;
    OpenCV's are ``cv2.setNumThreads``'s). ``model``: a saved OpenVINO model of the
    network to run instead (``.xml``: the INT8 one `stare quantize-detector` writes,
    0.6-0.7x the forward pass's CPU; docs/frontend.md), ``openvino`` only.
    """

    every: int = 2
    min_score: float = 0.4
    nms_iou: float = 0.5
    tiles: tuple[int, int] = (2, 1)
    overlap: float = 0.125
    min_height_px: float = 40.0
    max_height_px: float = 800.0
    min_foreground: float = 0.1
    whole_frame: bool = True
    graph: str | None = None
    backend: str = "openvino"
    threads: int = 0
    model: str | None = None

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"SsdConfig.backend must be one of {', '.join(BACKENDS)}, "
                             f"got {self.backend!r}")
        if self.model is not None and self.backend != "openvino":
            raise ValueError(f"SsdConfig.model ({self.model}) is an OpenVINO model: it needs "
                             f"backend 'openvino', not {self.backend!r}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) \
                or self.threads < 0:
            raise ValueError(f"SsdConfig.threads must be an integer >= 0 (0: the engine's "
                             f"default), got {self.threads!r}")
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise ValueError(f"SsdConfig.every must be an integer >= 1, got {self.every!r}")
        if len(self.tiles) != 2 or any(isinstance(t, bool) or not isinstance(t, int)
                                       or not 1 <= t <= 8 for t in self.tiles):
            raise ValueError(f"SsdConfig.tiles must be (columns, rows), each 1..8, "
                             f"got {self.tiles!r}")
        for name in ("min_score", "nms_iou"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"SsdConfig.{name} must be in (0, 1), "
                                 f"got {getattr(self, name)!r}")
        if not 0 <= self.overlap < 0.5:
            raise ValueError(f"SsdConfig.overlap must be in [0, 0.5), got {self.overlap!r}")
        if not 0 <= self.min_foreground <= 1:
            raise ValueError(f"SsdConfig.min_foreground must be in [0, 1], "
                             f"got {self.min_foreground!r}")
        if not 0 < self.min_height_px < self.max_height_px:
            raise ValueError(f"SsdConfig heights must satisfy 0 < min_height_px < "
                             f"max_height_px, got {self.min_height_px!r}, "
                             f"{self.max_height_px!r}")


def tile_grid(width: int, height: int, tiles: tuple[int, int],
              overlap: float) -> list[tuple[int, int, int, int]]:
    """``(x0, y0, x1, y1)`` tiles covering a ``width`` x ``height`` frame: ``tiles``
    (columns, rows), neighbours sharing ``overlap`` of a tile."""
    def spans(size: int, n: int) -> list[tuple[int, int]]:
        if n == 1:
            return [(0, size)]
        tile = size / (n - (n - 1) * overlap)
        step = tile * (1 - overlap)
        return [(round(i * step), min(size, round(i * step + tile))) for i in range(n)]
    return [(x0, y0, x1, y1) for y0, y1 in spans(height, tiles[1])
            for x0, x1 in spans(width, tiles[0])]


class SsdPeople:
    """The SSDLite pedestrian network run on the tiles of a frame (module docstring)."""

    def __init__(self, config: SsdConfig | None = None) -> None:
        self.config = config or SsdConfig()
        self.network = SsdNetwork(self.config.graph, backend=self.config.backend,
                                  threads=self.config.threads, model=self.config.model)

    def find(self, frame: np.ndarray, regions, scale: float = 1.0,
             tracks=()) -> np.ndarray:
        """Person boxes ``(n, 4)`` in ``frame`` px: the network on the tiles that overlap a
        box of ``regions`` (foreground blobs, frame px; None: every tile) or ``tracks``
        (predicted person boxes, frame px). ``scale``: frame px per full-resolution px."""
        c = self.config
        H, W = frame.shape[:2]
        grid = tile_grid(W, H, c.tiles, c.overlap)
        if regions is not None:
            boxes = np.concatenate([np.asarray(regions, float).reshape(-1, 4),
                                    np.asarray(tracks, float).reshape(-1, 4)])
            grid = [t for t in grid if _touches(t, boxes)]
        if not grid:
            return np.zeros((0, 4))
        found = self.network.detect([frame[y0:y1, x0:x1] for x0, y0, x1, y1 in grid],
                                    c.min_score)
        rows = [d + np.array([x0, y0, 0, 0, 0]) for d, (x0, y0, _, _) in
                zip(found, grid, strict=True) if len(d)]
        if not rows:
            return np.zeros((0, 4))
        det = np.concatenate(rows)
        det = det[(det[:, 3] >= c.min_height_px * scale) & (det[:, 3] <= c.max_height_px * scale)]
        if not len(det):
            return np.zeros((0, 4))
        return det[_nms(det[:, :4], det[:, 4], c.nms_iou), :4]


def _touches(tile: tuple[int, int, int, int], boxes: np.ndarray) -> bool:
    if not len(boxes):
        return False
    x0, y0, x1, y1 = tile
    return bool(np.any((boxes[:, 0] < x1) & (boxes[:, 0] + boxes[:, 2] > x0)
                       & (boxes[:, 1] < y1) & (boxes[:, 1] + boxes[:, 3] > y0)))
