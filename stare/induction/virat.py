"""Activity grammars learnt from annotated VIRAT-format clips.

`person_sequences` gives each annotated person's per-step true symbols (or, collapsed,
their action sequence). `learn_activity_grammars` learns one grammar per activity label
(delivery, collection, other) the way the shipped ones are built, with the structure
learnt instead of written: the search of `stare.induction.search` finds the structure
over the people's action sequences (one symbol per run), then every terminal x becomes
an action block ``X -> x X | SKIP X | x | SKIP`` (a geometric length with the mean of
the training runs, one step in ten detector noise, as the shipped blocks) and, with
duration models (`stare.grammar.durations.fit_durations`), a duration chain. The result
is an ordinary `Grammar` that `stare eval` and the parser read unchanged.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from stare.grammar.durations import DurationModel, run_lengths, with_durations
from stare.grammar.model import SKIP, Grammar, Rule, is_nonterminal
from stare.induction.demos import from_symbols
from stare.induction.search import WHOLE_SEQUENCE, Result, Settings, induce

#: The share of a block's steps explained as detector noise (SKIP), as in the shipped
#: grammars' blocks (X -> x X [0.765] | SKIP X [0.085] | x [0.135] | SKIP [0.015]).
SKIP_SHARE = 0.1


@dataclass(frozen=True)
class PersonSequence:
    """One annotated person: ``steps[i]`` is the step of ``symbols[i]`` (steps where the
    person is not visible are left out), ``activity`` the person's activity label."""

    clip: str
    track_id: int
    activity: str
    steps: tuple[int, ...]
    symbols: tuple[str, ...]

    @property
    def name(self) -> str:
        return f"{self.clip} person {self.track_id}"


def person_sequences(clips: Iterable, step_frames: int = 15, *, activity: str | None = None,
                     collapse_runs: bool = False) -> list[PersonSequence]:
    """Every annotated person of ``clips`` (`stare.virat.Clip`), in clip and track order.

    ``activity`` keeps only that activity's people; ``collapse_runs`` writes a run of one
    symbol once (the action sequence rather than one symbol per step), keeping the run's
    first step.
    """
    out = []
    for clip in clips:
        for track_id in sorted(clip.person_tracks()):
            label = clip.activity_of(track_id)
            if activity is not None and label != activity:
                continue
            by_step = clip.symbols(track_id, step_frames)
            steps = sorted(by_step)
            if collapse_runs:
                steps = [s for i, s in enumerate(steps)
                         if i == 0 or by_step[steps[i - 1]] != by_step[s]]
            if steps:
                out.append(PersonSequence(clip.name, track_id, label, tuple(steps),
                                          tuple(by_step[s] for s in steps)))
    return out


def block_name(terminal: str) -> str:
    """The action block's nonterminal for a terminal: ``getout`` -> ``GETOUT``."""
    name = "".join(c if c.isalnum() else "_" for c in terminal).upper()
    if not is_nonterminal(name):
        raise ValueError(f"terminal {terminal!r} gives no nonterminal name for its block")
    return name


def with_action_blocks(grammar: Grammar, mean_steps: Mapping[str, float],
                       skip_share: float = SKIP_SHARE) -> Grammar:
    """``grammar`` over action sequences made a grammar over steps: each terminal x of a
    right-hand side becomes its block, which lasts a geometric number of steps of mean
    ``mean_steps[x]`` (1 when there were no runs), ``skip_share`` of them noise."""
    terminals = sorted({s for r in grammar.rules for s in r.rhs if not is_nonterminal(s)})
    names = {t: block_name(t) for t in terminals}
    clash = sorted(set(names.values()) & set(grammar.nonterminals))
    if clash:
        raise ValueError(f"grammar {grammar.name!r} already has a nonterminal {clash[0]}, "
                         "the name of an action block")
    rules = [Rule(r.lhs, tuple(names.get(s, s) for s in r.rhs), r.prob) for r in grammar.rules]
    for t in terminals:
        go = 1.0 - 1.0 / max(1.0, mean_steps.get(t, 1.0))
        x = names[t]
        keep = 1.0 - skip_share
        if go > 0.0:
            rules += [Rule(x, (t, x), go * keep), Rule(x, (SKIP, x), go * skip_share)]
        rules += [Rule(x, (t,), (1 - go) * keep), Rule(x, (SKIP,), (1 - go) * skip_share)]
    return Grammar(grammar.name, tuple(rules), grammar.source, grammar.start)


@dataclass(frozen=True)
class LearntActivity:
    """An activity's learnt grammar, the search behind its structure and its people."""

    grammar: Grammar
    search: Result
    people: int
    sequences: int


def learn_activity_grammars(clips: Sequence, step_frames: int = 15, *,
                            settings: Settings | None = None,
                            durations: Mapping[str, DurationModel] | None = None,
                            activities: Sequence[str] | None = None,
                            ) -> dict[str, LearntActivity]:
    """One grammar per activity label of the clips' people (or of ``activities``),
    named after it, from their action sequences (see the module docstring).

    ``settings``: the search's (`WHOLE_SEQUENCE` by default, the settings the VIRAT
    table of docs/induction.md was measured with; the action sequences are certain, so
    the proposed and the base method agree). Block lengths are the mean
    uncensored run lengths over ``clips`` (`run_lengths`);
    ``durations`` then replaces the blocks of the terminals it has a model for by
    duration chains (`with_durations`).
    """
    people = person_sequences(clips, step_frames, collapse_runs=True)
    labels = activities or sorted({p.activity for p in people})
    runs = run_lengths(clips, step_frames)
    means = {t: statistics.fmean(v) for t, v in runs.items() if v}
    out = {}
    for label in labels:
        mine = [p for p in people if p.activity == label]
        if not mine:
            raise ValueError(f"no annotated people of activity {label!r} in the training "
                             "clips: give clips that have some")
        alphabet = tuple(sorted({s for p in mine for s in p.symbols}))
        demos = [from_symbols(p.symbols, alphabet, p.name) for p in mine]
        result = induce(demos, settings or WHOLE_SEQUENCE)
        grammar = with_action_blocks(result.best.grammar.to_grammar(label), means)
        if durations:
            grammar, _ = with_durations(grammar, durations)
        out[label] = LearntActivity(grammar, result, len(mine),
                                    len({p.symbols for p in mine}))
    return out
