"""What the learnt grammars are compared with, and how a grammar corrects a demonstration.

`METHODS` names the two searches: ``proposed`` (uncertainty-weighted counts, soft-input
likelihood) and ``base`` (Stolcke & Omohundro's merging: plain counts on the reported
symbols). ``pure imitation`` learns nothing and repeats the detector's top symbols.
"""

from __future__ import annotations

from stare.grammar.model import Grammar
from stare.induction.demos import Demonstration
from stare.induction.search import BASE, THESIS, THESIS_BASE, Settings
from stare.parsing.viterbi.search import viterbi_parse

METHODS: dict[str, Settings] = {"proposed": Settings(), "base": BASE}
#: The two methods with the thesis's settings (top symbol at its confidence for the
#: proposed one, scaled data term, every substring of 2-5 symbols seen twice).
THESIS_METHODS: dict[str, Settings] = {"proposed": THESIS, "base": THESIS_BASE}


def pure_imitation(demo: Demonstration) -> tuple[str, ...]:
    """The detector's top symbol at each step."""
    return demo.symbols


def corrected(grammar: Grammar, demo: Demonstration) -> tuple[str, ...]:
    """The symbols of the best derivation of the demonstration's soft rows (the Viterbi
    correction); empty when the grammar cannot derive them."""
    return viterbi_parse(grammar, demo.alphabet, demo.rows).symbols
