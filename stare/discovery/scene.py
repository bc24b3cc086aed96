"""What happens beside a person: the vehicle part next to them moving, and the person
appearing at or vanishing into a vehicle (``--groups lid,door,presence``).

`stare.discovery.statistics` describes the person's own box, and the box does not tell
opening a trunk from closing it, nor getting out from getting in: the same place, the same
pose, only the order differs. What differs in the pixels is the scene: a trunk lid rises
while it is opened and falls while it is closed, a door swings out and back, and someone
getting out appears at the car while someone getting in vanishes into it. Two groups
measure those from the video and the tracks, never from the action labels:

* ``lid`` and ``door``: dense optical flow (OpenCV's Farneback) between each frame and the
  one `LAG` frames before, in the part of the nearest vehicle next to the person: the third
  of the vehicle's box nearest the person's foot along its width. A person at either end
  third (past a trunk, or a bonnet) gives ``lid``: the upper half of that third and a
  quarter of the box's height above it (a lid rises above the box). A person at the middle
  third (a door) gives ``door``: that third from a quarter of the height above the box to a
  quarter below it (a door swings out and down). Each is the mean flow magnitude over the
  region's pixels outside every person's box (``*_motion``, pixels per frame) and the mean
  upward flow (``*_rise``, positive when the part moves up); the other group is 0, and both
  are 0 when the person is farther than `NEAR_VEHICLE` person heights from every vehicle.
  A step's values are the means over its frames. Keeping the end and the middle apart
  matters: one region for both lets the door's swinging (and the person's own limbs at its
  edge) dominate the spread of the values, and Ward's distances then never see the lid.
* ``presence``: ``appeared``, 1 when the person's track began at this step's last frame,
  falling linearly to 0 `HORIZON` seconds after it, and ``vanishing``, the same towards the
  track's end; each only when that end of the track was near a vehicle (within
  `NEAR_VEHICLE` person heights) and inside the clip (a track cut by the clip's start or
  end, or by the frame's edge, says nothing).

The vehicles are where they are parked: each vehicle's median box over the clip, as a scene
map would give it (the annotated box of a car grows while its lid or door is open; the
median does not carry that).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["HORIZON", "LAG", "NEAR_VEHICLE", "SCENE_GROUPS", "SCENE_NAMES", "SceneMotion",
           "parked", "presence"]

SCENE_GROUPS: dict[str, tuple[str, ...]] = {
    "lid": ("lid_motion", "lid_rise"),
    "door": ("door_motion", "door_rise"),
    "presence": ("appeared", "vanishing"),
}
SCENE_NAMES = tuple(n for names in SCENE_GROUPS.values() for n in names)

#: Frames between the two images of a flow: a lid's tip moves about half a pixel a frame
#: in the 640x360 renders, which one frame's sensor noise would drown.
LAG = 3
#: Person heights from a vehicle's box within which the vehicle is "next to" the person
#: (set once: a trunk spot is about a quarter of a height past the car, a door spot on it).
NEAR_VEHICLE = 1.0
#: Seconds after a track's start (before its end) over which ``appeared`` (``vanishing``)
#: fades: about one action's length, set once, not tuned.
HORIZON = 2.0
#: Fraction of a frame's width (height) within which a track's end counts as at the edge.
EDGE = 0.03


def parked(tracks: Iterable) -> list[np.ndarray]:
    """Each vehicle track's median ``(x, y, w, h)`` box over the clip."""
    return [np.median(np.asarray(t.boxes, dtype=float), axis=0) for t in tracks if len(t)]


def _gap(point: np.ndarray, box: np.ndarray) -> float:
    x, y, w, h = box
    return float(np.hypot(max(x - point[0], 0.0, point[0] - (x + w)),
                          max(y - point[1], 0.0, point[1] - (y + h))))


def _nearest(foot: np.ndarray, height: float, vehicles: list[np.ndarray]) -> np.ndarray | None:
    if not vehicles:
        return None
    gaps = [_gap(foot, v) for v in vehicles]
    k = int(np.argmin(gaps))
    return vehicles[k] if gaps[k] <= NEAR_VEHICLE * height else None


def _region(vehicle: np.ndarray, foot_x: float, shape: tuple[int, int]) -> tuple[int, ...]:
    """(x0, y0, x1, y1, is the middle third) of the vehicle's part next to ``foot_x``
    (module docstring), clipped to the frame."""
    x, y, w, h = vehicle
    third = int(np.clip((foot_x - x) / max(w, 1.0) * 3, 0, 2))
    x0, x1 = x + third * w / 3, x + (third + 1) * w / 3
    y0, y1 = y - 0.25 * h, (y + 1.25 * h if third == 1 else y + 0.5 * h)
    H, W = shape
    c = [int(np.clip(round(v), 0, lim)) for v, lim in ((x0, W), (y0, H), (x1, W), (y1, H))]
    return (*c, int(third == 1))


