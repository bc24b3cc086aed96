"""Evaluating policies on a recorded session (``stare eval --recording FILE``).

The recording's `StepTracks` (one camera's ``tracks`` key, as the recorder wrote them)
are played through the in-process handlers of `stare.evaluation.annotations` instead of the clip's
own, once per policy and seed, and scored as `stare.evaluation.annotations.evaluate` scores them.

Ground truth. Tracks carry boxes and ids, not what the people do, so the truth (each
track's activity, and the true action the simulated detector is drawn from per step)
comes from the annotations the session was recorded from (``--annotations``, one clip).
The recording must be of those annotations: every step's track ids must be the
annotation source's for that step (same ``--step-frames``), which is checked step by
step; a mismatch is an `EvaluationError` naming the first step that differs. (A live
tracker's own ids are not matched to annotated people: such recordings cannot be scored
this way yet.) For a recording of the annotation source the report is the one
``stare eval --annotations`` gives for that clip, number for number.

A recording cut short (no ``final`` step: the session was stopped or the file
truncated) is evaluated up to its last step, which is then taken as final (the tracks
still alive end there); the report says ``"complete": false``.

This module reads no file: `stare.services.mcap_io.reader.read_tracks` reads the MCAP file
and hands its messages to `collect_tracks`, so the library never loads mcap.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import msgspec

from stare.evaluation.annotations import (
    CONFIDENT,
    assemble,
    clip_summary,
    decision_costs,
    run_with_progress,
)
from stare.evaluation.inputs import (
    EvaluationError,
    check_beam,
    check_observation,
    check_run_arguments,
)
from stare.evaluation.parallel import check_jobs
from stare.evaluation.scores import run_settings
from stare.loop.inputs import load_clips, load_grammars
from stare.loop.simdetector import detector_confusion
from stare.schemas import codec, keys


@dataclass(frozen=True)
class RecordedTracks:
    """The `StepTracks` of one tracks key of a recording."""

    path: str
    topic: str
    steps: tuple  # StepTracks, step 0 .. n-1
    complete: bool  # the last one was final in the recording
    damaged: str | None  # why reading stopped early, if it did


def collect_tracks(path: str, messages: Iterable[tuple[str, bytes]],
                   camera: str | None = None, damaged: str | None = None) -> RecordedTracks:
    """The tracks among a recording's ``(topic, payload)`` messages (the one tracks key, or
    ``camera``'s), in file order; ``path`` names the file in errors and ``damaged`` says why
    reading stopped early, if it did (`stare.services.mcap_io.reader.read_tracks` reads the file
    and calls this). `EvaluationError` if there are none, several cameras without
    ``camera``, or not one stream of steps."""
    by_topic: dict[str, list] = {}
    for topic, data in messages:
        try:
            parsed = keys.parse(topic)
        except ValueError:
            continue
        if parsed.kind != keys.Kind.TRACKS:
            continue
        if camera is not None and parsed.fields.get("camera") != camera:
            continue
        try:
            msg = codec.decode_for_key(topic, data)
        except (codec.DecodeError, ValueError) as exc:
            raise EvaluationError(f"{path}: a message on {topic} does not decode: {exc}") \
                from None
        by_topic.setdefault(topic, []).append(msg)
    if not by_topic:
        where = f" of camera {camera}" if camera else ""
        raise EvaluationError(f"{path}: no tracks{where} in the recording (it must record "
                              "the tracks key, e.g. the recorder's default: everything)")
    if len(by_topic) > 1:
        raise EvaluationError(f"{path}: tracks of several cameras ({', '.join(sorted(by_topic))})"
                              ": say which with --camera")
    (topic, msgs), = by_topic.items()
    for i, msg in enumerate(msgs):
        if msg.step != i:
            raise EvaluationError(
                f"{path}: {topic} is not one stream of steps 0, 1, ...: message {i} is step "
                f"{msg.step} (a recording of several runs, or messages lost); record one run")
        if msg.final and i != len(msgs) - 1:
            raise EvaluationError(f"{path}: {topic} goes on after its final step {i}: "
                                  "a recording of several runs; record one run")
    complete = bool(msgs[-1].final)
    if not complete:
        msgs[-1] = msgspec.structs.replace(msgs[-1], final=True)
    return RecordedTracks(str(path), topic, tuple(msgs), complete, damaged)


def check_against(recorded: RecordedTracks, clip, step_frames: int) -> None:
    """`EvaluationError` unless every recorded step has the clip's tracks for that step."""
    from stare.loop.handlers import AnnotationSourceHandler

    source = AnnotationSourceHandler(clip, "check", step_frames, clock=lambda: 0)
    if len(recorded.steps) > source.n_steps:
        raise EvaluationError(
            f"{recorded.path}: {len(recorded.steps)} steps recorded but the annotations "
            f"{clip.name} have {source.n_steps} at --step-frames {step_frames}: not the "
            "recording of these annotations (or another --step-frames)")
    for msg in recorded.steps:
        want = source.step_message(msg.step)
        got_ids = sorted(t.track_id for t in msg.tracks)
        want_ids = sorted(t.track_id for t in want.tracks)
        if got_ids != want_ids or msg.frame_start != want.frame_start:
            raise EvaluationError(
                f"{recorded.path}: step {msg.step} has tracks {got_ids} (frames from "
                f"{msg.frame_start}) but the annotations {clip.name} have {want_ids} (from "
                f"{want.frame_start}) at --step-frames {step_frames}: the recording must be "
                "of these annotations, with the same --step-frames")


