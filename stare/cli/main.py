"""The ``stare`` command: a small dispatcher over subcommands.

Each subcommand lives in its own module and registers here as
``name -> (add_arguments, run)``: ``add_arguments(parser)`` adds its options
to an `argparse.ArgumentParser`, ``run(args) -> int`` does the work and
returns the exit status. The first line of ``run``'s docstring is the
subcommand's one-line help. Exit status 2 means bad usage or bad input.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

from stare.cli import (
    bench,
    discover,
    durations,
    evaluate,
    experiment,
    induce,
    network,
    parse,
    persons,
    quantize,
    recording,
    replay,
    run,
    synth,
    track,
    train,
    view,
)

Subcommand = tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]

SUBCOMMANDS: dict[str, Subcommand] = {
    "parse": (parse.add_arguments, parse.run),
    "bench": (bench.add_arguments, bench.run),
    "router": (network.add_router_arguments, network.run_router),
    "status": (network.add_status_arguments, network.run_status),
    "eval": (evaluate.add_arguments, evaluate.run),
    "service": (run.add_service_arguments, run.run_service),
    "run": (run.add_run_arguments, run.run_pipeline),
    "recording": (recording.add_arguments, recording.run),
    "synth": (synth.add_arguments, synth.run),
    "replay": (replay.add_arguments, replay.run),
    "view": (view.add_arguments, view.run),
    "train-detector": (train.add_arguments, train.run),
    "train-persons": (persons.add_arguments, persons.run),
    "track-eval": (track.add_arguments, track.run),
    "quantize-detector": (quantize.add_arguments, quantize.run),
    "fit-durations": (durations.add_arguments, durations.run),
    "induce": (induce.add_arguments, induce.run),
    "experiment": (experiment.add_arguments, experiment.run),
    "discover": (discover.add_arguments, discover.run),
}


#: Commands whose --help is their service's, which lists every flag (argparse would show
#: only the one positional that forwards them).
FORWARDS_HELP = frozenset({"replay"})


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stare",
        description="SCFG activity parsing and information-theoretic attention.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (add_arguments, handler) in SUBCOMMANDS.items():
        summary = (handler.__doc__ or "").strip().splitlines()[0] if handler.__doc__ else None
        sub = commands.add_parser(name, help=summary, description=summary)
        add_arguments(sub)
        sub.set_defaults(_run=handler)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``stare`` with ``argv`` (default: the command line) and return the exit status."""
    parser = build_parser()
    words = list(sys.argv[1:] if argv is None else argv)
    if len(words) > 1 and words[0] in FORWARDS_HELP and {"-h", "--help"} & set(words[1:]):
        return int(SUBCOMMANDS[words[0]][1](argparse.Namespace(args=words[1:])))
    try:
        args = parser.parse_args(words)
    except SystemExit as stop:  # argparse's usage errors (status 2) and --help (status 0)
        return int(stop.code or 0)
    try:
        return int(args._run(args))
    except BrokenPipeError:  # e.g. `stare parse ... | head`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
