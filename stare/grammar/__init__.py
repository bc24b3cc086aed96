"""Activity grammars: the SCFG model, the ``.scfg`` reader and its checks, compilation
for one alphabet, the closed-form blocks and learnt action durations.

Modules: `model` (rules, grammars), `reader` (``.scfg`` files; `lines` and `checks` are
its two stages), `compiled` (index arrays for the parser), `closures` (the parsers'
chain closures, dense or by components, with the size limits), `blocks` (closed forms of the
``X -> X X | leaf`` idiom), `durations` (learnt action durations).

May import: numpy and scipy only; nothing else of stare.
"""
