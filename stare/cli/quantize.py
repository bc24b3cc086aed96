"""``stare quantize-detector``: the SSDLite pedestrian network in INT8, calibrated on a camera.

::

    stare quantize-detector VIDEO_OR_SEQUENCE [...] --out FILE.xml [--frames 60]
                            [--preview-scale 0.5] [--tiles 2x1]

Reads up to ``--frames`` frames spread evenly over the videos (a file, a MOTChallenge
sequence directory, or a VIRAT clip prefix, as ``stare track-eval`` takes them),
shrinks them to the preview the tracker will see (``--preview-scale``, as the ingest's)
and cuts them into the network's tiles (``--tiles``, as `SsdConfig.tiles`), quantises
the wheel's network on them (`stare.vision.tracking.ssd.int8`) and writes the OpenVINO
model (``FILE.xml`` and ``FILE.bin``). Run it with ``SsdConfig(model=FILE.xml)``: ``stare
track-eval --detector ssd --ssd-model FILE.xml``, the tracker service's ``--ssd-model``.
Needs NNCF (installed with stare). Bad input: one ``stare quantize-detector: error: ...``
line, exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stare.cli.args import positive_float, positive_int

PROG = "stare quantize-detector"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("videos", nargs="+", metavar="VIDEO_OR_SEQUENCE",
                        help="footage of the camera to watch: video files, MOTChallenge "
                             "sequence directories or VIRAT clip prefixes")
    parser.add_argument("--out", required=True, metavar="FILE.xml",
                        help="the OpenVINO model to write (FILE.xml and FILE.bin)")
    parser.add_argument("--frames", type=positive_int, default=60, metavar="N",
                        help="calibration frames, spread over the videos (default 60)")
    parser.add_argument("--preview-scale", type=positive_float, default=0.5, metavar="S",
                        help="preview size / full size, as the ingest's (default 0.5)")
    parser.add_argument("--tiles", default="2x1", metavar="CxR",
                        help="tiles per preview, columns x rows, as SsdConfig.tiles "
                             "(default 2x1)")


def _video(location: str) -> str:
    from stare.cli.track import _source, find_video
    from stare.evaluation.motchallenge import is_sequence

    path = Path(location)
    if path.is_file():
        return str(path)
    if is_sequence(path):
        return str(_source(path)[0])
    return str(find_video(path))


def _frames(videos: list[str], count: int, scale: float) -> list:
    """``count`` frames spread evenly over ``videos`` (each shrunk by ``scale``)."""
    import cv2

    per = [max(1, count // len(videos) + (i < count % len(videos)))
           for i in range(len(videos))]
    out = []
    for video, want in zip(videos, per, strict=True):
        cap = cv2.VideoCapture(video)
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or want
        step = max(1, total // want)
        index = 0
        got = 0
        while got < want:
            ok, frame = cap.read()
            if not ok:
                break
            if index % step == 0:
                out.append(frame if scale == 1 else cv2.resize(
                    frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
                got += 1
            index += 1
        cap.release()
        if not got:
            raise ValueError(f"{video}: no frame could be decoded")
    return out


def _tiles(text: str) -> tuple[int, int]:
    try:
        columns, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--tiles {text!r}: expected COLUMNSxROWS, e.g. 2x1") from None
    if not (1 <= columns <= 8 and 1 <= rows <= 8):
        raise ValueError(f"--tiles {text!r}: columns and rows must be 1..8")
    return columns, rows


def run(args: argparse.Namespace) -> int:
    """Quantise the SSDLite pedestrian network to INT8 on frames of your camera."""
    out = Path(args.out)
    if args.preview_scale > 1:
        print(f"{PROG}: error: --preview-scale must be in (0, 1]", file=sys.stderr)
        return 2
    if out.suffix != ".xml":
        print(f"{PROG}: error: --out {out}: an OpenVINO model file ends in .xml",
              file=sys.stderr)
        return 2
    try:
        import openvino as ov

        from stare.vision.tracking.ssd.int8 import calibration_tiles, quantize

        tiles = _tiles(args.tiles)
        started = time.perf_counter()
        frames = _frames([_video(v) for v in args.videos], args.frames, args.preview_scale)
        images = calibration_tiles(frames, tiles)
        model = quantize(images)
        out.parent.mkdir(parents=True, exist_ok=True)
        ov.save_model(model, str(out))
    except (FileNotFoundError, ValueError, OSError, ImportError) as error:
        print(f"{PROG}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    print(f"{PROG}: {len(frames)} frames, {len(images)} tiles, "
          f"{time.perf_counter() - started:.0f} s: wrote {out} and {out.with_suffix('.bin')}")
    return 0
