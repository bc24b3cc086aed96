"""Stepping many beliefs at once, sharing the work of those in the same state.

In a loop with many tracks and a small observation budget most beliefs step with a
missing observation, and many of them are in the same state: tracks nobody has
looked at since they started have the same charts (`stare.parsing.earley` walks them
down one shared chain) and the same posterior. `step_shared` steps one belief of each
group of beliefs with the same state and the same observation and gives the others
forks of its parsers and its `BeliefState`: the numbers are the ones stepping each
belief would give, bit for bit, because stepping is a function of the state and the
observation alone.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from stare.belief.activity import ActivityBelief
from stare.belief.state import BeliefState


def step_shared(beliefs: Sequence[ActivityBelief], likelihoods: Sequence[np.ndarray | None],
                finish: Callable[[ActivityBelief, BeliefState], BeliefState] | None = None
                ) -> list[BeliefState]:
    """``[b.step(lik) for b, lik in zip(beliefs, likelihoods)]``, each distinct (state,
    observation) stepped once. ``finish(belief, state)``, if given, is applied to each
    group's state once (e.g. `stare.belief.thesis.with_information`) and its result
    returned for every member."""
    if len(beliefs) != len(likelihoods):
        raise ValueError(f"{len(beliefs)} beliefs but {len(likelihoods)} observations")
    # Every key is taken before anything steps (a parser's key holds its chart).
    keys = [belief.step_key(lik) for belief, lik in zip(beliefs, likelihoods, strict=True)]
    done: dict[tuple, tuple[ActivityBelief, BeliefState]] = {}
    out = []
    for belief, lik, key in zip(beliefs, likelihoods, keys, strict=True):
        hit = done.get(key)
        if hit is None:
            state = belief.step(lik)
            if finish is not None:
                state = finish(belief, state)
            done[key] = (belief, state)
        else:
            belief.adopt(hit[0])
            state = hit[1]
        out.append(state)
    return out
