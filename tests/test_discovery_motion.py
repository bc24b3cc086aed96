"""The motion segment descriptors (`stare.discovery.motion`) and the purity score."""

from __future__ import annotations

import numpy as np
import pytest

from stare.discovery.evaluate import purity
from stare.discovery.motion import MOTION_NAMES, standardise, step_motion
from stare.vision.features import FeatureConfig

CONFIG = FeatureConfig()


def crops(n: int = 2) -> np.ndarray:
    d = np.zeros((n, CONFIG.descriptor_size))
    d[1:, 0] = 0.5  # the HOG's first value changes between the crops
    d[1:, -1] = 1.0  # the second crop has flow
    start = CONFIG.hog_size + CONFIG.flow_size
    d[1:, start:start + CONFIG.motion_size:2] = 3.0  # every cell moves right
    return d


def test_step_motion_against_hand_values():
    value = dict(zip(MOTION_NAMES, step_motion(
        (110, 100, 20, 40), (100, 100, 20, 40), [(100, 150, 100, 50), (0, 0, 5, 5)],
        crops(), CONFIG), strict=True))
    # foot (120, 140), 10 px above the car (100..200 x 150..200): 0.25 person heights
    assert value["vehicle_dist"] == pytest.approx(0.25)
    assert value["rel_x"] == pytest.approx(0.2) and value["rel_y"] == pytest.approx(-0.2)
    assert value["dx"] == pytest.approx(0.25) and value["dy"] == 0
    assert value["speed"] == pytest.approx(0.25) and value["approach"] == 0
    assert value["log_aspect"] == pytest.approx(np.log(0.5)) and value["new"] == 0
    assert value["hog_change"] == pytest.approx(0.5 / CONFIG.hog_size)
    assert value["flow_x"] == pytest.approx(3.0) and value["flow_y"] == 0


def test_step_motion_new_track_far_from_vehicles():
    value = dict(zip(MOTION_NAMES, step_motion((0, 0, 10, 10), None, [(500, 500, 10, 10)],
                                               crops(1), CONFIG), strict=True))
    assert value["new"] == 1 and value["speed"] == 0 and value["hog_change"] == 0
    assert value["vehicle_dist"] == 5.0  # clipped
    assert value["rel_x"] == value["rel_y"] == 0  # too far for the offsets to count
    with pytest.raises(ValueError, match="descriptors"):
        step_motion((0, 0, 10, 10), None, [], np.zeros((1, 3)), CONFIG)


def test_standardise_and_purity():
    a, b = standardise([np.array([[1.0, 5.0], [3.0, 5.0]]), np.array([[5.0, 5.0]])])
    assert np.concatenate([a, b])[:, 0].tolist() == pytest.approx(
        [-1.224744871, 0.0, 1.224744871])
    assert np.concatenate([a, b])[:, 1].tolist() == [0.0, 0.0, 0.0]
    assert purity([0, 0, 1, 1], ["x", "y", "y", "y"]) == 0.75
    assert purity([0, 0, 0, 0], ["x", "y", "y", "y"]) == 0.75
    assert purity([0, 1, 2, 3], ["x", "y", "y", "y"]) == 1.0
    with pytest.raises(ValueError, match="labels"):
        purity([0], ["x", "y"])


def test_unknown_descriptor_is_named():
    from stare.cli.discover.clips import clip_segments

    with pytest.raises(ValueError, match="unknown descriptor 'hog'.*crops, motion"):
        clip_segments("no-such-dir", descriptor="hog")
