"""Ingest -> ePTZ through a real router: a generated clip, tracks from its annotation files.

The ingest plays a 2 s clip (640x360) as fast as it decodes, full frames through Zenoh
shared memory, paced by the tracks (``--max-ahead``: reliable frames, none dropped); the
test plays the tracker and the attention, publishing each step's tracks (from the clip's
annotation files) and a decision, and checks that crops arrive for exactly the chosen
(track, frame) pairs and contain the person.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh_fixtures
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import AttentionDecision, Image, ServiceStats

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

CAMERA = "eptz-test"
STEP_FRAMES = 15
CROP_EVERY = 5


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from stare.synth import SceneSpec, write_scene
    from stare.virat import load_clip

    out = tmp_path_factory.mktemp("clip")
    scene = write_scene(out / "SYNTH_0_000",
                        SceneSpec(width=640, height=360, seconds=2.0, seed=3, people=2))
    return scene.video, load_clip(out / "SYNTH_0_000"), scene.plan.n_frames


def _start(module: str, router: str, log: Path, *flags: str) -> subprocess.Popen:
    with log.open("w") as out:
        return subprocess.Popen(
            [sys.executable, "-m", module, "--connect", router, "--camera", CAMERA,
             "--stats-interval", "0.2", *flags],
            cwd=ROOT, env=child_env(), stdout=out, stderr=subprocess.STDOUT)


class Inbox:
    """Every message of the test's subscriptions, decoded, with the payload's SHM flag."""

    def __init__(self, session, camera: str = CAMERA) -> None:
        self.camera = camera
        self.lock = threading.Lock()
        self.crops: list[Image] = []
        self.previews: list[Image] = []
        self.frames_shm: list[bool] = []
        self.stats: dict[str, ServiceStats] = {}
        self.subs = [
            session.declare_subscriber(keys.crops_all(camera), self._on(self.crops)),
            session.declare_subscriber(keys.preview(camera), self._on(self.previews)),
            session.declare_subscriber(keys.frames(camera), self._on_frame),
            session.declare_subscriber(keys.stats_all(), self._on_stats),
        ]

    def _on(self, into: list):
        def on_sample(sample) -> None:
            msg = codec.decode(sample.payload, Image)
            with self.lock:
                into.append(msg)
        return on_sample

    def _on_frame(self, sample) -> None:
        if len(sample.payload) < 1000:
            return  # the test's own garbage
        with self.lock:
            self.frames_shm.append(sample.payload.as_shm() is not None)

    def _on_stats(self, sample) -> None:
        msg = codec.decode(sample.payload, ServiceStats)
        with self.lock:  # the newest: best-effort stats may overtake the reliable last ones
            old = self.stats.get(msg.service)
            if msg.camera_id == self.camera and (old is None or old.t_ns < msg.t_ns):
                self.stats[msg.service] = msg

    def extra(self, service: str, name: str) -> float | None:
        with self.lock:
            stats = self.stats.get(service)
        return None if stats is None else stats.extra.get(name)

    def decode_errors(self, service: str) -> int:
        with self.lock:
            stats = self.stats.get(service)
        return 0 if stats is None else stats.decode_errors

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def _put(session, key: str, payload: bytes) -> None:
    from stare.services.runtime.session import publisher_options

    # the key's own QoS: tracks and decisions are reliable and never dropped, as the
    # services send them (a default publisher drops under congestion)
    publisher = session.declare_publisher(key, **publisher_options(key))
    try:
        publisher.put(payload)
    finally:
        publisher.undeclare()


def test_crops_only_for_chosen_tracks_and_they_contain_the_person(router, zsession, clip,
                                                                   tmp_path):
    from stare.loop.handlers import AnnotationSourceHandler

    video, annotations, n_frames = clip
    source = AnnotationSourceHandler(annotations, CAMERA, STEP_FRAMES)
    inbox = Inbox(zsession)
    # crops and previews lossless (reliable, blocking): a test process slow to read them
    # on a loaded machine holds the publishers back instead of losing any
    eptz = _start("stare.services.eptz", router, tmp_path / "eptz.log", "--frame-queue", "64",
                  "--lossless", "crops")
    ingest = None
    try:
        wait_for(lambda: inbox.extra("eptz", "frames_buffered") is not None, 20,
                 "the eptz service's first stats")
        # Paced by the tracks (--max-ahead): full frames are sent reliably and never
        # dropped, however loaded the machine; this test plays the tracker's part.
        ingest = _start("stare.services.ingest", router, tmp_path / "ingest.log", "--source",
                        str(video), "--rate", "max", "--frames", "shm", "--step-frames",
                        str(STEP_FRAMES), "--preview-scale", "0.25", "--frames-every",
                        str(CROP_EVERY), "--wait-for", "eptz", "--max-ahead", "2",
                        "--lossless", "preview")

        def ingest_live() -> bool:
            replies = zsession.liveliness().get(
                keys.liveliness("ingest", f"ingest-{CAMERA}"), timeout=0.5)
            return any(r.ok is not None for r in replies)

        wait_for(ingest_live, 20, "the ingest's liveliness (its tracks subscription is up)")
        # malformed payloads are counted, and the service goes on
        _put(zsession, keys.attention(CAMERA), b"\xc1 not msgpack")
        _put(zsession, keys.frames(CAMERA), b"garbage")
        wait_for(lambda: inbox.decode_errors("eptz") >= 2, 10,
                 "the two malformed payloads counted")

        expected: set[tuple[int, int]] = set()
        seen_before: set[tuple[int, int]] = set()  # (track, step) also in the step before
        for step in range(source.n_steps):
            tracks = source.step_message(step)
            ids = [t.track_id for t in tracks.tracks]
            seen_before |= {(i, step) for i in ids if step and i in source.live_at(step - 1)}
            chosen = [] if step == 1 or not ids else [ids[step % len(ids)]]
            expected |= {(chosen[0], f) for f in range(tracks.frame_start, tracks.frame_end)
                         if f % CROP_EVERY == 0} if chosen else set()
            _put(zsession, keys.tracks(CAMERA), codec.encode(tracks))
            _put(zsession, keys.attention(CAMERA), codec.encode(AttentionDecision(
                camera_id=CAMERA, step=step, t_ns=1, policy="test", budget=1,
                chosen_track_ids=chosen)))
        assert ingest.wait(60) == 0, (tmp_path / "ingest.log").read_text()
        assert len({t for t, _ in expected}) >= 2, "the clip should show two people"
        wait_for(lambda: {(c.track_id, c.frame_index) for c in list(inbox.crops)} >= expected,
                 60, "the crops of every chosen track and frame")
        wait_for(lambda: inbox.extra("eptz", "crops") == len(expected), 30,
                 "the eptz stats after the last crop")
        wait_for(lambda: any(p.final for p in list(inbox.previews)), 30,
                 "the final preview marker (after every preview)")
    finally:
        for proc in (ingest, eptz):
            if proc is not None:
                stop_process(proc)
        inbox.close()

    crops = list(inbox.crops)
    assert {(c.track_id, c.frame_index) for c in crops} == expected
    assert len(crops) == len(expected)
    tracks = annotations.person_tracks()
    width, height = 640, 360
    for crop in crops:
        assert (crop.width_px, crop.height_px, crop.encoding) == (128, 128, "jpeg")
        assert crop.step == crop.frame_index // STEP_FRAMES
        x, y, w, h = crop.region_xywh_px
        assert 0 <= x and 0 <= y and x + w <= width and y + h <= height
        assert w >= 128 and h >= 128 and crop.zoom == pytest.approx(min(128 / w, 128 / h, 1))
        pixels = cv2.imdecode(np.frombuffer(crop.data, np.uint8), cv2.IMREAD_COLOR)
        assert pixels.shape == (128, 128, 3)
        bx, by, bw, bh = tracks[crop.track_id].box_at(crop.frame_index)
        cx, cy = x + w / 2, y + h / 2
        clamped = x == 0 or y == 0 or x + w == width or y + h == height
        if not clamped and (crop.track_id, crop.step) in seen_before:  # interpolated box
            assert bx <= cx <= bx + bw and by <= cy <= by + bh, (crop.track_id, x, y, w, h)
        slack = 8  # the person moves a little within a step
        assert x - slack <= bx and bx + bw <= x + w + slack
        assert y - slack <= by and by + bh <= y + h + slack

    previews = list(inbox.previews)
    final = [p for p in previews if p.final]
    assert len(final) == 1 and final[0].frame_index == n_frames and final[0].data == b""
    frames = [p for p in previews if not p.final]
    assert sorted(p.frame_index for p in frames) == list(range(n_frames))  # none lost
    assert {(p.width_px, p.height_px, p.zoom) for p in frames} == {(160, 90, 0.25)}
    assert all(p.region_xywh_px == (0, 0, 640, 360) for p in frames)
    assert len(inbox.frames_shm) >= n_frames // CROP_EVERY * 0.8 and all(inbox.frames_shm)
    shm, plain = (inbox.extra("ingest", k) or 0 for k in ("frames_shm", "frames_plain"))
    # a full pool (readers slower than the camera) falls back to a plain put
    assert shm + plain == n_frames // CROP_EVERY and shm >= plain, (shm, plain)
    assert inbox.extra("ingest", "end_markers") == 1
    rates = {k: inbox.extra("eptz", k) for k in ("bytes_vs_all_tracks", "bytes_vs_full_frame")}
    assert 0 < rates["bytes_vs_all_tracks"] < 1 and 0 < rates["bytes_vs_full_frame"] < 0.2


def test_ingest_names_a_missing_source_and_exits_2(tmp_path):
    missing = tmp_path / "nowhere.mp4"
    result = subprocess.run(
        [sys.executable, "-m", "stare.services.ingest", "--source", str(missing)],
        cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "nowhere.mp4" in result.stderr and "does not exist" in result.stderr
