"""Slow, exact reference computations for testing the Earley parsers.

Everything here is a plain dynamic programme over spans of the observation
sequence, written for clarity rather than speed (strings up to length ~8 and
grammars with a handful of nonterminals). None of it shares code with
``stare.parsing.earley`` or ``stare.parsing.viterbi.search``, so agreement is real evidence.

Input model (the same as the library's): ``alphabet`` is a tuple of terminal
names containing every terminal of the grammar, and ``L`` is an
``(n_steps, len(alphabet))`` matrix of non-negative likelihoods. A terminal
string ``x_1..x_n`` weighs ``prod_t L[t, x_t]``; the wildcard ``SKIP`` stands
for any one terminal ``a`` with probability ``1/len(alphabet)``, so a SKIP leaf
at step t weighs ``sum_a L[t, a] / len(alphabet)`` (sum-product) or
``max_a L[t, a] / len(alphabet)`` (max-product).

Same-span dependencies (unit rules ``X -> Y`` for the inside probability,
left corners ``X -> Y ...`` for the prefix probability) are solved exactly as
small linear systems, never by iterating to convergence.
"""

from reference.grammars import g, random_grammar
from reference.inputs import (
    NEG_INF,
    enumerate_strings,
    one_hot,
    random_likelihoods,
    string_weight,
)
from reference.sum_product import brute_inside, brute_prefix, inside, prefix
from reference.viterbi import derivation_log_prob, viterbi_brute, viterbi_brute_full

__all__ = [
    "NEG_INF",
    "brute_inside",
    "brute_prefix",
    "derivation_log_prob",
    "enumerate_strings",
    "g",
    "inside",
    "one_hot",
    "prefix",
    "random_grammar",
    "random_likelihoods",
    "string_weight",
    "viterbi_brute",
    "viterbi_brute_full",
]
