"""The visible part of each person: VIRAT-style boxes around what the camera sees.

VIRAT's person boxes cover the visible person: legs hidden behind a car are not in the
box. `visible_boxes(plan)` replays each frame's drawing order (`render.frame_items`) on a
one-channel mask: the person's figure drawn in white, then everything drawn after it
(cars with someone behind them or with an open lid or door, boxes on the ground, nearer
people) in black over it; the box is the extent of the white pixels left, so it is
exact to the pixel for the rendered frame (sensor noise aside).
"""

from __future__ import annotations

import numpy as np

from stare.synth.figures import Look, car_extent, draw_box, draw_car, draw_person, person_shape
from stare.synth.render import frame_items
from stare.synth.scene import ScenePlan

__all__ = ["visible_boxes"]

_WHITE = Look((255, 255, 255), (255, 255, 255), (255, 255, 255), (255, 255, 255))
_PAD = 4


def _white(_color):
    return (255, 255, 255)


def _black(_color):
    return (0, 0, 0)


def _item_box(kind: str, payload) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1), exclusive, around what an item draws."""
    if kind == "person":
        p, k = payload
        x, y, w, h = p.rough[k]
        return x - _PAD, y - _PAD, x + w + _PAD, y + h + _PAD
    if kind == "car":
        car, lid, door = payload
        x0, y0, x1, y1 = car_extent(car.box, lid, door)
        return x0 - _PAD, y0 - _PAD, x1 + _PAD, y1 + _PAD
    x, y, w, h = payload
    return x - 1, y - 1, x + w + 1, y + h + 1


def _meets(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def visible_boxes(plan: ScenePlan) -> dict[int, list[tuple[int, int, int, int]]]:
    """Per person (by track id), per frame of its life (like `PersonPlan.boxes`), the
    ``(x, y, w, h)`` box of its pixels that are visible in the rendered frame; ``(0, 0,
    0, 0)`` when none is (hidden or out of view)."""
    W, H = plan.spec.width, plan.spec.height
    mask = np.zeros((H, W), np.uint8)
    people = sorted(plan.people, key=lambda p: p.first_frame)
    out = {p.track_id: [(0, 0, 0, 0)] * len(p.rough) for p in plan.people}
    for f in range(plan.n_frames):
        items = frame_items(plan, people, f)
        boxes = [_item_box(kind, payload) for _, _, kind, payload in items]
        for i, (_, _, kind, payload) in enumerate(items):
            if kind != "person":
                continue
            p, k = payload
            x0, y0, x1, y1 = boxes[i]
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
            if x1 <= x0 or y1 <= y0:
                continue
            roi = mask[y0:y1, x0:x1]
            roi[:] = 0
            draw_person(mask, person_shape((p.foot[k, 0], p.foot[k, 1]), p.height[k],
                                           p.poses[k]), _WHITE, _white)
            for j in range(i + 1, len(items)):
                if not _meets(boxes[i], boxes[j]):
                    continue
                _, _, kj, pj = items[j]
                if kj == "person":
                    q, kq = pj
                    draw_person(mask, person_shape((q.foot[kq, 0], q.foot[kq, 1]),
                                                   q.height[kq], q.poses[kq]), _WHITE, _black)
                elif kj == "car":
                    car, lid, door = pj
                    draw_car(mask, car.box, (0, 0, 0), lid, door, _black)
                else:
                    draw_box(mask, pj, _black)
            rows = np.flatnonzero(roi.any(axis=1))
            if rows.size:
                cols = np.flatnonzero(roi.any(axis=0))
                out[p.track_id][k] = (int(x0 + cols[0]), int(y0 + rows[0]),
                                      int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1))
            roi[:] = 0
    return out
