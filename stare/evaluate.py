"""In-process evaluation of attention policies on annotated clips.

`evaluate` plays every clip through the service handlers of
`services.handlers` in one process, in the loop order documented there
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
import operator
import sys
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .attention import POLICIES, make_policy
from .compiled import CompiledGrammar
from .grammar import Grammar
from .metrics import macro_auc, one_vs_rest_auc
from .simdetector import SimulatedDetector
from .virat import TERMINALS, Clip, list_clips, load_clip

__all__ = [
    "CONFIDENT",
    "DEFAULT_DETECTOR",
    "EvaluationError",
    "TrackResult",
    "detector_confusion",
    "evaluate",
    "format_table",
    "load_clips",
    "load_grammars",
    "run_clip",
]

CONFIDENT = 0.9
#: The simulated detector's settings unless told otherwise (those of SimulatedDetector).
DEFAULT_DETECTOR: dict[str, float] = {
    "correct_mean": 0.85,
    "other_mean": 0.15,
    "sigma": 0.1,
    "floor": 0.01,
    "substitution_rate": 0.2,
}
METRICS = ("macro", "accuracy", "observed_fraction", "mean_steps_to_confident",
           "n_tracks", "detector_calls", "track_steps", "never_confident")


class EvaluationError(ValueError):
    """Bad evaluation input: no clips, no grammars, an unknown policy, bad settings."""


@dataclass(frozen=True)
class TrackResult:
    """One track's outcome in one run."""

    clip: str
    track_id: int
    activity: str
    final_posterior: dict[str, float]
    best: str
    n_steps: int
    n_observed: int
    steps_to_confident: int
    confident: bool

    def as_dict(self) -> dict:
        return {"clip": self.clip, "track_id": self.track_id, "activity": self.activity,
                "final_posterior": dict(self.final_posterior), "best": self.best,
                "n_steps": self.n_steps, "n_observed": self.n_observed,
                "steps_to_confident": self.steps_to_confident, "confident": self.confident}


# --------------------------------------------------------------------------- inputs


def load_grammars(source: str | Path | Sequence[str | Path | Grammar | CompiledGrammar],
                  alphabet: Sequence[str] = TERMINALS) -> tuple[CompiledGrammar, ...]:
    """Grammars compiled for ``alphabet`` from a directory of ``.scfg`` files (sorted), a
    list of files, or `Grammar`/`CompiledGrammar` objects. Each is named after its file
    stem, which must be an activity label to be scored."""
    from .scfg import load_grammar

    if isinstance(source, str | Path):
        path = Path(source)
        if path.is_dir():
            items: list = sorted(path.glob("*.scfg"))
            if not items:
                raise EvaluationError(f"no .scfg grammar files in {path}")
        else:
            items = [path]
    else:
        items = list(source)
    if not items:
        raise EvaluationError("no grammars given")
    out = []
    alphabet = tuple(alphabet)
    for item in items:
        if isinstance(item, CompiledGrammar):
            if item.alphabet != alphabet:
                raise EvaluationError(
                    f"grammar {item.grammar.name!r} is compiled for another alphabet")
            out.append(item)
        elif isinstance(item, Grammar):
            out.append(CompiledGrammar(item, alphabet))
        else:
            out.append(CompiledGrammar(load_grammar(item), alphabet))
    names = [c.grammar.name for c in out]
    if len(set(names)) != len(names):
        raise EvaluationError(f"grammar names must be unique, got {names}")
    return tuple(out)


def load_clips(source: str | Path | Iterable[str | Path | Clip]) -> tuple[Clip, ...]:
    """Clips from a directory (every clip in it), a prefix, or a list of those or `Clip`s."""
    items = [source] if isinstance(source, str | Path | Clip) else list(source)
    out: list[Clip] = []
    for item in items:
        if isinstance(item, Clip):
            out.append(item)
            continue
        path = Path(item)
        if path.is_dir():
            prefixes = list_clips(path)
            if not prefixes:
                raise EvaluationError(f"no VIRAT clips (*.viratdata.objects.txt) in {path}")
            out += [load_clip(p) for p in prefixes]
        else:
            out.append(load_clip(path))
    if not out:
        raise EvaluationError("no clips given")
    return tuple(out)


