"""The rerun live viewer: messages -> rerun calls (no Zenoh), then the real loop.

Both read the saved ``.rrd`` back with `rerun.chunk.RrdReader`. No viewer is ever
spawned: the end-to-end test runs ``stare.services.viewer --save``.
"""

from __future__ import annotations

import threading
from collections import defaultdict
from pathlib import Path

import pytest
import rerun as rr
import zenoh_fixtures
from rerun.chunk import RrdReader
from test_services import _run_loop, _start
from zenoh_fixtures import stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import (
    ActivityBelief,
    AttentionDecision,
    CandidateScore,
    ServiceStats,
    StepTracks,
    TrackBox,
    TrackEnded,
)
from stare.services.viewer_log import ViewerLog, blueprint

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

CAMERA = "viewer-test"


def read_series(path: Path) -> dict[str, list[int]]:
    """entity path -> the steps of its (non-static) rows, sorted."""
    out: dict[str, list[int]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        if chunk.is_static or chunk.is_empty:
            continue
        batch = chunk.to_record_batch()
        if "step" in batch.schema.names:
            out[chunk.entity_path].extend(batch.column("step").to_pylist())
    return {k: sorted(v) for k, v in out.items()}


def _belief(step: int, track: int) -> ActivityBelief:
    return ActivityBelief(camera_id="c", step=step, track_id=track, t_ns=0,
                          grammars=["walk", "load"], posterior=[0.25, 0.75],
                          prefix_log_likelihood=[-1.0, -0.5], entropy_bits=0.8,
                          expected_entropy_bits=0.5, mutual_information_bits=0.3,
                          terminals=["a"], next_symbol=[0.5], observed=track == 1)


def _tracks(step: int, ids) -> StepTracks:
    return StepTracks(camera_id="c", step=step, t_ns=0, frame_start=step, frame_end=step + 1,
                      tracks=[TrackBox(track_id=i, bbox_xywh_px=(10.0 * i, 5.0, 20.0, 40.0))
                              for i in ids])


def test_viewer_log_writes_one_point_per_step_and_track(tmp_path):
    path = tmp_path / "unit.rrd"
    rec = rr.RecordingStream("stare", recording_id="unit")
    rec.save(path, default_blueprint=blueprint())
    viewer = ViewerLog(rec, send_blueprints=True)
    live = {0: [1, 2], 1: [1, 2, 3], 2: [2, 3], 3: [3]}
    for step, ids in live.items():
        viewer.on_tracks(_tracks(step, ids))
        viewer.on_decision(AttentionDecision(
            camera_id="c", step=step, t_ns=0, policy="mmia", budget=1,
            chosen_track_ids=[ids[0]],
            scores=[CandidateScore(track_id=i, score=0.3, mutual_information_bits=0.3)
                    for i in ids]))
        for i in ids:
            viewer.on_belief(_belief(step, i))
    viewer.on_ended(TrackEnded(camera_id="c", step=1, track_id=1, t_ns=0,
                               grammars=["walk", "load"], final_posterior=[0.25, 0.75],
                               sentence_log_likelihood=[-2.0, -1.0], best="load",
                               viterbi_symbols={"load": ["a", "a"]},
                               viterbi_log_probability=[None, -1.0], n_steps=2,
                               n_observed=2))
    rec.flush()
    rec.disconnect()

    series = read_series(path)
    for track in (1, 2, 3):
        steps = [s for s, ids in live.items() if track in ids]
        for what in ("entropy", "expected_entropy", "mutual_information",
                     "posterior/walk", "posterior/load"):
            assert series[f"/tracks/{track}/{what}"] == steps, (track, what)
    # each step's boxes: once on the tracks, again coloured by the decision
    assert series["/camera/tracks"] == sorted(2 * list(live))
    assert series["/log/decisions"] == [0, 1, 1, 2, 3]  # 4 decisions + 1 ended track
    assert RrdReader(path).blueprints()  # the default layout is in the file


def test_exactly_one_mode_is_required():
    from stare.services.runtime.config import ConfigError, load_config
    from stare.services.viewer import ViewerConfig

    for argv in ([], ["--serve", "--spawn"]):
        with pytest.raises(ConfigError, match="exactly one of"):
            load_config(ViewerConfig, argv, {})
    assert load_config(ViewerConfig, ["--save", "x.rrd"], {}).save == "x.rrd"


@pytest.fixture(scope="module")
def small_clip(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("viewer-clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=5.0, seed=0)
    return out


class _Stats:
    def __init__(self, session) -> None:
        self.lock = threading.Lock()
        self.last: ServiceStats | None = None
        self.sub = session.declare_subscriber(keys.stats_all("viewer"), self._on)

    def _on(self, sample) -> None:
        msg = codec.decode(sample.payload, ServiceStats)
        if msg.camera_id == CAMERA:
            with self.lock:
                self.last = msg

    def extra(self, name: str) -> float:
        with self.lock:
            return self.last.extra.get(name, 0) if self.last else 0


def test_end_to_end_the_saved_recording_has_every_track(router, zsession, small_clip,
                                                        tmp_path):
    out = tmp_path / "out.rrd"
    log = tmp_path / "viewer.log"
    stats = _Stats(zsession)
    viewer = _start("stare.services.viewer", router, log, "--save", str(out),
                    "--stats-interval", "0.1", camera=CAMERA)
    try:
        wait_for(lambda: stats.last is not None or viewer.poll() is not None, 15,
                 "the viewer's first stats")
        assert viewer.poll() is None, log.read_text()
        for listener, handler, rc in _run_loop(router, zsession, small_clip, tmp_path,
                                               CAMERA):
            assert rc == 0, (tmp_path / "annotations.log").read_text()
            n_beliefs = len(listener[ActivityBelief])
            wait_for(lambda: stats.extra("beliefs") >= n_beliefs  # noqa: B023
                     and stats.extra("ended") >= len(handler.spans), 10,  # noqa: B023
                     f"the viewer to log {n_beliefs} beliefs")
            live = {i: [s for s in range(handler.n_steps) if i in handler.live_at(s)]
                    for i in handler.spans}
            n_steps = handler.n_steps
    finally:
        rc = stop_process(viewer)
        stats.sub.undeclare()
    text = log.read_text()
    assert rc == 0, text
    assert "Traceback" not in text, text
    assert n_steps == 10 and len(live) == 3  # 3 people, 10 steps

    series = read_series(out)
    for track, steps in live.items():
        for what in ("entropy", "mutual_information"):
            assert series[f"/tracks/{track}/{what}"] == steps, (track, what, text)
    assert sorted(set(series["/camera/tracks"])) == list(range(n_steps))
    decisions_and_ended = series["/log/decisions"]
    assert len(decisions_and_ended) == n_steps + len(live)


def test_attended_boxes_are_coloured_whatever_arrives_first(tmp_path):
    from stare.services.viewer_log import ATTENDED_RADIUS, CAMERA, RADIUS, track_color

    path = tmp_path / "colours.rrd"
    rec = rr.RecordingStream("stare", recording_id="colours")
    rec.save(path)
    viewer = ViewerLog(rec)
    decision = AttentionDecision(camera_id="c", step=0, t_ns=0, policy="mmia", budget=1,
                                 chosen_track_ids=[2])
    viewer.on_decision(decision)  # before its tracks: the boxes are logged once
    viewer.on_tracks(_tracks(0, [1, 2]))
    rec.flush()
    rec.disconnect()
    rows = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == CAMERA and not chunk.is_static:
            batch = chunk.to_record_batch()
            rows += zip(batch.column("Boxes2D:labels").to_pylist(),
                        batch.column("Boxes2D:colors").to_pylist(),
                        batch.column("Boxes2D:radii").to_pylist(), strict=True)

    def rgba(rgb):
        return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 0xFF

    # each box in its track's colour (the colour of its lines), the attended one thicker
    assert rows == [(["1", "2 attended"], [rgba(track_color(1)), rgba(track_color(2))],
                     [RADIUS, ATTENDED_RADIUS])]
    assert track_color(1) != track_color(2)


def test_a_look_is_a_point_on_the_attended_tracks_mi_line(tmp_path):
    from stare.schemas.messages import CandidateScore

    path = tmp_path / "looks.rrd"
    rec = rr.RecordingStream("stare", recording_id="looks")
    rec.save(path)
    viewer = ViewerLog(rec)
    viewer.on_tracks(_tracks(3, [1, 2]))
    viewer.on_decision(AttentionDecision(
        camera_id="c", step=3, t_ns=0, policy="mmia", budget=1, chosen_track_ids=[2],
        scores=[CandidateScore(track_id=1, score=0.1, mutual_information_bits=0.1),
                CandidateScore(track_id=2, score=0.4, mutual_information_bits=0.4)]))
    rec.flush()
    rec.disconnect()
    looks = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.endswith("/look") and not chunk.is_static:
            batch = chunk.to_record_batch()
            looks[chunk.entity_path] = list(zip(batch.column("step").to_pylist(),
                                                batch.column("Scalars:scalars").to_pylist(),
                                                strict=True))
    assert looks == {"/tracks/2/look": [(3, [0.4])]}


def test_previews_are_thinned_to_preview_hz_and_the_lag_is_measured(tmp_path):
    import msgspec

    from stare.schemas.messages import Image

    rec = rr.RecordingStream("stare", recording_id="thin")
    rec.save(tmp_path / "thin.rrd")
    viewer = ViewerLog(rec, preview_hz=5.0, clock=lambda: 10**9 + 30_000_000)
    preview = Image(camera_id="c", step=0, t_ns=0, frame_index=0,
                    region_xywh_px=(0.0, 0.0, 4.0, 2.0), width_px=4, height_px=2,
                    encoding="mono8", data=bytes(8))
    # 15 previews a second for one second: a 5 Hz view keeps every third
    for i in range(15):
        t = i * 1_000_000_000 // 15
        viewer.on_image(msgspec.structs.replace(preview, t_ns=t, frame_index=2 * i))
    rec.flush()
    rec.disconnect()
    assert (viewer.logged, viewer.previews_skipped) == (5, 10)
    # logged at 0, 0.2, ..., 0.8 s of publish time, all at 1.03 s: lags 1030 .. 230 ms
    p50, p99 = viewer.lag_ms()
    assert p50 == pytest.approx(630.0) and 830.0 < p99 <= 1030.0
    assert viewer.summary() == ("5 messages logged; lag after publishing p50 630 ms, p99 "
                                f"{p99:.0f} ms (last 5 messages), max 1030 ms; previews "
                                "skipped 10")
    with pytest.raises(ValueError, match="preview_hz"):
        ViewerLog(rec, preview_hz=-1.0)
