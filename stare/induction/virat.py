"""Demonstrations from annotated VIRAT clips: each person's per-step true symbols."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class PersonSequence:
    """One annotated person: ``steps[i]`` is the step of ``symbols[i]`` (steps where the
    person is not visible are left out), ``activity`` the person's activity label."""

    clip: str
    track_id: int
    activity: str
    steps: tuple[int, ...]
    symbols: tuple[str, ...]

    @property
    def name(self) -> str:
        return f"{self.clip} person {self.track_id}"


def person_sequences(clips: Iterable, step_frames: int = 15, *, activity: str | None = None,
                     collapse_runs: bool = False) -> list[PersonSequence]:
    """Every annotated person of ``clips`` (`stare.virat.Clip`), in clip and track order.

    ``activity`` keeps only that activity's people; ``collapse_runs`` writes a run of one
    symbol once (the action sequence rather than one symbol per step), keeping the run's
    first step.
    """
    out = []
    for clip in clips:
        for track_id in sorted(clip.person_tracks()):
            label = clip.activity_of(track_id)
            if activity is not None and label != activity:
                continue
            by_step = clip.symbols(track_id, step_frames)
            steps = sorted(by_step)
            if collapse_runs:
                steps = [s for i, s in enumerate(steps)
                         if i == 0 or by_step[steps[i - 1]] != by_step[s]]
            if steps:
                out.append(PersonSequence(clip.name, track_id, label, tuple(steps),
                                          tuple(by_step[s] for s in steps)))
    return out
