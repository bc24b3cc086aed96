"""Drawing people, cars and boxes, and their exact pixel extents.

A person is an articulated side-view figure (legs with thigh and shin, torso,
arms with upper arm and forearm, head) posed by a `Pose`; `person_shape`
computes its joints once, and both the renderer (`draw_person`) and the
annotation (`PersonShape.extent`) use the same shape, so the annotated box is
exactly the drawn figure (line caps included). A car is seen from its side,
facing left, with the trunk at its right end; its trunk lid and driver's door
open by a fraction in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

Point = tuple[float, float]
Color = tuple[int, int, int]


@dataclass(frozen=True)
class Pose:
    """How a person stands in one frame.

    ``facing`` is +1 (right) or -1 (left); ``phase`` is the gait phase in radians and
    ``stride`` its amplitude (0 standing, 1 walking); ``lean`` bends the torso forward
    (0 upright, 1 bent down to lift); ``arm`` is the upper arms' angle from hanging down
    towards the front (radians; used when not walking); ``hold`` is True when the hands
    hold a box in front of the body.
    """

    facing: int
    phase: float = 0.0
    stride: float = 0.0
    lean: float = 0.0
    arm: float = 0.0
    hold: bool = False


@dataclass(frozen=True)
class PersonShape:
    """Joints of one posed figure in pixels, with its line widths."""

    lines: tuple[tuple[Point, Point, int, int], ...]  # (a, b, thickness, part: 0 back 1 front)
    head: Point
    head_radius: int
    box: tuple[int, int, int, int] | None  # the held box (x, y, w, h)

    def extent(self) -> tuple[int, int, int, int]:
        """The drawn figure's bounding box (x0, y0, x1, y1), inclusive pixel bounds."""
        xs0, ys0, xs1, ys1 = [], [], [], []
        for (ax, ay), (bx, by), t, _ in self.lines:
            r = t / 2.0
            xs0.append(min(ax, bx) - r)
            xs1.append(max(ax, bx) + r)
            ys0.append(min(ay, by) - r)
            ys1.append(max(ay, by) + r)
        hx, hy = self.head
        xs0.append(hx - self.head_radius)
        xs1.append(hx + self.head_radius)
        ys0.append(hy - self.head_radius)
        ys1.append(hy + self.head_radius)
        if self.box is not None:
            x, y, w, h = self.box
            xs0.append(x)
            ys0.append(y)
            xs1.append(x + w)
            ys1.append(y + h)
        return (math.floor(min(xs0)), math.floor(min(ys0)),
                math.ceil(max(xs1)), math.ceil(max(ys1)))


def shifted(shape: PersonShape, dx: int, dy: int) -> PersonShape:
    """The same figure moved by whole pixels (``dx``, ``dy`` even, so that rounding to
    pixels, which rounds halves to even, moves with it and the drawing is identical)."""
    lines = tuple(((a[0] + dx, a[1] + dy), (b[0] + dx, b[1] + dy), t, part)
                  for a, b, t, part in shape.lines)
    box = None if shape.box is None else (shape.box[0] + dx, shape.box[1] + dy, *shape.box[2:])
    return PersonShape(lines, (shape.head[0] + dx, shape.head[1] + dy), shape.head_radius, box)