def evaluate_recording(
    recorded: RecordedTracks | Callable[[], RecordedTracks],
    clips,
    grammars,
    policies: Sequence[str],
    budget: int = 1,
    seeds: int | Sequence[int] = 5,
    step_frames: int = 15,
    *,
    min_mi: float = 0.0,
    prune: float = 1e-12,
    max_states: int | None = None,
    priors: Mapping[str, float] | None = None,
    confusion: str | None = "detector",
    detector: Mapping[str, float] | None = None,
    confident: float = CONFIDENT,
    progress: bool = True,
    observation: str = "soft",
    jobs: int | None = 1,
    timing: dict | None = None,
    group_prune: float = 0.0,
    merge_origins: bool = False,
) -> dict:
    """`stare.evaluation.annotations.evaluate`'s report for the ``recorded`` tracks, the
    truth from ``clips`` (exactly one clip); the report adds ``"recording"``. ``recorded``
    may be a function that reads them (`stare.services.mcap_io.reader.read_tracks`), called once
    the other arguments are checked so that their errors come first."""
    jobs = check_jobs(jobs)
    clip_list = load_clips(clips)
    if len(clip_list) != 1:
        raise EvaluationError(f"--recording needs the one clip it was recorded from as "
                              f"--annotations, got {len(clip_list)} clips")
    clip = clip_list[0]
    compiled = load_grammars(grammars)
    names = tuple(c.grammar.name for c in compiled)
    policies, budget, step_frames, seed_list, settings_detector = check_run_arguments(
        policies, budget, step_frames, seeds, min_mi, confident, detector)
    if confusion not in ("detector", "identity", None):
        raise EvaluationError(f"confusion must be 'detector' or 'identity', got {confusion!r}")
    check_observation(observation, confusion)
    beam = check_beam(group_prune, merge_origins)
    matrix = (detector_confusion(compiled[0].alphabet, settings_detector["substitution_rate"])
              if confusion == "detector" else None)
    if callable(recorded):
        recorded = recorded()
    check_against(recorded, clip, step_frames)

    units = [(p, s, 0) for p in policies for s in seed_list]
    options = dict(budget=budget, min_mi=min_mi, step_frames=step_frames,
                   detector=settings_detector, confusion=matrix, priors=priors, prune=prune,
                   max_states=max_states, confident=confident, observation=observation,
                   **beam)
    results = run_with_progress(units, [clip], compiled, options, jobs=jobs,
                                sizes=[len(recorded.steps)], progress=progress,
                                steps=[recorded.steps])
    report_policies = assemble(units, results, policies, seed_list, names)
    if timing is not None:
        timing.update(decision_costs(units, results))
    unscored = sorted(set(clip.activity_labels().values()) - set(names))
    return {
        "settings": run_settings(
            policies=policies, budget=budget, seeds=seed_list, step_frames=step_frames,
            min_mi=min_mi, prune=prune, phase_weight=0.0, observation=observation,
            max_states=max_states, priors=priors, confusion=confusion or "identity",
            detector=settings_detector, grammars=names, confident=confident,
            unscored=unscored, **beam),
        "clips": [clip_summary(clip, step_frames)],
        "policies": report_policies,
        "recording": {"path": recorded.path, "topic": recorded.topic,
                      "n_steps": len(recorded.steps), "complete": recorded.complete,
                      "damaged": recorded.damaged},
    }


__all__ = ["RecordedTracks", "check_against", "collect_tracks", "evaluate_recording"]
