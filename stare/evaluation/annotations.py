"""In-process evaluation of attention policies on annotated clips.

`evaluate` plays every clip through the service handlers of
`stare.loop.handlers` in one process, in the loop order documented there
(source -> attention -> simulated detector -> parser, lockstep), once per
policy and seed, and scores the tracks' final activity posteriors.

Randomness. Seed ``s`` on clip number ``k`` gives the simulated detector the
seed derived from ``SeedSequence([s, k])`` and the random policy the one from
``SeedSequence([s, k, 1])``. The detector's draw for a (track, step) does not
depend on what else was observed, so for one seed every policy sees the same
detection whenever it looks at the same person at the same step (common random
numbers: policy differences are not detector luck). Publish times come from a
clock fixed at 0, so the same arguments give the same report, number for number.

Metrics, per policy and seed, over the tracks of all clips:

``auc``
    per grammar g, the one-vs-rest ROC AUC (Mann-Whitney, ties = 1/2) of
    score = the track's final posterior of g against label = the track's
    activity is g (grammar names are the activity labels: delivery,
    collection, other). A grammar with only one class present among the
    tracks gets ``None`` and is left out of ``macro``, the mean of the rest.
``accuracy``
    fraction of tracks whose final posterior's argmax (ties: the first
    grammar) is their activity.
``observed_fraction``
    observations made / track-steps (a track-step is one track in one step).
``mean_steps_to_confident``
    mean over tracks of the number of steps from the track's start until the
    running posterior (``ActivityBelief.posterior``, after each step) of the
    true activity first exceeds ``confident`` (0.9); a track that never gets
    there counts as its length in steps (``never_confident`` counts them).
``n_tracks``, ``detector_calls``, ``track_steps``
    the counts behind the fractions.

The final posterior is P(E | the observations are a whole sentence), from the
sentence likelihoods (`stare.belief.ActivityBelief.final`), not the Viterbi
parse. The report lists each metric per seed and its mean and standard
deviation over seeds (for ``auc`` per grammar over the seeds where it is
defined), plus per-track results for the ROC plot.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from stare.attention.policies import POLICIES, Policy, make_policy
from stare.evaluation.inputs import (
    DEFAULT_DETECTOR,
    EvaluationError,
    check_beam,
    check_observation,
    check_run_arguments,
)
from stare.evaluation.parallel import check_jobs, describe, run_units
from stare.evaluation.scores import (
    TrackResult,
    check_score,
    final_scores,
    run_settings,
    score_tracks,
    scored_tracks,
    summarise_seeds,
)
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import Grammar
from stare.loop.inputs import load_clips, load_grammars
from stare.loop.simdetector import SimulatedDetector, derived_seed, detector_confusion
from stare.virat import Clip

__all__ = ["CONFIDENT", "assemble", "clip_summary", "decision_costs", "evaluate", "run_clip",
           "run_steps",
           "run_with_progress", "zero_clock"]

CONFIDENT = 0.9

# --------------------------------------------------------------------------- one run


def zero_clock() -> int:
    return 0


def run_clip(clip: Clip, clip_index: int, compiled: Sequence[CompiledGrammar],
             policy: str | Policy,
             seed: int, *, budget: int = 1, min_mi: float = 0.0, step_frames: int = 15,
             detector: Mapping[str, float] | None = None, confusion: np.ndarray | None = None,
             priors: Mapping[str, float] | None = None, prune: float = 1e-12,
             max_states: int | None = None, confident: float = CONFIDENT,
             on_step=None, steps=None, phase_weight: float = 0.0,
             observation: str = "soft", score: str = "sentence",
             group_prune: float = 0.0, merge_origins: bool = False,
             ) -> tuple[list[TrackResult], dict[str, int]]:
    """One clip under one policy and seed, through the handlers; per-track results and the
    counts (``detector_calls``, ``track_steps``, ``steps``). ``steps``: the `StepTracks`
    to play instead of the clip's (a recorded session, `stare.evaluation.recording`; the
    clip is still the truth). ``score``: the tracks' final scores (`SCORES`)."""
    from stare.loop.handlers import (
        AnnotationSourceHandler,
        AttentionHandler,
        ParserHandler,
        SimDetectorHandler,
        camera_id_for,
    )

    camera = camera_id_for(clip.name or f"clip{clip_index}")
    alphabet = compiled[0].alphabet
    settings = dict(DEFAULT_DETECTOR if detector is None else detector)
    sim = SimulatedDetector(alphabet, seed=derived_seed(seed, clip_index), **settings)
    source = AnnotationSourceHandler(clip, camera, step_frames, clock=zero_clock)
    det = SimDetectorHandler(sim, source.truth_symbol, camera, clock=zero_clock)
    if isinstance(policy, Policy):  # an object of its own (`stare.evaluation.hazard_training`)
        chooser = policy
    else:
        chooser = make_policy(policy, seed=derived_seed(seed, clip_index, 1),
                              phase_weight=phase_weight if policy == "mmia" else 0.0)
    parser = ParserHandler(compiled, alphabet, camera, prune=prune, max_states=max_states,
                           group_prune=group_prune, merge_origins=merge_origins,
                           priors=priors, confusion=confusion, observation=observation,
                           viterbi=score == "thesis", information=chooser.information,
                           clock=zero_clock)
    attention = _TimedAttention(AttentionHandler(chooser, budget, min_mi, camera_id=camera,
                                                 clock=zero_clock))
    results, track_steps = run_steps(source.steps() if steps is None else steps, parser,
                                     attention, det, source.activities, clip.name,
                                     confident=confident, on_step=on_step, score=score)
    counts = {"detector_calls": det.calls, "track_steps": track_steps,
              "steps": source.n_steps, "decide_ns": attention.ns,
              "decisions": attention.decisions}
    return results, counts


