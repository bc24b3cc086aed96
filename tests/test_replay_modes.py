"""``stare replay`` on hand-made recordings: selection, counting, damage, bad settings;
and the plumbing of ``stare bench recording`` (not its speed)."""

from __future__ import annotations

import io
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh_fixtures
from zenoh_fixtures import ROOT, child_env

from stare.schemas import codec, keys
from stare.schemas.messages import Heartbeat, StepTracks, TrackBox
from stare.services.recorder import McapFile

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

CAMERA = "replay-modes"


def _tracks(step: int) -> StepTracks:
    return StepTracks(camera_id=CAMERA, step=step, t_ns=step, frame_start=15 * step,
                      frame_end=15 * step + 15,
                      tracks=[TrackBox(track_id=1, bbox_xywh_px=(1.0, 2.0, 3.0, 4.0))])


def _write(path: Path, n: int = 10, *, bad: bool = False) -> None:
    f = McapFile(path, 1024)  # small chunks: a truncated file keeps the early ones
    t0 = time.time_ns()
    for step in range(n):
        f.write(keys.tracks(CAMERA), codec.encode(_tracks(step)), t0 + step * 10_000_000,
                step)
        f.write(keys.heartbeat("x", "x-1"), codec.encode(Heartbeat(
            service="x", instance="x-1", t_ns=t0, pid=1)), t0 + step * 10_000_000 + 1, 0)
    if bad:
        f.write(keys.tracks(CAMERA), b"\x93not a message", t0 + n * 10_000_000, 0)
    f.finish()


class _Count:
    def __init__(self, session, key: str) -> None:
        self.lock = threading.Lock()
        self.got: list[StepTracks] = []
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        with self.lock:
            self.got.append(codec.decode(sample.payload, StepTracks))


def _replay(router: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "stare", "replay", *args, "--connect", router,
                           "--wait-for", "", "--camera", CAMERA], cwd=ROOT, env=child_env(),
                          capture_output=True, text=True, timeout=60)


def test_max_speed_replays_the_tracks_and_counts_the_rest(router, zsession, tmp_path):
    path = tmp_path / "a.mcap"
    _write(path, bad=True)
    count = _Count(zsession, keys.tracks(CAMERA))
    try:
        time.sleep(0.2)
        run = _replay(router, str(path), "--speed", "max")
        deadline = time.monotonic() + 5
        while len(count.got) < 10 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        count.sub.undeclare()
    assert run.returncode == 1, run.stdout + run.stderr  # the undecodable one was dropped
    assert "sent 10 messages (tracks 10;" in run.stdout, run.stdout
    assert "dropped 1 (failed 0, undecodable 1); skipped 10 on other keys" in run.stdout
    assert [m.step for m in count.got] == list(range(10))


def test_timed_replay_of_a_truncated_file_says_how_far_it_got(router, tmp_path):
    path = tmp_path / "cut.mcap"
    _write(path, 40)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    run = _replay(router, str(path), "--speed", "20", "--keys", keys.tracks(CAMERA))
    assert run.returncode == 1, run.stdout + run.stderr
    assert "is damaged (" in run.stdout, run.stdout
    assert "the last good record ends at byte" in run.stdout, run.stdout
    sent = int(run.stdout.split("sent ")[1].split()[0])
    skipped = int(run.stdout.split("skipped ")[1].split()[0])
    assert 0 < sent < 40 and 0 < skipped < 40  # the heartbeats are not selected


def test_bad_settings_exit_2(router, tmp_path):
    path = tmp_path / "b.mcap"
    _write(path, 2)
    run = _replay(router, str(path), "--speed", "2", "--lockstep")
    assert run.returncode == 2 and "either --speed or --lockstep" in run.stderr
    run = _replay(router, str(tmp_path / "missing.mcap"))
    assert run.returncode == 2 and "no such recording" in run.stderr, run.stderr
    run = subprocess.run([sys.executable, "-m", "stare", "replay", str(path), "--lockstep",
                          "--connect", router, "--camera", "other-cam", "--wait-for", ""],
                         cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and f"pass --camera {CAMERA}" in run.stderr, run.stderr
    run = _replay(router, str(path), "--speed", "0")
    assert run.returncode == 2 and "--speed must be > 0" in run.stderr, run.stderr
    from stare.cli.main import main

    assert main(["replay"]) == 2


def test_bench_recording_quick_structure(tmp_path):
    from stare.cli.bench import load_suite

    out = io.StringIO()
    report = load_suite("recording").run(quick=True, cases=["tracks"], out=out,
                                         json_path=tmp_path / "r.json")
    [case] = report["cases"]
    m = case["median"]
    assert case["case"] == "tracks" and m["messages"] == 2000
    assert m["record_lost"] == 0 and m["replay_sent"] == 2000 and m["replay_dropped"] == 0
    assert m["replay_received"] == 2000
    assert m["record_msg_per_s"] > 0 and m["replay_msg_per_s"] > 0
    assert "record msg/s" in out.getvalue() and (tmp_path / "r.json").is_file()
    with pytest.raises(ValueError, match="unknown case"):
        load_suite("recording").run(cases=["nope"])


def test_eval_on_a_recording_cut_short_scores_the_steps_it_has(tmp_path):
    from stare.evaluation.recording import evaluate_recording
    from stare.loop.handlers import AnnotationSourceHandler
    from stare.loop.inputs import load_clips
    from stare.services.mcap_io.reader import read_tracks
    from stare.synth.annotations import make_annotation_set

    clip_dir = tmp_path / "clip"
    make_annotation_set(clip_dir, 1, people_at_once=3, seconds=10.0, seed=0)
    source = AnnotationSourceHandler(load_clips(clip_dir)[0], CAMERA)
    path = tmp_path / "short.mcap"
    f = McapFile(path, 1024 * 1024)
    for step in range(12):  # of 20: the session was stopped
        f.write(keys.tracks(CAMERA), codec.encode(source.step_message(step)), step, step)
    f.finish()
    grammars = ROOT / "pipelines" / "virat" / "grammars"
    report = evaluate_recording(read_tracks(path), clip_dir, grammars, ["mmia"], seeds=1,
                                progress=False)
    assert report["recording"]["n_steps"] == 12 and not report["recording"]["complete"]
    [seed] = report["policies"]["mmia"]["per_seed"]
    live = {i for s in range(12) for i in source.live_at(s)}
    assert sorted(t["track_id"] for t in seed["tracks"]) == sorted(live)
    assert seed["track_steps"] == sum(len(source.live_at(s)) for s in range(12))


def test_the_replay_waits_for_the_services_the_recording_saw(tmp_path):
    from stare.schemas.messages import Heartbeat
    from stare.services.replay_input import recorded_services

    path = tmp_path / "beats.mcap"
    f = McapFile(path, 1024 * 1024)
    for service, instance in (("eptz", "eptz-cam0"), ("parser", "parser-cam0-1"),
                              ("tracker", "tracker-cam0"), ("detector", "detector-other"),
                              ("recorder", "recorder-cam0")):
        beat = Heartbeat(service=service, instance=instance, t_ns=1, pid=1, step=0)
        f.write(keys.heartbeat(service, instance), codec.encode(beat), 1, 1)
    f.finish()
    # the pixel loop's services on this camera; not the tracker (replayed), nor the
    # recorder, nor another camera's detector
    assert recorded_services((str(path),), "cam0") == ("eptz", "parser")
    empty = tmp_path / "none.mcap"
    McapFile(empty, 1024 * 1024).finish()
    assert recorded_services((str(empty),), "cam0") == ("attention", "simdetector", "parser")
