"""Evaluation of attention policies from pixels: video, tracks, ePTZ crops, trained detector.

`evaluate_pixels` scores the same policies with the same metrics and the same report
layout as `stare.evaluation.annotations.evaluate` (see there: ``auc`` per grammar, ``macro``,
``accuracy``, ``observed_fraction``, ``mean_steps_to_confident``, ``n_tracks``,
``detector_calls``, ...), but the parsers' input is the trained action detector
(`stare.vision.detectors.load_detector`) applied to the crops of the chosen windows, not a
simulated detector:

1. each clip's video is read once (`stare.evaluation.pixel_features.extract_clip`): the
   tracks of every step (``groundtruth``: the annotated persons as the annotation source
   plays them; ``live``: the live tracker on the ingest's preview, each track labelled by
   the person it overlaps most, unmatched ones ``other``), every track's window and crops
   per step exactly as the ePTZ service cuts them, and the crop descriptors, once per
   (track, step);
2. per policy and seed the loop of `stare.evaluation.annotations.run_clip` runs through the service
   handlers (`stare.loop.handlers.AttentionHandler`, `ParserHandler`), with
   `PixelDetectorHandler` answering each decision: it runs the detector on the cached
   descriptors of the chosen tracks only, keeping per track the state the detector
   service keeps (`stare.vision.detectors.TrackActionDetector`: the sliding window of the last
   ``window_steps`` *observed* steps, and optical flow into a step's first crop only when
   the track was observed in the step before), so each policy's detector outputs follow
   its own observations.

The parsers' detector confusion is the model's held-out ``confusion.csv`` (written by
`stare train-detector`); without one, identity, with a warning in the report.

Beyond `stare.evaluation.annotations`'s fields the report has per policy and seed ``detector_top1``
(top-1 accuracy of the detector on the observed track-steps whose truth is known),
``missing_crops`` (chosen track-steps without a readable frame: answered unobserved) and
``unmatched_calls`` (calls on live tracks matching no person); per clip the track mode
and, for live tracks, ``matched_tracks``, ``unmatched_tracks``, ``people_matched`` and
``matches`` (live track -> person or null); ``extraction`` (frames, crops, CPU seconds).

CPU. Per policy, ``cpu.detector_s`` is ``time.process_time`` summed around the detector
calls (bag of words, SVM/HMM, calibration); ``cpu.features_s`` charges each observed
(track, step) the feature-extraction CPU time measured once for its crops when they were
cached (HOG + optical flow per crop), and ``cpu.crops_s`` the ePTZ windowing and cropping
time; ``cpu.total_s`` = detector + features. An `all` run is charged every track-step, so
the ratios between policies are those of a live pipeline whose detector only sees chosen
windows. CPU figures vary from run to run; they are kept under ``cpu`` (and the
extraction's under ``extraction``), and everything else in the report is reproducible
number for number.

Randomness: as `stare.evaluation.annotations` (the random policy's seed from
``(seed, clip index, 1)``);
with a trained detector every other policy gives the same numbers for every seed.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter, deque
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from stare.attention.policies import POLICIES, make_policy
from stare.evaluation.annotations import CONFIDENT, run_steps
from stare.evaluation.inputs import (
    EvaluationError,
    check_beam,
    check_observation,
    check_run_arguments,
)
from stare.evaluation.pixel_features import TRACKS, ClipFeatures, PixelSettings, descriptors_for
from stare.evaluation.scores import TrackResult, run_settings, score_tracks, summarise_seeds
from stare.grammar.compiled import CompiledGrammar
from stare.loop.inputs import load_clips, load_grammars
from stare.loop.simdetector import derived_seed
from stare.virat import TERMINALS

__all__ = ["DEFAULT_MODEL", "PixelDetectorHandler", "evaluate_pixels", "load_model",
           "run_pixel_clip"]

#: The shipped model (`stare train-detector` on `stare synth --seed 1` clips).
DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "models" / "svm-synthetic"


def zero_clock() -> int:
    return 0


class PixelDetectorHandler:
    """Answers an attention decision with the trained detector's likelihoods for the
    chosen tracks, from the clip's cached descriptors (like
    `stare.loop.handlers.SimDetectorHandler`, whose interface it has).

    Per track it keeps the detector service's state: the descriptors of the last
    ``window_steps`` observed steps and the last observed step. ``calls`` counts the
    detector calls, ``cpu_s`` their CPU seconds, ``features_s`` / ``crops_s`` the cached
    extraction time of the observed crops, ``top1`` / ``top1_known`` the observed
    track-steps whose top-1 symbol is the truth / that have a known truth,
    ``unmatched_calls`` the calls on live tracks that match no annotated person.
    """

    def __init__(self, detector, cf: ClipFeatures, camera_id: str, *,
                 clock=zero_clock) -> None:
        self.detector = detector
        self.cf = cf
        self.camera_id = camera_id
        self._clock = clock
        self._window: dict[int, deque] = {}
        self._last: dict[int, int] = {}
        self._index = {a: i for i, a in enumerate(detector.terminals)}
        self.calls = 0
        self.missing = 0
        self.cpu_s = 0.0
        self.features_s = 0.0
        self.crops_s = 0.0
        self.top1 = 0
        self.top1_known = 0
        self.unmatched_calls = 0

    def on_tracks(self, msg) -> None:
        """Forget the state of ended tracks (as the detector service does)."""
        for track_id in msg.ended_track_ids:
            self._window.pop(track_id, None)
            self._last.pop(track_id, None)

    def on_decision(self, decision, tracks) -> list:
        from stare.schemas.messages import ActionLikelihoods

        present = {t.track_id for t in tracks.tracks}
        terminals = list(self.detector.terminals)
        features = self.detector.features
        out = []
        for track_id in decision.chosen_track_ids:
            if track_id not in present:
                raise EvaluationError(f"the decision for step {decision.step} chose track "
                                      f"{track_id}, which is not in that step")
            key = (track_id, decision.step)
            if key not in self.cf.descriptors:  # no frame of this step was readable
                self.missing += 1
                out.append(ActionLikelihoods(
                    camera_id=self.camera_id, step=decision.step, track_id=track_id,
                    t_ns=self._clock(), terminals=terminals,
                    likelihoods=[1.0] * len(terminals), observed=False, source="pixels"))
                continue
            previous = self._last.get(track_id) == decision.step - 1
            d = descriptors_for(self.cf, track_id, decision.step, previous, features)
            window = self._window.setdefault(track_id, deque(maxlen=features.window_steps))
            window.append(d)
            started = time.process_time()
            lik = self.detector.likelihoods(list(window))
            self.cpu_s += time.process_time() - started
            self._last[track_id] = decision.step
            self.calls += 1
            self.features_s += self.cf.feature_cpu_s[key]
            self.crops_s += self.cf.crop_cpu_s[key]
            if self.cf.tracks_mode == "live" and self.cf.matched.get(track_id) is None:
                self.unmatched_calls += 1
            truth = self.cf.truth.get(key)
            if truth is not None:
                self.top1_known += 1
                self.top1 += int(np.argmax(lik)) == self._index.get(truth, -1)
            out.append(ActionLikelihoods(
                camera_id=self.camera_id, step=decision.step, track_id=track_id,
                t_ns=self._clock(), terminals=terminals, likelihoods=[float(v) for v in lik],
                observed=True, source=self.detector.kind))
        return out


def run_pixel_clip(cf: ClipFeatures, clip_index: int, compiled: Sequence[CompiledGrammar],
                   policy: str, seed: int, detector, *, budget: int = 1, min_mi: float = 0.0,
                   confusion: np.ndarray | None = None, prune: float = 1e-12,
                   max_states: int | None = None, confident: float = CONFIDENT,
                   on_step=None, observation: str = "soft", phase_weight: float = 0.0,
                   group_prune: float = 0.0, merge_origins: bool = False,
                   ) -> tuple[list[TrackResult], dict]:
    """One clip under one policy and seed (the loop of `stare.evaluation.annotations.run_clip`, with
    `PixelDetectorHandler`); per-track results and the counts."""
    from stare.loop.handlers import AttentionHandler, ParserHandler, camera_id_for

    camera = camera_id_for(cf.name or f"clip{clip_index}")
    alphabet = compiled[0].alphabet
    det = PixelDetectorHandler(detector, cf, camera)
    chooser = make_policy(policy, seed=derived_seed(seed, clip_index, 1),
                          phase_weight=phase_weight if policy == "mmia" else 0.0)
    parser = ParserHandler(compiled, alphabet, camera, prune=prune, max_states=max_states,
                           group_prune=group_prune, merge_origins=merge_origins,
                           confusion=confusion, observation=observation, viterbi=False,
                           information=chooser.information, clock=zero_clock)
    attention = AttentionHandler(chooser, budget, min_mi, camera_id=camera, clock=zero_clock)
    results, track_steps = run_steps(cf.steps, parser, attention, det, cf.activities, cf.name,
                                     confident=confident, on_step=on_step)
    counts = {"detector_calls": det.calls, "track_steps": track_steps, "steps": cf.n_steps,
              "missing_crops": det.missing, "top1": det.top1, "top1_known": det.top1_known,
              "unmatched_calls": det.unmatched_calls}
    cpu = {"detector_s": det.cpu_s, "features_s": det.features_s, "crops_s": det.crops_s}
    return results, {**counts, "cpu": cpu}


# --------------------------------------------------------------------------- inputs


def load_model(model: str | Path | None, alphabet: Sequence[str]):
    """(detector, confusion matrix or None, warning or None) of a model directory
    (default `DEFAULT_MODEL`); `stare.vision.detectors.ModelError` names the file."""
    from stare.parsing.observations import read_confusion
    from stare.vision.detectors import load_detector
    from stare.vision.detectors.storage import CONFUSION_FILE

    directory = Path(DEFAULT_MODEL if model is None else model)
    detector = load_detector(directory, alphabet)
    path = directory / CONFUSION_FILE
    if not path.is_file():
        return detector, None, (f"{path} not found: the beliefs trust the detector "
                                "(identity confusion)")
    return detector, read_confusion(path, alphabet), None


def _clip_videos(clips) -> list[Path]:
    from stare.vision.detectors.dataset import clip_video

    out = []
    for clip in clips:
        if clip.files is None:
            raise EvaluationError(f"clip {clip.name!r} has no files: give clip prefixes")
        out.append(clip_video(clip.files.prefix))
    return out


# --------------------------------------------------------------------------- evaluate


def evaluate_pixels(
    clips, grammars, policies: Sequence[str] = POLICIES, budget: int = 1,
    seeds: int | Sequence[int] = 5, *, tracks: str = "groundtruth",
    model: str | Path | None = None, settings: PixelSettings | None = None,
    min_mi: float = 0.0, prune: float = 1e-12, max_states: int | None = None,
    confident: float = CONFIDENT, progress: bool = True, observation: str = "soft",
    phase_weight: float = 0.0, group_prune: float = 0.0, merge_origins: bool = False,
) -> dict:
    """Evaluate ``policies`` from the videos of ``clips`` (a directory, prefixes or
    `Clip`s with files; each video is ``PREFIX.mp4`` next to the annotation files); the
    report (module docstring). ``tracks``: ``groundtruth`` or ``live``. ``model``: a
    model directory (default `DEFAULT_MODEL`). ``observation``: as
    `stare.evaluation.annotations.evaluate`
    (``report`` needs the model's confusion.csv); ``phase_weight``, ``group_prune`` and
    ``merge_origins``: as `stare.evaluation.annotations.evaluate`'s. Bad input raises
    `EvaluationError`, FileNotFoundError (no video) or ValueError (unreadable video,
    incompatible model), each naming the file."""
    from tqdm import tqdm

    beam = check_beam(group_prune, merge_origins)

    from stare.evaluation.pixel_features import extract_clip

    settings = settings or PixelSettings()
    if tracks not in TRACKS:
        raise EvaluationError(f"tracks must be one of {', '.join(TRACKS)}, got {tracks!r}")
    clip_list = load_clips(clips)
    videos = _clip_videos(clip_list)
    compiled = load_grammars(grammars, TERMINALS)
    names = tuple(c.grammar.name for c in compiled)
    policies, budget, step_frames, seed_list, _ = check_run_arguments(
        policies, budget, settings.step_frames, seeds, min_mi, confident, None)
    if not (isinstance(phase_weight, int | float) and math.isfinite(phase_weight)
            and phase_weight >= 0):
        raise EvaluationError(f"phase_weight must be a number >= 0, got {phase_weight!r}")
    detector, confusion, warning = load_model(model, compiled[0].alphabet)
    check_observation(observation, confusion)

    frames_total = sum(max(1, c.n_frames) for c in clip_list)
    bar = tqdm(total=frames_total, unit="frame", desc="stare eval: crops", file=sys.stderr,
               disable=not progress, leave=False, dynamic_ncols=True)
    features: list[ClipFeatures] = []
    started_wall, started_cpu = time.perf_counter(), time.process_time()
    try:
        from stare.loop.handlers import camera_id_for

        for clip, video in zip(clip_list, videos, strict=True):
            features.append(extract_clip(clip, video, detector.features, settings, tracks,
                                         camera_id=camera_id_for(clip.name),
                                         progress=bar.update))
    finally:
        bar.close()
    extraction = {"wall_s": time.perf_counter() - started_wall,
                  "cpu_s": time.process_time() - started_cpu,
                  "features_cpu_s": sum(sum(cf.feature_cpu_s.values()) for cf in features),
                  "crops_cpu_s": sum(sum(cf.crop_cpu_s.values()) for cf in features),
                  "crops": sum(len(d) for cf in features for d in cf.descriptors.values()),
                  "frames": sum(cf.n_frames for cf in features)}

    total_steps = sum(cf.n_steps for cf in features) * len(policies) * len(seed_list)
    bar = tqdm(total=total_steps, unit="step", desc="stare eval", file=sys.stderr,
               disable=not progress, leave=False, dynamic_ncols=True)
    report_policies: dict[str, dict] = {}
    try:
        for policy in policies:
            bar.set_postfix_str(policy)
            per_seed, cpu_runs = [], []
            for seed in seed_list:
                results: list[TrackResult] = []
                counts: Counter = Counter()
                cpu: Counter = Counter()
                for k, cf in enumerate(features):
                    found, c = run_pixel_clip(
                        cf, k, compiled, policy, seed, detector, budget=budget, min_mi=min_mi,
                        confusion=confusion, prune=prune, max_states=max_states,
                        confident=confident, on_step=lambda: bar.update(1),
                        observation=observation, phase_weight=phase_weight, **beam)
                    results += found
                    cpu.update(c.pop("cpu"))
                    counts.update(c)
                scored = score_tracks(results, names, counts)
                scored["seed"] = seed
                scored["missing_crops"] = counts["missing_crops"]
                scored["unmatched_calls"] = counts["unmatched_calls"]
                scored["detector_top1"] = (counts["top1"] / counts["top1_known"]
                                           if counts["top1_known"] else None)
                scored["tracks"] = [t.as_dict() for t in results]
                per_seed.append(scored)
                cpu_runs.append(dict(cpu))
            mean, std = summarise_seeds(per_seed, names)
            mean["detector_top1"] = _mean([s["detector_top1"] for s in per_seed])
            report_policies[policy] = {"mean": mean, "std": std, "per_seed": per_seed,
                                       "cpu": _cpu_summary(cpu_runs)}
    finally:
        bar.close()
    unscored = sorted({a for cf in features for a in cf.activities.values()} - set(names))
    return {
        "settings": run_settings(
            policies=policies, budget=budget, seeds=seed_list, step_frames=step_frames,
            min_mi=min_mi, prune=prune, max_states=max_states, priors=None,
            observation=observation, phase_weight=phase_weight,
            confusion="model" if confusion is not None else "identity",
            detector={"model": str(Path(DEFAULT_MODEL if model is None else model)),
                      "kind": detector.kind, "window_steps": detector.features.window_steps},
            grammars=names, confident=confident, unscored=unscored, tracks=tracks, **beam,
            pixels=settings.as_dict(), warnings=[warning] if warning else []),
        "clips": [cf.summary() for cf in features],
        "policies": report_policies,
        "extraction": extraction,
    }


def _mean(values: list) -> float | None:
    present = [float(v) for v in values if v is not None]
    return float(np.mean(present)) if present else None


def _cpu_summary(runs: list[Mapping[str, float]]) -> dict:
    """Mean CPU seconds per run (one run = every clip under one seed)."""
    out = {k: float(np.mean([r.get(k, 0.0) for r in runs])) for k in
           ("detector_s", "features_s", "crops_s")}
    out["total_s"] = out["detector_s"] + out["features_s"]
    return out


def format_cpu(report: dict) -> str:
    """Lines of CPU seconds per policy (means over seeds) and the extraction's."""
    live = report["settings"]["tracks"] == "live"
    lines = ["policy        detector CPU s  features CPU s  total CPU s  detector top-1"
             + ("  calls on unmatched" if live else "")]
    for policy, entry in report["policies"].items():
        c, top1 = entry["cpu"], entry["mean"].get("detector_top1")
        unmatched = np.mean([s["unmatched_calls"] for s in entry["per_seed"]])
        lines.append(f"{policy:<12}  {c['detector_s']:14.2f}  {c['features_s']:14.2f}  "
                     f"{c['total_s']:11.2f}  " + ("-" if top1 is None else f"{top1:14.3f}")
                     + (f"  {unmatched:19.1f}" if live else ""))
    e = report["extraction"]
    lines.append(f"extraction: {e['frames']} frames, {e['crops']} crops in {e['wall_s']:.1f} s "
                 f"({e['cpu_s']:.1f} s CPU; features {e['features_cpu_s']:.1f} s, crops "
                 f"{e['crops_cpu_s']:.1f} s)")
    for clip in report["clips"]:
        if clip.get("tracks") == "live":
            lines.append(f"{clip['name']}: {clip['n_tracks']} live tracks for "
                         f"{clip['n_people']} people: {clip['matched_tracks']} matched "
                         f"({clip['people_matched']} people), {clip['unmatched_tracks']} "
                         "unmatched (scored as other)")
    for w in report["settings"]["warnings"]:
        lines.append(f"warning: {w}")
    return "\n".join(lines)
