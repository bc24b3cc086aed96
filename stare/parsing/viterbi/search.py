"""Viterbi (best single derivation) parsing of a whole observation sequence.

This is the max-product variant of Stolcke's (1995) probabilistic Earley
parser (his section 4.7, Viterbi parses) with the soft-input scanning of
Ivanov & Bobick (2000): step t reads the likelihood row ``L[t]`` over the
alphabet, scanning terminal ``a`` multiplies by ``L[t, a]`` and scanning the
wildcard ``SKIP`` by ``max_a L[t, a] / len(alphabet)`` (the wildcard stands for
the terminal that explains the step best).

How it works.

* States are dotted rules with an origin, hashed per column in a dict keyed by
  one integer ``origin * n_items + item``; advancing the dot is ``key + 1``.
  Each state carries its Viterbi inner score (gamma, the best derivation of the
  part before the dot) and its Viterbi forward score (alpha, the best
  derivation prefix from ``S`` reaching it, used only for the beam). Scores are
  natural logs, so 10,000-step inputs never underflow.
* Prediction uses the max-product left-corner closure ``R_L`` (best chain of
  leftmost expansions ``Z => Y ...``), so left recursion is handled in one
  step. Unit rules ``X -> Y`` are never predicted as states; completion
  instead uses the max-product unit closure ``R_U`` (best chain of unit rules
  ``Z =>* Y``), so unit cycles are exact: probabilities are at most 1, hence
  the best chain never goes round a cycle. Both closures are computed once
  per grammar object and shared by later parses (max-plus Floyd-Warshall
  for small grammars, Dijkstra for large ones: `stare.grammar.closures`).
* Without epsilon rules a completed state only completes states of strictly
  smaller origin, so each column's completions run in decreasing origin order
  and every completed state is final when it is used.
* Back-pointers record, for each state made by completion, the column where
  the completed child starts and the child's key; scanned states need none.
  The tree is rebuilt iteratively (no recursion limit), unit chains are
  re-expanded from the closure's next-hop table.

Exactness: with ``prune=0`` and no ``max_states`` the result is the exact
best derivation (the tests compare it with a CKY-style max-product DP to
1e-9 relative on random grammars with left recursion, unit cycles and SKIP).

Beam. ``prune`` drops every state, and every single completion step, whose
forward score is below ``prune`` times the best forward score of its column
(the best is always a scanned state, so it is known before completion).
Everything dropped lies on derivations whose prefix is already ``1/prune``
times less likely than the best prefix, so the result is a valid derivation
and a lower bound on the exact one; on the tests' activity grammar the
default 1e-12 finds the exact optimum. ``max_states`` additionally keeps
only the best states of each column (by forward score).

Speed (pure Python, measured as CPU time on a loaded 2-core machine). A
20-nonterminal, 48-rule activity grammar with 10 SKIP rules on noisy soft
input over 12 terminals: 1000 steps in 1.2-1.3 s with ``prune=1e-12`` (0.5 s
at 1e-6, 0.16 s at 1e-3, all with the same optimum); exact parsing of the same
input (``prune=0``) takes minutes because every origin stays open. Time is
linear in the input length (10,000 steps: 13 s at 1e-12). A random, highly
ambiguous 20-nonterminal grammar: about 2.5 s per 1000 steps. Memory grows
with the steps times the live states per column (about 150 kB per step on
the activity grammar at 1e-12, half that at 1e-6). Right-recursive chains
(``S -> SKIP S``, ``S -> A S``) would keep every origin open and cost O(n^2);
their deterministic links are crossed in one jump instead
(`stare.parsing.viterbi.leo`, Leo's items), so they cost O(n).
The cyclic garbage collector is paused during the chart (it allocates many
small objects and no cycles) and restored afterwards.

Layout: the result types are in `stare.parsing.viterbi.tree`, the per-grammar tables
and closures in `stare.parsing.viterbi.tables`, the chart and tree rebuilding in
`stare.parsing.viterbi.chart`; this module checks the inputs and runs them in order.
"""

