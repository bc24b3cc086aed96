"""Per-grammar preparation for `stare.parsing.viterbi.search`: items, max-product closures,
left-linear blocks.

Everything here depends on the grammar and alphabet only, not on the input, and is
computed once per parse before the chart (`stare.parsing.viterbi.chart`) runs.
"""

from __future__ import annotations

import math

from stare.grammar.compiled import find_blocks
from stare.grammar.model import SKIP_ALIASES, Grammar, GrammarError, Rule, is_nonterminal

__all__ = ["NEG_INF", "left_linear_blocks"]

NEG_INF = float("-inf")

# What follows the dot of an item.
_END, _TERM, _WILD, _NONTERM = 0, 1, 2, 3


class _Tables:
    """Per-grammar item arrays and max-product closures (log space)."""

    def __init__(self, grammar: Grammar, alphabet: tuple[str, ...]):
        names = list(grammar.nonterminals)
        for rule in grammar.rules:
            for sym in rule.rhs:
                if is_nonterminal(sym) and sym not in names:
                    names.append(sym)  # used but never defined: derives nothing
        if grammar.start not in names:
            names.insert(0, grammar.start)
        self.names = names
        nt = {x: i for i, x in enumerate(names)}
        term = {a: i for i, a in enumerate(alphabet)}
        n_nt = len(names)
        start_lhs = n_nt  # the augmented rule "<start> -> S" has its own lhs slot

        # Items. Item 0/1 are "<start> -> . S" and "<start> -> S .".
        kind = [_NONTERM, _END]
        sym = [nt[grammar.start], -1]
        lhs = [start_lhs, start_lhs]
        self.rules_of: list[list[tuple[int, float]]] = [[] for _ in range(n_nt)]
        unit = [[NEG_INF] * n_nt for _ in range(n_nt)]
        corner = [[NEG_INF] * n_nt for _ in range(n_nt)]
        for rule in grammar.rules:
            if not rule.prob > 0.0:
                continue
            lp = math.log(rule.prob)
            x = nt[rule.lhs]
            head = rule.rhs[0]
            if is_nonterminal(head):
                corner[x][nt[head]] = max(corner[x][nt[head]], lp)
                if len(rule.rhs) == 1:
                    unit[x][nt[head]] = max(unit[x][nt[head]], lp)
                    continue  # unit rules act only through R_U and R_L
            item = len(kind)
            self.rules_of[x].append((item, lp))
            for s in rule.rhs:
                if s in SKIP_ALIASES:
                    kind.append(_WILD)
                    sym.append(-1)
                elif is_nonterminal(s):
                    kind.append(_NONTERM)
                    sym.append(nt[s])
                else:
                    if s not in term:
                        raise GrammarError(
                            f"symbol {s!r} of grammar {grammar.name!r} is not in the alphabet "
                            f"({', '.join(alphabet)})", grammar.source, rule.line, rule.column)
                    kind.append(_TERM)
                    sym.append(term[s])
                lhs.append(x)
            kind.append(_END)
            sym.append(-1)
            lhs.append(x)
        self.kind, self.sym, self.lhs = kind, sym, lhs
        self.n_items = len(kind)
        self.start_item = 0
        # For each item: does advancing its dot complete the rule?
        self.completes = [i + 1 < len(kind) and kind[i + 1] == _END for i in range(len(kind))]

        ru, hop = _max_closure(unit)
        rl, _ = _max_closure(corner)
        self.unit_hop = hop
        # unit_up[Y] = [(Z, log R_U(Z, Y))]: parents waiting for Z accept a complete Y.
        self.unit_up: list[list[tuple[int, float]]] = [[] for _ in range(n_nt + 1)]
        for z in range(n_nt):
            for y in range(n_nt):
                if ru[z][y] > NEG_INF:
                    self.unit_up[y].append((z, ru[z][y]))
        # predict[Z] = [(Y, log R_L(Z, Y))] for Y with rules to predict.
        self.predict: list[list[tuple[int, float]]] = [
            [(y, rl[z][y]) for y in range(n_nt) if rl[z][y] > NEG_INF and self.rules_of[y]]
            for z in range(n_nt)
        ]


def _max_closure(weights: list[list[float]]):
    """Max-plus reflexive-transitive closure and first-hop table (Floyd-Warshall).

    All weights are log probabilities (<= 0), so there are no positive cycles
    and the best paths are simple; ``hop[z][y]`` is the node after ``z`` on
    the best path to ``y``.
    """
    n = len(weights)
    dist = [row[:] for row in weights]
    hop = [[y if dist[z][y] > NEG_INF else -1 for y in range(n)] for z in range(n)]
    for z in range(n):
        if dist[z][z] < 0.0:
            dist[z][z] = 0.0
            hop[z][z] = z
    for k in range(n):
        dk = dist[k]
        for z in range(n):
            dzk = dist[z][k]
            if dzk == NEG_INF:
                continue
            dz, hz = dist[z], hop[z]
            for y in range(n):
                s = dzk + dk[y]
                if s > dz[y]:
                    dz[y] = s
                    hz[y] = hz[k]
    return dist, hop


def left_linear_blocks(grammar: Grammar) -> tuple[Grammar, dict[str, str]]:
    """The grammar with every block ``X -> X X [p] | leaves`` made left-linear.

    Every binary tree over the same m leaves of a block has the probability
    p^(m-1) times its leaves, so the best one may as well be left-branching:
    ``X -> X X1 [p]``, with ``X1 -> leaf`` one leaf of X. Parsed literally, a
    block keeps a state per split point; left-linear it keeps one. Returns
    the new grammar and the renaming that maps X1 back to X in parse trees
    (which are then derivations of the original grammar).
    """
    blocks = find_blocks(grammar)
    if not blocks:
        return grammar, {}
    taken = set(grammar.nonterminals)
    renames: dict[str, str] = {}
    rules: list[Rule] = []
    for rule in grammar.rules:
        if rule.lhs in blocks and rule.rhs == (rule.lhs, rule.lhs):
            leaf = rule.lhs + "_LEAF"
            while leaf in taken:
                leaf += "_"
            taken.add(leaf)
            renames[leaf] = rule.lhs
            rules.append(Rule(rule.lhs, (rule.lhs, leaf), rule.prob, rule.line, rule.column))
            rules.extend(Rule(leaf, (sym,), q, rule.line, rule.column)
                         for sym, q in blocks[rule.lhs][1])
        else:
            rules.append(rule)
    return Grammar(grammar.name, tuple(rules), grammar.source, grammar.start), renames
