"""Parsing soft detector output with a grammar: the incremental Earley parser and its
chart, the Viterbi parse, and observation files.

Modules: `earley` (the incremental parser), `chart` (its array chart), `viterbi` (the
best derivation), `observations` (one person's soft detector output as a file).

May import: `stare.grammar`.
"""
