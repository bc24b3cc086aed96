"""The ingest service: its pieces in-process, and a generated scene played over Zenoh."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import cv2
import msgspec
import numpy as np
import pytest
import zenoh_fixtures
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import Image, ServiceStats
from stare.services.ingest import (
    IngestConfig,
    full_image,
    preview_image,
    previews_frame,
    shm_enabled,
    shrink,
)
from stare.services.ingest_source import synth_spec

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

CAMERA = "ingest-test"


def test_shrink_is_an_area_average():
    image = np.zeros((720, 1280, 3), np.uint8)
    image[::2, ::2] = 200  # one pixel in four
    small = shrink(image, (320, 180))
    assert small.shape == (180, 320, 3)
    assert np.abs(small.astype(int) - 50).max() <= 1
    assert shrink(image, (1280, 720)) is image
    assert shrink(image, (500, 300)).shape == (300, 500, 3)


def test_preview_and_full_images():
    config = IngestConfig(source="x", camera=CAMERA, preview_scale=0.25, step_frames=10)
    image = np.full((360, 640, 3), 90, np.uint8)
    preview = codec.validate(preview_image(config, image, 23, 5))
    assert (preview.width_px, preview.height_px, preview.zoom) == (160, 90, 0.25)
    assert (preview.step, preview.frame_index, preview.region_xywh_px) == (2, 23, (0, 0, 640, 360))
    decoded = cv2.imdecode(np.frombuffer(preview.data, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (90, 160, 3) and abs(int(decoded.mean()) - 90) <= 2
    full = codec.decode(codec.encode(full_image(config, image, 23, 5)), Image)
    assert (full.encoding, full.width_px, full.height_px, full.zoom) == ("bgr8", 640, 360, 1.0)
    assert full.data == image.tobytes()


def test_synth_source_settings():
    from stare.synth import SceneSpec

    spec = synth_spec("synth:size=320x240,seconds=1.5,people=2,noise=off,seed=4", SceneSpec)
    assert (spec.width, spec.height, spec.seconds, spec.people, spec.noise, spec.seed) == (
        320, 240, 1.5, 2, False, 4)
    with pytest.raises(ValueError, match="unknown synth source setting 'colour'"):
        synth_spec("synth:colour=red", SceneSpec)
    with pytest.raises(ValueError, match="people must be a number"):
        synth_spec("synth:people=many", SceneSpec)
    with pytest.raises(ValueError, match="expected NAME=VALUE"):
        synth_spec("synth:people", SceneSpec)


def test_preview_every_k_th_frame_counted_from_each_step_start():
    config = IngestConfig(source="x", step_frames=15, preview_every=2)
    got = [i for i in range(45) if previews_frame(config, i)]
    assert got[:9] == [0, 2, 4, 6, 8, 10, 12, 14, 15]  # 15 starts step 1
    assert [i for i in got if i % 15 == 0] == [0, 15, 30] and len(got) == 24
    assert all(previews_frame(IngestConfig(source="x"), i) for i in range(40))


def test_config_needs_a_source_and_shm_follows_the_zenoh_config(tmp_path):
    with pytest.raises(ValueError, match="--source is required"):
        IngestConfig()
    assert shm_enabled(IngestConfig(source="x"))
    off = tmp_path / "off.json5"
    off.write_text('{transport: {shared_memory: {enabled: false}}}')
    assert not shm_enabled(IngestConfig(source="x", zenoh_config=str(off)))
    result = subprocess.run(
        [sys.executable, "-m", "stare.services.ingest", "--source", "x.mp4", "--zenoh-config",
         str(off)], cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and "use --frames plain" in result.stderr


def test_a_generated_scene_in_real_time_with_plain_frames(router, zsession, tmp_path):
    got: dict[str, list] = {"preview": [], "frames": [], "stats": []}
    lock = threading.Lock()

    def on(kind: str, type_):
        def cb(sample) -> None:
            msg = codec.decode(sample.payload, type_)
            with lock:
                got[kind].append(msg)
        return cb

    subs = [zsession.declare_subscriber(keys.preview(CAMERA), on("preview", Image)),
            zsession.declare_subscriber(keys.frames(CAMERA), on("frames", Image)),
            zsession.declare_subscriber(keys.stats("ingest", f"ingest-{CAMERA}"),
                                        on("stats", ServiceStats))]
    log = tmp_path / "ingest.log"
    try:
        with log.open("w") as out:
            proc = subprocess.Popen(
                [sys.executable, "-m", "stare.services.ingest", "--connect", router, "--camera",
                 CAMERA, "--source", "synth:size=320x240,seconds=1,people=1,seed=2",
                 "--rate", "realtime", "--frames", "plain", "--frames-every", "2",
                 "--preview-scale", "0.5"], cwd=ROOT, env=child_env(), stdout=out,
                stderr=subprocess.STDOUT)
        try:
            assert proc.wait(30) == 0, log.read_text()
        finally:
            stop_process(proc)
        wait_for(lambda: any(p.final for p in got["preview"]), 5, "the end-of-stream marker")
        time.sleep(0.2)
    finally:
        for sub in subs:
            sub.undeclare()
    frames = [p for p in got["preview"] if not p.final]
    assert len(frames) >= 24 and {(p.width_px, p.height_px) for p in frames} == {(160, 120)}
    assert [p.frame_index for p in got["preview"] if p.final] == [30]
    assert {f.frame_index % 2 for f in got["frames"]} == {0} and len(got["frames"]) >= 12
    first = got["frames"][0]
    assert (first.encoding, first.width_px, first.height_px) == ("bgr8", 320, 240)
    last = max(got["stats"], key=lambda s: s.t_ns)
    assert last.extra["frames"] == 30 and last.extra["frames_plain"] == 15
    assert last.extra["previews"] == 30
    assert last.extra["play_s"] >= 0.9  # 30 frames paced at 30 fps


def test_a_corrupt_frame_is_skipped_but_keeps_its_index(router, zsession, tmp_path):
    frames_dir = tmp_path / "frames"
    frames_dir.mkdir()
    for i in range(6):
        cv2.imwrite(str(frames_dir / f"{i:04d}.png"), np.full((120, 160, 3), 40 * i, np.uint8))
    (frames_dir / "0003.png").write_bytes(b"\x89PNG broken")
    got: list[Image] = []
    lock = threading.Lock()

    def on_preview(sample) -> None:
        with lock:
            got.append(codec.decode(sample.payload, Image))

    sub = zsession.declare_subscriber(keys.preview("corrupt"), on_preview)
    try:
        result = subprocess.run(
            [sys.executable, "-m", "stare.services.ingest", "--connect", router, "--camera",
             "corrupt", "--source", str(frames_dir), "--rate", "max", "--frames", "off",
             "--step-frames", "2"], cwd=ROOT, env=child_env(), capture_output=True, text=True,
            timeout=30)
        assert result.returncode == 0, result.stderr
        assert "skipped frame 3: 0003.png cannot be decoded" in result.stderr
        wait_for(lambda: any(p.final for p in got), 5, "the end-of-stream marker")
    finally:
        sub.undeclare()
    assert [(p.frame_index, p.step, p.final) for p in got] == [
        (0, 0, False), (1, 0, False), (2, 1, False), (4, 2, False), (5, 2, False), (6, 2, True)]


class _FakeService:
    """What `FramePublisher` uses of a `Service`: a session that declares publishers."""

    def __init__(self) -> None:
        self.puts: list = []
        self.counts: dict[str, float] = {}
        self.session = self

    def declare_publisher(self, key, **_options):
        assert key == keys.frames(CAMERA)
        return self

    def put(self, payload) -> None:
        self.puts.append(payload)

    def undeclare(self) -> None:
        pass

    def count(self, name: str, n: float = 1) -> None:
        self.counts[name] = self.counts.get(name, 0) + n

    def stamp(self, key, msg):
        from stare.services.runtime.accounting import Stamper

        self.stamper = getattr(self, "stamper", Stamper("ingest/test"))
        msgspec.structs.force_setattr(msg, "origin", self.stamper.stamp(key))
        return msg


def test_frames_go_to_shared_memory_and_fall_back_to_plain_when_the_pool_is_full():
    from zenoh.shm import ZShmMut

    from stare.services.ingest import FramePublisher

    svc = _FakeService()
    config = IngestConfig(source="x", camera=CAMERA, frames="shm", shm_pool_frames=2)
    frames = FramePublisher(svc, config)  # type: ignore[arg-type]
    image = np.full((360, 640, 3), 7, np.uint8)
    msgs = [full_image(config, image, i, 1) for i in range(3)]
    for msg in msgs:  # the puts hold their buffers, as slow readers would
        frames.publish(msg)
    assert [type(p) for p in svc.puts] == [ZShmMut, ZShmMut, bytes]
    assert svc.counts == {"frames_shm": 2, "shm_fallbacks": 1, "frames_plain": 1}
    assert codec.decode(bytes(svc.puts[0]), Image).data == image.tobytes()
    assert codec.decode(svc.puts[2], Image) == codec.decode(codec.encode(msgs[2]), Image)
    # every frame numbered, shared memory or not
    assert [codec.decode(bytes(p), Image).origin.seq for p in svc.puts] == [0, 1, 2]
