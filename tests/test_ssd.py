"""The SSDLite pedestrian detector: the TF graph cut at the wire level
(stare.vision.tracking.ssd.tfgraph), its anchors and tiles, its settings, and the network on a
real frame (stare.vision.tracking.ssd)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stare.vision.tracking.ssd import SsdConfig, tile_grid
from stare.vision.tracking.ssd.model import FEATURE_MAPS, anchors
from stare.vision.tracking.ssd.tfgraph import _field, read_graph, subgraph

FRAME = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mot15" \
    / "TUD-Stadtmitte" / "TUD-Stadtmitte.mp4"


def _node(name: str, op: str, *inputs: str, attr: bytes = b"") -> bytes:
    body = _field(1, name.encode()) + _field(2, op.encode())
    for i in inputs:
        body += _field(3, i.encode())
    return _field(1, body + attr)


def test_subgraph_keeps_what_the_outputs_need_from_a_new_placeholder():
    graph = (_node("image", "Placeholder") + _node("pre", "Cast", "image")
             + _node("w", "Const", attr=_field(5, b"\x0a\x01x")) + _node("in", "Identity", "pre")
             + _node("conv", "Conv2D", "in", "w") + _node("out", "BiasAdd", "conv:0", "^w")
             + _node("post", "NonMaxSuppression", "out") + _field(4, b"\x08\x1b"))
    nodes, rest = read_graph(subgraph(graph, ["out"], "in"))
    assert [(n.name, n.op) for n in nodes] == [("w", "Const"), ("in", "Placeholder"),
                                               ("conv", "Conv2D"), ("out", "BiasAdd")]
    assert nodes[1].inputs == () and nodes[3].inputs == ("conv:0", "^w")
    assert rest == _field(4, b"\x08\x1b")  # the versions field is kept
    with pytest.raises(ValueError, match="no node 'nope'"):
        subgraph(graph, ["nope"], "in")
    with pytest.raises(ValueError, match="do not depend on 'in'"):
        subgraph(graph, ["w"], "in")


def test_a_file_that_is_no_graph_is_refused():
    with pytest.raises(ValueError, match="truncated|not a protobuf|no node"):
        read_graph(b"\x0a\xff\x01abc")
    with pytest.raises(ValueError, match="no node"):
        read_graph(b"")


def test_anchors_follow_the_ssd_anchor_generator():
    a = anchors()
    assert len(a) == 3 * 19 * 19 + 6 * sum(s * s for s in FEATURE_MAPS[1:])  # 1917
    # the first cell of the finest map: a square of scale 0.1, then 0.2 at ratios 2, 1/2
    np.testing.assert_allclose(a[0], [0.5 / 19, 0.5 / 19, 0.1, 0.1])
    np.testing.assert_allclose(a[1, 2:], [0.2 / np.sqrt(2), 0.2 * np.sqrt(2)])
    # the last: the single 1x1 map's square between scale 0.95 and 1
    np.testing.assert_allclose(a[-1], [0.5, 0.5, np.sqrt(0.95), np.sqrt(0.95)])


def test_tiles_cover_the_frame_with_overlap():
    tiles = tile_grid(640, 480, (2, 1), 0.125)
    assert tiles[0][0] == 0 and tiles[-1][2] == 640
    assert all(t[1] == 0 and t[3] == 480 for t in tiles)
    assert tiles[1][0] < tiles[0][2]  # they overlap
    assert tile_grid(100, 50, (1, 1), 0.2) == [(0, 0, 100, 50)]
    assert len(tile_grid(768, 576, (3, 2), 0.1)) == 6


@pytest.mark.parametrize("bad, match", [
    ({"every": 0}, "every"), ({"tiles": (0, 1)}, "tiles"), ({"min_score": 1.0}, "min_score"),
    ({"overlap": 0.5}, "overlap"), ({"min_height_px": 90, "max_height_px": 60}, "heights"),
    ({"backend": "tpu"}, "backend"), ({"threads": -1}, "threads"),
])
def test_bad_settings_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        SsdConfig(**bad)


def test_a_bad_graph_file_is_named(tmp_path):
    from stare.vision.tracking.ssd.model import SsdNetwork

    bad = tmp_path / "graph.pb"
    bad.write_bytes(b"\x0a\x03abc")
    with pytest.raises(ValueError, match="graph.pb"):
        SsdNetwork(bad)
    with pytest.raises(FileNotFoundError, match="missing.pb"):
        SsdNetwork(tmp_path / "missing.pb")


def test_the_network_finds_the_people_of_a_real_frame():
    if not FRAME.is_file():
        pytest.skip(f"real footage absent: {FRAME.resolve()} (../shared/data/mot15)")
    import cv2

    from stare.evaluation.motchallenge import load_sequence
    from stare.vision.tracking.assignment import iou_matrix
    from stare.vision.tracking.ssd import SsdPeople

    ok, frame = cv2.VideoCapture(str(FRAME)).read()
    assert ok
    truth = np.array([b for _, b in load_sequence(FRAME.parent).truth.boxes_at(0)])
    found = SsdPeople().find(frame, None)
    best = iou_matrix(truth, found).max(axis=1)
    # most of the annotated people, each box its own person (no window margins)
    assert (best >= 0.5).mean() >= 0.6
    assert len(found) <= len(truth) + 1


def test_the_two_engines_give_the_same_boxes():
    """OpenVINO (shipped, for its speed) runs the network cut as cv2.dnn does: on a
    frame of real footage, over the whole frame's two tiles, the same detections
    to a thousandth of a pixel (the outputs of two libraries' float kernels differ in
    the last bits, no more)."""
    if not FRAME.is_file():
        pytest.skip(f"real footage absent: {FRAME.resolve()} (../shared/data/mot15)")
    import cv2

    from stare.vision.tracking.ssd import SsdPeople

    ok, frame = cv2.VideoCapture(str(FRAME)).read()
    assert ok
    ours, theirs = (SsdPeople(SsdConfig(backend=b)).find(frame, None)
                    for b in ("openvino", "opencv"))
    assert len(ours) >= 3 and ours.shape == theirs.shape
    assert np.abs(ours - theirs).max() < 1e-3
    with pytest.raises(ValueError, match="unknown SSD backend"):
        from stare.vision.tracking.ssd.model import SsdNetwork
        SsdNetwork(backend="tpu")
