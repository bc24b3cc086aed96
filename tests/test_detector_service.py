"""The detector service as a process behind a real router: crops in, likelihoods out."""

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from zenoh_fixtures import ROOT, child_env, router, stop_process, wait_for, zsession  # noqa: F401

from stare.schemas import codec, keys
from stare.schemas.messages import ActionLikelihoods, AttentionDecision, Image, ServiceStats
from stare.virat import TERMINALS

CAMERA = "dcam"
MODEL = ROOT / "models" / "svm-synthetic"


@pytest.fixture(scope="module")
def person_crops(tmp_path_factory):
    """JPEG crops of one generated person over two steps, cropped as the ePTZ does."""
    import cv2

    from stare.synth import SceneSpec, write_scene
    from stare.virat import load_clip
    from stare.vision.windows import crop_window, propose_window

    out = tmp_path_factory.mktemp("clip")
    prefix = write_scene(out / "SYNTH_4_000", SceneSpec(width=640, height=360, seconds=4,
                                                        seed=(4, 0), people=2,
                                                        walkers=0)).files.prefix
    track_id, track = next(iter(load_clip(prefix).person_tracks().items()))
    cap = cv2.VideoCapture(str(prefix.with_name(prefix.name + ".mp4")))
    seen = {}
    frame_index = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        box = track.box_at(frame_index)
        if box is not None and box[2] > 0:
            crop = crop_window(frame, propose_window(box, 0.0, (640, 360)))
            seen[frame_index] = cv2.imencode(".jpg", crop)[1].tobytes()
        frame_index += 1
    cap.release()
    first = next(s for s in range(frame_index // 15)
                 if all(f in seen for f in range(s * 15, s * 15 + 30)))
    crops = [(f, seen[f]) for f in range(first * 15, first * 15 + 30)]
    return track_id, crops


def image(track, frame, data, step=None, encoding="jpeg"):
    return Image(camera_id=CAMERA, step=frame // 15 if step is None else step, t_ns=1,
                 frame_index=frame, region_xywh_px=(0, 0, 128, 128), width_px=128,
                 height_px=128, encoding=encoding, data=data, track_id=track, zoom=0.5)


class Collect:
    def __init__(self, session):
        self.lock = threading.Lock()
        self.actions: list[ActionLikelihoods] = []
        self.stats: list[ServiceStats] = []
        self.subs = [
            session.declare_subscriber(keys.actions_all(CAMERA), self._on_actions),
            session.declare_subscriber(keys.stats("detector", "detector-dcam"), self._on_stats),
        ]

    def _on_actions(self, sample):
        with self.lock:
            self.actions.append(codec.decode(sample.payload, ActionLikelihoods))

    def _on_stats(self, sample):
        with self.lock:
            self.stats.append(codec.decode(sample.payload, ServiceStats))

    def close(self):
        for s in self.subs:
            s.undeclare()


def test_crops_in_likelihoods_out(router, zsession, person_crops, tmp_path):  # noqa: F811
    assert MODEL.is_dir(), "the shipped model models/svm-synthetic is missing"
    track, crops = person_crops
    other = track + 1000
    got = Collect(zsession)
    log = tmp_path / "detector.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "stare.services.detector", "--connect", router,
             "--camera", CAMERA,
             "--model", str(MODEL), "--stats-interval", "0.2", "--missing-timeout", "3"],
            cwd=ROOT, env=child_env(), stdout=out, stderr=subprocess.STDOUT)
    try:
        wait_for(lambda: got.stats, 30, "the detector's first stats")
        put = {k: zsession.declare_publisher(k) for k in
               (keys.crops(CAMERA, track), keys.crops(CAMERA, other), keys.attention(CAMERA))}
        first_step = crops[0][0] // 15
        for step, chosen in ((first_step, [track, other]), (first_step + 1, [track])):
            decision = AttentionDecision(camera_id=CAMERA, step=step, t_ns=1, policy="mmia",
                                         budget=2, chosen_track_ids=chosen)
            put[keys.attention(CAMERA)].put(codec.encode(decision))
        time.sleep(0.3)
        # The crops in order (the unchosen track's must cost nothing), then a JPEG that
        # does not decode and a payload that is not a message.
        for frame, data in crops:
            put[keys.crops(CAMERA, track)].put(codec.encode(image(track, frame, data)))
            if frame // 15 == first_step + 1:
                put[keys.crops(CAMERA, other)].put(codec.encode(image(other, frame, data)))
            time.sleep(0.005)
        put[keys.crops(CAMERA, track)].put(codec.encode(image(track, crops[-1][0] + 1, b"xx")))
        put[keys.crops(CAMERA, track)].put(b"\x00not msgpack")

        def answered():
            with got.lock:
                mine = [a for a in got.actions if a.track_id == track]
                missing = [a for a in got.actions if a.track_id != track]
            return (mine, missing) if len(mine) >= 2 and missing else None

        mine, missing = wait_for(answered, 30, "likelihoods of both steps")
        for a in mine:
            assert a.observed and a.source == "svm" and a.terminals == list(TERMINALS)
            v = np.array(a.likelihoods)
            assert v.sum() == pytest.approx(1) and v.min() > 0
        assert sorted(a.step for a in mine) == [first_step, first_step + 1]
        # `other` was chosen at the first step but sent no crop: reported unobserved; its
        # crops of the second step, where it was not chosen, are dropped uncomputed.
        assert [(a.track_id, a.step, a.observed) for a in missing] == [
            (other, first_step, False)]

        def counted():
            with got.lock:
                s = got.stats[-1] if got.stats else None
            done = s and s.decode_errors and all(
                s.extra.get(k) for k in ("unchosen_crops", "missing_crops", "malformed_crops"))
            return s if done else None

        stats = wait_for(counted, 10, "the malformed and unchosen crops in the stats")
        assert stats.extra.get("malformed_crops") == 1, stats.extra
        assert stats.extra["detector_calls"] == 2 and stats.extra["steps"] == 2
        assert stats.extra["crops"] == len(crops) - stats.dropped
        assert stats.extra["missing_crops"] == 1
    finally:
        got.close()
        status = stop_process(proc)
    text = Path(log).read_text()
    assert status == 0, text
    assert "Traceback" not in text


