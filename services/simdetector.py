"""The simulated detector: answers each attention decision from the annotations' truth.

::

    python -m stare.services.simdetector --annotations DIR_OR_PREFIX [--seed 0] [--clip-index 0]
        [--step-frames 15] [--substitution-rate 0.2 ...] [--connect ...]
    stare service simdetector ...

Reads:  ``keys.tracks(camera)`` (`StepTracks`), ``keys.attention(camera)``
        (`AttentionDecision`).
Writes: ``keys.actions(camera, track)`` (`ActionLikelihoods`, one per chosen track).

A decision for step ``t`` is answered once both it and ``StepTracks(t)`` are in (in
either order). The true terminal of a (track, step) comes from the same annotation files
as the source's (``--annotations``, ``--clip-index``, ``--step-frames`` must match
it). The detector's seed is derived from ``--seed`` and ``--clip-index`` exactly as
`stare.evaluation.annotations` does (`stare.loop.simdetector.derived_seed`), so a run over
Zenoh makes the same detections
as ``stare eval`` for that seed.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass

from stare.schemas import keys
from stare.schemas.messages import AttentionDecision, StepTracks
from stare.services.runtime.config import setting
from stare.services.runtime.shell import Service, ServiceConfig, config_or_exit, run_service

log = logging.getLogger("stare.services.simdetector")

NAME = "simdetector"
#: Steps kept while waiting for the other half of a (decision, tracks) pair.
_KEEP = 64


@dataclass(frozen=True, kw_only=True)
class SimDetectorConfig(ServiceConfig):
    annotations: str | None = setting(
        None, "the source's VIRAT annotation directory or clip prefix (the truth)")
    clip_index: int = setting(0, "which clip of the directory (sorted); also seeds", min=0)
    step_frames: int = setting(15, "video frames per step (as the source's)", min=1,
                               max=100_000)
    seed: int = setting(0, "evaluation seed (the detector's is derived with --clip-index)",
                        min=0, max=2**32 - 1)
    correct_mean: float = setting(0.85, "mean likelihood of the detected symbol", min=0, max=1)
    other_mean: float = setting(0.15, "mean likelihood of the other symbols", min=0, max=1)
    sigma: float = setting(0.1, "spread of the likelihoods", min=0, max=10)
    floor: float = setting(0.01, "smallest likelihood", min=1e-9, max=1)
    substitution_rate: float = setting(0.2, "probability the peak is a wrong symbol",
                                       min=0, max=1)

    def __post_init__(self) -> None:
        if not self.annotations:
            raise ValueError("--annotations is required (the truth of the detections)")


def setup(svc: Service) -> None:
    from stare.loop.handlers import AnnotationSourceHandler, SimDetectorHandler
    from stare.loop.simdetector import SimulatedDetector, derived_seed
    from stare.services.annotations import load_source_clip
    from stare.virat import TERMINALS

    config: SimDetectorConfig = svc.config  # type: ignore[assignment]
    clip = load_source_clip(config.annotations or "", config.clip_index)
    truth = AnnotationSourceHandler(clip, config.camera, config.step_frames)
    detector = SimulatedDetector(
        TERMINALS, seed=derived_seed(config.seed, config.clip_index),
        correct_mean=config.correct_mean, other_mean=config.other_mean, sigma=config.sigma,
        floor=config.floor, substitution_rate=config.substitution_rate)
    handler = SimDetectorHandler(detector, truth.truth_symbol, config.camera)
    tracks: dict[int, StepTracks] = {}
    decisions: dict[int, AttentionDecision] = {}

    def answer(step: int) -> None:
        if step not in tracks or step not in decisions:
            return
        for msg in handler.on_decision(decisions.pop(step), tracks[step]):
            svc.publish(keys.actions(config.camera, msg.track_id), msg)
        for old in [s for s in tracks if s < step - _KEEP]:
            del tracks[old]

    def on_tracks(msg: StepTracks) -> None:
        tracks[msg.step] = msg
        answer(msg.step)

    def on_decision(msg: AttentionDecision) -> None:
        decisions[msg.step] = msg
        for old in [s for s in decisions if s < msg.step - _KEEP]:
            del decisions[old]
        answer(msg.step)

    svc.subscribe(keys.tracks(config.camera), on_tracks)
    svc.subscribe(keys.attention(config.camera), on_decision)
    log.info("%s: truth from %s (%d steps); detector seed %d", NAME, clip.name,
             truth.n_steps, detector.seed)


def main(config: SimDetectorConfig) -> int:
    from stare.services.annotations import with_instance

    try:
        return run_service(NAME, with_instance(config, NAME), setup)
    except (OSError, ValueError) as exc:  # unreadable annotations
        log.error("%s: %s", NAME, exc)
        return 2


if __name__ == "__main__":
    sys.exit(main(config_or_exit(SimDetectorConfig, prog="python -m stare.services.simdetector")))
