"""Statistics over a step's frames (`stare.discovery.statistics`), against hand values."""

from __future__ import annotations

import numpy as np
import pytest

from stare.discovery.statistics import GROUPS, STATISTIC_NAMES, STILL, step_statistics, weighted
from stare.vision.features import FeatureConfig

CONFIG = FeatureConfig()
CAR = (100, 100, 300, 100)  # x 100..400, y 100..200


def stats(boxes, vehicles=(CAR,), crops=None) -> dict[str, float]:
    return dict(zip(STATISTIC_NAMES, step_statistics(np.array(boxes, dtype=float), vehicles,
                                                     crops, CONFIG), strict=True))


def test_standing_at_the_rear_of_a_car():
    # foot (410, 190): inside the car's rows, 10 px past its right end (0.25 heights)
    value = stats([(400, 150, 20, 40)] * 6)
    assert value["near_rear"] == 1 and value["far"] == value["near_middle"] == 0
    assert value["approach"] == value["leave"] == value["walk_far"] == 0
    assert value["speed"] == 0
    assert value["height_range"] == value["height_trend"] == value["aspect_trend"] == 0
    assert value["log_aspect"] == pytest.approx(np.log(0.5))
    assert all(value[n] == 0 for n in GROUPS["flow"])  # no crops given


def test_walking_towards_and_away_from_a_car_and_far_from_it():
    # along the car's lower edge from x 300 to 240: the foot at 1/3 .. 2/3 of its width
    towards = [(290 - 10 * i, 160, 20, 40) for i in range(6)]
    value = stats(towards)
    # walking frames count how the person moves, not where
    assert value["approach"] == 1 and value["leave"] == value["near_middle"] == 0
    # 30 px in 3 frames of a 40 px person: 0.25 heights per frame
    assert value["speed"] == pytest.approx(0.25)
    assert stats(towards[::-1])["leave"] == 1
    far = stats([(900 + 10 * i, 900, 20, 40) for i in range(6)])
    assert far["walk_far"] == 1 and far["far"] == far["approach"] == 0
    assert stats(towards, vehicles=())["walk_far"] == 1
    # moving less than STILL heights per frame is standing; the first LAG frames only
    # start a displacement: 3 of the 4 frames after them are at the middle third
    slow = 0.5 * STILL * 40
    assert stats([(400 + slow * i, 150, 20, 40) for i in range(6)])["near_rear"] == 1
    value = stats([(240, 160, 20, 40)] * 4 + [(400, 150, 20, 40)] * 3)
    assert value["near_middle"] == pytest.approx(0.25) and value["approach"] == 0
    assert value["leave"] == pytest.approx(0.75)


def test_bending_changes_the_shape_terms():
    bend = [(400, 150 + 4 * i, 20 + 2 * i, 40 - 4 * i) for i in range(5)]
    value = stats(bend)
    assert value["height_range"] == pytest.approx(np.log(40 / 24))
    assert value["height_trend"] == pytest.approx(np.log(24 / 40))
    assert value["aspect_trend"] == pytest.approx(np.log(28 / 24) - np.log(20 / 40))


