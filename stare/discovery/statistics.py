"""Segment descriptors as statistics over a step's frames (``--descriptor statistics``).

`stare.discovery.motion` describes a step by one box at its end and one before it, so a
step of getting out and one of getting in (the same place, the same pose) look alike, as
do opening and closing a trunk. Here every frame of the step counts, as the thesis's Hanoi
segments count the block's quantised positions and frame differences (section 5.3): a
step's vector is made of fractions of its frames and of summaries over them, in groups:

* ``place`` and ``velocity``, one histogram of quantised place and motion, one bin per
  frame: a frame where the person's foot point (bottom centre of the box) stands still
  (moves less than `STILL` person heights per frame, measured over `LAG` frames so that
  the gait's jitter of the box does not count) counts where it stands: far from every
  vehicle (more than `NEAR` person heights from the nearest vehicle's box), or near it at
  its front, middle or rear third (along the box's width: a door and a trunk are at
  different thirds); a frame where it moves counts how: far from the vehicles (more than
  `APPROACH` heights), or near one towards its centre or away from it (getting in,
  getting out). Where a walking person is is not binned: people walk anywhere, so a
  walker's place says little about the action and would spread the walkers out;
* ``shape``: the box's height range over the step (log of largest over smallest height:
  bending into a trunk, lifting a box), its trend (log of last over first: going down or
  coming up), the mean log aspect ratio and its trend;
* ``speed``: the mean speed, person heights per frame;
* ``flow``: the signed mean optical flow (dx, dy) of the step's ePTZ crops in each quarter
  of the crop (upper left, upper right, lower left, lower right), the crop descriptors'
  motion grid averaged: a trunk lid or a door going up or down beside the person, a box
  carried from or to the car.

* ``lid``, ``door`` and ``presence``: what happens beside the person, from the
  video and the tracks (`stare.discovery.scene`): the motion of the vehicle part next to
  them and whether they have just appeared at a vehicle or are about to vanish into one;
  `step_statistics` takes them ready-made (``scene``).

Nothing here reads the action labels. `weighted` standardises each value over all segments
and scales each group to the same total weight, so the four one-value-per-quarter flow
numbers do not outweigh the single speed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stare.discovery.scene import SCENE_GROUPS, SCENE_NAMES
from stare.vision.features import FeatureConfig

__all__ = ["APPROACH", "GROUPS", "LAG", "NEAR", "STATISTIC_NAMES", "STILL",
           "step_statistics", "weighted"]

GROUPS: dict[str, tuple[str, ...]] = {
    "place": ("far", "near_front", "near_middle", "near_rear"),
    "velocity": ("walk_far", "approach", "leave"),
    "shape": ("height_range", "height_trend", "log_aspect", "aspect_trend"),
    "speed": ("speed",),
    "flow": ("flow_ul_x", "flow_ul_y", "flow_ur_x", "flow_ur_y",
             "flow_ll_x", "flow_ll_y", "flow_lr_x", "flow_lr_y"),
    **SCENE_GROUPS,
}
STATISTIC_NAMES = tuple(n for names in GROUPS.values() for n in names)

#: Person heights from a vehicle's box within which the foot is "at" it. Set once from
#: the generator's geometry (a trunk spot is a tenth of a car's width past its end, about
#: a quarter of a person height), not tuned.
NEAR = 0.5
#: Person heights from a vehicle's box within which walking counts as towards or away
#: from it rather than past it.
APPROACH = 2.0
#: Person heights per frame below which the foot stands still (walking is about 0.8
#: heights per second, 0.027 per frame at 30 frames per second).
STILL = 0.008
#: Frames over which a displacement is measured.
LAG = 3


def _distance(point: np.ndarray, box: Sequence[float]) -> float:
    x, y, w, h = (float(v) for v in box)
    dx = max(x - point[0], 0.0, point[0] - (x + w))
    dy = max(y - point[1], 0.0, point[1] - (y + h))
    return float(np.hypot(dx, dy))


def step_statistics(boxes: np.ndarray, vehicles: Sequence[Sequence[float]],
                    crops: np.ndarray | None, config: FeatureConfig,
                    scene: Sequence[float] | None = None) -> np.ndarray:
    """The `STATISTIC_NAMES` values of one step of one person.

    ``boxes`` holds the person's ``(x, y, w, h)`` box in each annotated frame of the step,
    in frame order, preceded by up to `LAG` frames before it when the track had them (so
    the first frames have a displacement too); ``vehicles`` the boxes of the vehicles in
    view (none: every frame is far); ``crops`` the step's crop descriptors ``(n_crops,
    config.descriptor_size)`` (`stare.vision.features.CropFeatures`; None or no crop with
    flow: the flow values are 0); ``scene`` the step's `stare.discovery.scene.SCENE_NAMES`
    values (None: 0).
    """
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 4)
    if not len(boxes):
        raise ValueError("a step needs at least one box")
    heights = np.maximum(boxes[:, 3], 1.0)
    widths = np.maximum(boxes[:, 2], 1.0)
    feet = np.stack([boxes[:, 0] + boxes[:, 2] / 2, boxes[:, 1] + boxes[:, 3]], axis=1)
    out = dict.fromkeys(STATISTIC_NAMES, 0.0)
    n = len(boxes)
    vehicle_boxes = [np.asarray(v, dtype=float) for v in vehicles]
    nearest = []
    for i in range(n):
        if not vehicle_boxes:
            nearest.append(None)
            continue
        d = [_distance(feet[i], v) for v in vehicle_boxes]
        k = int(np.argmin(d))
        nearest.append((vehicle_boxes[k], d[k] / heights[i]))
    lag = min(LAG, n - 1)
    # one bin per frame (after the first `lag`, which only start a displacement): where
    # the person stands, or how they walk (a joint histogram of quantised place and motion)
    bins, speeds = [], []
    for i in range(lag, n):
        found = nearest[i]
        speed = float(np.hypot(*(feet[i] - feet[i - lag]))) / (lag * heights[i]) if lag else 0.0
        speeds.append(speed)
        if speed < STILL:
            if found is None or found[1] > NEAR:
                bins.append("far")
                continue
            x, _, w, _ = found[0]
            along = (feet[i, 0] - x) / max(w, 1.0)
            bins.append("near_front" if along < 1 / 3 else "near_middle" if along < 2 / 3
                        else "near_rear")
        elif found is None or found[1] > APPROACH:
            bins.append("walk_far")
        else:
            v = found[0]
            centre = np.array([v[0] + v[2] / 2, v[1] + v[3] / 2])
            closer = np.hypot(*(feet[i - lag] - centre)) > np.hypot(*(feet[i] - centre))
            bins.append("approach" if closer else "leave")
    out["speed"] = float(np.mean(speeds))
    for name in GROUPS["place"] + GROUPS["velocity"]:
        out[name] = bins.count(name) / len(bins)
    log_h = np.log(heights)
    log_a = np.log(widths / heights)
    out["height_range"] = float(log_h.max() - log_h.min())
    out["height_trend"] = float(log_h[-1] - log_h[0])
    out["log_aspect"] = float(log_a.mean())
    out["aspect_trend"] = float(log_a[-1] - log_a[0])
    if crops is not None and config.motion_cells:
        crops = np.asarray(crops, dtype=float)
        if crops.ndim != 2 or crops.shape[1] != config.descriptor_size:
            raise ValueError(f"crops must be (n, {config.descriptor_size}) descriptors, "
                             f"got shape {crops.shape}")
        moving = crops[crops[:, -1] > 0]
        if len(moving):
            m = config.motion_cells
            start = config.hog_size + config.flow_size
            grid = moving[:, start:start + config.motion_size].reshape(-1, m, m, 2).mean(axis=0)
            top, left = (m + 1) // 2, (m + 1) // 2
            quarters = (grid[:top, :left], grid[:top, left:], grid[top:, :left],
                        grid[top:, left:])
            for name, q in zip(("ul", "ur", "ll", "lr"), quarters, strict=True):
                if q.size:
                    out[f"flow_{name}_x"], out[f"flow_{name}_y"] = q.mean(axis=(0, 1))
    if scene is not None:
        if len(scene) != len(SCENE_NAMES):
            raise ValueError(f"scene must hold {len(SCENE_NAMES)} values "
                             f"({', '.join(SCENE_NAMES)}), got {len(scene)}")
        out.update(zip(SCENE_NAMES, (float(v) for v in scene), strict=True))
    return np.array([out[n] for n in STATISTIC_NAMES])


def weighted(vectors: Sequence[np.ndarray], names: Sequence[str],
             groups: Sequence[str]) -> tuple[list[np.ndarray], tuple[str, ...]]:
    """The values of ``groups`` (names of `GROUPS`) from ``vectors`` (whose columns are
    ``names``), each standardised over all segments to mean 0 and spread 1 (a constant
    value becomes 0), then each group divided by the square root of its size, so every
    group weighs the same in Ward's distances. Returns the vectors and their names."""
    unknown = [g for g in groups if g not in GROUPS]
    if unknown or not groups:
        raise ValueError(f"unknown statistic groups {unknown or '(none given)'}: use some of "
                         f"{', '.join(GROUPS)}")
    kept = [n for g in groups for n in GROUPS[g]]
    index = [list(names).index(n) for n in kept]
    scale = np.array([1.0 / np.sqrt(len(GROUPS[g])) for g in groups for _ in GROUPS[g]])
    if not vectors:
        return [], tuple(kept)
    stacked = np.concatenate([np.asarray(v, dtype=float)[:, index] for v in vectors])
    mean, spread = stacked.mean(axis=0), stacked.std(axis=0)
    spread[spread == 0] = 1.0
    return ([(np.asarray(v, dtype=float)[:, index] - mean) / spread * scale for v in vectors],
            tuple(kept))