class _TimedAttention:
    """An `AttentionHandler` whose decisions are timed (``ns`` of this thread's CPU time,
    so other processes' load does not count): the decision cost `decision_costs`
    reports. Timings never enter the report."""

    def __init__(self, handler) -> None:
        self.handler, self.ns, self.decisions = handler, 0, 0

    def __getattr__(self, name):
        return getattr(self.handler, name)

    def decide(self, step):
        started = time.thread_time_ns()
        decision = self.handler.decide(step)
        self.ns += time.thread_time_ns() - started
        self.decisions += 1
        return decision


def decision_costs(units, results) -> dict[str, float]:
    """Per policy, the mean CPU µs of one attention decision over its runs."""
    total: Counter = Counter()
    count: Counter = Counter()
    for (policy, _, _), (_, counts) in zip(units, results, strict=True):
        total[policy] += counts.get("decide_ns", 0)
        count[policy] += counts.get("decisions", 0)
    return {p: total[p] / count[p] / 1e3 for p in total if count[p]}


def run_steps(steps, parser, attention, detector, activities: Mapping[int, str], clip: str, *,
              confident: float = CONFIDENT, on_step=None,
              score: str = "sentence") -> tuple[list[TrackResult], int]:
    """The loop of one clip through the handlers: per step, tracks to the parser and the
    attention (and to the detector, if it has ``on_tracks``), the decision to the
    detector, its observations to the parser, the parser's beliefs back to the attention.
    Returns the ended tracks' results (by track id) and the number of track-steps."""
    from stare.schemas.messages import ActivityBelief, TrackEnded

    names = parser.grammar_names
    detector_tracks = getattr(detector, "on_tracks", None)
    first_confident: dict[int, int] = {}
    seen_steps: Counter[int] = Counter()
    results: list[TrackResult] = []
    track_steps = 0
    for tracks in steps:
        parser.on_tracks(tracks)
        attention.on_tracks(tracks)
        if detector_tracks is not None:
            detector_tracks(tracks)
        decision = attention.decide(tracks.step)
        for msg in detector.on_decision(decision, tracks):
            parser.on_actions(msg)
        track_steps += len(tracks.tracks)
        for msg in parser.finish_step(tracks.step):
            if isinstance(msg, ActivityBelief):
                attention.on_belief(msg)
                seen_steps[msg.track_id] += 1
                truth = activities[msg.track_id]
                if msg.track_id not in first_confident and truth in names:
                    if msg.posterior[names.index(truth)] > confident:
                        first_confident[msg.track_id] = seen_steps[msg.track_id]
            elif isinstance(msg, TrackEnded):
                final, best = final_scores(msg, score)
                results.append(TrackResult(
                    clip=clip, track_id=msg.track_id, activity=activities[msg.track_id],
                    final_posterior=final, best=best, n_steps=msg.n_steps,
                    n_observed=msg.n_observed,
                    steps_to_confident=first_confident.get(msg.track_id, msg.n_steps),
                    confident=msg.track_id in first_confident))
        if on_step is not None:
            on_step()
    results.sort(key=lambda r: r.track_id)
    return results, track_steps


