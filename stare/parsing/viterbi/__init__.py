"""Viterbi (best single derivation) parsing of a whole observation sequence.

Modules: `search` (``viterbi_parse``), `chart` (the max-product chart and the tree
rebuild), `tables` (per-grammar closures and left-linear blocks), `tree` (results).

May import: `stare.grammar`.
"""
