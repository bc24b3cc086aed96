"""Discovering the action symbols themselves (the thesis's chapter 5).

`clustering` builds the candidate symbol systems psi_1..psi_K from unlabelled segment
vectors (Ward linkage, the inconsistency coefficient; eqs. 5.1-5.3), `symbols` holds a
system's symbol set (the cluster means), its soft labels of segments and its file
format, `pareto` the Pareto filter and the votes (eqs. 5.6-5.7), `select` runs the
grammar learner of `stare.induction` on every system and ranks them, and `hanoi` /
`segments` make and read the segment data of the experiments. For video, `motion` and
`statistics` describe a tracked person's steps, and `runs` joins consecutive steps into
segments.
"""
