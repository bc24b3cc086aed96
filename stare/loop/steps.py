"""Per-frame track states grouped into the attention loop's steps (`StepTracks`).

A track ended during a step is listed in that step's ``ended_track_ids`` and never
reported again; a track that vanishes without the tracker ending it is ended at the
step boundary where it is first missing.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from stare.schemas.messages import StepTracks, TrackBox


class StepAssembler:
    """Groups per-frame track states into `StepTracks`, one per step of ``step_frames``.

    ``tracker`` is a `LiveTracker` (``live``) or a `GroundTruthTracker`; `add_frame`
    returns the steps that the frame completed, `end` the rest. ``clock`` stamps
    ``t_ns`` (the evaluation passes a constant so its runs are reproducible). Used by the
    tracker service and by the evaluation from pixels (stare.evaluation.pixel_features).
    """

    def __init__(self, tracker, camera_id: str, step_frames: int, *, live: bool,
                 clock: Callable[[], int] = time.time_ns) -> None:
        self.tracker = tracker
        self.clock = clock
        self.camera_id = camera_id
        self.step_frames = step_frames
        self.live = live
        self.last_frame: int | None = None
        self.step = 0  # the step being filled
        self._current: dict[int, TrackBox] = {}
        self._ended: set[int] = set()  # ended during the step being filled
        self._gone: set[int] = set()  # ended, never to be reported again
        self._published: set[int] = set()  # in the last completed step
        self.finished = False

    def add_frame(self, frame: np.ndarray | None, frame_index: int,
                  scale: float = 1.0) -> list[StepTracks]:
        """Track one frame; the steps completed by it (possibly several after a gap)."""
        if self.finished:
            raise ValueError("the stream has ended")
        if self.last_frame is not None and frame_index <= self.last_frame:
            raise ValueError(f"frame {frame_index} is not after frame {self.last_frame}")
        done = self._close_until(frame_index // self.step_frames)
        states = self.tracker.update(frame, frame_index, scale=scale)
        if self.live:  # every live track that has an id, standing or coasting too
            states = [s for s in self.tracker.states(include_hidden=True) if s.track_id >= 0]
        self.last_frame = frame_index
        self._ended.update(self.tracker.ended_track_ids)
        self._current = {
            s.track_id: TrackBox(track_id=s.track_id,
                                 bbox_xywh_px=tuple(float(v) for v in s.bbox_xywh_px),
                                 position_std_px=float(s.position_std_px))
            for s in states if s.track_id not in self._gone}
        return done

    def end(self, n_frames: int | None = None) -> list[StepTracks]:
        """The end of the stream (``n_frames`` frames in all, if known): the remaining
        steps, the last with ``final=True`` (its tracks are ended by the parsers)."""
        if self.finished:
            return []
        last_step = self.step
        if n_frames is not None and n_frames > 0:
            last_step = max(last_step, (n_frames - 1) // self.step_frames)
        done = self._close_until(last_step)
        done.append(self._emit(final=True, frame_end=n_frames))
        self.finished = True
        return done

    def _close_until(self, step: int) -> list[StepTracks]:
        done = []
        while self.step < step:
            done.append(self._emit(final=False))
        return done

    def _emit(self, *, final: bool, frame_end: int | None = None) -> StepTracks:
        s, sf = self.step, self.step_frames
        ended = sorted((self._ended | (self._published - set(self._current))) & (
            self._published | set(self._current)))
        self._gone.update(ended)
        tracks = [b for i, b in sorted(self._current.items()) if i not in self._gone]
        end = (s + 1) * sf
        if final and frame_end is not None:
            end = max(s * sf, min(end, frame_end))
        msg = StepTracks(camera_id=self.camera_id, step=s, t_ns=self.clock(),
                         frame_start=s * sf, frame_end=end, tracks=tracks,
                         ended_track_ids=ended, final=final, start=s == 0)
        self._published = {b.track_id for b in tracks}
        self._current = {i: b for i, b in self._current.items() if i not in self._gone}
        self._ended = set()
        self.step += 1
        return msg