def detector_confusion(alphabet: Sequence[str], substitution_rate: float) -> np.ndarray:
    """C[r, q] = P(the detector's peak is r | true q) of `SimulatedDetector`: 1 - rate on
    the diagonal, the rate spread evenly over the other symbols."""
    n = len(alphabet)
    if n == 1:
        return np.ones((1, 1))
    c = np.full((n, n), substitution_rate / (n - 1))
    np.fill_diagonal(c, 1.0 - substitution_rate)
    return c


def check_observation(observation: object, confusion: object) -> str:
    """``observation`` checked against `stare.belief.OBSERVATION_MODELS` and ``confusion``."""
    from .belief import OBSERVATION_MODELS

    if observation not in OBSERVATION_MODELS:
        raise EvaluationError(
            f"observation must be one of {', '.join(OBSERVATION_MODELS)}, got {observation!r}")
    if observation == "report" and (confusion is None or (isinstance(confusion, str)
                                                         and confusion == "identity")):
        raise EvaluationError(
            "observation 'report' needs a detector confusion (confusion 'detector' or a "
            "matrix), not the identity")
    return observation


def _derived_seed(*entropy: int) -> int:
    return int(np.random.SeedSequence(list(entropy)).generate_state(1, dtype=np.uint32)[0])


def _check_count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool):
        raise EvaluationError(f"{name} must be an integer >= {minimum}, got {value!r}")
    try:
        number = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise EvaluationError(f"{name} must be an integer >= {minimum}, got {value!r}") from None
    if number < minimum:
        raise EvaluationError(f"{name} must be an integer >= {minimum}, got {number}")
    return number


# --------------------------------------------------------------------------- one run


def _zero_clock() -> int:
    return 0


def run_clip(clip: Clip, clip_index: int, compiled: Sequence[CompiledGrammar], policy: str,
             seed: int, *, budget: int = 1, min_mi: float = 0.0, step_frames: int = 15,
             detector: Mapping[str, float] | None = None, confusion: np.ndarray | None = None,
             priors: Mapping[str, float] | None = None, prune: float = 1e-12,
             max_states: int | None = None, confident: float = CONFIDENT,
             on_step=None, steps=None, phase_weight: float = 0.0,
             observation: str = "soft") -> tuple[list[TrackResult], dict[str, int]]:
    """One clip under one policy and seed, through the handlers; per-track results and the
    counts (``detector_calls``, ``track_steps``, ``steps``). ``steps``: the `StepTracks`
    to play instead of the clip's (a recorded session, `stare.evaluate_recording`; the
    clip is still the truth)."""
    from services.handlers import (
        AnnotationSourceHandler,
        AttentionHandler,
        ParserHandler,
        SimDetectorHandler,
        camera_id_for,
    )

    camera = camera_id_for(clip.name or f"clip{clip_index}")
    alphabet = compiled[0].alphabet
    settings = dict(DEFAULT_DETECTOR if detector is None else detector)
    sim = SimulatedDetector(alphabet, seed=_derived_seed(seed, clip_index), **settings)
    source = AnnotationSourceHandler(clip, camera, step_frames, clock=_zero_clock)
    det = SimDetectorHandler(sim, source.truth_symbol, camera, clock=_zero_clock)
    parser = ParserHandler(compiled, alphabet, camera, prune=prune, max_states=max_states,
                           priors=priors, confusion=confusion, observation=observation,
                           viterbi=False, clock=_zero_clock)
    attention = AttentionHandler(
        make_policy(policy, seed=_derived_seed(seed, clip_index, 1),
                    phase_weight=phase_weight if policy == "mmia" else 0.0),
        budget, min_mi, camera_id=camera, clock=_zero_clock)
    results, track_steps = run_steps(source.steps() if steps is None else steps, parser,
                                     attention, det, source.activities, clip.name,
                                     confident=confident, on_step=on_step)
    counts = {"detector_calls": det.calls, "track_steps": track_steps,
              "steps": source.n_steps}
    return results, counts


def run_steps(steps, parser, attention, detector, activities: Mapping[int, str], clip: str, *,
              confident: float = CONFIDENT, on_step=None) -> tuple[list[TrackResult], int]:
    """The loop of one clip through the handlers: per step, tracks to the parser and the
    attention (and to the detector, if it has ``on_tracks``), the decision to the
    detector, its observations to the parser, the parser's beliefs back to the attention.
    Returns the ended tracks' results (by track id) and the number of track-steps."""
    from schemas.messages import ActivityBelief, TrackEnded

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
                results.append(TrackResult(
                    clip=clip, track_id=msg.track_id, activity=activities[msg.track_id],
                    final_posterior=dict(zip(msg.grammars, msg.final_posterior, strict=True)),
                    best=msg.best, n_steps=msg.n_steps, n_observed=msg.n_observed,
                    steps_to_confident=first_confident.get(msg.track_id, msg.n_steps),
                    confident=msg.track_id in first_confident))
        if on_step is not None:
            on_step()
    results.sort(key=lambda r: r.track_id)
    return results, track_steps


