"""`SceneSpec`: what a generated parking-lot scene holds (size, rate, length, seed, people).

Apart from `stare.synth.scene` so that the motion model can take it without a cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["SceneSpec"]


@dataclass(frozen=True)
class SceneSpec:
    """What to render: frame size, rate, length, seed, people at cars and walker lanes.

    ``seed`` is an int or a sequence of ints (SeedSequence entropy); `stare synth` uses
    ``(seed, clip index)``. ``noise`` adds sensor noise and illumination drift.
    ``warmup_seconds``: the empty-lot warm-up, like a camera installed before activity
    starts: for that long at the start nobody is at a car (only walkers pass), so a
    background model can be learnt from the empty lot; the people at cars' schedules fill
    the rest of the clip (at least 1 s must remain). ``visible_boxes``: annotate each
    person's visible part (as VIRAT does: legs behind a car are not in the box; a person
    wholly hidden has no box in that frame) instead of the whole drawn figure
    (`PersonPlan.boxes`); see `stare.synth.visible`.
    """

    width: int = 1280
    height: int = 720
    fps: int = 30
    seconds: float = 20.0
    seed: int | tuple[int, ...] = 0
    people: int = 4
    walkers: int = 2
    noise: bool = True
    activity_weights: dict | None = field(default=None, hash=False)
    warmup_seconds: float = 0.0
    visible_boxes: bool = False

    def __post_init__(self) -> None:
        w = self.warmup_seconds
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) \
                or w < 0 or (w > 0 and self.seconds - w < 1):
            raise ValueError(f"warmup_seconds must be >= 0 and leave at least 1 s of the "
                             f"{self.seconds:g} s clip, got {w!r}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 160:
                raise ValueError(f"{name} must be an integer >= 160 pixels, got {value!r}")
        if isinstance(self.people, bool) or not isinstance(self.people, int) or self.people < 1:
            raise ValueError(f"people must be a positive integer, got {self.people!r}")
        if isinstance(self.walkers, bool) or not isinstance(self.walkers, int) or \
                self.walkers < 0:
            raise ValueError(f"walkers must be an integer >= 0, got {self.walkers!r}")
