"""The SSDLite pedestrian network quantised to 8-bit integers, for a camera of one's own.

`quantize(tiles)` converts the wheel's frozen graph (`engines.convert`, the same cut
as the float network) and quantises its weights and activations to INT8 with NNCF's
post-training quantisation (``nncf.quantize``: the activations' ranges are taken from
the network run on ``tiles``, then a fast bias correction); `calibration_tiles` cuts
frames into the tiles the tracker runs the network on (`ssd.tile_grid`). OpenVINO's
CPU plugin runs the result in 0.6-0.7x the float network's CPU time per tile on this
machine (AVX2, no VNNI; docs/frontend.md), at a small cost in recall.

The ranges are the calibration frames' own: calibrate on footage of the camera the
tracker will watch (a minute of it is plenty). Frames from elsewhere work less well:
the project's rendered scenes lose about 0.02 more recall on real footage than frames
of another real camera do (docs/frontend.md).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from stare.vision.tracking.ssd import tile_grid
from stare.vision.tracking.ssd.engines import convert
from stare.vision.tracking.ssd.model import _OUTPUTS, INPUT_NODE, INPUT_SIZE, default_graph


def calibration_tiles(frames: Iterable[np.ndarray], tiles: tuple[int, int] = (2, 1),
                      overlap: float = 0.125) -> list[np.ndarray]:
    """Each BGR frame cut into ``tiles`` (columns, rows) sharing ``overlap``, as the
    tracker cuts its previews (`ssd.SsdPeople`)."""
    out = []
    for frame in frames:
        H, W = frame.shape[:2]
        out.extend(frame[y0:y1, x0:x1] for x0, y0, x1, y1 in tile_grid(W, H, tiles, overlap))
    return out


def network_input(image: np.ndarray) -> np.ndarray:
    """One BGR image as the network takes it (`model.SsdNetwork.detect`): squeezed to
    300 x 300, RGB, scaled to [-1, 1], NHWC with a batch of one."""
    blob = cv2.dnn.blobFromImage(image, 1 / 127.5, (INPUT_SIZE, INPUT_SIZE),
                                 (127.5, 127.5, 127.5), swapRB=True)
    return np.ascontiguousarray(blob.transpose(0, 2, 3, 1))


def import_nncf():
    """NNCF, imported with its usage statistics off; ImportError naming the package."""
    # NNCF sends usage statistics to Google Analytics unless it believes it runs in CI;
    # the library does no network I/O, so it says so before the import reads it.
    os.environ.setdefault("NNCF_CI", "1")
    try:
        import nncf
    except ImportError as error:
        raise ImportError(f"quantising the detector needs NNCF (pip install nncf): {error}") \
            from error
    return nncf


def quantize(tiles: list[np.ndarray], graph: str | Path | None = None):
    """The network of ``graph`` (None: the wheel's) quantised to INT8 on the calibration
    ``tiles`` (BGR images, each one network input), as an OpenVINO model (save it with
    ``openvino.save_model``; `ssd.SsdConfig.model` runs it). ImportError naming the
    package if NNCF is missing; ValueError without tiles."""
    if not tiles:
        raise ValueError("quantize needs calibration tiles: frames of the camera to watch")
    nncf = import_nncf()
    path = Path(graph) if graph is not None else default_graph()
    model = convert(path, _OUTPUTS, INPUT_NODE, INPUT_SIZE)
    data = nncf.Dataset([network_input(t) for t in tiles])
    return nncf.quantize(model, data, subset_size=len(tiles),
                         preset=nncf.QuantizationPreset.PERFORMANCE)