# --------------------------------------------------------------------------- metrics


def _score(tracks: list[TrackResult], names: Sequence[str], counts: Mapping[str, int]) -> dict:
    truth = [t.activity for t in tracks]
    probabilities = {g: [t.final_posterior[g] for t in tracks] for g in names}
    auc = one_vs_rest_auc(probabilities, truth) if tracks else {g: None for g in names}
    n = len(tracks)
    calls, steps = counts["detector_calls"], counts["track_steps"]
    return {
        "auc": auc,
        "macro": macro_auc(auc),
        "accuracy": (sum(t.best == t.activity for t in tracks) / n) if n else None,
        "observed_fraction": calls / steps if steps else None,
        "mean_steps_to_confident": (float(np.mean([t.steps_to_confident for t in tracks]))
                                    if n else None),
        "never_confident": sum(not t.confident for t in tracks),
        "n_tracks": n,
        "detector_calls": calls,
        "track_steps": steps,
    }


def _mean_std(values: list) -> tuple[float | None, float | None]:
    present = [float(v) for v in values if v is not None]
    if not present:
        return None, None
    return float(np.mean(present)), float(np.std(present))


def _summarise(per_seed: list[dict], names: Sequence[str]) -> tuple[dict, dict]:
    mean: dict = {"auc": {}}
    std: dict = {"auc": {}}
    for g in names:
        mean["auc"][g], std["auc"][g] = _mean_std([s["auc"][g] for s in per_seed])
    for key in METRICS:
        mean[key], std[key] = _mean_std([s[key] for s in per_seed])
    return mean, std


# --------------------------------------------------------------------------- evaluate


def check_run_arguments(policies, budget, step_frames, seeds, min_mi, confident, detector):
    """The checked (policies, budget, step_frames, seed list, detector settings) of a run."""
    policies = list(policies)
    if not policies:
        raise EvaluationError("no policies given")
    for p in policies:
        if p not in POLICIES:
            raise EvaluationError(f"unknown policy {p!r}; choose from {', '.join(POLICIES)}")
    if len(set(policies)) != len(policies):
        raise EvaluationError(f"a policy is listed twice: {policies}")
    budget = _check_count("budget", budget, 1)
    step_frames = _check_count("step_frames", step_frames, 1)
    if isinstance(seeds, Sequence):
        seed_list = [_check_count("seed", s, 0) for s in seeds]
        if not seed_list or len(set(seed_list)) != len(seed_list):
            raise EvaluationError(f"seeds must be distinct and at least one, got {seeds!r}")
    else:
        seed_list = list(range(_check_count("seeds", seeds, 1)))
    if not (isinstance(min_mi, int | float) and math.isfinite(min_mi) and min_mi >= 0):
        raise EvaluationError(f"min_mi must be a number >= 0, got {min_mi!r}")
    if not 0.0 < float(confident) < 1.0:
        raise EvaluationError(f"confident must be in (0, 1), got {confident!r}")
    settings_detector = {**DEFAULT_DETECTOR, **(detector or {})}
    unknown = sorted(set(settings_detector) - set(DEFAULT_DETECTOR))
    if unknown:
        raise EvaluationError(f"unknown detector setting {unknown[0]!r}; known: "
                              f"{', '.join(DEFAULT_DETECTOR)}")
    return policies, budget, step_frames, seed_list, settings_detector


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
) -> dict:
    """Evaluate ``policies`` on ``clips``; returns the report (see the module docstring).

    ``seeds``: a count n (seeds 0 .. n-1) or the seeds themselves. ``detector``:
    settings of `SimulatedDetector` (defaults `DEFAULT_DETECTOR`). ``confusion``: the
    beliefs' detector model: ``"detector"`` (default) derives it from the detector's
    substitution rate (`detector_confusion`), ``None`` or ``"identity"`` trusts the
    detector, or give the matrix. ``prune``/``max_states``: the parsers' beam.
    ``progress`` shows a tqdm bar on stderr. ``phase_weight``: mmia's weight of the phase
    information (`stare.attention.MmiaPolicy`; 0, the default, is the thesis's MMIA).
    ``observation``: how the detector's outputs update the beliefs, ``"soft"`` (the
    thesis) or ``"report"`` (`stare.belief.ActivityBelief`; needs a confusion).
    """
    check_observation(observation, confusion)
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
    clips_summary = [_clip_summary(c, step_frames) for c in clip_list]
    total_steps = sum(s["n_steps"] for s in clips_summary) * len(policies) * len(seed_list)

    from tqdm import tqdm

    bar = tqdm(total=total_steps, unit="step", desc="stare eval", file=sys.stderr,
               disable=not progress, leave=False, dynamic_ncols=True)
    report_policies: dict[str, dict] = {}
    try:
        for policy in policies:
            bar.set_postfix_str(policy)
            per_seed = []
            for seed in seed_list:
                tracks: list[TrackResult] = []
                counts = Counter()
                for k, clip in enumerate(clip_list):
                    found, c = run_clip(
                        clip, k, compiled, policy, seed, budget=budget, min_mi=min_mi,
                        step_frames=step_frames, detector=settings_detector, confusion=matrix,
                        priors=priors, prune=prune, max_states=max_states, confident=confident,
                        on_step=lambda: bar.update(1), phase_weight=phase_weight,
                        observation=observation)
                    tracks += found
                    counts.update(c)
                scored = _score(tracks, names, counts)
                scored["seed"] = seed
                scored["tracks"] = [t.as_dict() for t in tracks]
                per_seed.append(scored)
            mean, std = _summarise(per_seed, names)
            report_policies[policy] = {"mean": mean, "std": std, "per_seed": per_seed}
    finally:
        bar.close()

    report = {
        "settings": {
            "policies": policies, "budget": budget, "seeds": seed_list,
            "step_frames": step_frames, "min_mi": float(min_mi), "prune": float(prune),
            "phase_weight": float(phase_weight), "observation": observation,
            "max_states": max_states, "priors": dict(priors) if priors else None,
            "confusion": confusion_name, "detector": settings_detector,
            "grammars": list(names), "confident": float(confident),
            "unscored_activities": unscored,
        },
        "clips": clips_summary,
        "policies": report_policies,
    }
    return report


