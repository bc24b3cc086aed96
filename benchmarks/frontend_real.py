"""The real-footage front end's CPU time per frame, by part (part of ``stare bench frontend``)::

    python -m benchmarks.frontend_real [--quick]

TUD-Stadtmitte (``../shared/data/mot15``, 640x480, 179 frames) is resized to each camera
size of `CASES` and written to a temporary ``mp4v`` video, so the decode is that size's.
Then, in this process with one OpenCV and one BLAS thread (one core): decode
(`VideoFileSource`, one FFmpeg thread), the preview (`previews.preview_of`: shrunk to the
preview scale, JPEG-encoded and decoded at quality 95 as on the wire) and `LiveTracker`
with the SSDLite detector (`LiveTrackerConfig.ssd_people`, the network every
``every``-th frame on one engine thread; the foreground model on those frames only, or,
in the ``fg all`` comparison case, on every frame; ``fg px``: the share of the preview's
width it runs at, 0.5 shipped), split into the blob maps (MOG2), the
network's forward pass (``forward``: the engine, OpenVINO or, in the ``opencv``
comparison cases, ``cv2.dnn``; in the ``int8`` case OpenVINO running the network
quantised to INT8 by `stare.vision.tracking.ssd.int8`, calibrated here on 40 frames of
TUD-Campus: another camera than the one measured), the rest of the detector (``tiles``: cutting and
squeezing the tiles to 300 x 300, decoding the boxes, NMS) and the rest (the
foreground vetting of the detections, association, filters). ``det/s``: network runs per
second of video.
``cameras/core`` = 1000 / (the camera's fps x the CPU ms one frame costs): how many such
cameras one core keeps up with (>= 1: real time). Prints figures, asserts nothing.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


def cpu_timed(spent: dict[str, float], name: str, method):
    """``method``, adding the process CPU seconds of each call to ``spent[name]``."""
    def call(*args, **kwargs):
        started = time.process_time()
        try:
            return method(*args, **kwargs)
        finally:
            spent[name] += time.process_time() - started
    return call


SEQUENCE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mot15" \
    / "TUD-Stadtmitte"
CALIBRATION = SEQUENCE.parent / "TUD-Campus"
#: (width, height, camera fps, detector every k-th frame, preview scale, the foreground
#: model on the network's frames only: the shipped setting; False, on every frame, is
#: a comparison, the network's engine: openvino shipped, int8 (OpenVINO, the INT8 model) and
#: opencv the comparisons, and the
#: foreground model's scale of the preview: 0.5 shipped, 1 the comparison)
CASES = ((768, 576, 10, 1, 0.5, True, "openvino", 0.5),
         (768, 576, 10, 1, 0.5, True, "opencv", 0.5),
         (1280, 720, 30, 2, 0.5, True, "openvino", 0.5),
         (1280, 720, 30, 2, 0.5, True, "int8", 0.5),
         (1280, 720, 30, 2, 0.5, True, "opencv", 0.5),
         (1280, 720, 30, 2, 0.5, True, "openvino", 1.0),
         (1280, 720, 30, 2, 0.5, False, "openvino", 0.5),
         (1280, 720, 30, 3, 0.5, True, "openvino", 0.5),
         (1280, 720, 30, 4, 0.5, True, "openvino", 0.5))
#: the previews travel as JPEG at the pipeline's quality (pipelines/virat-synthetic.yaml)
JPEG_QUALITY = 95
PARTS = ("decode", "preview", "blobs", "forward", "tiles", "tracks")


def _resized_video(size: tuple[int, int], fps: int, out: Path, frames: int | None) -> Path:
    import cv2

    from stare.evaluation.motchallenge import load_sequence

    cap = cv2.VideoCapture(str(load_sequence(SEQUENCE).frames))
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    n = 0
    while frames is None or n < frames:
        ok, frame = cap.read()
        if not ok:
            break
        writer.write(cv2.resize(frame, size, interpolation=cv2.INTER_LINEAR))
        n += 1
    writer.release()
    return out


def _int8_model(out: Path) -> Path:
    """The network quantised on 40 frames of TUD-Campus (`stare.vision.tracking.ssd.int8`),
    saved to ``out``."""
    import cv2
    import openvino as ov

    from stare.vision.tracking.ssd.int8 import calibration_tiles, quantize

    cap = cv2.VideoCapture(str(CALIBRATION / "TUD-Campus.mp4"))
    frames = []
    while len(frames) < 40:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    ov.save_model(quantize(calibration_tiles(frames)), str(out))
    return out


def stages(video: Path, every: int, scale: float, sparse: bool = True,
           backend: str = "openvino", fg_scale: float = 0.5, model: Path | None = None) -> dict:
    """CPU ms per frame of each of `PARTS` on ``video``, and the frames; ``model``: a
    saved OpenVINO model of the network (the INT8 one) on the openvino backend."""
    import cv2
    from threadpoolctl import threadpool_limits

    from stare.vision.previews import preview_of
    from stare.vision.tracking import LiveTracker, LiveTrackerConfig
    from stare.vision.tracking.ssd import SsdConfig
    from stare.vision.video import VideoFileSource

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    tracker = LiveTracker(LiveTrackerConfig.ssd_people(
        preview_scale=scale, ssd=SsdConfig(every=every, backend=backend, threads=1,
                                           model=None if model is None else str(model)),
        foreground_with_detector=sparse, foreground_scale=fg_scale))
    spent = dict.fromkeys(PARTS, 0.0)

    tracker.blobs.detect = cpu_timed(spent, "blobs", tracker.blobs.detect)
    tracker.people.find = cpu_timed(spent, "tiles", tracker.people.find)
    engine = tracker.people.network._engine
    engine.run = cpu_timed(spent, "forward", engine.run)
    n = 0
    try:
        with threadpool_limits(1), VideoFileSource(video, threads=1) as source:
            frames = iter(source)
            while True:
                t0 = time.process_time()
                frame = next(frames, None)
                t1 = time.process_time()
                spent["decode"] += t1 - t0
                if frame is None:
                    break
                image, actual = preview_of(frame.image, scale, JPEG_QUALITY)
                t2 = time.process_time()
                spent["preview"] += t2 - t1
                tracker.update(image, n, scale=actual)
                spent["tracks"] += time.process_time() - t2
                n += 1
    finally:
        cv2.setNumThreads(threads)
    spent["tracks"] -= spent["blobs"] + spent["tiles"]
    spent["tiles"] -= spent["forward"]
    return {"frames": n, **{f"{k}_ms": 1000 * v / max(1, n) for k, v in spent.items()}}


def run(quick: bool = False) -> list[dict]:
    """One row per case of `CASES` (empty where the sequence is absent)."""
    if not (SEQUENCE / "seqinfo.ini").is_file():
        print(f"real-footage front end: skipped ({SEQUENCE.resolve()} is absent)")
        return []
    rows = []
    with tempfile.TemporaryDirectory(prefix="stare-bench-real-") as tmp:
        for width, height, fps, every, scale, sparse, backend, fg_scale in CASES:
            video = Path(tmp) / f"{width}x{height}.mp4"
            if not video.is_file():
                _resized_video((width, height), fps, video, 60 if quick else None)
            model = None
            if backend == "int8":
                model = Path(tmp) / "int8.xml"
                if not model.is_file():
                    _int8_model(model)
            row = {"size": f"{width}x{height}", "fps": fps, "every": every, "scale": scale,
                   "foreground": "det" if sparse else "all", "engine": backend,
                   "fg_scale": fg_scale,
                   **stages(video, every, scale, sparse,
                            "openvino" if backend == "int8" else backend, fg_scale, model)}
            row["total_ms"] = sum(row[f"{p}_ms"] for p in PARTS)
            row["cameras_per_core"] = 1000 / (fps * row["total_ms"])
            rows.append(row)
    print(format_table(rows))
    return rows


def format_table(rows: list[dict]) -> str:
    head = (f"{'real footage':<10} {'fps':>4} {'every':>5} {'det/s':>5} {'scale':>5} {'fg':>3} "
            f"{'engine':>8} {'fg px':>5} " + " ".join(f"{p:>8}" for p in PARTS)
            + f" {'total':>7} {'cameras/core':>12}")
    lines = ["real-footage front end (TUD-Stadtmitte resized; CPU ms per frame, one thread)",
             head]
    for r in rows:
        lines.append(f"{r['size']:<10} {r['fps']:>4} {r['every']:>5} "
                     f"{r['fps'] / r['every']:>5.1f} {r['scale']:>5.2f} {r['foreground']:>3} "
                     f"{r.get('engine', 'opencv'):>8} {r.get('fg_scale', 1.0):>5.2f} "
                     + " ".join(f"{r[p + '_ms']:>8.1f}" for p in PARTS)
                     + f" {r['total_ms']:>7.1f} {r['cameras_per_core']:>12.2f}")
    return "\n".join(lines)


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
