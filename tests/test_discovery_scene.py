"""The scene beside a person (`stare.discovery.scene`): a drawn lid rising and falling next
to a person standing past a vehicle's end, and tracks appearing at a vehicle."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stare.discovery.scene import HORIZON, LAG, SCENE_NAMES, SceneMotion, parked, presence
from stare.discovery.statistics import STATISTIC_NAMES, step_statistics
from stare.virat.records import ObjectType
from stare.virat.truth import Track
from stare.vision.features import FeatureConfig

VEHICLE = np.array([40.0, 60.0, 90.0, 40.0])  # x 40..130, y 60..100
PERSON = (132, 50, 12, 50)  # foot (138, 100): just past the vehicle's right end


def _track(frames, box=PERSON, tid=1) -> Track:
    frames = np.asarray(frames, dtype=np.int64)
    return Track(tid, ObjectType.PERSON, frames, np.tile(np.asarray(box, np.int64),
                                                         (len(frames), 1)))


def _frames(heights):
    """Textured frames with a vehicle and a lid (a bright bar at the vehicle's right end)
    whose top edge is at ``y = 60 - height``: the lid reaches up as ``height`` grows."""
    rng = np.random.default_rng(0)
    base = rng.integers(60, 120, (160, 200), dtype=np.uint8)
    base = cv2.GaussianBlur(base, (0, 0), 2)
    for height in heights:
        image = base.copy()
        cv2.rectangle(image, (40, 60), (130, 100), 140, -1)
        cv2.rectangle(image, (105, int(round(60 - height))), (125, 60), 230, -1)
        yield image


def _rise(heights) -> np.ndarray:
    person = _track(range(len(heights)))
    motion = SceneMotion({1: person}, [VEHICLE])
    for i, image in enumerate(_frames(heights)):
        motion.add(i, image)
    return motion.step(1, 0, len(heights))


def test_a_lid_rising_beside_the_person_flows_up_and_falling_flows_down():
    up = _rise(np.linspace(0, 12, 16))
    down = _rise(np.linspace(12, 0, 16))
    still = _rise(np.full(16, 6.0))
    motion, rise = SCENE_NAMES.index("lid_motion"), SCENE_NAMES.index("lid_rise")
    assert up[rise] > 0.1 and down[rise] < -0.1
    assert abs(still[rise]) < 0.05 and still[motion] < 0.1 * up[motion]
    door = [SCENE_NAMES.index("door_motion"), SCENE_NAMES.index("door_rise")]
    assert up[door].tolist() == [0.0, 0.0]  # the person is at the vehicle's end, not a door


def test_no_vehicle_near_the_person_gives_zeros():
    far = _track(range(8), box=(2, 0, 10, 20))  # foot (7, 20), far above and left
    motion = SceneMotion({1: far}, [VEHICLE])
    for i, image in enumerate(_frames(np.linspace(0, 12, 8))):
        motion.add(i, image)
    assert motion.step(1, 0, 8).tolist() == [0.0] * 4
    assert motion.step(2, 0, 8).tolist() == [0.0] * 4  # a track never seen
    assert motion.step(1, 0, LAG).tolist() == [0.0] * 4  # no frame LAG back yet


def test_appearing_and_vanishing_at_a_vehicle_fade_over_the_horizon():
    fps, shape = 30.0, (160, 200)
    track = _track(range(30, 300))
    first = presence(track, 30, 45, [VEHICLE], 400, shape, fps)
    later = presence(track, 45, 60, [VEHICLE], 400, shape, fps)
    assert first[0] == pytest.approx(1 - 14 / fps / HORIZON) and first[1] == 0
    assert later[0] == pytest.approx(1 - 29 / fps / HORIZON)
    last = presence(track, 285, 300, [VEHICLE], 400, shape, fps)
    assert last[1] == pytest.approx(1 - 14 / fps / HORIZON)
    # cut by the clip's start or end, or away from every vehicle: nothing is said
    assert presence(_track(range(0, 300)), 0, 15, [VEHICLE], 300, shape, fps).tolist() == [0, 0]
    away = _track(range(30, 60), box=(2, 0, 10, 20))
    assert presence(away, 30, 45, [VEHICLE], 400, shape, fps).tolist() == [0, 0]


def test_parked_is_the_median_box_and_step_statistics_takes_the_scene():
    grown = Track(5, ObjectType.CAR, np.arange(3), np.array([[0, 10, 50, 20], [0, 10, 50, 20],
                                                             [0, 0, 50, 30]]))
    assert parked([grown])[0].tolist() == [0, 10, 50, 20]
    scene = np.arange(1.0, len(SCENE_NAMES) + 1)
    values = step_statistics(np.array([PERSON] * 4, float), [VEHICLE], None, FeatureConfig(),
                             scene)
    assert [values[STATISTIC_NAMES.index(n)] for n in SCENE_NAMES] == scene.tolist()
    with pytest.raises(ValueError, match="scene must hold"):
        step_statistics(np.array([PERSON], float), [], None, FeatureConfig(), [1.0])


def test_select_require_names_a_bad_group(capsys):
    from stare.cli.main import main

    assert main(["experiment", "discover-select", "--clips", "DEV", "--require",
                 "lid,hog"]) == 2
    assert "unknown statistic groups hog" in capsys.readouterr().err