def _clip_summary(clip: Clip, step_frames: int) -> dict:
    from services.handlers import AnnotationSourceHandler

    source = AnnotationSourceHandler(clip, "summary", step_frames, clock=_zero_clock)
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


# --------------------------------------------------------------------------- table


def _cell(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{value:.{digits}f}"


def format_table(report: dict) -> str:
    """The report's means (± std over seeds) as a fixed-width text table."""
    names = report["settings"]["grammars"]
    head = (["policy"] + [f"auc:{g}" for g in names]
            + ["macro", "+-", "acc", "observed", "steps->0.9", "never", "tracks", "calls"])
    rows = [head]
    for policy, entry in report["policies"].items():
        m, s = entry["mean"], entry["std"]
        rows.append([policy] + [_cell(m["auc"][g]) for g in names] + [
            _cell(m["macro"]), _cell(s["macro"]), _cell(m["accuracy"]),
            _cell(m["observed_fraction"]), _cell(m["mean_steps_to_confident"], 1),
            _cell(m["never_confident"], 1), _cell(m["n_tracks"], 0),
            _cell(m["detector_calls"], 0)])
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in
                       enumerate(zip(r, widths, strict=True))) for r in rows]
    settings = report["settings"]
    clips = report["clips"]
    n_at_once = (min(c["people_at_once_min"] for c in clips),
                 max(c["people_at_once_max"] for c in clips))
    lines.insert(1, "-" * len(lines[0]))
    lines.append(
        f"{len(clips)} clip(s), {sum(c['n_tracks'] for c in clips)} tracks, "
        f"{sum(c['track_steps'] for c in clips)} track-steps, people at once "
        f"{n_at_once[0]}-{n_at_once[1]}; budget {settings['budget']}, "
        f"{len(settings['seeds'])} seed(s), min_mi {settings['min_mi']:g}, "
        f"prune {settings['prune']:g}, max_states {settings['max_states']}, "
        f"confusion {settings['confusion']}, "
        f"observation {settings.get('observation', 'soft')}")
    lines.append("means over seeds; +- = std of macro AUC over seeds; steps->0.9 = mean steps "
                 "until the true activity's posterior > 0.9 (never: counts the track length)")
    return "\n".join(lines)
