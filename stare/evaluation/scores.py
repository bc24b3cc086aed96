"""Per-track results and the metrics over them (AUC, accuracy, steps to confident), and the table.

Split from `stare.evaluation.annotations`: scoring needs only the results, not the loop that
makes them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stare.evaluation.metrics import macro_auc, one_vs_rest_auc

#: The tracks' final scores: ``sentence``, P(E | the observations are a whole sentence)
#: (`stare.belief.ActivityBelief.final`); ``thesis`` (section 6.3), each grammar's Viterbi
#: log-likelihood divided by the number of observations, turned into a distribution over
#: the grammars by a softmax (monotone in the normalised likelihoods, so the ROC is the
#: thesis's), scored only on the tracks whose activity has a grammar.
SCORES = ("sentence", "thesis")

METRICS = ("macro", "accuracy", "observed_fraction", "mean_steps_to_confident",
           "n_tracks", "detector_calls", "track_steps", "never_confident")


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


def check_score(score: object) -> str:
    if score not in SCORES:
        raise ValueError(f"score must be one of {', '.join(SCORES)}, got {score!r}")
    return score


def final_scores(ended, score: str = "sentence") -> tuple[dict[str, float], str]:
    """A `TrackEnded` message's final score per grammar and the best grammar (`SCORES`).

    ``thesis``: softmax over grammars of log V_E / n, with V_E the Viterbi probability and n
    the observations the track had (at least 1: an unobserved track is scored on its
    dummy steps); a grammar without a parse gets 0, and if none has one, every grammar
    gets the same score and the first is best.
    """
    names = list(ended.grammars)
    if score == "sentence":
        return dict(zip(names, ended.final_posterior, strict=True)), ended.best
    logv = np.array([-np.inf if v is None else float(v)
                     for v in ended.viterbi_log_probability])
    if not np.isfinite(logv).any():
        return {n: 1.0 / len(names) for n in names}, names[0]
    per_observation = logv / max(int(ended.n_observed), 1)
    weights = np.exp(per_observation - per_observation[np.isfinite(per_observation)].max())
    weights /= weights.sum()
    return dict(zip(names, map(float, weights), strict=True)), names[int(np.argmax(weights))]


def scored_tracks(tracks: list[TrackResult], names: Sequence[str],
                  score: str = "sentence") -> list[TrackResult]:
    """The tracks a score is computed over: all of them, or for ``thesis`` those whose
    activity has a grammar (the thesis's ROC is over the activities it models)."""
    if score == "thesis":
        return [t for t in tracks if t.activity in names]
    return tracks


def run_settings(*, policies, budget, seeds, step_frames, min_mi, prune, max_states, priors,
                 phase_weight, observation, confusion, detector, grammars, confident,
                 unscored, **extra) -> dict:
    """The report's ``settings``: what every evaluation records of its run (numbers as
    floats, so reports of the same settings compare equal), plus ``extra`` fields."""
    return {
        "policies": policies, "budget": budget, "seeds": seeds, "step_frames": step_frames,
        "min_mi": float(min_mi), "prune": float(prune), "phase_weight": float(phase_weight),
        "observation": observation, "max_states": max_states,
        "priors": dict(priors) if priors else None, "confusion": confusion,
        "detector": detector, "grammars": list(grammars), "confident": float(confident),
        "unscored_activities": unscored, **extra,
    }


def score_tracks(tracks: list[TrackResult], names: Sequence[str],
                 counts: Mapping[str, int]) -> dict:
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


def summarise_seeds(per_seed: list[dict], names: Sequence[str]) -> tuple[dict, dict]:
    mean: dict = {"auc": {}}
    std: dict = {"auc": {}}
    for g in names:
        mean["auc"][g], std["auc"][g] = _mean_std([s["auc"][g] for s in per_seed])
    for key in METRICS:
        mean[key], std[key] = _mean_std([s[key] for s in per_seed])
    return mean, std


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
        + (f"group_prune {settings['group_prune']:g}, " if "group_prune" in settings else "")
        + ("merge_origins, " if settings.get("merge_origins") else "")
        + f"confusion {settings['confusion']}, "
        f"observation {settings.get('observation', 'soft')}")
    lines.append("means over seeds; +- = std of macro AUC over seeds; steps->0.9 = mean steps "
                 "until the true activity's posterior > 0.9 (never: counts the track length)")
    return "\n".join(lines)
