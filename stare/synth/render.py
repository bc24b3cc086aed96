"""The frame loop: a pre-rendered lot, moving things drawn in depth order, noise.

The static background (textured asphalt, parking markings, a kerb and grass,
car shadows and the parked cars with everything closed) is drawn once per
clip. Each frame starts from a copy of it; then people, held and waiting boxes
and every car that is open or that a person behind it overlaps are drawn from
far to near (by the y of their ground point), so a car hides the legs of a
person walking along its far side. Sensor noise comes from two precomputed
noise fields, read at a per-frame random offset (cheap and never visibly
repeating), and illumination drifts slowly as a per-frame gain.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import cv2
import numpy as np

from stare.synth.annotations import clip_rng
from stare.synth.figures import draw_box, draw_car, draw_person, person_shape
from stare.synth.scene import ScenePlan, plan_scene
from stare.synth.spec import SceneSpec

__all__ = ["background", "render_frames", "render_plan"]

_NOISE_PAD = 64
_NOISE_MEAN = 5


def background(plan: ScenePlan) -> np.ndarray:
    """The static lot with all cars closed (BGR uint8)."""
    spec = plan.spec
    W, H = spec.width, spec.height
    rng = clip_rng([*_entropy(spec.seed), 1])
    img = np.empty((H, W, 3), np.uint8)
    img[:] = (88, 90, 92)
    # asphalt: fine grain plus blotches
    grain = rng.normal(0, 7, (H, W)).astype(np.float32)
    blotch = cv2.resize(rng.normal(0, 6, (H // 40 + 2, W // 40 + 2)).astype(np.float32),
                        (W, H), interpolation=cv2.INTER_CUBIC)
    tex = np.clip(grain + blotch, -40, 40)
    img = np.clip(img.astype(np.float32) + tex[..., None], 0, 255).astype(np.uint8)
    top = int(0.20 * H)
    grass = rng.normal(0, 12, (top, W)).astype(np.float32)
    img[:top] = np.clip(np.stack([grass + 55, grass + 105, grass + 70], -1), 0, 255)
    cv2.rectangle(img, (0, top), (W, top + max(2, H // 90)), (170, 170, 165), -1)  # kerb
    for k in range(max(2, W // 260)):  # a row of trees along the kerb
        cx = int((k + 0.5 + rng.uniform(-0.25, 0.25)) * W / max(2, W // 260))
        r = int(top * rng.uniform(0.28, 0.36))
        cy = int(top * 0.45)
        cv2.ellipse(img, (cx + r // 2, cy + r), (r, max(1, r // 3)), 0, 0, 360, (30, 60, 35), -1,
                    cv2.LINE_AA)
        cv2.rectangle(img, (cx - max(1, r // 8), cy), (cx + max(1, r // 8), cy + r),
                      (40, 60, 85), -1)
        for _ in range(5):
            dx, dy = rng.uniform(-0.5, 0.5, 2) * r
            shade = rng.uniform(0.8, 1.1)
            cv2.circle(img, (int(cx + dx), int(cy - r * 0.2 + dy)), int(r * 0.6),
                       (int(35 * shade), int(95 * shade), int(45 * shade)), -1, cv2.LINE_AA)
    u = max(1, H // 360)
    for bottom in plan.rows:
        cars = [c for c in plan.cars if abs(c.box[1] + 0.84 * c.box[3] - bottom) < 2]
        if not cars:
            continue
        y0 = int(min(c.box[1] for c in cars) + 0.45 * cars[0].box[3])
        y1 = int(bottom + 0.08 * cars[0].box[3])
        cv2.line(img, (0, y1), (W, y1), (200, 200, 200), 2 * u, cv2.LINE_AA)
        xs = [c.box[0] - 0.05 * c.box[2] for c in cars]
        xs.append(cars[-1].box[0] + 1.25 * cars[-1].box[2])
        for x in xs:
            cv2.line(img, (int(x), y0), (int(x), y1), (200, 200, 200), 2 * u, cv2.LINE_AA)
    mid = int((plan.rows[0] + plan.rows[1] - 0.84 * plan.cars[-1].box[3]) / 2) + 8 * u
    dash = max(8, W // 40)
    for x in range(0, W, 2 * dash):
        cv2.line(img, (x, mid), (x + dash, mid), (40, 170, 200), 2 * u, cv2.LINE_AA)
    for car in plan.cars:
        x, y, w, h = car.box
        cv2.ellipse(img, (int(x + w / 2), int(y + 0.86 * h)), (int(0.55 * w), int(0.12 * h)),
                    0, 0, 360, (45, 45, 48), -1, cv2.LINE_AA)
        draw_car(img, car.box, car.color, 0.0, 0.0)
    return img


def _entropy(seed) -> list[int]:
    return list(seed) if isinstance(seed, tuple | list) else [int(seed)]


def _overlap(a, b) -> bool:
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]


def frame_items(plan: ScenePlan, people, f: int) -> list:
    """What is drawn over the empty lot in frame ``f``, back to front: ``(depth, order,
    kind, payload)`` with kind "person" (payload ``(person, index)``), "car" (``(car,
    lid, door)``; only cars with an open lid or door, or with someone behind them) or
    "gbox" (a box on the ground). ``people``: ``plan.people`` sorted by first frame."""
    items = []  # (depth, order, kind, payload)
    active = []
    for p in people:
        if p.first_frame > f:
            break
        if f >= p.end_frame:
            continue
        box = p.rough[f - p.first_frame]
        if box[2] == 0:
            continue
        k = f - p.first_frame
        active.append((p, box))
        items.append((float(p.foot[k, 1]), 1, "person", (p, k)))
    for car in plan.cars:
        x, y, w, h = car.box
        depth = y + 0.84 * h
        lid, door = float(car.lid[f]), float(car.door[f])
        if car.ground_box[f]:
            gx, gy, gw, gh = car.ground_box_rect
            items.append((float(gy + gh), 2, "gbox", car.ground_box_rect))
        behind = any(p.foot[f - p.first_frame, 1] < depth and _overlap(b, car.box)
                     for p, b in active)
        if lid > 0 or door > 0 or behind:
            items.append((depth, 0, "car", (car, lid, door)))
    items.sort(key=lambda it: (it[0], it[1]))
    return items


def render_plan(plan: ScenePlan) -> Iterator[np.ndarray]:
    """Yield the BGR frames of ``plan`` in order (each a new array)."""
    spec = plan.spec
    W, H = spec.width, spec.height
    base = background(plan)
    rng = clip_rng([*_entropy(spec.seed), 2])
    if spec.noise:
        # triangular noise in 0..10 (mean 5, sd ~2.4): the sum of two uniform draws (more
        # noise mostly makes the mp4 bigger and slower to encode)
        shape = (H + _NOISE_PAD, W + _NOISE_PAD, 3)
        fields = [cv2.add(rng.integers(0, _NOISE_MEAN + 1, shape, dtype=np.uint8),
                          rng.integers(0, _NOISE_MEAN + 1, shape, dtype=np.uint8))
                  for _ in range(2)]
        offsets = rng.integers(0, _NOISE_PAD, (plan.n_frames, 2))
        drift_phase = rng.uniform(0, 2 * math.pi)
        drift_period = rng.uniform(30.0, 60.0) * spec.fps
    levels = np.arange(256, dtype=np.float64)
    people = sorted(plan.people, key=lambda p: p.first_frame)
    for f in range(plan.n_frames):
        if spec.noise:
            # Lighting: every colour goes through v * gain - mean noise (the noise adds it
            # back on average); the background through a lookup table (which also copies
            # it), the moving things by toning their colours before drawing.
            gain = 1.0 + 0.07 * math.sin(2 * math.pi * f / drift_period + drift_phase)
            lut = np.clip(np.round(levels * gain - _NOISE_MEAN), 0, 255).astype(np.uint8)
            frame = cv2.LUT(base, lut)

            def tone(c, lut=lut):
                return tuple(int(lut[v]) for v in c)
        else:
            frame = base.copy()
            tone = None
        items = frame_items(plan, people, f)
        for _, _, kind, payload in items:
            if kind == "person":
                p, k = payload
                shape = person_shape((p.foot[k, 0], p.foot[k, 1]), p.height[k], p.poses[k])
                draw_person(frame, shape, p.look, tone)
            elif kind == "car":
                car, lid, door = payload
                draw_car(frame, car.box, car.color, lid, door, tone)
            else:
                draw_box(frame, payload, tone)
        if spec.noise:
            dy, dx = offsets[f]
            cv2.add(frame, fields[f % 2][dy:dy + H, dx:dx + W], frame)
        yield frame


def render_frames(spec: SceneSpec) -> Iterator[np.ndarray]:
    """Yield the BGR uint8 frames (height, width, 3) of the scene ``spec`` in order;
    deterministic for ``spec.seed``. The annotations of the same frames come from
    `stare.synth.plan_scene` (or `write_scene`)."""
    return render_plan(plan_scene(spec))
