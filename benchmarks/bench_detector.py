"""``stare bench detector``: CPU cost of one detector call on ePTZ crops, per kind.

This prints figures; it is not a test and asserts nothing about speed.

A scene (default 6 s, 1280x720, 30 fps, the default `stare.synth.SceneSpec` with seed
(2, 0)) is rendered in memory; every person is cropped every frame exactly as the ePTZ
service does (`stare.vision.windows`) and JPEG-encoded (quality 90, as
``stare.services.eptz``). Then,
for each shipped model (``models/svm-synthetic``, ``models/hmm-synthetic``), each
person's steps of 15 crops go through what the detector service does per observed
window and step: JPEG decode, `stare.vision.detectors.TrackActionDetector.update` (HOG and flow
per crop, then the model). Figures, per model: the median and p90 CPU milliseconds of a
call (15 crops, decode included) over all (person, step) calls of ``--repeat`` runs
(process time, so other jobs on the machine inflate them less than wall clock), the
split into decode / features / model, and the calls per second one core would give.
The detector's work per step is one call per observed window, whatever the number of
people in view.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("svm-synthetic", "hmm-synthetic")


def _crops(seconds: float) -> list[list[tuple[int, bytes]]]:
    """Per person: the (frame, JPEG) crops of every frame it is visible in."""
    import cv2

    from stare.synth import SceneSpec, plan_scene, render_plan
    from stare.vision.windows import crop_window, propose_window

    plan = plan_scene(SceneSpec(seconds=seconds, seed=(2, 0)))
    people: dict[int, list[tuple[int, bytes]]] = {}
    for frame_index, frame in enumerate(render_plan(plan)):
        size = (frame.shape[1], frame.shape[0])
        for p in plan.people:
            i = frame_index - p.first_frame
            if not 0 <= i < len(p.boxes) or p.boxes[i][2] < 1 or p.boxes[i][3] < 1:
                continue
            crop = crop_window(frame, propose_window(p.boxes[i], 0.0, size))
            ok, data = cv2.imencode(".jpg", crop, [cv2.IMWRITE_JPEG_QUALITY, 90])
            people.setdefault(p.track_id, []).append((frame_index, data.tobytes()))
    return list(people.values())


def _steps(crops: list[tuple[int, bytes]], step_frames: int = 15):
    steps: dict[int, list[tuple[int, bytes]]] = {}
    for frame, data in crops:
        steps.setdefault(frame // step_frames, []).append((frame, data))
    return [steps[s] for s in sorted(steps)]


def _time_model(detector, people, repeat: int) -> dict:
    import cv2

    from stare.vision.detectors import TrackActionDetector
    from stare.vision.features import CropFeatures

    calls, decode, features = [], [], []
    for _ in range(repeat):
        for crops in people:
            window = TrackActionDetector(detector)
            probe = CropFeatures(detector.features)
            for step in _steps(crops):
                c0 = time.process_time()
                images = [cv2.imdecode(np.frombuffer(d, np.uint8), cv2.IMREAD_COLOR)
                          for _, d in step]
                c1 = time.process_time()
                window.update(images, [f for f, _ in step])
                c2 = time.process_time()
                for (f, _), image in zip(step, images, strict=True):
                    probe.update(image, f)
                c3 = time.process_time()
                calls.append(c2 - c0)
                decode.append(c1 - c0)
                features.append(c3 - c2)
    ms = np.array(calls) * 1e3
    dec, feat = float(np.median(decode) * 1e3), float(np.median(features) * 1e3)
    med = float(np.median(ms))
    return {"model": detector.kind, "calls": len(ms), "median_ms": med,
            "p90_ms": float(np.percentile(ms, 90)), "decode_ms": dec, "features_ms": feat,
            "model_ms": max(0.0, med - dec - feat), "calls_per_s": 1e3 / med}


def run(*, quick: bool = False, repeat: int | None = None, json_path: str | None = None,
        models_dir: Path = ROOT / "models") -> list[dict]:
    """Print the figures (and write them to ``json_path``)."""
    import cv2

    from stare.vision.detectors import load_detector

    cv2.setNumThreads(1)
    repeat = repeat or (1 if quick else 3)
    seconds = 2.0 if quick else 6.0
    t0 = time.perf_counter()
    people = _crops(seconds)
    n_crops = sum(len(c) for c in people)
    print(f"stare bench detector: {seconds:g} s scene, {len(people)} people, {n_crops} crops "
          f"(rendered and cropped in {time.perf_counter() - t0:.1f} s); {repeat} run(s); "
          f"load average {os.getloadavg()[0]:.2f}")
    results = [_time_model(load_detector(models_dir / name), people, repeat)
               for name in MODELS]
    print(f"{'model':<6} {'calls':>6} {'median ms':>10} {'p90 ms':>8} {'decode':>7} "
          f"{'features':>9} {'model':>6} {'calls/s':>8}")
    for r in results:
        print(f"{r['model']:<6} {r['calls']:>6} {r['median_ms']:>10.1f} {r['p90_ms']:>8.1f} "
              f"{r['decode_ms']:>7.1f} {r['features_ms']:>9.1f} {r['model_ms']:>6.1f} "
              f"{r['calls_per_s']:>8.1f}")
    print("(CPU ms per call of up to 15 crops: JPEG decode, HOG + flow features, model; "
          "median over calls)")
    if json_path:
        Path(json_path).write_text(json.dumps(
            {"seconds": seconds, "people": len(people), "crops": n_crops, "repeat": repeat,
             "load_average": os.getloadavg()[0], "results": results}, indent=2))
    return results
