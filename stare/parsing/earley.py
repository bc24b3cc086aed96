"""Incremental probabilistic Earley parsing on soft detector output.

This is Stolcke's (1995) probabilistic Earley parser with the soft-input
scanning of Ivanov & Bobick (2000): every step reads a likelihood vector over
the alphabet instead of one symbol. States carry forward (alpha) and inner
(gamma) probabilities; left-corner and unit-production chains of any length
are summed in closed form through R_L = (I - P_L)^-1 and R_U = (I - P_U)^-1,
so left recursion (``X -> X X``) and unit cycles are exact.

How a column is held (stare.parsing.chart, stare.parsing.store). The states
of one column are parallel arrays (origin position, dotted rule, alpha, gamma); states waiting for a
nonterminal are also appended to a chart-wide *store*, kept for as long as
their origin can still be completed. A step is then a handful of array
operations: scanning is one multiply, prediction one matrix product with
R_L, and completion one gather over the store rows of the columns that
received complete states (the store is sorted by column and awaited
nonterminal, so the gather finds exactly the states a completion advances).
Completions that end at the same step and complete further states
(``X_k -> ... Y.`` done, so column k's states waiting for X advance) are
pushed through in rounds over all positions at once; the number of rounds is
the depth of such chains, not their count.

Right recursion (stare.parsing.leo). In ``S -> A S | A`` every step completes
one S per earlier origin, one link of a chain each. Leo's (1991) items,
carried over to forward and inner probabilities: where a completion can only
pass on down such a chain, the column records where the chain ends and what
a unit of completion becomes there, so the chain is one jump and the columns
inside it are dropped. A right-recursive parse then costs the same per step
at step 10,000 as at step 100, with the literal chart's numbers.

Merged origins (stare.parsing.classes; opt-in, ``merge_origins=True``). Two
states of one dotted rule whose origins' contexts are proportional (what a
completion does there differs only by a factor) are one state, with summed
forward and rescaled inner probabilities; each column gets the classes of its contexts when it is
finished. In a long stretch of equally plausible boundaries this keeps one
state per dotted rule instead of one per boundary, with the same numbers. It is
off by default: on the loop's short learnt-duration tracks the class work costs
more than it saves (docs/parser.md).

Blocks (stare.grammar.blocks). A nonterminal whose rules are exactly
``X -> X X [p]`` plus single-terminal leaves (the thesis's "an action lasts
one or more steps, any of them noise") is parsed in closed form as a segment
with a Catalan length distribution: one state per open segment instead of
one per split point, with identical probabilities. Without this a run of m
steps costs O(m) states per column and O(m^2) work per step.

Numerics. Each column is divided by its scanned probability mass and the
logs of those scales are summed, so alpha values stay near 1 however long
the input is; all probabilities leave the parser as natural logs.

Pruning (stare.parsing.beam). A state (or open block) is kept when its
forward probability is at least ``prune`` times the largest in its column,
or when it is the most probable state of its dotted rule (block) in the
column: so every structurally different hypothesis keeps its best boundary
and can win again later, however unlikely it is now. With ``max_states`` at
most that many origins are kept per dotted rule (and per block) in each
column. Several origins of one dotted rule are alternative boundaries of
the same hypothesis, so the cap thins boundaries and never drops a
hypothesis outright. ``group_prune`` (off by default) also drops origins
far below their own dotted rule's best. Dropping states only removes derivations, so the
prefix likelihood becomes a lower bound; tests/test_parser_pruning.py and
``stare bench parser --case beam-1k`` measure the error against exact
parsing (docs/parser.md quotes them).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence

import numpy as np

from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import Grammar
from stare.parsing.chart import Chart, advance, initial_chart
from stare.parsing.lengths import log_surv
from stare.parsing.store import append, new_buffer


# Column 0 depends only on the grammar and the beam, so every parser of a grammar starts
# from one shared chart (charts are immutable snapshots, shared the way forks share them);
# a loop opening hundreds of tracks then builds it once per grammar, not once per track.
# It is the first chart of the missing-observation chain below.
def _initial_chart(g: CompiledGrammar, beam: tuple) -> Chart:
    return _missing_chain(g, beam)[0]


# A track nobody has looked at yet reads only missing observations, so its chart after k
# steps depends on k alone: every such track of a grammar and beam walks one shared chain
# (chain[k] = the chart after k missing observations), computed once, however many tracks
# and whenever they started. In a loop with far more tracks than observations per step
# most tracks are such tracks. The chain is cut at _CHAIN_CAP charts to bound its memory
# (later charts share the chain's buffers, so a chart costs its own column's arrays only).
_CHAIN_CAP = 64
_MISSING: weakref.WeakKeyDictionary[CompiledGrammar, dict[tuple, list[Chart]]] = (
    weakref.WeakKeyDictionary())
# Viterbi parses of all-missing inputs by length, per grammar and beam (the same for every
# never-observed track that ends after n steps); the most recent _VITERBI_CAP lengths.
_VITERBI_CAP = 64
_MISSING_VITERBI: weakref.WeakKeyDictionary[CompiledGrammar, dict[tuple, object]] = (
    weakref.WeakKeyDictionary())


def _missing_chain(g: CompiledGrammar, beam: tuple) -> list[Chart]:
    """The shared chain of grammar ``g`` under ``beam`` = (prune, max_states, group_prune,
    merge_origins)."""
    chains = _MISSING.setdefault(g, {})
    chain = chains.get(beam)
    if chain is None:
        chain = chains[beam] = [initial_chart(g, *beam)]
    return chain


class EarleyParser:
    """Incremental parser of one grammar over a stream of likelihood vectors.

    Parameters
    ----------
    grammar:
        The grammar (start symbol ``S``, no epsilon rules).
    alphabet:
        The detector's terminal names, in the order of the likelihood vectors.
        Every terminal of the grammar must be in it.
    prune:
        Beam: states with forward probability below ``prune`` times the
        column's largest are dropped, unless they are the most probable of
        their dotted rule (or block). 0 parses exactly. Default 1e-12.
    max_states:
        Optional cap: in each column keep at most this many origins (the most
        probable) per dotted rule and per block. None keeps all.
    group_prune:
        Optional bound relative to a hypothesis's own best (`stare.parsing.beam`):
        also drop states below ``group_prune`` times the best of their dotted rule
        (block). 0 (default) is off.
    merge_origins:
        Merge the origins of a dotted rule whose futures are proportional
        (`stare.parsing.classes`): exact, far fewer states on long inputs with
        stretches of equally plausible boundaries, but slower on short ones.
        False (default) is off.
    keep_history:
        Keep the observations so that :meth:`viterbi` can run at the end.

    Examples
    --------
    >>> from stare.grammar.reader import parse_grammar
    >>> g = parse_grammar("S -> S S [0.3] | a [0.7]", "ss")
    >>> p = EarleyParser(g, ["a"])
    >>> round(math.exp(p.step([1.0]) + 0), 6), round(math.exp(p.sentence_log_likelihood()), 6)
    (1.0, 0.7)
    """

    def __init__(
        self,
        grammar: Grammar | CompiledGrammar,
        alphabet: Sequence[str] | None = None,
        *,
        prune: float = 1e-12,
        max_states: int | None = None,
        keep_history: bool = True,
        group_prune: float = 0.0,
        merge_origins: bool = False,
    ):
        if isinstance(grammar, CompiledGrammar):
            if alphabet is not None and tuple(alphabet) != grammar.alphabet:
                raise ValueError("alphabet differs from the compiled grammar's alphabet")
            self._g = grammar
        else:
            if alphabet is None:
                raise ValueError("give the alphabet (the detector's terminal names)")
            self._g = CompiledGrammar(grammar, alphabet)
        if not (0.0 <= prune < 1.0) or not math.isfinite(prune):
            raise ValueError(f"prune must be in [0, 1), got {prune!r}")
        if max_states is not None and max_states < 1:
            raise ValueError(f"max_states must be a positive integer, got {max_states!r}")
        if not (0.0 <= group_prune < 1.0) or not math.isfinite(group_prune):
            raise ValueError(f"group_prune must be in [0, 1), got {group_prune!r}")
        self.prune = float(prune)
        self.max_states = max_states
        if not isinstance(merge_origins, (bool, np.bool_)):
            raise ValueError(f"merge_origins must be True or False, got {merge_origins!r}")
        self.group_prune = float(group_prune)
        self.merge_origins = bool(merge_origins)
        self._beam = (self.prune, self.max_states, self.group_prune, self.merge_origins)
        self.keep_history = keep_history
        # The observations as rows of a buffer shared with forks (stare.parsing.store):
        # 8 bytes per terminal and step, and a fork copies nothing.
        self._history = new_buffer(np.zeros(0), self._g.n_terminals, float)
        self._n_history = 0
        self._chart = _initial_chart(self._g, self._beam)
        # Steps taken so far while every one was a missing observation (None after the
        # first real one): the chart is then _missing_chain()[_n_missing] while that exists.
        self._n_missing: int | None = 0

    # ------------------------------------------------------------------ API
    @property
    def grammar(self) -> Grammar:
        return self._g.grammar

    @property
    def alphabet(self) -> tuple[str, ...]:
        return self._g.alphabet

    @property
    def compiled(self) -> CompiledGrammar:
        return self._g

    @property
    def n_steps(self) -> int:
        return self._chart.steps

    @property
    def n_states(self) -> int:
        """States in the current column (waiting for a terminal or a nonterminal)."""
        return self._chart.n_states

    @property
    def n_live_origins(self) -> int:
        return self._chart.n_live

    @property
    def prefix_log_likelihood(self) -> float:
        """log P(observations so far are a prefix of a sentence); 0 before any step."""
        return self._chart.log_total

    def step(self, likelihoods: Sequence[float] | np.ndarray | None) -> float:
        """Read one observation and return the new prefix log-likelihood.

        ``likelihoods[a]`` is the likelihood of terminal ``alphabet[a]`` (any
        non-negative scale); ``None`` is a missing observation (all ones): it
        only says the string goes on, so the prefix log-likelihood drops by
        -log(1 - P(end here)).
        Once the input has become impossible (every derivation has
        likelihood 0) the prefix log-likelihood stays ``-inf``.
        """
        lik = self._check(likelihoods)
        if self.keep_history:
            self._history = append(self._history, self._n_history, lik.reshape(1, -1))
            self._n_history += 1
        k = self._n_missing
        if likelihoods is None and k is not None:
            self._n_missing = k + 1
            if k < _CHAIN_CAP:
                chain = _missing_chain(self._g, self._beam)
                if k + 1 == len(chain):
                    chain.append(advance(self._g, chain[k], lik, *self._beam))
                self._chart = chain[k + 1]
                return self._chart.log_total
        else:
            self._n_missing = None
        self._chart = advance(self._g, self._chart, lik, *self._beam)
        return self._chart.log_total

    def state_key(self) -> tuple:
        """Equal for two parsers whose futures are the same: the same chart and the same
        observations so far (charts and buffers compare by identity, and the key holds
        them, so it stays valid after the parsers move on). Two such parsers stepped alike
        stay alike, so one can be stepped and the other given a `fork` of it
        (`stare.belief.shared`)."""
        if not self.keep_history or self._n_missing == self._n_history:
            history: object = None  # no rows, or every row a missing observation's ones
        else:
            history = self._history  # its rows below _n_history never change (store.py)
        return (id(self._g), self._beam, self.keep_history, self._chart, history,
                self._n_history)

    def next_symbol_distribution(self) -> tuple[np.ndarray, float]:
        """P(next terminal = a | observations), over the alphabet, and P(the string ends here).

        The two parts sum to 1. The wildcard spreads its mass evenly over the
        alphabet. After an impossible input both are zero.
        """
        c = self._chart
        total = float(c.next_mass.sum()) + c.end
        if total <= 0.0 or not math.isfinite(c.log_scale):
            return np.zeros(self._g.n_terminals), 0.0
        return c.next_mass / total, c.end / total

    @property
    def max_forward_log_probability(self) -> float:
        """log of the largest forward probability among the current column's hypotheses: the
        states waiting for the next terminal, the open blocks (before their next leaf) and
        the completed start symbol (the string ends here). The thesis's "maximum forward
        probability at the prediction step" (section 6.2). -inf after an impossible input."""
        c = self._chart
        if not math.isfinite(c.log_scale):
            return -math.inf
        best = max(float(c.t_a.max()) if len(c.t_a) else 0.0, float(c.end))
        if len(c.b_b):
            blocks = c.b_la + log_surv(self._g, c.b_b, c.b_m) + c.b_lp
            best = max(best, float(np.exp(blocks.max())))
        return c.log_total + math.log(best) if best > 0.0 else -math.inf

    def sentence_log_likelihood(self) -> float:
        """log P(the observations so far are a whole sentence)."""
        c = self._chart
        if c.end <= 0.0 or not math.isfinite(c.log_scale):
            return -math.inf
        return c.log_total + math.log(c.end)

    def fork(self) -> EarleyParser:
        """A copy that can be stepped without touching this parser (O(1): charts are shared)."""
        other = object.__new__(EarleyParser)
        other.__dict__.update(self.__dict__)
        return other

    def viterbi(self):
        """The best derivation of the observations so far as a whole sentence.

        Returns a :class:`stare.parsing.viterbi.search.ViterbiResult` (log probability, parse
        tree, corrected terminal per step). Needs ``keep_history=True``.
        """
        if not self.keep_history:
            raise RuntimeError("viterbi() needs the observations: create the parser with "
                               "keep_history=True")
        from stare.parsing.viterbi.search import viterbi_parse

        n = self._n_history
        missing = self._n_missing == n
        if missing:
            cache = _MISSING_VITERBI.setdefault(self._g, {})
            key = (self.prune, self.max_states, n)
            if key in cache:
                return cache[key]
        obs = self._history.data[:n].copy()
        result = viterbi_parse(self._g.grammar, self._g.alphabet, obs,
                               prune=self.prune, max_states=self.max_states)
        if missing:
            if len(cache) >= _VITERBI_CAP:
                del cache[next(iter(cache))]
            cache[key] = result
        return result

    # ------------------------------------------------------------ internals
    def _check(self, likelihoods) -> np.ndarray:
        n = self._g.n_terminals
        if likelihoods is None:
            return np.ones(n)
        lik = np.asarray(likelihoods, dtype=float)
        if lik.shape != (n,):
            raise ValueError(
                f"expected {n} likelihoods (one per terminal: {', '.join(self._g.alphabet)}), "
                f"got shape {lik.shape}")
        # 0 <= v < inf fails on NaN too; a detector's few symbols are checked faster as
        # Python floats than by numpy calls, which count on small charts (parsing.small).
        if n <= 16:
            ok = all(0.0 <= v < math.inf for v in lik.tolist())
        else:
            ok = bool(lik.min() >= 0.0 and lik.max() < math.inf)
        if not ok:
            raise ValueError(f"likelihoods must be finite and non-negative, got {lik.tolist()}")
        return lik