def drawn_extent(shape: PersonShape) -> tuple[int, int, int, int] | None:
    """The exact bounding box (x0, y0, x1, y1; inclusive) of the pixels `draw_person`
    touches for ``shape``, found by drawing it on a small blank canvas; None if none."""
    x0, y0, x1, y1 = shape.extent()
    ox, oy = (x0 - 4) & ~1, (y0 - 4) & ~1
    canvas = np.zeros((y1 - oy + 6, x1 - ox + 6), np.uint8)
    draw_person(canvas, shifted(shape, -ox, -oy), _WHITE)
    rows = np.flatnonzero(canvas.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(canvas.any(axis=0))
    return int(cols[0] + ox), int(rows[0] + oy), int(cols[-1] + ox), int(rows[-1] + oy)


def _pt(p: Point) -> tuple[int, int]:
    return int(round(p[0])), int(round(p[1]))


def person_shape(foot: Point, height: float, pose: Pose) -> PersonShape:
    """The figure standing on ``foot`` (the ground point between the feet), ``height``
    pixels tall when upright."""
    d = 1 if pose.facing >= 0 else -1
    fx, fy = foot
    h = float(height)
    thigh, shin, torso, upper, fore = 0.25 * h, 0.25 * h, 0.30 * h, 0.17 * h, 0.16 * h
    amp = 0.38 * pose.stride
    squat = 0.35 * pose.lean  # knees bend as the back bends
    hip = (fx - d * 0.08 * h * pose.lean, fy - (thigh + shin) * math.cos(squat))
    lines: list[tuple[Point, Point, int, int]] = []
    leg_t = max(2, int(round(0.075 * h)))
    for part, sign in ((0, -1.0), (1, 1.0)):
        swing = sign * amp * math.sin(pose.phase) + squat
        # the knee bends while the leg swings forward, and more when squatting
        flex = 1.3 * amp * max(0.0, math.cos(pose.phase + sign * math.pi / 2)) + 2.2 * squat
        knee = (hip[0] + d * thigh * math.sin(swing), hip[1] + thigh * math.cos(swing))
        ankle = (knee[0] + d * shin * math.sin(swing - flex),
                 knee[1] + shin * math.cos(swing - flex))
        lines.append((hip, knee, leg_t, part))
        lines.append((knee, ankle, leg_t, part))
    alpha = 1.25 * pose.lean  # torso angle from vertical, forward
    neck = (hip[0] + d * torso * math.sin(alpha), hip[1] - torso * math.cos(alpha))
    torso_t = max(3, int(round(0.13 * h)))
    lines.insert(2, (hip, neck, torso_t, 1))
    head_r = max(2, int(round(0.065 * h)))
    head = (neck[0] + d * 0.085 * h * math.sin(alpha), neck[1] - 0.085 * h * math.cos(alpha))
    arm_t = max(2, int(round(0.055 * h)))
    box = None
    hands = []
    for part, sign in ((0, -1.0), (1, 1.0)):
        if pose.hold:
            beta, bend = 0.55 - 0.35 * pose.lean, 1.0 - 0.5 * pose.lean
        elif pose.stride > 0:
            beta, bend = -sign * 0.8 * amp * math.sin(pose.phase), 0.25
        else:
            beta, bend = pose.arm + (0.0 if part else 0.15), 0.2
        shoulder = (neck[0] - d * 0.02 * h, neck[1] + 0.03 * h)
        elbow = (shoulder[0] + d * upper * math.sin(beta), shoulder[1] + upper * math.cos(beta))
        hand = (elbow[0] + d * fore * math.sin(beta + bend),
                elbow[1] + fore * math.cos(beta + bend))
        lines.append((shoulder, elbow, arm_t, 2 + part))
        lines.append((elbow, hand, arm_t, 2 + part))
        hands.append(hand)
    if pose.hold:
        bw, bh = 0.24 * h, 0.17 * h
        cx = (hands[0][0] + hands[1][0]) / 2 + d * 0.06 * h
        cy = (hands[0][1] + hands[1][1]) / 2
        box = (int(round(cx - bw / 2)), int(round(cy - bh / 2)),
               int(round(bw)), int(round(bh)))
    return PersonShape(tuple(lines), head, head_r, box)


@dataclass(frozen=True)
class Look:
    """A person's colours (BGR)."""

    shirt: Color
    pants: Color
    skin: Color
    hair: Color


_WHITE = Look((255, 255, 255), (255, 255, 255), (255, 255, 255), (255, 255, 255))


def _same(c: Color) -> Color:
    return c


def _darker(c: Color, f: float = 0.7) -> Color:
    return tuple(int(v * f) for v in c)  # type: ignore[return-value]


BOX_COLOR: Color = (70, 125, 175)  # cardboard
BOX_EDGE: Color = (40, 75, 110)


def draw_box(img: np.ndarray, box: tuple[int, int, int, int], tone=None) -> None:
    """A cardboard box with a tape line."""
    tone = tone or _same
    x, y, w, h = box
    cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), tone(BOX_COLOR), -1)
    cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), tone(BOX_EDGE), 1)
    cv2.line(img, (x + w // 2, y), (x + w // 2, y + h // 3), tone(BOX_EDGE), 1)


def draw_person(img: np.ndarray, shape: PersonShape, look: Look, tone=None) -> None:
    """Draw the far leg and arm (shaded), the torso, the near leg, the head, the held box
    and the near arm, in that order. ``tone`` maps every colour (the frame's lighting)."""
    tone = tone or _same
    look = Look(tone(look.shirt), tone(look.pants), tone(look.skin), tone(look.hair))
    lines = shape.lines
    by_part = {k: [ln for ln in lines if ln[3] == k] for k in range(4)}
    torso = lines[2]
    color = {0: _darker(look.pants), 1: look.pants, 2: _darker(look.shirt), 3: look.shirt}
    for part in (0, 2):
        for a, b, t, _ in by_part[part]:
            cv2.line(img, _pt(a), _pt(b), color[part], t, cv2.LINE_AA)
    cv2.line(img, _pt(torso[0]), _pt(torso[1]), look.shirt, torso[2], cv2.LINE_AA)
    for a, b, t, part in by_part[1]:
        if (a, b) != (torso[0], torso[1]):
            cv2.line(img, _pt(a), _pt(b), color[part], t, cv2.LINE_AA)
    cv2.circle(img, _pt(shape.head), shape.head_radius, look.skin, -1, cv2.LINE_AA)
    hx, hy = shape.head
    cv2.ellipse(img, _pt((hx, hy - shape.head_radius * 0.25)),
                (shape.head_radius, max(1, int(shape.head_radius * 0.75))), 0, 180, 360,
                look.hair, -1, cv2.LINE_AA)
    if shape.box is not None:
        draw_box(img, shape.box, tone)
    for a, b, t, part in by_part[3]:
        cv2.line(img, _pt(a), _pt(b), color[part], t, cv2.LINE_AA)
    for _, hand, t, _ in (by_part[2][-1:] + by_part[3][-1:]):
        cv2.circle(img, _pt(hand), max(1, t // 2), look.skin, -1, cv2.LINE_AA)


# --------------------------------------------------------------------------- cars


def _poly(points) -> np.ndarray:
    return np.round(np.array(points, dtype=np.float64)).astype(np.int32)


def trunk_mouth(box: tuple[int, int, int, int]) -> Point:
    """Where boxes go in and out of the trunk (its opening's centre)."""
    x, y, w, h = box
    return x + 0.87 * w, y + 0.42 * h


def car_parts(box: tuple[int, int, int, int], lid: float, door: float):
    """The car's polygons in drawing order: a list of (polygon int32 Nx2, role)."""
    x, y, w, h = box
    body_top = y + 0.42 * h
    parts = [
        (_poly([(x + 0.02 * w, y + 0.50 * h), (x + 0.08 * w, body_top), (x + 0.98 * w, body_top),
                (x + w, y + 0.52 * h), (x + w, y + 0.84 * h), (x, y + 0.84 * h)]), "body"),
        (_poly([(x + 0.22 * w, body_top), (x + 0.33 * w, y + 0.06 * h),
                (x + 0.68 * w, y + 0.06 * h), (x + 0.78 * w, body_top)]), "cabin"),
        (_poly([(x + 0.26 * w, body_top - 0.02 * h), (x + 0.35 * w, y + 0.12 * h),
                (x + 0.49 * w, y + 0.12 * h), (x + 0.49 * w, body_top - 0.02 * h)]), "window"),
        (_poly([(x + 0.51 * w, body_top - 0.02 * h), (x + 0.51 * w, y + 0.12 * h),
                (x + 0.66 * w, y + 0.12 * h), (x + 0.74 * w, body_top - 0.02 * h)]), "window"),
    ]
    if lid > 0:
        parts.append((_poly([(x + 0.78 * w, body_top), (x + 0.98 * w, body_top),
                             (x + 0.98 * w, y + 0.58 * h), (x + 0.78 * w, y + 0.58 * h)]),
                      "cavity"))
        ang = lid * math.radians(75)
        hinge = (x + 0.78 * w, body_top)
        length = 0.21 * w
        tip = (hinge[0] + length * math.cos(ang), hinge[1] - length * math.sin(ang))
        t = 0.08 * h
        parts.append((_poly([hinge, tip, (tip[0] + t * math.sin(ang), tip[1] + t * math.cos(ang)),
                             (hinge[0] + t * math.sin(ang), hinge[1] + t * math.cos(ang))]),
                      "lid"))
    door_x0, door_x1 = x + 0.30 * w, x + 0.50 * w
    door_y0, door_y1 = body_top - 0.30 * h, y + 0.80 * h
    if door > 0:
        parts.append((_poly([(door_x0, door_y0), (door_x1, door_y0), (door_x1, door_y1),
                             (door_x0, door_y1)]), "cavity"))
        ang = door * math.radians(65)
        dx = (door_x1 - door_x0) * math.cos(ang)
        dy = 0.35 * h * math.sin(ang)
        parts.append((_poly([(door_x0, body_top), (door_x0 + dx, body_top + dy),
                             (door_x0 + dx, door_y1 + dy), (door_x0, door_y1)]), "door"))
        parts.append((_poly([(door_x0, door_y0), (door_x0 + 0.8 * dx, door_y0 + 0.8 * dy),
                             (door_x0 + dx, body_top + dy), (door_x0, body_top)]),
                      "doorglass"))
    else:
        parts.append((_poly([(door_x0, door_y0 + 0.30 * h), (door_x1, door_y0 + 0.30 * h)]),
                      "seam"))
    return parts


def car_extent(box, lid: float, door: float) -> tuple[int, int, int, int]:
    """The drawn car's bounding box (x0, y0, x1, y1) including an open lid or door."""
    x, y, w, h = box
    pts = np.concatenate([p for p, _ in car_parts(box, lid, door)])
    r = max(2, int(round(0.13 * h)))  # wheel radius reaches below the body
    return (int(min(pts[:, 0].min(), x)), int(min(pts[:, 1].min(), y)),
            int(max(pts[:, 0].max(), x + w)), int(max(pts[:, 1].max(), y + 0.84 * h + r)))


def draw_car(img: np.ndarray, box, color: Color, lid: float, door: float,
             tone=None) -> None:
    """Body, cabin, windows, wheels, and the lid/door at their opening fractions; ``tone``
    maps every colour (the frame's lighting)."""
    tone = tone or _same
    x, y, w, h = box
    dark = tone(_darker(color, 0.55))
    glass = tone((95, 80, 70))
    cabin = tone(_darker(color, 0.85))
    color = tone(color)
    r = max(2, int(round(0.13 * h)))
    for cx in (x + 0.2 * w, x + 0.8 * w):
        cv2.circle(img, _pt((cx, y + 0.84 * h)), r, tone((25, 25, 25)), -1, cv2.LINE_AA)
        cv2.circle(img, _pt((cx, y + 0.84 * h)), max(1, r // 2), tone((140, 140, 140)), -1,
                   cv2.LINE_AA)
    for poly, role in car_parts(box, lid, door):
        if role == "body":
            cv2.fillPoly(img, [poly], color, cv2.LINE_AA)
            cv2.polylines(img, [poly], True, dark, 1, cv2.LINE_AA)
        elif role == "cabin":
            cv2.fillPoly(img, [poly], cabin, cv2.LINE_AA)
        elif role == "window":
            cv2.fillPoly(img, [poly], glass, cv2.LINE_AA)
        elif role == "cavity":
            cv2.fillPoly(img, [poly], tone((30, 30, 35)), cv2.LINE_AA)
        elif role in ("lid", "door"):
            cv2.fillPoly(img, [poly], color, cv2.LINE_AA)
            cv2.polylines(img, [poly], True, dark, 1, cv2.LINE_AA)
        elif role == "doorglass":
            cv2.fillPoly(img, [poly], glass, cv2.LINE_AA)
            cv2.polylines(img, [poly], True, dark, 1, cv2.LINE_AA)
        elif role == "seam":
            cv2.line(img, tuple(poly[0]), tuple(poly[1]), dark, 1, cv2.LINE_AA)
    # lights
    cv2.rectangle(img, _pt((x + w - 0.03 * w, y + 0.50 * h)), _pt((x + w, y + 0.60 * h)),
                  tone((40, 40, 200)), -1)
    cv2.rectangle(img, _pt((x, y + 0.52 * h)), _pt((x + 0.03 * w, y + 0.60 * h)),
                  tone((200, 230, 240)), -1)