def test_a_bad_model_exits_2_naming_the_file(router, tmp_path):  # noqa: F811
    proc = subprocess.run(
        [sys.executable, "-m", "stare.services.detector", "--connect", router, "--camera", CAMERA,
         "--model", str(tmp_path / "nothing")], cwd=ROOT, env=child_env(),
        capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "nothing/model.json: model file not found" in proc.stderr + proc.stdout


PIPELINE = ROOT / "pipelines" / "virat-synthetic.yaml"


def test_the_pixel_pipeline_file_is_complete():
    from stare.services.pipeline import apply_sets, check_keys, check_parameters, load_pipeline

    pipeline = apply_sets(load_pipeline(PIPELINE), [])
    assert check_keys(pipeline) == []
    check_parameters(pipeline)
    services = {n.service for n in pipeline.nodes}
    assert services == {"ingest", "tracker", "eptz", "detector", "parser", "attention",
                        "recorder", "viewer"}
    written = {key: n.id for n in pipeline.nodes for key in n.writes}
    assert written["stare/cam0/crops/*"] == "eptz"
    assert written["stare/cam0/actions/*"] == "detector"
    assert "stare/cam0/attention" in pipeline.node("eptz").reads
    assert Path(pipeline.node("detector").parameters["model"]) == MODEL


def test_the_pixel_pipeline_runs_from_video_to_likelihoods_without_losing_crops(
        router, zsession, tmp_path):  # noqa: F811
    """Every node its own process, in lockstep, with the detector slowed down (the test
    hook sleeps 80 ms before each message, 1.2 s per observed step of 15 crops, so the
    loop lags the real-time video; without --max-ahead 8 chosen windows lose their frames
    and are reported unobserved): the ingest paces itself on the tracker, so every chosen
    window gets its crops (none evicted or reported missing) and is answered."""
    lock = threading.Lock()
    got: list[ActionLikelihoods] = []
    chosen: set[tuple[int, int]] = set()
    stats: dict[str, ServiceStats] = {}

    def on_stats(sample):
        msg = codec.decode(sample.payload, ServiceStats)
        with lock:
            stats[msg.service] = msg

    def on_decision(sample):
        msg = codec.decode(sample.payload, AttentionDecision)
        with lock:
            chosen.update((t, msg.step) for t in msg.chosen_track_ids)

    subs = [zsession.declare_subscriber(keys.actions_all("cam0"), lambda s: got.append(
                codec.decode(s.payload, ActionLikelihoods))),
            zsession.declare_subscriber(keys.attention("cam0"), on_decision),
            zsession.declare_subscriber(keys.stats_all(), on_stats)]
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "stare", "run", str(PIPELINE), "--connect", router,
             "--set", "ingest.source=synth:seed=2,seconds=8,size=1280x720,fps=30",
             "--set", f"recorder.out={tmp_path / 'rec'}", "--without", "viewer"],
            cwd=ROOT, env=child_env(STARE_FAULT="detector:delay_ms:80"),
            capture_output=True, text=True, timeout=240)
        time.sleep(0.5)  # the final stats
    finally:
        for sub in subs:
            sub.undeclare()
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stdout + proc.stderr
    observed = [a for a in got if a.observed]
    assert observed, f"no observed likelihoods among {len(got)} answers"
    assert all(a.source == "svm" and a.terminals == list(TERMINALS) for a in observed)
    assert [a for a in got if not a.observed] == []
    assert {(a.track_id, a.step) for a in observed} == chosen
    extra = {name: stats[name].extra for name in ("ingest", "eptz", "detector")}
    assert extra["ingest"].get("paced_waits", 0) > 0, extra["ingest"]  # the hook made it lag
    assert extra["ingest"].get("pace_timeouts", 0) == 0
    assert extra["eptz"]["frames_in"] == extra["ingest"]["frames"] == 240  # none dropped
    assert extra["eptz"].get("frames_evicted", 0) == 0, extra["eptz"]
    assert extra["eptz"].get("frames_late", 0) == 0, extra["eptz"]
    assert extra["detector"].get("missing_crops", 0) == 0, extra["detector"]
    assert extra["detector"]["detector_calls"] == len(chosen)
