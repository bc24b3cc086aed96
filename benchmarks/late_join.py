"""How soon a viewer that joins a long session late sees its recent history.

    python -m benchmarks.late_join [--minutes 60] [--tracks 10] [--server-memory 1GiB]
                                   [--quick]

The live viewer's own logging (`ViewerLog`) and sink (`serve_rerun`, newest first, as
``stare service viewer --serve``) are fed a generated session: per step (0.5 s of video)
one JPEG preview, one attended crop, the tracks' boxes, a belief per track and the
decision. Then a late viewer joins the gRPC proxy (``rerun download``, the same stream a
browser's web viewer reads) and the benchmark prints when its first bytes arrived, when
the newest step had arrived (newest first: it comes before the old history), and when the
whole history the server kept was in. It asserts nothing about speed.

Why generated and not a recorded run: an hour of a live session would take an hour to
record; what a late joiner waits for is the amount the server holds, which this sets.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
from rerun.chunk import RrdReader

from stare.schemas import ActivityBelief, AttentionDecision, Image, StepTracks, TrackBox
from stare.services.rerun_serve import rerun_binary, serve_rerun
from stare.services.viewer import APPLICATION_ID
from stare.services.viewer_log import ViewerLog, blueprint

STEP_NS = 500_000_000  # 15 frames at 30 fps
GRPC_PORT, WEB_PORT = 19876, 19090


def _jpeg(rng: np.random.Generator, w: int, h: int) -> bytes:
    # a smooth picture with noise compresses like a camera's, not like random pixels
    base = cv2.resize(rng.integers(0, 255, (9, 16, 3), dtype=np.uint8), (w, h))
    noisy = np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)
    return cv2.imencode(".jpg", noisy, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()


def _step_messages(step: int, tracks: int, preview: bytes, crop: bytes):
    t_ns = step * STEP_NS
    ids = list(range(1, tracks + 1))
    p = 0.5 + 0.4 * np.sin(step / 50.0)
    yield Image(camera_id="cam0", step=step, t_ns=t_ns, frame_index=15 * step,
                region_xywh_px=(0.0, 0.0, 1280.0, 720.0), width_px=320, height_px=180,
                encoding="jpeg", data=preview)
    yield StepTracks(camera_id="cam0", step=step, t_ns=t_ns, frame_start=15 * step,
                     frame_end=15 * step + 14,
                     tracks=[TrackBox(track_id=i, bbox_xywh_px=(100.0 * i, 300.0, 40.0, 110.0))
                             for i in ids])
    chosen = ids[step % tracks]
    yield AttentionDecision(camera_id="cam0", step=step, t_ns=t_ns, policy="mmia", budget=1,
                            chosen_track_ids=[chosen])
    for i in ids:
        yield ActivityBelief(camera_id="cam0", step=step, track_id=i, t_ns=t_ns,
                             grammars=["delivery", "collection", "other"],
                             posterior=[p / 2, p / 2, 1 - p],
                             prefix_log_likelihood=[-1.0, -1.0, -0.5], entropy_bits=1.2,
                             expected_entropy_bits=1.0, mutual_information_bits=0.2,
                             terminals=["a"], next_symbol=[1.0], observed=i == chosen)
    yield Image(camera_id="cam0", step=step, t_ns=t_ns, frame_index=15 * step,
                region_xywh_px=(100.0 * chosen, 300.0, 40.0, 110.0), width_px=64,
                height_px=128, encoding="jpeg", data=crop, track_id=chosen)


def _join(url: str, out: Path, settle: float) -> tuple[float | None, float, int]:
    """Download ``url`` into ``out``: (first-bytes s, all-in s, bytes). The stream never
    ends (the session is live), so it is cut once nothing has arrived for ``settle`` s."""
    start = time.monotonic()
    proc = subprocess.Popen([rerun_binary(), "download", url, "-o", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first, last_change, size = None, start, 0
    path = out / "output.rrd"
    try:
        while time.monotonic() - last_change < settle:
            time.sleep(0.02)
            now_size = path.stat().st_size if path.exists() else 0
            if now_size != size:
                size, last_change = now_size, time.monotonic()
                first = first if first is not None else last_change - start
    finally:
        proc.terminate()
        proc.wait(10)
    return first, last_change - start, size


def _newest_position(path: Path, newest: int) -> float | None:
    """Where in the download (fraction of its bytes, by chunk order) the newest step's
    boxes came: newest first puts it near 0."""
    with warnings.catch_warnings():  # a cut live stream has no footer: expected here
        warnings.simplefilter("ignore")
        reader = RrdReader(path)
    chunks = [c for c in reader.stream() if not c.is_static and not c.is_empty]
    for index, chunk in enumerate(chunks):
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/camera/tracks" and "step" in batch.schema.names \
                and newest in batch.column("step").to_pylist():
            return index / max(1, len(chunks))
    return None


def run(minutes: float, tracks: int, server_memory: str, settle: float) -> None:
    steps = int(minutes * 60 * 1e9 / STEP_NS)
    rng = np.random.default_rng(0)
    preview, crop = _jpeg(rng, 320, 180), _jpeg(rng, 64, 128)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id="stare-late-join")
    served = serve_rerun(rec, bind="127.0.0.1", grpc_port=GRPC_PORT, web_port=WEB_PORT,
                         default_blueprint=blueprint(), server_memory_limit=server_memory,
                         newest_first=True)
    try:
        viewer = ViewerLog(rec)
        t0 = time.perf_counter()
        for step in range(steps):
            for msg in _step_messages(step, tracks, preview, crop):
                getattr(viewer, {Image: "on_image", StepTracks: "on_tracks",
                                 AttentionDecision: "on_decision",
                                 ActivityBelief: "on_belief"}[type(msg)])(msg)
        rec.flush()
        logged = time.perf_counter() - t0
        print(f"session: {steps} steps ({minutes:g} min at 2 steps/s), {tracks} tracks, "
              f"logged in {logged:.1f} s; server memory {server_memory}")
        url = f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy"
        with tempfile.TemporaryDirectory() as tmp:
            first, whole, size = _join(url, Path(tmp), settle)
            position = _newest_position(Path(tmp) / "output.rrd", steps - 1)
        shown = "never" if first is None else f"after {first:.2f} s"
        print(f"late joiner: first bytes {shown}; "
              f"everything kept ({size / 2**20:.1f} MiB) after {whole:.2f} s")
        if position is None:
            print(f"late joiner: the newest step ({steps - 1}) was not in what it received")
        else:
            print(f"late joiner: the newest step's boxes came {position:.1%} of the way into "
                  f"the stream, i.e. after about {1000 * whole * position:.0f} ms")
    finally:
        served.close()
        rec.disconnect()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.late_join",
                                     description=__doc__.split("\n\n")[1])
    parser.add_argument("--minutes", type=float, default=60.0,
                        help="length of the session before the viewer joins (default 60)")
    parser.add_argument("--tracks", type=int, default=10, help="people in view (default 10)")
    parser.add_argument("--server-memory", default="1GiB",
                        help="the viewer's --server-memory (default 1GiB, its default)")
    parser.add_argument("--quick", action="store_true", help="a 2-minute session")
    args = parser.parse_args(argv)
    if args.minutes <= 0 or args.tracks < 1:
        parser.error("--minutes must be > 0 and --tracks >= 1")
    run(2.0 if args.quick else args.minutes, args.tracks, args.server_memory, settle=3.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
