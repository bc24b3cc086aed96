"""The action detector's state: crops grouped per (track, step), one detector call per
group, one `ActionLikelihoods` per observed track and step (`stare.services.detector`
runs it).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from stare.schemas import keys
from stare.schemas.messages import ActionLikelihoods, AttentionDecision, Image, StepTracks
from stare.vision.detectors import TrackActionDetector

__all__ = ["CropDetector", "decode_crop"]

log = logging.getLogger("stare.loop.crop_detector")

#: Steps of decisions and answers kept (older ones are forgotten).
_KEEP = 64


def decode_crop(msg: Image) -> np.ndarray:
    """The crop's pixels (BGR or grey uint8); ValueError when they do not decode."""
    import cv2

    if msg.encoding in ("jpeg", "png"):
        image = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise ValueError(f"{msg.encoding} data does not decode")
        return image
    raw = np.frombuffer(msg.data, dtype=np.uint8)
    if msg.encoding == "mono8":
        return raw.reshape(msg.height_px, msg.width_px)
    image = raw.reshape(msg.height_px, msg.width_px, 3)
    return image[..., ::-1].copy() if msg.encoding == "rgb8" else image


@dataclass
class _Group:
    crops: list[tuple[int, np.ndarray]]
    last_arrival: float


class CropDetector:
    """Groups crops by (track, step), runs the detector once per group and answers
    (behaviour and counters: the `stare.services.detector` docstring).

    ``out`` publishes and counts: ``publish(key, msg)``, ``count(name, n=1)`` and
    ``progress(step)`` (a `stare.services.runtime.shell.Service`; tests pass their own).
    ``settings`` has the detector service's fields: ``camera``, ``step_frames``,
    ``crop_every``, ``crop_timeout`` and ``missing_timeout``. ``detector`` is a loaded
    `stare.vision.detectors` model. `tick` is called periodically."""

    def __init__(self, out, settings, detector) -> None:
        self.out = out
        self.config = settings
        self.detector = detector
        self.terminals = list(detector.terminals)
        self.windows: dict[int, object] = {}  # track -> TrackActionDetector
        self.groups: dict[tuple[int, int], _Group] = {}
        self.decisions: dict[int, tuple[set[int], float]] = {}  # step -> (chosen, arrival)
        self.answered: set[tuple[int, int]] = set()
        self.last_frame: dict[int, int] = {}  # track -> last frame given to its detector
        self.calls_by_step: dict[int, int] = {}
        self._last_reported = 0

    # ---- inputs

    def on_crop(self, msg: Image) -> None:
        if msg.track_id is None:
            self.out.count("malformed_crops")
            log.debug("detector: crop without track_id dropped")
            return
        track, step = msg.track_id, msg.step
        if (track, step) in self.answered:
            self.out.count("late_crops")
            return
        chosen = self.decisions.get(step)
        if chosen is not None and track not in chosen[0]:
            self.out.count("unchosen_crops")
            return
        if msg.frame_index <= self.last_frame.get(track, -1):
            self.out.count("out_of_order_crops")
            return
        try:
            image = decode_crop(msg)
            if image.shape[0] < 2 or image.shape[1] < 2:
                raise ValueError(f"crop of {image.shape[1]}x{image.shape[0]} px is too small")
        except ValueError as exc:
            self.out.count("malformed_crops")
            log.warning("detector: crop of track %d, frame %d dropped: %s", track,
                        msg.frame_index, exc)
            return
        self.out.count("crops")
        group = self.groups.setdefault((track, step), _Group([], 0.0))
        group.crops.append((msg.frame_index, image))
        group.last_arrival = time.monotonic()
        for (t, s) in list(self.groups):
            if t == track and s < step:
                self._answer(t, s)
        if msg.frame_index >= self._last_crop_frame(step):
            self._answer(track, step)

    def _last_crop_frame(self, step: int) -> int:
        last = (step + 1) * self.config.step_frames - 1
        return last - last % self.config.crop_every

    def on_decision(self, msg: AttentionDecision) -> None:
        self.decisions[msg.step] = (set(msg.chosen_track_ids), time.monotonic())
        for old in [s for s in self.decisions if s < msg.step - _KEEP]:
            del self.decisions[old]
        for (t, s) in list(self.groups):
            if s == msg.step and t not in msg.chosen_track_ids:
                self.out.count("unchosen_crops", len(self.groups.pop((t, s)).crops))

    def on_tracks(self, msg: StepTracks) -> None:
        self.out.count("track_steps_in_view", len(msg.tracks))
        for track in msg.ended_track_ids:
            self.windows.pop(track, None)
            self.last_frame.pop(track, None)

    def tick(self) -> None:
        """Answer groups whose crops stopped coming, report chosen tracks without crops."""
        now = time.monotonic()
        for key, group in list(self.groups.items()):
            if now - group.last_arrival > self.config.crop_timeout:
                self._answer(*key)
        for step, (chosen, arrival) in self.decisions.items():
            if now - arrival <= self.config.missing_timeout:
                continue
            for track in chosen:
                if (track, step) not in self.answered and (track, step) not in self.groups:
                    self._publish(track, step, [1.0] * len(self.terminals), observed=False)
                    self.out.count("missing_crops")
        self._forget()

    # ---- outputs

    def _answer(self, track: int, step: int) -> None:
        group = self.groups.pop((track, step))
        crops = sorted(group.crops, key=lambda c: c[0])
        window = self.windows.get(track)
        if window is None:
            window = self.windows[track] = TrackActionDetector(self.detector)
        try:
            likelihoods = window.update([c for _, c in crops], [f for f, _ in crops])
        except ValueError as exc:  # e.g. frames repeated within the group
            self.out.count("malformed_crops", len(crops))
            log.warning("detector: track %d step %d: crops dropped: %s", track, step, exc)
            self.windows.pop(track, None)
            return
        self.last_frame[track] = crops[-1][0]
        self.out.count("detector_calls")
        calls = self.calls_by_step[step] = self.calls_by_step.get(step, 0) + 1
        if calls == 1:
            self.out.count("steps")
        if step >= max(self.calls_by_step):
            self.out.count("detector_calls_last_step", calls - self._last_reported)
            self._last_reported = calls
        self._publish(track, step, [float(v) for v in likelihoods], observed=True)

    def _publish(self, track: int, step: int, likelihoods: list[float], observed: bool) -> None:
        self.answered.add((track, step))
        self.out.publish(keys.actions(self.config.camera, track), ActionLikelihoods(
            camera_id=self.config.camera, step=step, track_id=track, t_ns=time.time_ns(),
            terminals=self.terminals, likelihoods=likelihoods, observed=observed,
            source=self.detector.kind))
        self.out.progress(step)

    def _forget(self) -> None:
        if not self.calls_by_step and not self.answered:
            return
        newest = max([s for _, s in self.answered] + list(self.calls_by_step) + [0])
        self.answered = {(t, s) for t, s in self.answered if s >= newest - _KEEP}
        for old in [s for s in self.calls_by_step if s < newest - _KEEP]:
            del self.calls_by_step[old]
        for old in [s for s in self.decisions if s < newest - _KEEP]:
            del self.decisions[old]
