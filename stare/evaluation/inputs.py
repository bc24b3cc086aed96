"""The checked settings of an evaluation: policies, budget, seeds, detector, observation.

Split from `stare.evaluation.annotations` so that module holds the runs; the pixel,
recording and Zenoh evaluators share these checks (clips and grammars are loaded by
`stare.loop.inputs`, as the services load them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from stare._integers import checked_int
from stare.attention.policies import KNOWN_POLICIES
from stare.loop.inputs import InputError

#: The simulated detector's settings unless told otherwise (those of SimulatedDetector).
DEFAULT_DETECTOR: dict[str, float] = {
    "correct_mean": 0.85,
    "other_mean": 0.15,
    "sigma": 0.1,
    "floor": 0.01,
    "substitution_rate": 0.2,
}


class EvaluationError(InputError):
    """Bad evaluation settings: an unknown policy, a bad budget, seed or detector setting
    (bad clips and grammars raise the `stare.loop.inputs.InputError` it derives from)."""


def check_observation(observation: object, confusion: object) -> str:
    """``observation`` checked against `stare.belief.OBSERVATION_MODELS` and ``confusion``."""
    from stare.belief import OBSERVATION_MODELS

    if observation not in OBSERVATION_MODELS:
        raise EvaluationError(
            f"observation must be one of {', '.join(OBSERVATION_MODELS)}, got {observation!r}")
    if observation == "report" and (confusion is None or (isinstance(confusion, str)
                                                         and confusion == "identity")):
        raise EvaluationError(
            "observation 'report' needs a detector confusion (confusion 'detector' or a "
            "matrix), not the identity")
    return observation


def check_beam(group_prune: object, merge_origins: object) -> dict:
    """The parsers' optional beam settings (`stare.belief.ActivityBelief`: ``group_prune``
    in [0, 1), ``merge_origins`` a bool), checked; the report's extra settings: only those
    that are not the default, so that a default run's report keeps its keys."""
    if isinstance(group_prune, bool) or not isinstance(group_prune, int | float) or not (
            0.0 <= float(group_prune) < 1.0):
        raise EvaluationError(f"group_prune must be a number in [0, 1), got {group_prune!r}")
    if not isinstance(merge_origins, bool):
        raise EvaluationError(f"merge_origins must be True or False, got {merge_origins!r}")
    return {**({"group_prune": float(group_prune)} if group_prune else {}),
            **({"merge_origins": True} if merge_origins else {})}


def _check_count(name: str, value: object, minimum: int) -> int:
    return checked_int(value, name, minimum=minimum, error=EvaluationError)


def check_run_arguments(policies, budget, step_frames, seeds, min_mi, confident, detector):
    """The checked (policies, budget, step_frames, seed list, detector settings) of a run."""
    policies = list(policies)
    if not policies:
        raise EvaluationError("no policies given")
    for p in policies:
        if p not in KNOWN_POLICIES:
            raise EvaluationError(
                f"unknown policy {p!r}; choose from {', '.join(KNOWN_POLICIES)}")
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
