"""Simulated Towers of Hanoi segments (section 5.3): the data of `stare experiment
discover-hanoi`.

The thesis tracks the moving block and describes each segment by a 10-dimensional
histogram of its quantised positions and frame differences. Here a block's track is
simulated per action of the optimal solution: lift (rise at a tower), the transfer
between two towers (a: 1-2, b: 1-3, c: 2-3; carried high, either way), drop (descend),
each with a random number of frames (more for a longer transfer), a few still frames at
either end, and Gaussian position noise on every frame. A segment's 10 numbers are
fractions of its frames: five bins of the horizontal position counted over the frames
that move sideways (so a transfer says which towers it spans, whichever way it goes, and
a lift or drop says nothing about where it happens), then still, rising, falling, high
(above half height) and low. Gaussian noise is added to the histogram (clipped at 0).
The true alphabet has 5 symbols: l, d, a, b, c.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stare.induction.experiments.hanoi import PAIRS

TOWERS = {1: 0.1, 2: 0.5, 3: 0.9}
TRUE_SYMBOLS = ("l", "d", "a", "b", "c")
#: Per-frame position noise and the noise added to each histogram bin.
POSITION_SD = 0.01
HISTOGRAM_SD = 0.02
_MOVING = 0.01  # a frame difference above this (in tower-span units) is movement


def moves(disks: int, source: int = 1, target: int = 3, spare: int = 2
          ) -> list[tuple[int, int]]:
    """The optimal solution as (from tower, to tower) moves."""
    if disks == 0:
        return []
    return (moves(disks - 1, source, spare, target) + [(source, target)]
            + moves(disks - 1, spare, target, source))


def actions(disks: int) -> list[tuple[str, int, int]]:
    """Per segment: the true symbol and the towers it is at (lift, transfer, drop)."""
    out = []
    for src, dst in moves(disks):
        out += [("l", src, src), (PAIRS[frozenset((src, dst))], src, dst), ("d", dst, dst)]
    return out


def _track(symbol: str, src: int, dst: int, rng: np.random.Generator) -> np.ndarray:
    """The block's (x, y) per frame for one action."""
    x0, x1 = TOWERS[src], TOWERS[dst]
    if symbol == "l":
        n, ys, xs = rng.integers(8, 15), (0.2, 0.85), (x0, x0)
    elif symbol == "d":
        n, ys, xs = rng.integers(8, 15), (0.85, 0.2), (x0, x0)
    else:
        n, ys, xs = int(rng.integers(10, 16) * abs(x1 - x0) / 0.4), (0.85, 0.85), (x0, x1)
    t = np.linspace(0.0, 1.0, int(n))
    path = np.stack([xs[0] + (xs[1] - xs[0]) * t, ys[0] + (ys[1] - ys[0]) * t], axis=1)
    hold = [np.repeat(path[:1], rng.integers(0, 2), axis=0), path,
            np.repeat(path[-1:], rng.integers(0, 2), axis=0)]
    track = np.concatenate(hold)
    return track + rng.normal(0.0, POSITION_SD, size=track.shape)


def histogram(track: np.ndarray) -> np.ndarray:
    """The 10 fractions of a track's frame differences described above."""
    step = np.diff(track, axis=0)
    here = track[1:]
    dx, dy = np.abs(step[:, 0]), step[:, 1]
    sideways = (dx > _MOVING) & (dx > np.abs(dy))
    vertical = (np.abs(dy) > _MOVING) & ~sideways
    bins = np.clip((here[:, 0] * 5).astype(int), 0, 4)
    h = np.zeros(10)
    np.add.at(h, bins[sideways], 1.0)
    h[5] = np.sum(~sideways & ~vertical)
    h[6] = np.sum(vertical & (dy > 0))
    h[7] = np.sum(vertical & (dy < 0))
    h[8] = np.sum(here[:, 1] > 0.5)
    h[9] = np.sum(here[:, 1] <= 0.5)
    return h / len(step)


@dataclass(frozen=True, eq=False)
class Demo:
    """One demonstration's segment vectors (n x 10) and their true symbols."""

    vectors: np.ndarray
    truth: tuple[str, ...]


def demonstrate(disks: int, rng: np.random.Generator) -> Demo:
    """The segments of one solution of ``disks`` disks, with noise."""
    acts = actions(disks)
    rows = np.stack([histogram(_track(s, a, b, rng)) for s, a, b in acts])
    rows = np.maximum(rows + rng.normal(0.0, HISTOGRAM_SD, size=rows.shape), 0.0)
    return Demo(rows, tuple(s for s, _, _ in acts))


def dataset(seed: int, train_disks: tuple[int, ...] = (2, 3), test_disks: int = 4,
            repeats: int = 3) -> tuple[list[Demo], list[Demo]]:
    """Training demonstrations (each of ``train_disks``, ``repeats`` times) and the test
    ones (``test_disks``, ``repeats`` times), drawn from ``seed``."""
    rng = np.random.default_rng([seed, 5])
    train = [demonstrate(d, rng) for d in train_disks for _ in range(repeats)]
    test = [demonstrate(test_disks, rng) for _ in range(repeats)]
    return train, test