from __future__ import annotations

import gc
import math
from collections.abc import Sequence

import numpy as np

from stare.grammar.compiled import check_alphabet
from stare.grammar.model import SKIP, Grammar
from stare.parsing.viterbi.chart import _build_tree, _chart
from stare.parsing.viterbi.tables import NEG_INF, tables_for
from stare.parsing.viterbi.tree import ParseTree, ViterbiResult

__all__ = ["ParseTree", "ViterbiResult", "viterbi_parse"]


def _check_inputs(
    grammar: Grammar, alphabet: Sequence[str], L
) -> tuple[tuple[str, ...], np.ndarray]:
    alphabet = check_alphabet(grammar, alphabet)
    obs = np.asarray(L, dtype=float)
    if obs.size == 0:
        obs = obs.reshape(0, len(alphabet))
    if obs.ndim != 2 or obs.shape[1] != len(alphabet):
        raise ValueError(
            f"the observation matrix must have shape (n_steps, {len(alphabet)}), got {obs.shape}")
    if not np.all(np.isfinite(obs)) or np.any(obs < 0):
        raise ValueError("likelihoods must be finite and non-negative")
    return alphabet, obs


def viterbi_parse(
    grammar: Grammar,
    alphabet: Sequence[str],
    L,
    *,
    prune: float = 1e-12,
    max_states: int | None = None,
) -> ViterbiResult:
    """The best derivation of the whole observation matrix ``L`` as one sentence.

    Parameters
    ----------
    grammar:
        Start symbol ``S``, no epsilon rules.
    alphabet:
        Terminal names in the column order of ``L``; must contain every
        terminal of the grammar.
    L:
        ``(n_steps, len(alphabet))`` non-negative likelihoods; a missing
        observation is a row of ones.
    prune:
        Beam: drop states whose Viterbi forward score is below ``prune`` times
        the best in their column. 0 parses exactly.
    max_states:
        If given, keep at most this many incomplete states per column (the
        ones with the best forward scores).

    Exact (for ``prune=0`` and no cap): the result equals the best derivation
    over all strings and derivations. An empty input has no derivation
    (there are no epsilon rules): ``log_probability == -inf``, ``tree is None``.
    """
    alphabet, obs = _check_inputs(grammar, alphabet, L)
    if not prune >= 0:
        raise ValueError(f"prune must be >= 0, got {prune}")
    if max_states is not None and max_states < 1:
        raise ValueError(f"max_states must be at least 1, got {max_states}")
    n = obs.shape[0]
    if n == 0:
        return ViterbiResult(NEG_INF, None, (), ())
    tab, renames = tables_for(grammar, alphabet)
    with np.errstate(divide="ignore"):
        log_l = np.log(obs)
        log_skip = np.log(obs.max(axis=1)) - math.log(len(alphabet))
    log_prune = math.log(prune) if prune > 0 else NEG_INF
    # The parse allocates millions of small objects and no reference cycles;
    # the cyclic collector would only rescan them, so it is paused meanwhile.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        bps, links, score = _chart(tab, log_l.tolist(), log_skip.tolist(), log_prune,
                                   max_states)
    finally:
        if gc_was_enabled:
            gc.enable()
    if score == NEG_INF:
        return ViterbiResult(NEG_INF, None, (), ())
    tree = _build_tree(tab, bps, links, n, obs, alphabet, renames)
    symbols: list[str] = []
    skipped: list[bool] = []
    stack = [tree]
    while stack:
        node = stack.pop()
        if node.symbol == SKIP:
            symbols.append(node.children[0].symbol)
            skipped.append(True)
        elif not node.children:
            symbols.append(node.symbol)
            skipped.append(False)
        else:
            stack.extend(reversed(node.children))
    return ViterbiResult(score, tree, tuple(symbols), tuple(skipped))
