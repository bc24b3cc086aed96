"""Lockstep pacing of the ingest (``--max-ahead``), behind a real router: the full frames
waiting for the ePTZ cropper stay within a few steps of the tracker's last step, so a slow
loop cannot make the cropper evict them (the pipeline test, tests/test_detector_service.py,
checks that no crop goes missing end to end)."""

import subprocess
import sys
import threading
import time

from zenoh_fixtures import ROOT, child_env, router, stop_process, wait_for, zsession  # noqa: F401

from stare.schemas import codec, keys
from stare.schemas.messages import Image, ServiceStats, StepTracks

CAMERA = "pcam"
STEP = 5  # frames per step


def test_the_ingest_stays_within_max_ahead_steps_of_the_tracker(router, zsession):  # noqa: F811
    lock = threading.Lock()
    frames: list[int] = []
    stats: list[ServiceStats] = []

    def on_frame(sample):
        msg = codec.decode(sample.payload, Image)
        with lock:
            if not msg.final:
                frames.append(msg.frame_index)

    def on_stats(sample):
        with lock:
            stats.append(codec.decode(sample.payload, ServiceStats))

    # the previews are paced as the full frames are, and small: no congestion drops
    subs = [zsession.declare_subscriber(keys.preview(CAMERA), on_frame),
            zsession.declare_subscriber(keys.stats("ingest", f"ingest-{CAMERA}"), on_stats)]
    tracks = zsession.declare_publisher(keys.tracks(CAMERA))

    def tracker_step(step):
        tracks.put(codec.encode(StepTracks(camera_id=CAMERA, step=step, t_ns=time.time_ns(),
                                           frame_start=step * STEP,
                                           frame_end=(step + 1) * STEP, tracks=[])))

    def settled(n):  # the frame count has stopped growing at n
        def check():
            with lock:
                got = len(frames)
            time.sleep(0.3)
            with lock:
                return len(frames) == got == n
        return check

    proc = subprocess.Popen(
        [sys.executable, "-m", "stare.services.ingest", "--connect", router, "--camera", CAMERA,
         "--source", "synth:seed=1,seconds=2,size=320x180,fps=30", "--rate", "realtime",
         "--step-frames", str(STEP), "--frames", "off",
         "--max-ahead", "2", "--pace-timeout", "3", "--stats-interval", "0.2"],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # no tracker step yet (the last is "-1"): steps 0 and 1 only, then it waits
        wait_for(settled(2 * STEP), 20, "the frames of steps 0 and 1, then nothing")
        tracker_step(0)
        wait_for(settled(3 * STEP), 10, "the frames of step 2 after the tracker's step 0")
        tracker_step(5)
        wait_for(settled(8 * STEP), 10, "the frames up to step 7 after the tracker's step 5")
        started = time.monotonic()  # no tracker step for --pace-timeout: it goes on, a step
        wait_for(lambda: len(frames) >= 9 * STEP, 10, "one more step after the timeout")
        assert time.monotonic() - started > 2.0
        tracker_step(100)
        assert proc.wait(20) == 0
        with lock:
            assert frames == list(range(60))  # 2 s at 30 fps, none lost, in order
    finally:
        stop_process(proc)
        out, err = proc.communicate()
        for sub in subs:
            sub.undeclare()
        tracks.undeclare()
    assert "no tracker step 6 within 3 s" in err, err[-2000:]
    final = [s for s in stats if s.extra.get("frames") == 60]
    assert final and final[-1].extra["paced_waits"] >= 3
    assert final[-1].extra["pace_timeouts"] == 1
