"""``stare bench synth``: how fast `stare synth` renders, with and without mp4 encoding.

This prints figures; it is not a test and asserts nothing about speed.

One clip (default 10 s, 1280x720, 30 fps, the default scene: 4 people at cars and 2
walker lanes, noise on) is planned once (`stare.synth.plan_scene`, timed on its own, as
are the exact person boxes the annotation files need), then rendered twice on one core
(the process is pinned to one CPU and OpenCV to one thread):

* ``render``: the frame loop alone (`stare.synth.render_plan`), each frame timed;
* ``render + mp4``: the frame loop plus `cv2.VideoWriter` (mp4v) to a temporary file,
  each frame's render and write timed together.

Figures: median and p90 wall-clock milliseconds per frame, frames per second (frames /
summed frame times) and the real-time ratio (frames per second / the clip's fps; above
1 is faster than real time); then the same from the process's CPU time
(``time.process_time``), which is what the pinned core would give if nothing else ran on
it. The machine's 1-minute load average is printed too: on a shared machine the
wall-clock figures drop with it.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def _pin_one_core() -> str:
    import cv2

    cv2.setNumThreads(1)
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})
        return f"cpu {cpus[-1]}"
    except (AttributeError, OSError):
        return "not pinned"


def _figures(name: str, wall_s: list[float], cpu_s: list[float], fps: int) -> dict:
    wall, cpu = np.array(wall_s) * 1e3, np.array(cpu_s) * 1e3
    rate_wall, rate_cpu = len(wall) / wall.sum() * 1e3, len(cpu) / cpu.sum() * 1e3
    return {"case": name, "frames": len(wall), "median_ms": float(np.median(wall)),
            "p90_ms": float(np.percentile(wall, 90)), "fps": rate_wall,
            "realtime": rate_wall / fps, "cpu_median_ms": float(np.median(cpu)),
            "cpu_fps": rate_cpu, "cpu_realtime": rate_cpu / fps}


def _timed(frames, deadline: float, sink=None) -> tuple[list[float], list[float]]:
    wall, cpu = [], []
    while time.perf_counter() < deadline:
        t, c = time.perf_counter(), time.process_time()
        frame = next(frames, None)
        if frame is None:
            break
        if sink is not None:
            sink(frame)
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - t)
    return wall, cpu


def run(*, quick: bool = False, seconds: float | None = None, size=(1280, 720), fps: int = 30,
        json_path: str | None = None, budget: float = 300.0, pin: bool = True) -> list[dict]:
    """Print the figures (and write them to ``json_path``); ``pin=False`` leaves the
    process's CPU affinity alone (for tests)."""
    import cv2

    from stare.synth import SceneSpec, plan_scene, render_plan

    seconds = seconds if seconds is not None else (2.0 if quick else 10.0)
    pinned = _pin_one_core() if pin else "not pinned"
    spec = SceneSpec(width=size[0], height=size[1], fps=fps, seconds=seconds, seed=(0, 0))
    t0, c0 = time.perf_counter(), time.process_time()
    plan = plan_scene(spec)
    plan_s, plan_cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"stare bench synth: {size[0]}x{size[1]} {fps} fps, {plan.n_frames} frames, "
          f"{len(plan.people)} people, {len(plan.cars)} cars; {pinned}; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"plan: {plan_s:.2f} s, CPU {plan_cpu:.2f} s")
    t0, c0 = time.perf_counter(), time.process_time()
    for person in plan.people:
        person.boxes  # noqa: B018 - the exact boxes are computed on first use
    boxes_s, boxes_cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"exact person boxes (for the annotation files only): {boxes_s:.2f} s, "
          f"CPU {boxes_cpu:.2f} s")
    results = []
    deadline = time.perf_counter() + budget

    results.append(_figures("render", *_timed(render_plan(plan), deadline), fps))
    with tempfile.TemporaryDirectory(prefix="bench-synth-") as tmp:
        path = Path(tmp) / "clip.mp4"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
        if not writer.isOpened():
            raise RuntimeError(f"OpenCV cannot open an mp4v writer at {path}")
        try:
            timed = _timed(render_plan(plan), deadline, writer.write)
        finally:
            writer.release()
        results.append(_figures("render + mp4", *timed, fps))

    print(f"{'case':<14} {'frames':>6} {'median ms':>10} {'p90 ms':>8} {'fps':>7} "
          f"{'x real time':>11} | {'CPU median ms':>13} {'CPU fps':>8} {'x real time':>11}")
    for r in results:
        print(f"{r['case']:<14} {r['frames']:>6} {r['median_ms']:>10.2f} {r['p90_ms']:>8.2f} "
              f"{r['fps']:>7.1f} {r['realtime']:>11.2f} | {r['cpu_median_ms']:>13.2f} "
              f"{r['cpu_fps']:>8.1f} {r['cpu_realtime']:>11.2f}")
    print("(wall-clock figures on the left; CPU time of this process on the right, which is "
          "what one free core would give)")
    if json_path:
        Path(json_path).write_text(json.dumps(
            {"size": list(size), "fps": fps, "frames": plan.n_frames, "plan_s": plan_s,
             "plan_cpu_s": plan_cpu, "boxes_s": boxes_s, "boxes_cpu_s": boxes_cpu,
             "load_average": os.getloadavg()[0], "results": results}, indent=2))
    return results
