"""``stare experiment NAME``: one of the thesis's experiments, run and reported.

::

    stare experiment colour-windows [--seeds 10] [--out OUT] ...   (chapter 6, Figs. 6.1-6.2)
    stare experiment balls|hanoi|pruning|speed [--seed 0] [--out OUT] ...  (chapter 4)
    stare experiment virat-grammars [--test-clips 4] ...  (learnt against shipped grammars)
    stare experiment attention-scorer [--train-seed 5] ...  (the hazard policy's model)
    stare experiment attention-forecast [--train-seed 5] ...  (the ahead policy's chain)

The experiments are a registry, `EXPERIMENTS`: a name and the module of ``stare.cli``
that runs it, which has ``add_arguments(parser)`` and ``run(args) -> int`` like a
subcommand (the first line of ``run``'s docstring is its help). Adding an experiment is
one line here and its module.
"""

from __future__ import annotations

import argparse
import importlib

#: NAME -> the module that runs ``stare experiment NAME``.
EXPERIMENTS: dict[str, str] = {
    "colour-windows": "stare.cli.colour_windows",
    **dict.fromkeys(("discover-hanoi", "discover-parking"), "stare.cli.discover.experiments"),
    "discover-select": "stare.cli.discover.select",
    **{name: "stare.cli.induction_experiments"
       for name in ("balls", "hanoi", "pruning", "speed")},
    "virat-grammars": "stare.cli.virat_grammars",
    "attention-scorer": "stare.cli.attention_scorer",
    "attention-forecast": "stare.cli.attention_forecast",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    experiments = parser.add_subparsers(dest="experiment", metavar="NAME", required=True)
    for name, module_name in EXPERIMENTS.items():
        module = importlib.import_module(module_name)
        # a module that runs several experiments names each in SUMMARIES
        summary = getattr(module, "SUMMARIES", {}).get(name) or (
            (module.run.__doc__ or "").strip().splitlines() or [None])[0]
        sub = experiments.add_parser(name, help=summary, description=summary)
        module.add_arguments(sub)
        sub.set_defaults(_experiment=module.run)


def run(args: argparse.Namespace) -> int:
    """Run one of the thesis's experiments (colour-windows, ...) and print its figures."""
    return int(args._experiment(args))
