"""``stare bench frontend``: frames per second of the pixel front end at 1280x720.

This prints figures; it is not a test and asserts nothing about speed.

A clip is rendered once with `stare.synth` (1280x720, 30 fps, 10 s; ``--quick`` 4 s) into
a temporary directory. Then, ``--repeat`` times (default 3, ``--quick`` 1), interleaved:

* ``decode``: the clip decoded alone in this process (`stare.vision.video.VideoFileSource`,
  OpenCV's default decoding threads); ``decode/1`` with one FFmpeg thread, as the ingest
  decodes (``--decode-threads 1``);
* ``ingest``: a router and ``stare.services.ingest --rate max --frames off`` (a preview JPEG per
  frame published, nobody to wait for);
* ``frontend``: a router, ``stare.services.tracker`` (live mode, no lockstep, on the previews),
  ``stare.services.attention`` (round-robin, budget 1, no belief wait, so every step has a
  decision), ``stare.services.eptz`` and ``stare.services.ingest --rate max --frames shm``, each a
  separate process; the ingest starts once the others are live. Previews are half size
  (the ingest's default), one per frame at JPEG quality 80 (the ingest's defaults);
  ``frontend/2`` is the pipeline's setting (pipelines/virat-synthetic.yaml): a preview
  for every 2nd frame of each step (``--preview-every 2``, so the tracker runs on every
  2nd frame) at JPEG quality 95; ``frontend/3`` every 3rd. These run free: the ingest
  publishes as fast as it decodes and a tracker that falls behind drops previews;
* ``paced/1``, ``paced/2``: the same with the ingest paced by the tracker (``--max-ahead
  2``, the pipeline's lockstep pacing: a step's frames go out only once the tracker has
  finished the step before the previous one) and the cropper's frame queue holding
  those steps' frames, so nothing is dropped: their rate is what the whole front end
  sustains.

The ingest's rate is its frames / the wall time from its first frame read to its last
frame published (its final ``ServiceStats``: ``fps``), start-up excluded. For the front
end the downstream services' ``received`` counters say how many previews (tracker) and
full frames (eptz) reached them, and the tracker's ``frames`` how many it tracked (it
drops the oldest queued previews when it falls behind): best-effort data is dropped
rather than let it slow the camera down, so a rate is only good if those stay close to
the number sent. Figures are
medians over the runs; ``ratio`` = front-end fps / decode-only fps (the target: >= 0.8).
For the paced cases ``CPUs for 0.8`` is the CPU time one frame costs all processes
together times 0.8 x the decode-only rate: how many fully used CPUs the front end needs
to keep 80 % of the decode-only rate (a lower bound: it assumes perfect overlap and
counts no router).

After the table, `tracker_stages`: where the tracker's time goes, in process; then the
real-footage front end's CPU ms per frame by part at 768x576 and 1280x720
(`benchmarks.frontend_real`, on TUD-Stadtmitte where ``../shared`` has it).

``CPU ms/frame``: user + system CPU time per frame of the decode loop (its process time),
of the ingest from its first frame on (``play_cpu_s`` in its stats) and of the downstream
processes during the ingest's run (``/proc``; the router is not counted). On a shared
machine the fps follow the CPU share the scheduler hands out; the CPU times much less so.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from benchmarks import frontend_real
from benchmarks.bench_loop import _spawn, cpu_seconds, machine_facts, start_router, stop

CAMERA = "bench-frontend"
SIZE = (1280, 720)
FPS = 30
STEP_FRAMES = 15
#: The front-end cases: preview every k-th frame, JPEG quality, paced by the tracker.
FRONTENDS = {"frontend": ("1", "80", False), "frontend/2": ("2", "95", False),
             "frontend/3": ("3", "95", False), "paced/1": ("1", "80", True),
             "paced/2": ("2", "95", True)}
#: ``--max-ahead`` of the paced cases, and the cropper's frame queue that holds their
#: frames in flight (N + 2 steps of every 3rd frame, the ingest's ``--frames-every``).
MAX_AHEAD = 2
PACED_FRAME_QUEUE = (MAX_AHEAD + 2) * STEP_FRAMES // 3 + 4
CASES = ("decode", "decode/1", "ingest", *FRONTENDS)


def render_clip(out: Path, seconds: float) -> tuple[Path, int]:
    from stare.synth import SceneSpec, write_scene

    scene = write_scene(out / "SYNTH_0_000", SceneSpec(width=SIZE[0], height=SIZE[1], fps=FPS,
                                                       seconds=seconds, seed=0))
    return scene.video, scene.plan.n_frames


def decode_fps(video: Path, threads: int | None = None) -> tuple[float, int, float]:
    from stare.vision.video import VideoFileSource

    with VideoFileSource(video, threads=threads) as source:
        started, cpu = time.perf_counter(), time.process_time()
        n = sum(1 for _ in source)
        return n / (time.perf_counter() - started), n, 1000 * (time.process_time() - cpu) / n


def tracker_stages(video: Path) -> dict:
    """`LiveTracker.update` in this process on the previews the pipeline's ingest makes
    (`stare.vision.previews.PreviewSettings`: half size, every 2nd frame of a step, JPEG 95),
    one OpenCV and one BLAS thread as in the tracker service: CPU ms per preview in all,
    in the blob maps (MOG2 and the rest of `BlobDetector.detect`) and in the person
    windows (`PersonWindows.find`); the rest is association, Kalman filters and looks."""
    import cv2
    from threadpoolctl import threadpool_limits

    from stare.vision.previews import PreviewSettings, previews
    from stare.vision.tracking import LiveTracker, LiveTrackerConfig

    items = list(previews(video, PreviewSettings()))
    tracker = LiveTracker(LiveTrackerConfig(preview_scale=items[0][2]))
    spent = {"blobs": 0.0, "persons": 0.0}

    tracker.blobs.detect = frontend_real.cpu_timed(spent, "blobs", tracker.blobs.detect)
    tracker.persons.find = frontend_real.cpu_timed(spent, "persons", tracker.persons.find)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(1):
            started = time.process_time()
            for index, image, scale in items:
                tracker.update(image, index, scale=scale)
            total = time.process_time() - started
    finally:
        cv2.setNumThreads(threads)
    n = max(1, len(items))
    out = {"previews": len(items), "update_ms": 1000 * total / n,
           "blobs_ms": 1000 * spent["blobs"] / n, "persons_ms": 1000 * spent["persons"] / n}
    out["rest_ms"] = out["update_ms"] - out["blobs_ms"] - out["persons_ms"]
    return out


class Stats:
    """The newest `ServiceStats` of each service of the camera."""

    def __init__(self, session) -> None:
        from stare.schemas import keys

        self.lock = threading.Lock()
        self.latest: dict[str, object] = {}
        self.sub = session.declare_subscriber(keys.stats_all(), self._on)

    def _on(self, sample) -> None:
        from stare.schemas import codec
        from stare.schemas.messages import ServiceStats

        try:
            msg = codec.decode(sample.payload, ServiceStats)
        except codec.DecodeError:
            return
        with self.lock:
            old = self.latest.get(msg.service)
            if msg.camera_id == CAMERA and (old is None or old.t_ns < msg.t_ns):
                self.latest[msg.service] = msg

    def get(self, service: str):
        with self.lock:
            return self.latest.get(service)

    def close(self) -> None:
        self.sub.undeclare()


def _service(module: str, endpoint: str, log: Path, *flags: str):
    return _spawn([sys.executable, "-m", module, "--connect", endpoint, "--camera", CAMERA,
                   "--stats-interval", "0.5", *flags], log)


def _wait_live(session, services: list[str], timeout: float = 30.0) -> None:
    from stare.schemas import keys

    deadline = time.monotonic() + timeout
    missing = list(services)
    while missing:
        missing = [s for s in missing if not any(
            r.ok is not None for r in session.liveliness().get(keys.liveliness_all(s),
                                                               timeout=0.5))]
        if missing and time.monotonic() > deadline:
            raise RuntimeError(f"not live after {timeout:g} s: {', '.join(missing)}")


def run_pipeline(video: Path, work: Path, full: bool, preview_every: str = "1",
                 preview_quality: str = "80", paced: bool = False) -> dict:
    """One ingest run (with the tracker, attention and eptz if ``full``); its figures."""
    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import open_session

    router, endpoint = start_router(work / "router.log")
    procs = []
    try:
        with open_session(SessionConfig(connect=(endpoint,))) as session:
            stats = Stats(session)
            try:
                wait = []
                if full:
                    procs.append(_service("stare.services.tracker", endpoint, work / "tracker.log",
                                          "--no-lockstep", "--wait-for", "",
                                          "--step-frames", str(STEP_FRAMES)))
                    procs.append(_service("stare.services.attention", endpoint,
                                          work / "attention.log", "--policy", "round-robin",
                                          "--budget", "1", "--belief-wait", "0"))
                    procs.append(_service("stare.services.eptz", endpoint, work / "eptz.log",
                                          *(("--frame-queue", str(PACED_FRAME_QUEUE))
                                            if paced else ())))
                    wait = ["tracker", "attention", "eptz"]
                    _wait_live(session, wait)
                ingest = _service(
                    "stare.services.ingest", endpoint, work / "ingest.log", "--source", str(video),
                    "--rate", "max", "--frames", "shm" if full else "off", "--step-frames",
                    str(STEP_FRAMES), "--preview-every", preview_every,
                    "--preview-quality", preview_quality,
                    *(("--max-ahead", str(MAX_AHEAD)) if paced else ()),
                    *(f for s in wait for f in ("--wait-for", s)))
                procs.append(ingest)
                cpu0 = {p.pid: cpu_seconds(p.pid) for p in procs[:-1]}
                if ingest.wait(600) != 0:
                    raise RuntimeError("the ingest failed: "
                                       + (work / "ingest.log").read_text()[-2000:])
                time.sleep(1.5)  # downstream stats settle (published every 0.5 s)
                out = _figures(stats, full)
                for name, proc in zip(("tracker", "attention", "eptz"), procs[:-1],
                                      strict=False):
                    now, then = cpu_seconds(proc.pid), cpu0[proc.pid]
                    if now is not None and then is not None and out["frames"]:
                        out[f"{name}_cpu_ms"] = 1000 * (now - then) / out["frames"]
                return out
            finally:
                stats.close()
    finally:
        stop(procs)
        stop([router])


def _figures(stats: Stats, full: bool) -> dict:
    ingest = stats.get("ingest")
    if ingest is None:
        raise RuntimeError("no stats from the ingest")
    frames = int(ingest.extra.get("frames", 0))
    out = {"fps": ingest.extra.get("fps", 0.0), "frames": frames,
           "ingest_cpu_ms": 1000 * ingest.extra.get("play_cpu_s", 0.0) / max(1, frames),
           "previews": int(ingest.extra.get("previews", frames)),
           "frames_sent": int(ingest.extra.get("frames_shm", 0)
                              + ingest.extra.get("frames_plain", 0))}
    if full:
        tracker, eptz = stats.get("tracker"), stats.get("eptz")
        out["tracker_received"] = tracker.received if tracker else 0
        out["tracked"] = int(tracker.extra.get("frames", 0)) if tracker else 0
        out["eptz_received"] = int(eptz.extra.get("frames_in", 0)) if eptz else 0
        out["crops"] = int(eptz.extra.get("crops", 0)) if eptz else 0
        out["bytes_vs_all_tracks"] = eptz.extra.get("bytes_vs_all_tracks") if eptz else None
        out["bytes_vs_full_frame"] = eptz.extra.get("bytes_vs_full_frame") if eptz else None
    return out


def _median(runs: list[dict], key: str):
    values = [r[key] for r in runs if r.get(key) is not None]
    return statistics.median(values) if values else None


def run(*, quick: bool = False, repeat: int | None = None, json_path: str | None = None
        ) -> dict:
    repeat = repeat or (1 if quick else 3)
    seconds = 4.0 if quick else 10.0
    full = Path(__file__).resolve().parents[1].joinpath("services", "tracker.py").is_file()
    with tempfile.TemporaryDirectory(prefix="stare-bench-frontend-") as tmp:
        work = Path(tmp)
        print(f"rendering a {seconds:g} s {SIZE[0]}x{SIZE[1]} clip ...", flush=True)
        video, n_frames = render_clip(work, seconds)
        runs: dict[str, list[dict]] = {case: [] for case in CASES}
        for r in range(repeat):
            fps, n, cpu_ms = decode_fps(video)
            runs["decode"].append({"fps": fps, "frames": n, "decode_cpu_ms": cpu_ms})
            fps, n, cpu_ms = decode_fps(video, threads=1)
            runs["decode/1"].append({"fps": fps, "frames": n, "decode_cpu_ms": cpu_ms})
            runs["ingest"].append(run_pipeline(video, work, full=False))
            if full:
                for case, flags in FRONTENDS.items():
                    runs[case].append(run_pipeline(video, work, True, *flags))
                runs.setdefault("tracker_stages", []).append(tracker_stages(video))
            print(f"run {r + 1}/{repeat}: " + ", ".join(
                f"{k} {v[-1]['fps']:.1f} fps" for k, v in runs.items() if v and k in CASES),
                flush=True)
    report = {"machine": machine_facts(), "size": list(SIZE), "frames": n_frames,
              "repeat": repeat, "runs": runs,
              "median": {k: {f: _median(v, f) for f in (v[0] if v else {})}
                         for k, v in runs.items()}}
    decode = report["median"]["decode"]["fps"]
    for case in CASES[1:]:
        fps = report["median"][case].get("fps")
        report["median"][case]["ratio"] = fps / decode if fps and decode else None
    print(format_table(report))
    if not full:
        print("frontend: skipped (services/tracker.py is not there)")
    report["real_footage"] = frontend_real.run(quick)
    if json_path:
        Path(json_path).write_text(json.dumps(report, indent=2) + "\n")
    return report


def format_table(report: dict) -> str:
    med = report["median"]
    n = report["frames"]
    lines = [f"pixel front end, {report['size'][0]}x{report['size'][1]}, {n} frames, "
             f"median of {report['repeat']} run(s) ({report['machine'].get('cpus')} CPUs)",
             f"{'case':<13} {'fps':>8} {'ratio':>7} {'CPU ms/frame':>13}  notes"]
    for case in CASES:
        m = med.get(case) or {}
        if m.get("fps") is None:
            continue
        ratio = "" if case == "decode" else f"{m['ratio']:.2f}" if m.get("ratio") else "-"
        cpu = {k[:-7]: v for k, v in m.items() if k.endswith("_cpu_ms") and v is not None}
        total = f"{sum(cpu.values()):.1f}" if cpu else "-"
        note = " + ".join(f"{k} {v:.1f}" for k, v in cpu.items()) if len(cpu) > 1 else ""
        if case.startswith("frontend"):
            note += (f"; tracker got {m['tracker_received'] / max(1, m['previews']):.0%} "
                     f"of the {m['previews']:.0f} previews and tracked "
                     f"{m['tracked'] / max(1, m['previews']):.0%}, eptz "
                     f"{m['eptz_received'] / max(1, m['frames_sent']):.0%} of the "
                     f"{m['frames_sent']:.0f} full frames sent, {m['crops']:.0f} crops")
            if m.get("bytes_vs_all_tracks") is not None:
                note += (f"; crop bytes = {m['bytes_vs_all_tracks']:.2f} x every track's, "
                         f"{m['bytes_vs_full_frame']:.4f} x the full frames'")
        if case.startswith("paced") and cpu and med["decode"].get("fps"):
            note += (f"; CPUs for 0.8: "
                     f"{sum(cpu.values()) * 0.8 * med['decode']['fps'] / 1000:.2f}")
        lines.append(f"{case:<13} {m['fps']:>8.1f} {ratio:>7} {total:>13}  {note}")
    stages = med.get("tracker_stages")
    if stages and stages.get("update_ms") is not None:
        lines.append(f"tracker in process (pipeline previews, one thread): "
                     f"{stages['update_ms']:.1f} CPU ms per preview = blob maps "
                     f"{stages['blobs_ms']:.1f} + person windows {stages['persons_ms']:.1f}"
                     f" + tracks and looks {stages['rest_ms']:.1f}")
    return "\n".join(lines)
