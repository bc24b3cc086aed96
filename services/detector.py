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
from dataclasses import dataclass

from stare.loop.crop_detector import CropDetector
from stare.schemas import keys
from stare.schemas.messages import Image
from stare.services.runtime.config import setting
from stare.services.runtime.shell import Service, ServiceConfig, config_or_exit, run_service

log = logging.getLogger("stare.services.detector")

NAME = "detector"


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


def setup(svc: Service) -> None:
    from stare.virat import TERMINALS
    from stare.vision.detectors import load_detector

    config: DetectorConfig = svc.config  # type: ignore[assignment]
    detector = load_detector(config.model or "", TERMINALS)
    shell = CropDetector(svc, config, detector)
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
