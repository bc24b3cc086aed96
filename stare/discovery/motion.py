"""Segment descriptors of what a tracked person does in a step rather than who they are.

The crop descriptors (HOG and flow of the person's ePTZ crops) differ more between people
than between actions, so clustering them groups steps by person. In the spirit of the
thesis's Hanoi segments (section 5.3: a histogram of the block's quantised position and
velocity), `step_motion` describes a step by the person's box and its motion relative
to the nearest vehicle, and by how the crops move and change within the step:

* where the person's foot point (bottom centre of the box) is relative to the nearest
  vehicle's box, in units of that box's width and height (the door and the trunk are
  at different places along it; 0 when farther than `NEAR` person heights from it), and
  its distance from the box in person heights;
* the foot point's displacement since the previous step in person heights (dx, dy, speed)
  and the change of that distance to the vehicle (approaching or leaving it);
* the change of the box's log height and log aspect ratio since the previous step (bending,
  lifting, turning) and the log aspect ratio itself;
* whether the track is new this step (a person appears where they get out of a car);
* within the step: the mean change of the crops' HOG between consecutive crops, the
  mean signed flow of the whole crop and of its upper and lower halves.

Nothing here reads the action labels. `standardise` then scales each dimension over all
segments to zero mean and unit spread, so no unit (pixels, fractions) dominates Ward's
distances.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stare.vision.features import FeatureConfig

__all__ = ["KEPT", "MOTION_NAMES", "NEAR", "standardise", "step_motion"]

MOTION_NAMES = ("rel_x", "rel_y", "vehicle_dist", "dx", "dy", "speed", "approach",
                "dlog_h", "dlog_aspect", "log_aspect", "new", "hog_change", "flow_x",
                "flow_y", "flow_y_upper", "flow_y_lower")

# Offsets and distances are clipped so that a person far from every vehicle (or a
# track jumping) does not stretch the dimension that standardise then divides by.
_REL_RANGE = (-1.0, 2.0)
_DIST_MAX = 5.0
_STEP_MAX = 2.0
#: Person heights from a vehicle within which the offsets along it are kept: farther
#: away they say only where someone walks, and their spread split the walkers into
#: many clusters before the actions at the cars were told apart.
NEAR = 0.3
#: The values the ``motion`` segments keep (`stare.cli.discover.clips`): with all 16,
#: Ward's clusters on the generated parking lot were no purer than the crop descriptors'.
KEPT = ("rel_x", "rel_y", "vehicle_dist", "speed", "log_aspect", "hog_change")


def _foot(box: Sequence[float]) -> np.ndarray:
    x, y, w, h = (float(v) for v in box)
    return np.array([x + w / 2, y + h])


def _distance(point: np.ndarray, box: Sequence[float]) -> float:
    x, y, w, h = (float(v) for v in box)
    dx = max(x - point[0], 0.0, point[0] - (x + w))
    dy = max(y - point[1], 0.0, point[1] - (y + h))
    return float(np.hypot(dx, dy))


def _nearest(point: np.ndarray, vehicles: Sequence[Sequence[float]]):
    if not vehicles:
        return None
    return min(vehicles, key=lambda v: _distance(point, v))


def step_motion(box: Sequence[float], previous: Sequence[float] | None,
                vehicles: Sequence[Sequence[float]], crops: np.ndarray,
                config: FeatureConfig) -> np.ndarray:
    """The `MOTION_NAMES` values of one step of one person.

    ``box`` and ``previous`` are ``(x, y, w, h)`` pixels at the end of this step and of
    the previous one (None: the track is new); ``vehicles`` the boxes of the vehicles in
    view at the end of the step (none: the vehicle terms are 0); ``crops`` the step's crop
    descriptors ``(n_crops, config.descriptor_size)`` (`stare.vision.features.CropFeatures`).
    """
    crops = np.asarray(crops, dtype=float)
    if crops.ndim != 2 or crops.shape[1] != config.descriptor_size:
        raise ValueError(f"crops must be (n, {config.descriptor_size}) descriptors, "
                         f"got shape {crops.shape}")
    height = max(float(box[3]), 1.0)
    foot = _foot(box)
    out = np.zeros(len(MOTION_NAMES))
    vehicle = _nearest(foot, vehicles)
    if vehicle is not None:
        vx, vy, vw, vh = (float(v) for v in vehicle)
        out[2] = min(_distance(foot, vehicle) / height, _DIST_MAX)
        if out[2] <= NEAR:
            out[0] = np.clip((foot[0] - vx) / max(vw, 1.0), *_REL_RANGE)
            out[1] = np.clip((foot[1] - vy) / max(vh, 1.0), *_REL_RANGE)
    out[9] = np.log(max(float(box[2]), 1.0) / height)
    if previous is None:
        out[10] = 1.0
    else:
        before = _foot(previous)
        step = np.clip((foot - before) / height, -_STEP_MAX, _STEP_MAX)
        out[3:5] = step
        out[5] = float(np.hypot(*step))
        if vehicle is not None:
            out[6] = np.clip((_distance(before, vehicle) - _distance(foot, vehicle)) / height,
                             -_STEP_MAX, _STEP_MAX)
        previous_height = max(float(previous[3]), 1.0)
        out[7] = np.log(height / previous_height)
        out[8] = out[9] - np.log(max(float(previous[2]), 1.0) / previous_height)
    hog = crops[:, :config.hog_size]
    if len(hog) > 1:
        out[11] = float(np.abs(np.diff(hog, axis=0)).mean())
    moving = crops[crops[:, -1] > 0]
    if len(moving) and config.motion_cells:
        m = config.motion_cells
        start = config.hog_size + config.flow_size
        cells = moving[:, start:start + config.motion_size].reshape(-1, m, m, 2).mean(axis=0)
        out[12:14] = cells.mean(axis=(0, 1))
        out[14] = cells[:m // 2, :, 1].mean() if m > 1 else cells[..., 1].mean()
        out[15] = cells[m // 2:, :, 1].mean()
    return out


def standardise(vectors: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Each dimension scaled over all segments of all demonstrations to mean 0 and
    standard deviation 1 (a constant dimension becomes 0)."""
    if not vectors:
        return []
    stacked = np.concatenate([np.asarray(v, dtype=float) for v in vectors])
    mean, spread = stacked.mean(axis=0), stacked.std(axis=0)
    spread[spread == 0] = 1.0
    return [(np.asarray(v, dtype=float) - mean) / spread for v in vectors]
