"""Ingest -> tracker -> eptz as separate processes through a real router.

A generated 2 s clip (640x360) is played by the ingest; the tracker turns its previews
into StepTracks (ground truth from the clip's annotation files, aligned to the ingest's
frame indices, or the live tracker on the pixels); the test plays the attention
controller, answering every StepTracks with a decision for one track, and checks that the
cropper sends crops for exactly the chosen (track, step) pairs and that they contain the
person.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh_fixtures
from test_ingest_eptz import Inbox
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import AttentionDecision, StepTracks

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

STEP_FRAMES = 15
FRAMES_EVERY = 5


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from stare.synth import SceneSpec, write_scene
    from stare.virat import load_clip

    out = tmp_path_factory.mktemp("frontend")
    scene = write_scene(out / "SYNTH_1_000",
                        SceneSpec(width=640, height=360, seconds=2.0, seed=5, people=2))
    return out / "SYNTH_1_000", scene.video, load_clip(out / "SYNTH_1_000")


def _start(module: str, router: str, camera: str, log: Path, *flags: str) -> subprocess.Popen:
    with log.open("w") as out:
        return subprocess.Popen(
            [sys.executable, "-m", module, "--connect", router, "--camera", camera,
             "--stats-interval", "0.2", *flags],
            cwd=ROOT, env=child_env(), stdout=out, stderr=subprocess.STDOUT)


def _play(router, zsession, clip, tmp_path: Path, camera: str, tracking: list[str],
          ingest: tuple[str, ...] = ()):
    """Run the three services on the clip, deciding one track per step (round robin);
    (the decisions by step, every StepTracks, the inbox) once the final step is cropped.
    ``ingest``: more ingest flags."""
    prefix, video, _ = clip
    inbox = Inbox(zsession, camera)
    steps: list[StepTracks] = []
    lock = threading.Lock()

    def on_tracks(sample) -> None:
        with lock:
            steps.append(codec.decode(sample.payload, StepTracks))

    sub = zsession.declare_subscriber(keys.tracks(camera), on_tracks)
    decide = zsession.declare_publisher(keys.attention(camera))
    procs = [
        _start("stare.services.tracker", router, camera, tmp_path / "tracker.log", *tracking,
               "--no-lockstep", "--wait-for", "", "--step-frames", str(STEP_FRAMES)),
        _start("stare.services.eptz", router, camera, tmp_path / "eptz.log"),
    ]
    decisions: dict[int, list[int]] = {}
    try:
        procs.append(_start(
            "stare.services.ingest", router, camera, tmp_path / "ingest.log",
            "--source", str(video),
            "--rate", "realtime", "--frames", "shm", "--frames-every", str(FRAMES_EVERY),
            "--step-frames", str(STEP_FRAMES), "--wait-for", "tracker", "--wait-for", "eptz",
            *ingest))
        deadline = time.monotonic() + 30
        while not (steps and steps[-1].final and len(decisions) == len(steps)):
            assert time.monotonic() < deadline, "no final StepTracks within 30 s: " + (
                tmp_path / "tracker.log").read_text()[-2000:]
            with lock:
                todo = [s for s in steps if s.step not in decisions]
            for msg in todo:  # the attention controller: one track per step, in turn
                ids = [t.track_id for t in msg.tracks]
                chosen = [ids[msg.step % len(ids)]] if ids and msg.step != 1 else []
                decisions[msg.step] = chosen
                decide.put(codec.encode(AttentionDecision(
                    camera_id=camera, step=msg.step, t_ns=time.time_ns(), policy="test",
                    budget=1, chosen_track_ids=chosen)))
            time.sleep(0.01)
        assert procs[2].wait(20) == 0, (tmp_path / "ingest.log").read_text()
        wanted = {(t, s.step) for s in steps for t in decisions[s.step]}
        wait_for(lambda: {(c.track_id, c.step) for c in list(inbox.crops)} >= wanted, 10,
                 "crops of every decided track")
        time.sleep(0.3)  # nothing else may come
    finally:
        for proc in procs:
            stop_process(proc)
        sub.undeclare()
        decide.undeclare()
        inbox.close()
    return decisions, steps, inbox


def _inside(box, x: float, y: float, slack: float = 0.0) -> bool:
    bx, by, bw, bh = box
    return bx - slack <= x <= bx + bw + slack and by - slack <= y <= by + bh + slack


def test_groundtruth_tracks_through_the_front_end(router, zsession, clip, tmp_path):
    decisions, steps, inbox = _play(router, zsession, clip, tmp_path, "fe-gt",
                                    ["--tracking", "groundtruth", "--annotations",
                                     str(clip[0])])
    annotations = clip[2]
    assert [s.step for s in steps] == list(range(len(steps))) and steps[-1].final
    assert len({t for chosen in decisions.values() for t in chosen}) >= 2
    crops = list(inbox.crops)
    expected = {(t, f) for s in steps for t in decisions[s.step]
                for f in range(s.frame_start, s.frame_end) if f % FRAMES_EVERY == 0}
    got = {(c.track_id, c.frame_index) for c in crops}
    assert got <= expected and len(got) >= 0.9 * len(expected)  # frames are best effort
    tracks = annotations.person_tracks()
    present_before = {(t.track_id, s.step + 1) for s in steps for t in s.tracks}
    for crop in crops:
        x, y, w, h = crop.region_xywh_px
        box = tracks[crop.track_id].box_at(crop.frame_index)
        clamped = x == 0 or y == 0 or x + w == 640 or y + h == 360
        if not clamped and (crop.track_id, crop.step) in present_before:
            assert _inside(box, x + w / 2, y + h / 2), (crop.track_id, crop.frame_index)
        bx, by, bw, bh = box
        assert _inside((x, y, w, h), bx, by, 8) and _inside((x, y, w, h), bx + bw, by + bh, 8)


def test_live_tracks_through_the_front_end(router, zsession, clip, tmp_path):
    # as pipelines/virat-synthetic.yaml: the tracker sees every 2nd frame of each step
    decisions, steps, inbox = _play(router, zsession, clip, tmp_path, "fe-live",
                                    ["--tracking", "live"],
                                    ("--preview-every", "2", "--preview-quality", "95"))
    assert [s.step for s in steps] == list(range(len(steps))) and steps[-1].final
    crops = list(inbox.crops)
    chosen = {(t, s) for s, ids in decisions.items() for t in ids}
    assert crops and {(c.track_id, c.step) for c in crops} <= chosen
    people = clip[2].person_tracks()
    on_a_person = sum(
        any(_inside(b, c.region_xywh_px[0] + c.region_xywh_px[2] / 2,
                    c.region_xywh_px[1] + c.region_xywh_px[3] / 2, 4)
            for b in (t.box_at(c.frame_index) for t in people.values()) if b is not None)
        for c in crops)
    assert on_a_person >= 0.75 * len(crops), (on_a_person, len(crops))
