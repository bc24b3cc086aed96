"""The thesis's experiments that are not runs of the attention loop on clips: each module
builds its scene, runs it and returns plain results; `stare experiment NAME` (stare.cli)
prints and plots them.

Modules: `colour_windows` (chapter 6's synthetic colour windows, Figs. 6.1 and 6.2).

May import: `stare.attention`, `stare.belief`, `stare.parsing`, `stare.grammar`, numpy and
scipy; never the services, the loop's wire messages or the CLI.
"""