# --------------------------------------------------------------------------- evaluate


def evaluate(
    clips: Sequence[Clip] | str | Path,
    grammars: Sequence[CompiledGrammar | Grammar | str | Path] | str | Path,
    policies: Sequence[str] = POLICIES,
    budget: int = 1,
    seeds: int | Sequence[int] = 5,
    step_frames: int = 15,
    *,
    min_mi: float = 0.0,
    prune: float = 1e-12,
    max_states: int | None = None,
    priors: Mapping[str, float] | None = None,
    confusion: str | np.ndarray | None = "detector",
    detector: Mapping[str, float] | None = None,
    confident: float = CONFIDENT,
    progress: bool = True,
    phase_weight: float = 0.0,
    observation: str = "soft",
    score: str = "sentence",
    jobs: int | None = 1,
    timing: dict | None = None,
    group_prune: float = 0.0,
    merge_origins: bool = False,
) -> dict:
    """Evaluate ``policies`` on ``clips``; returns the report (see the module docstring).

    ``seeds``: a count n (seeds 0 .. n-1) or the seeds themselves. ``detector``:
    settings of `SimulatedDetector` (defaults `DEFAULT_DETECTOR`). ``confusion``: the
    beliefs' detector model: ``"detector"`` (default) derives it from the detector's
    substitution rate (`detector_confusion`), ``None`` or ``"identity"`` trusts the
    detector, or give the matrix. ``prune``/``max_states``: the parsers' beam, and
    ``group_prune``/``merge_origins`` its opt-in parts (`stare.belief.ActivityBelief`; in
    the report's settings only when set).
    ``progress`` shows a tqdm bar on stderr. ``phase_weight``: mmia's weight of the phase
    information (`stare.attention.policies.MmiaPolicy`; 0, the default, is the thesis's MMIA).
    ``observation``: how the detector's outputs update the beliefs, ``"soft"`` (the
    thesis) or ``"report"`` (`stare.belief.ActivityBelief`; needs a confusion).
    ``score``: the tracks' final scores, ``"sentence"`` or ``"thesis"`` (`SCORES`; the
    thesis's also scores only the tracks whose activity has a grammar).
    ``jobs``: processes running the policy x seed x clip runs at once (None: every
    core; `stare.evaluation.parallel`, the same report as 1). ``timing``: a dict to fill
    with each policy's mean CPU µs per attention decision (a timing, so not in the report).
    """
    jobs = check_jobs(jobs)
    check_observation(observation, confusion)
    check_score(score)
    beam = check_beam(group_prune, merge_origins)
    clip_list = load_clips(clips)
    compiled = load_grammars(grammars)
    names = tuple(c.grammar.name for c in compiled)
    alphabet = compiled[0].alphabet
    policies, budget, step_frames, seed_list, settings_detector = check_run_arguments(
        policies, budget, step_frames, seeds, min_mi, confident, detector)
    if not (isinstance(phase_weight, int | float) and math.isfinite(phase_weight)
            and phase_weight >= 0):
        raise EvaluationError(f"phase_weight must be a number >= 0, got {phase_weight!r}")
    if isinstance(confusion, str):
        if confusion == "detector":
            matrix = detector_confusion(alphabet, settings_detector["substitution_rate"])
        elif confusion == "identity":
            matrix = None
        else:
            raise EvaluationError(
                f"confusion must be 'detector', 'identity', None or a matrix, got {confusion!r}")
        confusion_name = confusion
    elif confusion is None:
        matrix, confusion_name = None, "identity"
    else:
        matrix, confusion_name = np.asarray(confusion, dtype=float), "given"

    unscored = sorted({a for c in clip_list for a in c.activity_labels().values()} - set(names))
    clips_summary = [clip_summary(c, step_frames) for c in clip_list]
    units = [(p, s, k) for p in policies for s in seed_list for k in range(len(clip_list))]
    options = dict(budget=budget, min_mi=min_mi, step_frames=step_frames,
                   detector=settings_detector, confusion=matrix, priors=priors, prune=prune,
                   max_states=max_states, confident=confident, phase_weight=phase_weight,
                   observation=observation, score=score, **beam)
    sizes = [s["n_steps"] for s in clips_summary]
    results = run_with_progress(units, clip_list, compiled, options, jobs=jobs, sizes=sizes,
                                progress=progress)
    report_policies = assemble(units, results, policies, seed_list, names, score)
    if timing is not None:
        timing.update(decision_costs(units, results))

    report = {
        "settings": run_settings(
            policies=policies, budget=budget, seeds=seed_list, step_frames=step_frames,
            min_mi=min_mi, prune=prune, phase_weight=phase_weight, observation=observation,
            max_states=max_states, priors=priors, confusion=confusion_name,
            detector=settings_detector, grammars=names, confident=confident,
            unscored=unscored, **({"score": score} if score != "sentence" else {}), **beam),
        "clips": clips_summary,
        "policies": report_policies,
    }
    return report