@dataclass
class SceneMotion:
    """The ``lid`` and ``door`` values of every person in every frame.

    Feed the frames in order with `add`; `step` gives a person's means over a step.
    ``people``: track id -> `stare.virat.truth.Track` (the boxes a tracker gives);
    ``vehicles``: the parked boxes (`parked`)."""

    people: Mapping[int, object]
    vehicles: list[np.ndarray]
    _grey: dict[int, np.ndarray] = field(default_factory=dict)
    _values: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)

    def _boxes(self, frame: int) -> dict[int, np.ndarray]:
        out = {}
        for tid, track in self.people.items():
            i = int(np.searchsorted(track.frames, frame))
            if i < len(track.frames) and track.frames[i] == frame:
                out[tid] = np.asarray(track.boxes[i], dtype=float)
        return out

    def add(self, index: int, image: np.ndarray) -> None:
        """Measure frame ``index`` (BGR or grey) against frame ``index - LAG``."""
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        self._grey[index] = cv2.GaussianBlur(grey, (5, 5), 0)
        self._grey.pop(index - LAG - 1, None)
        before = self._grey.get(index - LAG)
        if before is None:
            return
        boxes = self._boxes(index)
        if not boxes:
            return
        # pixels of any person now or LAG frames ago are the person's, not the vehicle's
        mask = np.ones(grey.shape, bool)
        for b in (*boxes.values(), *self._boxes(index - LAG).values()):
            x, y, w, h = b
            mask[max(int(y - 0.1 * h), 0):int(y + 1.1 * h) + 1,
                 max(int(x - 0.1 * w), 0):int(x + 1.1 * w) + 1] = False
        flows: dict[tuple[int, ...], np.ndarray] = {}
        for tid, (x, y, w, h) in boxes.items():
            foot = np.array([x + w / 2, y + h])
            vehicle = _nearest(foot, max(h, 1.0), self.vehicles)
            values = np.zeros(4)
            if vehicle is not None:
                region = _region(vehicle, foot[0], grey.shape)
                if region not in flows:
                    flows[region] = self._measure(before, self._grey[index], mask, region)
                values = flows[region]
            self._values[(tid, index)] = values

    @staticmethod
    def _measure(before: np.ndarray, after: np.ndarray, mask: np.ndarray,
                 region: tuple[int, ...]) -> np.ndarray:
        x0, y0, x1, y1, middle = region
        out = np.zeros(4)
        keep = mask[y0:y1, x0:x1]
        if x1 - x0 < 4 or y1 - y0 < 4 or not keep.any():
            return out
        flow = cv2.calcOpticalFlowFarneback(before[y0:y1, x0:x1], after[y0:y1, x0:x1], None,
                                            0.5, 2, 9, 3, 5, 1.1, 0)[keep] / LAG
        at = 2 if middle else 0
        out[at:at + 2] = np.hypot(flow[:, 0], flow[:, 1]).mean(), -flow[:, 1].mean()
        return out

    def step(self, track_id: int, frame_start: int, frame_end: int) -> np.ndarray:
        """The person's four values averaged over the frames ``[frame_start, frame_end)``
        that were measured (0 where none was)."""
        rows = [self._values[(track_id, f)] for f in range(frame_start, frame_end)
                if (track_id, f) in self._values]
        return np.mean(rows, axis=0) if rows else np.zeros(4)


def presence(track, frame_start: int, frame_end: int, vehicles: list[np.ndarray],
             n_frames: int, shape: tuple[int, int], fps: float) -> np.ndarray:
    """``(appeared, vanishing)`` of the person's step ``[frame_start, frame_end)`` (module
    docstring); ``n_frames``: the clip's length, ``shape``: the frames' (height, width)."""
    H, W = shape
    out = []
    for i, frame, inside in ((0, track.first_frame, track.first_frame > LAG),
                             (-1, track.last_frame, track.last_frame < n_frames - 1 - LAG)):
        x, y, w, h = (float(v) for v in track.boxes[i])
        foot = np.array([x + w / 2, y + h])
        edge = min(x, y, W - (x + w), H - (y + h)) < EDGE * min(W, H)
        if not inside or edge or _nearest(foot, max(h, 1.0), vehicles) is None:
            out.append(0.0)
            continue
        # from the track's start to the step's last frame, or from the step's first frame
        # to the track's end
        seconds = max(frame_end - 1 - frame if i == 0 else frame - frame_start, 0) / fps
        out.append(float(np.clip(1.0 - seconds / HORIZON, 0.0, 1.0)))
    return np.array(out)
