"""Viterbi (best single derivation) parsing of a whole observation sequence.

Modules: `search` (``viterbi_parse``), `chart` (the max-product chart and the tree
rebuild), `tables` (per-grammar items, closures and left-linear blocks, cached per
grammar), `tree` (results).

May import: `stare.grammar`.
"""
