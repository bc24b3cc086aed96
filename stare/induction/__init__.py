"""Learning task grammars from noisy demonstrations (the thesis's chapter 4).

`demos` holds the demonstrations (soft detector rows plus the reported symbol and its
confidence per step), `rules` the grammar under construction (counts per rule) and the
Substitute and Merge operators, `candidates` the uncertainty-weighted substring table,
`score` the Bayesian / MDL description length, `search` the beam search and
`baselines` pure imitation. Experiments are in `stare.induction.experiments`.
"""
