"""Scoring a discovered system against the truth (Fig. 5.5's S column).

As the thesis executes a parsed symbol as "the closest executable action", each
discovered symbol is mapped to the true action whose mean segment vector (its
prototype, from the training segments and their true symbols) is nearest to the
symbol's mean. A test demonstration is soft-labelled with the system's symbols, parsed
with its learnt grammar (the Viterbi correction) and mapped; it succeeds when the mapped
sequence is exactly the true one. ``accuracy`` is the fraction of segments mapped right.
The truth is used here only, never by discovery.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stare.discovery.select import Candidate, labelled
from stare.induction.baselines import corrected


def prototypes(vectors: Sequence[np.ndarray], truth: Sequence[Sequence[str]]
               ) -> dict[str, np.ndarray]:
    """The mean vector of each true action."""
    x = np.concatenate(vectors)
    t = np.array([s for ts in truth for s in ts])
    return {a: x[t == a].mean(axis=0) for a in dict.fromkeys(t.tolist())}


def action_map(candidate: Candidate, protos: dict[str, np.ndarray]) -> dict[str, str]:
    """Each discovered symbol's nearest true action."""
    names, means = list(protos), np.stack(list(protos.values()))
    return {s: names[int(np.argmin(((means - m) ** 2).sum(axis=1)))]
            for s, m in zip(candidate.symbols.names, candidate.symbols.means, strict=True)}


@dataclass(frozen=True)
class Score:
    successes: int
    tests: int
    accuracy: float

    @property
    def rate(self) -> float:
        return self.successes / self.tests if self.tests else 0.0


def score(candidate: Candidate, protos: dict[str, np.ndarray],
          tests: Sequence[np.ndarray], truth: Sequence[Sequence[str]]) -> Score:
    """How many test demonstrations the system's grammar parses into the true actions."""
    mapping = action_map(candidate, protos)
    grammar = candidate.result.best.grammar.to_grammar()
    wins = right = total = 0
    for demo, want in zip(labelled(candidate.symbols, tests), truth, strict=True):
        got = [mapping[s] for s in corrected(grammar, demo)]
        wins += tuple(got) == tuple(want)
        right += sum(g == w for g, w in zip(got, want, strict=False))
        total += len(want)
    return Score(wins, len(tests), right / total if total else 0.0)


def purity(labels: Sequence[int], truth: Sequence[str]) -> float:
    """The fraction of segments whose cluster's commonest true action is their own (1 for
    clusters that each hold one action; the commonest action's share for one cluster)."""
    labels, truth = np.asarray(labels), np.asarray(truth)
    if len(labels) != len(truth):
        raise ValueError(f"{len(labels)} labels for {len(truth)} true symbols")
    right = 0
    for k in np.unique(labels):
        _, counts = np.unique(truth[labels == k], return_counts=True)
        right += int(counts.max())
    return right / len(labels) if len(labels) else 0.0
