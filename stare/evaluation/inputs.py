"""The checked inputs of an evaluation: grammars, clips, detector settings, run arguments.

Split from `stare.evaluation.annotations` so that the loop module holds the loop; the pixel,
recording and
Zenoh evaluators share these checks.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from stare.attention.policies import POLICIES
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import Grammar
from stare.virat import TERMINALS, Clip, list_clips, load_clip

#: The simulated detector's settings unless told otherwise (those of SimulatedDetector).
DEFAULT_DETECTOR: dict[str, float] = {
    "correct_mean": 0.85,
    "other_mean": 0.15,
    "sigma": 0.1,
    "floor": 0.01,
    "substitution_rate": 0.2,
}


class EvaluationError(ValueError):
    """Bad evaluation input: no clips, no grammars, an unknown policy, bad settings."""


def load_grammars(source: str | Path | Sequence[str | Path | Grammar | CompiledGrammar],
                  alphabet: Sequence[str] = TERMINALS) -> tuple[CompiledGrammar, ...]:
    """Grammars compiled for ``alphabet`` from a directory of ``.scfg`` files (sorted), a
    list of files, or `Grammar`/`CompiledGrammar` objects. Each is named after its file
    stem, which must be an activity label to be scored."""
    from stare.grammar.reader import load_grammar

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
