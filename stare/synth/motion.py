"""How people move and pose: places at a car, walking routes around cars, action poses.

A person working at a car stands at the car's trunk (right end) for open, close,
load and unload, and beside its driver's door for getout and getin. Between actions
they walk at about 0.8 body heights per second, taking a detour when the next spot is
too close for the time the plan gives them, and always around the cars' footprints (the
ground under a car in the image), so nobody walks through a car. Two actions planned
back to back at different spots (get out at the door, then open the trunk) are joined
by a walk inside the door action: getting out ends by walking away from the door,
getting in starts by walking to it; nobody jumps, and the trunk actions stay pure.
Action poses follow the action's progress: reaching up to the lid, leaning into the
trunk, lifting the box, turning and bending to put it down (or the reverse for loading).
"""

from __future__ import annotations

import math

import numpy as np

from stare.synth.figures import Pose
from stare.synth.spec import SceneSpec
from stare.virat import WANDER

__all__ = ["anchor", "footprint", "person_height", "person_motion", "push_out"]


def person_height(y: float, frame_h: int) -> float:
    """Upright height in pixels of a person whose feet are at ``y``."""
    return 0.16 * frame_h * (0.55 + 0.6 * y / frame_h)


def anchor(symbol: str, box) -> tuple[float, float]:
    """Foot point for an action at a car: its trunk (right end) or its driver's door."""
    x, y, w, h = box
    if symbol in ("open", "close", "load", "unload"):
        return x + w + 0.10 * w, y + 0.80 * h
    return x + 0.58 * w, y + 0.88 * h


def _clamp_foot(p, spec: SceneSpec) -> tuple[float, float]:
    W, H = spec.width, spec.height
    return (min(max(p[0], 0.04 * W), 0.96 * W), min(max(p[1], 0.36 * H), 0.97 * H))


def _route(rng, start, end, length: float, spec: SceneSpec) -> list[tuple[float, float]]:
    """A polyline from start to end about ``length`` long (a detour if the direct way is
    shorter)."""
    (sx, sy), (ex, ey) = start, end
    direct = math.hypot(ex - sx, ey - sy)
    if direct >= 0.8 * length:
        return [start, end]
    mx, my = (sx + ex) / 2, (sy + ey) / 2
    theta = rng.uniform(0, 2 * math.pi)
    ux, uy = math.cos(theta), 0.6 * math.sin(theta)
    lo, hi = 0.0, length
    for _ in range(20):  # bisect the waypoint's distance so that the path is `length` long
        r = (lo + hi) / 2
        wx, wy = _clamp_foot((mx + ux * r, my + uy * r), spec)
        total = math.hypot(wx - sx, wy - sy) + math.hypot(ex - wx, ey - wy)
        lo, hi = (r, hi) if total < length else (lo, r)
    return [start, _clamp_foot((mx + ux * lo, my + uy * lo), spec), end]


def footprint(box) -> tuple[float, float, float, float]:
    """The ground a car stands on in the image (x0, y0, x1, y1): people walk around it."""
    x, y, w, h = box
    return x - 0.03 * w, y + 0.64 * h, x + 1.03 * w, y + 0.86 * h


def _inside(p, r) -> bool:
    return r[0] < p[0] < r[2] and r[1] < p[1] < r[3]


def push_out(p, rects):
    """Move a point out of any footprint, to the nearer of its far and near edges."""
    for r in rects:
        if _inside(p, r):
            m = 0.15 * (r[3] - r[1])
            p = (p[0], r[1] - m if p[1] - r[1] < r[3] - p[1] else r[3] + m)
    return p


def _crosses(p, q, r) -> bool:
    return any(_inside((p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t), r)
               for t in np.linspace(0.02, 0.98, 25))


def _detour(p, q, r):
    """The shortest way from p to q around rectangle r through one or two of its corners
    (pushed out by a margin)."""
    m = 0.15 * (r[3] - r[1])
    c = [(r[0] - m, r[1] - m), (r[2] + m, r[1] - m), (r[2] + m, r[3] + m), (r[0] - m, r[3] + m)]
    options = [[k] for k in c] + [[c[i], c[(i + d) % 4]] for i in range(4) for d in (1, 3)]
    best, best_len = [], math.inf
    for way in options:
        pts = [p, *way, q]
        if any(_crosses(a, b, r) for a, b in zip(pts, pts[1:], strict=False)):
            continue
        length = sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))
        if length < best_len:
            best, best_len = way, length
    return best


def _avoid(path, rects):
    """Reroute a polyline around the car footprints it would cross."""
    out = [path[0]]
    todo = list(path[1:])
    for _ in range(64):
        if not todo:
            break
        p, q = out[-1], todo[0]
        hit = next((r for r in rects if _crosses(p, q, r)), None)
        way = _detour(p, q, hit) if hit is not None else []
        if not way:
            out.append(todo.pop(0))
        else:
            todo[:0] = way
    return out + todo