def run_with_progress(units, clips, compiled, options, *, jobs: int, sizes, progress: bool,
                      steps=None) -> list:
    """`stare.evaluation.parallel.run_units` under a tqdm bar (its time left is the ETA),
    after one line on stderr saying how much work there is on how many processes."""
    from tqdm import tqdm

    total = sum(sizes[k] for _, _, k in units)
    if progress:
        print(describe(len(units), total, jobs), file=sys.stderr)
    bar = tqdm(total=total, unit="step", desc="stare eval", file=sys.stderr,
               disable=not progress, leave=False, dynamic_ncols=True)
    try:
        return run_units(run_clip, units, clips, compiled, options, jobs=jobs, steps=steps,
                         sizes=sizes, on_steps=bar.update)
    finally:
        bar.close()


def assemble(units, results, policies, seed_list, names,
             score: str = "sentence") -> dict[str, dict]:
    """The report's ``policies`` part from the runs' results (units: (policy, seed, clip)),
    clips in order within a seed, exactly as a serial loop over them builds it; ``score``
    as `evaluate`'s (the thesis's scores only the tracks whose activity has a grammar)."""
    by_unit = dict(zip(units, results, strict=True))
    n_clips = 1 + max((k for _, _, k in units), default=-1)
    out: dict[str, dict] = {}
    for policy in policies:
        per_seed = []
        for seed in seed_list:
            tracks: list[TrackResult] = []
            counts: Counter = Counter()
            for k in range(n_clips):
                found, c = by_unit[(policy, seed, k)]
                tracks += found
                counts.update(c)
            tracks = scored_tracks(tracks, names, score)
            scored = score_tracks(tracks, names, counts)
            scored["seed"] = seed
            scored["tracks"] = [t.as_dict() for t in tracks]
            per_seed.append(scored)
        mean, std = summarise_seeds(per_seed, names)
        out[policy] = {"mean": mean, "std": std, "per_seed": per_seed}
    return out


def clip_summary(clip: Clip, step_frames: int) -> dict:
    from stare.loop.handlers import AnnotationSourceHandler

    source = AnnotationSourceHandler(clip, "summary", step_frames, clock=zero_clock)
    counts = [len(source.live_at(s)) for s in range(source.n_steps)]
    busy = [c for c in counts if c]
    return {
        "name": clip.name,
        "n_steps": source.n_steps,
        "n_tracks": len(source.spans),
        "track_steps": int(sum(counts)),
        "people_at_once_max": max(busy, default=0),
        "people_at_once_min": min(busy, default=0),
        "activities": dict(sorted(Counter(source.activities.values()).items())),
    }