def test_flow_per_quarter_of_the_crop():
    crops = np.zeros((3, CONFIG.descriptor_size))
    crops[1:, -1] = 1.0  # the first crop has no flow and is left out
    m, start = CONFIG.motion_cells, CONFIG.hog_size + CONFIG.flow_size
    grid = np.zeros((m, m, 2))
    grid[: m // 2, : m // 2, 1] = -2.0  # the upper left quarter moves up
    grid[m // 2:, m // 2:, 0] = 4.0  # the lower right one moves right
    crops[1:, start:start + CONFIG.motion_size] = grid.reshape(-1)
    crops[0, start:start + CONFIG.motion_size] = 100.0
    value = stats([(400, 150, 20, 40)] * 3, crops=crops)
    assert value["flow_ul_y"] == -2 and value["flow_lr_x"] == 4
    assert value["flow_ul_x"] == value["flow_ur_y"] == value["flow_ll_x"] == 0
    with pytest.raises(ValueError, match="descriptors"):
        stats([(0, 0, 1, 1)], crops=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="at least one box"):
        step_statistics(np.zeros((0, 4)), [], None, CONFIG)


def test_weighted_scales_each_group_to_the_same_weight():
    x = np.zeros((4, len(STATISTIC_NAMES)))
    x[:, STATISTIC_NAMES.index("speed")] = [0, 1, 2, 3]
    x[:, STATISTIC_NAMES.index("far")] = [0, 0, 1, 1]
    x[:, STATISTIC_NAMES.index("leave")] = [1, 1, 1, 1]
    (out,), names = weighted([x], STATISTIC_NAMES, ("speed", "place", "velocity"))
    assert names == ("speed", *GROUPS["place"], *GROUPS["velocity"])
    assert out[:, 0].std() == pytest.approx(1.0)  # a group of one value
    assert out[:, 1].std() == pytest.approx(0.5)  # one of four: 1 / sqrt(4)
    assert (out[:, 2:] == 0).all()  # constant values
    with pytest.raises(ValueError, match="unknown statistic groups.*hog"):
        weighted([x], STATISTIC_NAMES, ("hog",))


def test_merge_runs_joins_neighbours_below_the_threshold():
    from stare.discovery.runs import merge_runs

    x = np.array([[0.0], [0.1], [5.0], [5.2], [5.1], [0.0]])
    # joining [0] and [0.1] costs 1/2 * 0.01; the two runs 0..1 and 2..4 are 5 apart
    assert merge_runs(x, 0.1) == [[0, 1], [2, 3, 4], [5]]
    assert merge_runs(x, 0.0) == [[0], [1], [2], [3], [4], [5]]
    assert merge_runs(x, 1e9) == [[0, 1, 2, 3, 4, 5]]
    assert merge_runs(np.zeros((0, 2)), 1.0) == []
    with pytest.raises(ValueError, match=">= 0"):
        merge_runs(x, -1.0)


def test_merged_segments_keep_the_commonest_truth():
    from stare.discovery.runs import merged
    from stare.discovery.segments import Segments

    seg = Segments(["a"], [np.array([[0.0], [0.0], [0.1], [9.0]])],
                   [("x", "y", "y", "z")], ("v",))
    out = merged(seg, 0.1)
    assert [v.tolist() for v in out.vectors] == [[[pytest.approx(1 / 30)], [9.0]]]
    assert out.truth == [("y", "z")] and out.names == ["a"]
    ties = merged(Segments(["a"], [np.zeros((2, 1))], [("x", "y")], ("v",)), 0.0)
    assert ties.truth == [("x",)]  # identical neighbours join; the earliest wins a tie
    assert merged(Segments(["a"], [np.zeros((2, 1))], None, ("v",)), 0.0).truth is None


def test_select_scores_a_clean_split_with_rand_index_one():
    from stare.cli.discover.select import scores

    names = STATISTIC_NAMES
    rows = np.zeros((6, len(names)))
    rows[3:, names.index("far")] = 1.0  # three steps at a car, then three far away
    rows[:, names.index("speed")] = [0.0, 0.01, 0.0, 0.5, 0.51, 0.5]
    ari = scores([rows[:3], rows[3:]], [("open",) * 3, ("wander",) * 3], names,
                 ("place", "speed"), 0.0, 3)
    assert ari[0] == 0.0 and ari[1] == pytest.approx(1.0)


def test_discover_from_a_rendered_clip_with_statistics_and_runs(tmp_path, capsys):
    """End to end on real video: a tiny rendered clip, its steps described by statistics,
    joined into runs, discovered, the symbols written; fewer runs than steps."""
    from stare.cli.main import main
    from stare.discovery.segments import read_npz
    from stare.discovery.symbols import load_symbols

    clips = tmp_path / "clips"
    assert main(["synth", "--out", str(clips), "--clips", "1", "--seconds", "4", "--size",
                 "320x180", "--seed", "0", "--no-progress"]) == 0
    counts = {}
    for merge in ("0", "1"):
        out = tmp_path / f"out{merge}"
        assert main(["discover", "--clips", str(clips), "--descriptor", "statistics",
                     "--groups", "place,speed", "--merge", merge, "--max-symbols", "2",
                     "--save-segments", str(out / "seg.npz"), "--out", str(out),
                     "--no-progress"]) == 0
        seg = read_npz(out / "seg.npz")
        assert seg.vectors[0].shape[1] == len(GROUPS["place"]) + 1
        counts[merge] = sum(len(v) for v in seg.vectors)
        assert load_symbols(out / "symbols.json").means.shape[1] == len(GROUPS["place"]) + 1
    assert 0 < counts["1"] < counts["0"]
    assert "ranked by votes" in capsys.readouterr().out
    assert main(["discover", "--clips", str(clips), "--descriptor", "statistics",
                 "--groups", "hog", "--out", str(tmp_path / "x")]) == 2