def _walk(path, n: int):
    """``n`` foot points spaced evenly along ``path``, with the distance walked."""
    pts = np.array(path, dtype=float)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, cum[-1], n) if n > 1 else np.zeros(1)
    x = np.interp(s, cum, pts[:, 0])
    y = np.interp(s, cum, pts[:, 1])
    return np.stack([x, y], axis=1), s


def _smooth(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3 - 2 * u)


def _action_pose(symbol: str, u: float) -> tuple[Pose, bool | None]:
    """Pose at progress ``u`` of an action, and whether the box is held (None: no box)."""
    if symbol in ("open", "close"):
        return Pose(-1, arm=2.4 * math.sin(math.pi * u), lean=0.15 * math.sin(math.pi * u)), None
    if symbol in ("getout", "getin"):
        lean = 0.35 * (1 - _smooth(u / 0.3)) if symbol == "getout" else 0.35 * _smooth(
            (u - 0.7) / 0.3)
        return Pose(1 if symbol == "getout" else -1, lean=lean, arm=0.2), None
    # unload: bend into the trunk, lift, turn, put down beside the car; load reverses it
    v = u if symbol == "unload" else 1 - u
    if v < 0.5:
        lean = 0.8 * math.sin(math.pi * min(v / 0.45, 1.0))
        held = v >= 0.25
        return Pose(-1, lean=lean, arm=1.3, hold=held), held
    lean = 1.0 * math.sin(math.pi * min((v - 0.5) / 0.45, 1.0))
    held = v < 0.8
    return Pose(1, lean=lean, arm=0.25, hold=held), held


def person_motion(rng, segments, car_box, spec: SceneSpec, rects, scale: float):
    """Per-frame foot points and poses of a person working at a car."""
    feet, poses = [], []
    prev = None
    fps = spec.fps
    for i, seg in enumerate(segments):
        n = seg.n_frames
        if seg.symbol != WANDER:
            a = anchor(seg.symbol, car_box)
            walk = 0
            if prev is not None and math.dist(prev, a) > 1.0:
                # The plan may put two actions at different spots back to back (get out at
                # the door, then open the trunk): the person walks there instead of
                # jumping, within the door action (getting out ends by walking away from
                # the door, getting in starts by walking to it; at most half of its
                # frames), so that the trunk actions stay what they are.
                speed = 0.8 * scale * person_height(a[1], spec.height) / fps
                need = max(1, math.ceil(math.dist(prev, a) / speed))
                previous = segments[i - 1]
                if previous.symbol == "getout" and previous.n_frames >= 2:
                    back = min(previous.n_frames // 2, need)
                    pts, dist = _walk(_avoid([prev, a], rects), back + 1)
                    del feet[-back:], poses[-back:]
                    _append_walk(feet, poses, pts[1:], dist[1:], scale, spec)
                else:
                    walk = min(n // 2, need)
                    pts, dist = _walk(_avoid([prev, a], rects), walk + 1)
                    _append_walk(feet, poses, pts[1:], dist[1:], scale, spec)
            m = n - walk
            for k in range(m):
                feet.append(a)
                poses.append(_action_pose(seg.symbol, k / max(1, m - 1))[0])
            prev = a
            continue
        nxt = segments[i + 1].symbol if i + 1 < len(segments) else None
        here = prev if prev is not None else anchor(nxt or "getout", car_box)
        speed = 0.8 * scale * person_height(here[1], spec.height) * rng.uniform(0.8, 1.15)
        length = speed * n / fps
        if prev is None or nxt is None:
            theta = rng.uniform(0, 2 * math.pi)
            far = push_out(_clamp_foot((here[0] + length * math.cos(theta),
                                         here[1] + 0.5 * length * math.sin(theta)), spec),
                            rects)
            path = [far, here] if prev is None else [here, far]
            if nxt is None and prev is None:
                path = [here, far]
        else:
            path = _route(rng, prev, anchor(nxt, car_box), length, spec)
            path = [path[0], *(push_out(q, rects) for q in path[1:-1]), path[-1]]
        pts, dist = _walk(_avoid(path, rects), n)
        _append_walk(feet, poses, pts, dist, scale, spec)
        prev = (float(pts[-1, 0]), float(pts[-1, 1]))
    return np.array(feet, dtype=float), poses


def _append_walk(feet: list, poses: list, pts: np.ndarray, dist: np.ndarray, scale: float,
                 spec: SceneSpec) -> None:
    """Walking poses along foot points ``pts`` (``dist``: the distance walked at each)."""
    n = len(pts)
    for k in range(n):
        p = (float(pts[k, 0]), float(pts[k, 1]))
        step = pts[min(k + 1, n - 1), 0] - pts[max(k - 1, 0), 0]
        facing = 1 if step >= 0 else -1
        if poses and abs(step) < 1e-6:
            facing = poses[-1].facing
        h = scale * person_height(p[1], spec.height)
        poses.append(Pose(facing, phase=2 * math.pi * dist[k] / (0.8 * h), stride=1.0))
        feet.append(p)
