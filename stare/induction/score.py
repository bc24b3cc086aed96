"""The Bayesian / MDL description length -log P(M) - log P(D|M) (eqs. 4.6-4.10).

P(M) = P(M_S) P(M_theta | M_S). The structure prior draws each rule's length from a
Poisson distribution (mean 3, the average production length) and each of its symbols
uniformly from the nonterminals and the alphabet (Stolcke & Omohundro's encoding); the
parameter prior is, per nonterminal with n rules, a symmetric Dirichlet density with
alpha_i = 1/n (so the alphas sum to 1) at the rule probabilities. P(D|M) is the product
over demonstrations of the soft-input Viterbi parse's probability (or, optionally, the
full likelihood summed over all derivations, or each demonstration's probability scaled
to P^(1/T), `scaled_weights`). All in nats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.special import gammaln

from stare.grammar.model import Grammar
from stare.induction.demos import Demonstration, span_probability
from stare.induction.rules import CountedGrammar
from stare.parsing.earley import EarleyParser
from stare.parsing.viterbi.search import ParseTree, viterbi_parse

LIKELIHOODS = ("viterbi", "inside")
PRUNE = 1e-6


def structure_length(grammar: CountedGrammar, n_terminals: int, mean: float = 3.0) -> float:
    """-log P(M_S): per rule -log Poisson(|rhs|; mean) + |rhs| log(|N| + |alphabet|)."""
    choices = math.log(len(grammar.nonterminals) + n_terminals)
    log_mean = math.log(mean)
    # -log Poisson(k; m) = m - k log m + log k!
    return float(sum(mean - len(rhs) * log_mean + math.lgamma(len(rhs) + 1) + len(rhs) * choices
                     for _, rhs, _ in grammar.rules))


def parameter_length(grammar: CountedGrammar) -> float:
    """-log P(M_theta | M_S): the symmetric Dirichlet (alpha_i = 1/n) density per nonterminal.

    A nonterminal with one rule has no free parameter and costs nothing.
    """
    probs = grammar.probabilities()
    by_lhs: dict[str, list[float]] = {}
    for (lhs, _), p in probs.items():
        by_lhs.setdefault(lhs, []).append(p)
    total = 0.0
    for thetas in by_lhs.values():
        n = len(thetas)
        if n < 2:
            continue
        alpha = 1.0 / n
        log_density = (gammaln(1.0) - n * gammaln(alpha)
                       + (alpha - 1.0) * float(np.sum(np.log(thetas))))
        total -= log_density
    return float(total)


def model_length(grammar: CountedGrammar, n_terminals: int, mean: float = 3.0) -> float:
    """-log P(M) = -log P(M_S) - log P(M_theta | M_S)."""
    return structure_length(grammar, n_terminals, mean) + parameter_length(grammar)


def parse_trees(grammar: Grammar, demos: Sequence[Demonstration]) -> list[ParseTree] | None:
    """The Viterbi derivation of each demonstration's rows; None if one has none."""
    trees = []
    for demo in demos:
        result = viterbi_parse(grammar, demo.alphabet, demo.rows, prune=PRUNE)
        if result.tree is None:
            return None
        trees.append(result.tree)
    return trees


def inner_nodes(tree: ParseTree):
    """The rule uses of a derivation: (node, rhs) for every node with children."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if node.children:
            yield node, tuple(c.symbol for c in node.children)
            stack.extend(node.children)


def recount(trees: Sequence[ParseTree], demos: Sequence[Demonstration],
            weights: Sequence[float], weighted: bool) -> CountedGrammar:
    """Rule scores re-estimated from derivations: each use of a rule adds the probability
    of the span it covers (eq. 4.3; 1 without uncertainty weighting), times the
    demonstration's multiplicity ``weights``."""
    rules = []
    for tree, demo, w in zip(trees, demos, weights, strict=True):
        for node, rhs in inner_nodes(tree):
            p = span_probability(demo.confidences[node.start:node.end]) if weighted else 1.0
            rules.append((node.symbol, rhs, w * p))
    return CountedGrammar.of(r for r in rules if r[2] > 0)


def tree_log_probability(tree: ParseTree, demo: Demonstration,
                         probs: dict[tuple[str, tuple[str, ...]], float]) -> float:
    """log of a derivation's probability under ``probs`` times its leaves' likelihoods."""
    index = {a: i for i, a in enumerate(demo.alphabet)}
    total = 0.0
    for node, rhs in inner_nodes(tree):
        p = probs.get((node.symbol, rhs), 0.0)
        if p <= 0.0:
            return -math.inf
        total += math.log(p)
        for child in node.children:
            if not child.children:
                lik = float(demo.rows[child.start, index[child.symbol]])
                if lik <= 0.0:
                    return -math.inf
                total += math.log(lik)
    return total


def data_length(grammar: Grammar, demos: Sequence[Demonstration],
                weights: Sequence[float] | None = None, likelihood: str = "viterbi",
                scaled: bool = False) -> float:
    """-log P(D|M): the Viterbi parse (or ``"inside"``: all derivations) of each
    demonstration, times its multiplicity. inf when one cannot be parsed.

    ``scaled``: each demonstration's -log P divided by its length T, i.e. -log of the
    uncertain-input parser's scaled probability P^(1/T) (section 4.2.2's 1/l scaling;
    `scaled_weights`)."""
    if likelihood not in LIKELIHOODS:
        raise ValueError(f"likelihood must be one of {', '.join(LIKELIHOODS)}, got {likelihood!r}")
    weights = [1.0] * len(demos) if weights is None else weights
    if scaled:
        weights = scaled_weights(demos, weights)
    total = 0.0
    for demo, w in zip(demos, weights, strict=True):
        if likelihood == "viterbi":
            log_p = viterbi_parse(grammar, demo.alphabet, demo.rows).log_probability
        else:
            parser = EarleyParser(grammar, demo.alphabet, keep_history=False)
            for row in demo.rows:
                parser.step(row)
            log_p = parser.sentence_log_likelihood()
        if log_p == -math.inf:
            return math.inf
        total -= w * log_p
    return total


def scaled_weights(demos: Sequence[Demonstration], weights: Sequence[float]) -> list[float]:
    """Multiplicities divided by the demonstrations' lengths: with them the data term is
    the sum over demonstrations of -(1/T) log P(demonstration | M), the per-symbol
    (geometric-mean) probability that Ivanov & Bobick's parser reports as the scaled
    probability. Why (docs/induction-experiments.md, "the scaled data term"): the thesis scales
    likelihoods by 1/l (section 4.2.2) and observes that -log P(M) changes much more
    than -log P(D|M) during its search (section 5.2.2), which a sum of whole-sequence
    log probabilities contradicts on the Hanoi demonstrations."""
    return [w / len(d) for d, w in zip(demos, weights, strict=True)]


def description_length(grammar: CountedGrammar, demos: Sequence[Demonstration],
                       mean: float = 3.0, likelihood: str = "viterbi",
                       scaled: bool = False) -> tuple[float, float]:
    """(-log P(M), -log P(D|M)) of a grammar on demonstrations."""
    n_terminals = len(demos[0].alphabet)
    return (model_length(grammar, n_terminals, mean),
            data_length(grammar.to_grammar(), demos, likelihood=likelihood, scaled=scaled))
