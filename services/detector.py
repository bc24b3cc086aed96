"""The action detector: turns the ePTZ crops of each observed window into likelihoods.

::

    python -m stare.services.detector --model models/NAME [--step-frames 15] [--crop-every 1]
        [--crop-timeout 0.5] [--missing-timeout 2.0] [--crop-queue 256] [--connect ...]
    stare service detector ...

Reads:  ``keys.crops_all(camera)`` (`Image` with ``track_id``: JPEG, PNG or raw
        ``mono8``/``bgr8``/``rgb8``), ``keys.attention(camera)`` (`AttentionDecision`),
        ``keys.tracks(camera)`` (`StepTracks`, for ended tracks and the people in view).
Writes: ``keys.actions(camera, track)`` (`ActionLikelihoods`, one per observed track
        and step, ``source`` = the model's kind).

The model is a directory written by ``stare train-detector`` (`stare.vision.detectors`),
loaded once; its terminals must be the parser's (`stare.virat.TERMINALS`). Crops are
grouped by (track, step); a group is complete when the last frame of the step that the
cropper cuts (the last multiple of ``--crop-every`` below ``(step + 1) * step_frames``)
arrived, when a crop of a later step of the same
track arrived, or ``--crop-timeout`` s after its last crop. A complete group is one
detector call (`stare.vision.detectors.TrackActionDetector.update`, one state per window, so
the optical flow and the step window continue across the track's observed steps) and
one `ActionLikelihoods`. The work is proportional to the crops received, i.e. to the
windows observed, not to the people in view: the stats report ``detector_calls``,
``detector_calls_last_step``, ``steps`` (steps with at least one call) and
``track_steps_in_view`` (people in view summed over `StepTracks`).

Like ``simdetector``, only attended tracks are answered: crops of a track that the
decision for their step did not choose are dropped uncomputed (``unchosen_crops``);
a chosen track whose crops never came (``--missing-timeout`` s after the decision)
gets an ``observed=False`` message, which the parser treats as missing, so that it
does not wait for its own step timeout (``missing_crops``). A crop that does not
decode, has no ``track_id`` or comes at or before an already used frame of its track
is counted (``malformed_crops``, ``out_of_order_crops``) and dropped.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass

import numpy as np

from stare.schemas import keys
from stare.schemas.messages import ActionLikelihoods, AttentionDecision, Image, StepTracks
from stare.services.runtime.config import setting
from stare.services.runtime.shell import Service, ServiceConfig, config_or_exit, run_service

log = logging.getLogger("stare.services.detector")

NAME = "detector"
#: Steps of decisions and answers kept (older ones are forgotten).
_KEEP = 64


@dataclass(frozen=True, kw_only=True)
class DetectorConfig(ServiceConfig):
    model: str | None = setting(None, "model directory written by `stare train-detector`")
    step_frames: int = setting(15, "video frames per step (as the ingest's)", min=1,
                               max=100_000)
    crop_every: int = setting(1, "the ePTZ cropper's --crop-every (which frame of a step is "
                                 "its last crop)", min=1, max=100_000)
    crop_timeout: float = setting(0.5, "seconds after a step's last crop to answer it "
                                       "without the rest", min=0.001, max=3600.0)
    missing_timeout: float = setting(2.0, "seconds after a decision to report a chosen track "
                                          "without crops as not observed", min=0.001,
                                     max=3600.0)
    crop_queue: int = setting(256, "crops queued before the oldest are dropped (the crops of "
                                   "a step come in bursts)", min=1, max=100_000)

    def __post_init__(self) -> None:
        if not self.model:
            raise ValueError("--model is required (a directory from `stare train-detector`)")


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


class DetectorShell:
    """Groups crops, runs the detector, answers; see the module docstring."""

    def __init__(self, svc: Service, config: DetectorConfig, detector) -> None:
        self.svc = svc
        self.config = config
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
            self.svc.count("malformed_crops")
            log.debug("%s: crop without track_id dropped", NAME)
            return
        track, step = msg.track_id, msg.step
        if (track, step) in self.answered:
            self.svc.count("late_crops")
            return
        chosen = self.decisions.get(step)
        if chosen is not None and track not in chosen[0]:
            self.svc.count("unchosen_crops")
            return
        if msg.frame_index <= self.last_frame.get(track, -1):
            self.svc.count("out_of_order_crops")
            return
        try:
            image = decode_crop(msg)
            if image.shape[0] < 2 or image.shape[1] < 2:
                raise ValueError(f"crop of {image.shape[1]}x{image.shape[0]} px is too small")
        except ValueError as exc:
            self.svc.count("malformed_crops")
            log.warning("%s: crop of track %d, frame %d dropped: %s", NAME, track,
                        msg.frame_index, exc)
            return
        self.svc.count("crops")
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
                self.svc.count("unchosen_crops", len(self.groups.pop((t, s)).crops))

    def on_tracks(self, msg: StepTracks) -> None:
        self.svc.count("track_steps_in_view", len(msg.tracks))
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
                    self.svc.count("missing_crops")
        self._forget()

    # ---- outputs

    def _answer(self, track: int, step: int) -> None:
        from stare.vision.detectors import TrackActionDetector

        group = self.groups.pop((track, step))
        crops = sorted(group.crops, key=lambda c: c[0])
        window = self.windows.get(track)
        if window is None:
            window = self.windows[track] = TrackActionDetector(self.detector)
        try:
            likelihoods = window.update([c for _, c in crops], [f for f, _ in crops])
        except ValueError as exc:  # e.g. frames repeated within the group
            self.svc.count("malformed_crops", len(crops))
            log.warning("%s: track %d step %d: crops dropped: %s", NAME, track, step, exc)
            self.windows.pop(track, None)
            return
        self.last_frame[track] = crops[-1][0]
        self.svc.count("detector_calls")
        calls = self.calls_by_step[step] = self.calls_by_step.get(step, 0) + 1
        if calls == 1:
            self.svc.count("steps")
        if step >= max(self.calls_by_step):
            self.svc.count("detector_calls_last_step", calls - self._last_reported)
            self._last_reported = calls
        self._publish(track, step, [float(v) for v in likelihoods], observed=True)

    def _publish(self, track: int, step: int, likelihoods: list[float], observed: bool) -> None:
        self.answered.add((track, step))
        self.svc.publish(keys.actions(self.config.camera, track), ActionLikelihoods(
            camera_id=self.config.camera, step=step, track_id=track, t_ns=time.time_ns(),
            terminals=self.terminals, likelihoods=likelihoods, observed=observed,
            source=self.detector.kind))
        self.svc.progress(step)

    def _forget(self) -> None:
        if not self.calls_by_step and not self.answered:
            return
        newest = max([s for _, s in self.answered] + list(self.calls_by_step) + [0])
        self.answered = {(t, s) for t, s in self.answered if s >= newest - _KEEP}
        for old in [s for s in self.calls_by_step if s < newest - _KEEP]:
            del self.calls_by_step[old]
        for old in [s for s in self.decisions if s < newest - _KEEP]:
            del self.decisions[old]


def setup(svc: Service) -> None:
    from stare.virat import TERMINALS
    from stare.vision.detectors import load_detector

    config: DetectorConfig = svc.config  # type: ignore[assignment]
    detector = load_detector(config.model or "", TERMINALS)
    shell = DetectorShell(svc, config, detector)
    svc.subscribe(keys.crops_all(config.camera), shell.on_crop, Image,
                  queue_size=config.crop_queue)
    svc.subscribe(keys.attention(config.camera), shell.on_decision)
    svc.subscribe(keys.tracks(config.camera), shell.on_tracks)
    svc.every(0.05, shell.tick)
    log.info("%s: %s model from %s (classes %s)", NAME, detector.kind, config.model,
             ", ".join(detector.terminals[i] for i in detector.classes))


def main(config: DetectorConfig) -> int:
    from stare.services.annotations import with_instance

    try:
        return run_service(NAME, with_instance(config, NAME), setup)
    except (OSError, ValueError) as exc:  # unreadable or incompatible model (ModelError)
        log.error("%s: %s", NAME, exc)
        return 2


if __name__ == "__main__":
    sys.exit(main(config_or_exit(DetectorConfig, prog="python -m stare.services.detector")))
