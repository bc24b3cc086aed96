"""``stare view``: a recorded session turned into the live viewer's rerun view, offline.

A short lockstep run (3 people, 10 steps) is recorded by the recorder through ``stare
run``; ``stare view FILE --save OUT.rrd`` writes the view, which is read back with
`rerun.chunk.RrdReader`. Previews and crops are checked on a small MCAP file written by
the recorder's own writer. No viewer is ever spawned.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from rerun.chunk import RrdReader
from test_replay import recorded_run
from test_viewer import read_series

from stare.cli.main import main
from stare.schemas import codec, keys
from stare.schemas.messages import ActivityBelief, Image, StepTracks, TrackBox
from stare.services.mcap_io.reader import iter_messages
from stare.services.recorder import McapFile

CAMERA = "view-test"


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    clip = tmp_path_factory.mktemp("view-clip")
    make_annotation_set(clip, 1, people_at_once=3, seconds=5.0, seed=0)
    return recorded_run(clip, tmp_path_factory.mktemp("view-run"), "mmia", CAMERA)


def test_the_view_has_an_entropy_and_mi_point_per_step_for_every_track(recording, tmp_path,
                                                                       capsys):
    out = tmp_path / "view.rrd"
    assert main(["view", str(recording), "--save", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"view: camera {CAMERA}" in printed and "open it with `rerun" in printed

    steps_of: dict[int, list[int]] = {}
    n_steps = 0
    for topic, m in iter_messages(recording):
        msg = codec.decode_for_key(topic, m.data)
        if isinstance(msg, ActivityBelief):
            steps_of.setdefault(msg.track_id, []).append(msg.step)
        elif isinstance(msg, StepTracks):
            n_steps += 1
    assert n_steps == 10 and len(steps_of) >= 3
    series = read_series(out)
    for track, steps in steps_of.items():
        assert sorted(steps) == sorted(set(steps)), "one belief per step in the recording"
        for what in ("entropy", "expected_entropy", "mutual_information"):
            assert series[f"/tracks/{track}/{what}"] == sorted(steps), (track, what)
    assert sorted(set(series["/camera/tracks"])) == list(range(n_steps))
    assert len(series["/log/decisions"]) == n_steps + len(steps_of)  # decisions + ended
    assert RrdReader(out).blueprints()  # the default layout


def test_the_default_blueprint_lays_out_camera_crops_and_two_series_views():
    from stare.services.viewer_log import blueprint

    root = blueprint([1, 2]).root_container
    left, right = root.contents
    assert [v.origin for v in left.contents] == ["/camera", "/crops"]
    names = [v.name for v in right.contents]
    assert names == ["entropy (bits)", "mutual information (bits), points: looks"]
    mi = right.contents[1]
    assert list(mi.contents) == ["/tracks/1/mutual_information", "/tracks/1/look",
                                 "/tracks/2/mutual_information", "/tracks/2/look"]


def _image(step: int, track: int | None, frame_wh=(640, 360)) -> Image:
    if track is None:  # a jpeg preview at half size
        w, h = frame_wh[0] // 2, frame_wh[1] // 2
        ok, data = cv2.imencode(".jpg", np.full((h, w, 3), 80, np.uint8))
        assert ok
        return Image(camera_id=CAMERA, step=step, t_ns=time.time_ns(), frame_index=15 * step,
                     region_xywh_px=(0.0, 0.0, *map(float, frame_wh)), width_px=w,
                     height_px=h, encoding="jpeg", data=data.tobytes(), zoom=0.5)
    pixels = np.full((32, 16, 3), 200, np.uint8)
    return Image(camera_id=CAMERA, step=step, t_ns=time.time_ns(), frame_index=15 * step,
                 region_xywh_px=(100.0, 50.0, 32.0, 64.0), width_px=16, height_px=32,
                 encoding="bgr8", data=pixels.tobytes(), track_id=track, zoom=0.5)


def _write(path: Path, items) -> None:
    f = McapFile(path, 1024 * 1024)
    now = time.time_ns()
    for i, (key, msg) in enumerate(items):
        f.write(key, codec.encode(msg), now + i, now + i)
    f.finish()


def test_previews_and_crops_are_shown(tmp_path):
    path = tmp_path / "pixels.mcap"
    items = []
    for step in range(3):
        items.append((keys.preview(CAMERA), _image(step, None)))
        items.append((keys.tracks(CAMERA), StepTracks(
            camera_id=CAMERA, step=step, t_ns=0, frame_start=15 * step,
            frame_end=15 * step + 15,
            tracks=[TrackBox(track_id=4, bbox_xywh_px=(100.0, 50.0, 30.0, 60.0))])))
        items.append((keys.crops(CAMERA, 4), _image(step, 4)))
    _write(path, items)
    out = tmp_path / "pixels.rrd"
    assert main(["view", str(path), "--save", str(out)]) == 0
    series = read_series(out)
    assert series["/camera/image"] == [0, 0, 1, 1, 2, 2]  # transform + image per step
    assert series["/crops/attended"] == [0, 1, 2]
    assert series["/camera/tracks"] == [0, 1, 2]


def test_bad_recordings_are_refused(tmp_path, capsys):
    path = tmp_path / "two.mcap"
    _write(path, [(keys.crops("cam-a", 1), _image(0, 1)),
                  (keys.crops("cam-b", 1), _image(0, 1))])
    out = str(tmp_path / "x.rrd")
    assert main(["view", str(path), "--save", out]) == 2
    assert "several cameras (cam-a, cam-b): say which with --camera" in capsys.readouterr().err
    assert main(["view", str(path), "--save", out, "--camera", "cam-c"]) == 2
    assert "camera cam-c is not in the recording" in capsys.readouterr().err
    assert main(["view", str(path), "--save", out, "--camera", "cam-b"]) == 0
    assert main(["view", str(tmp_path / "missing.mcap"), "--save", out]) == 2
    assert "no such recording" in capsys.readouterr().err
    assert main(["view", str(path)]) == 2  # a mode is required
