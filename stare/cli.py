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

from . import (
    cli_bench,
    cli_durations,
    cli_eval,
    cli_parse,
    cli_persons,
    cli_recording,
    cli_replay,
    cli_run,
    cli_services,
    cli_synth,
    cli_track,
    cli_train,
    cli_view,
)

Subcommand = tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]

SUBCOMMANDS: dict[str, Subcommand] = {
    "parse": (cli_parse.add_arguments, cli_parse.run),
    "bench": (cli_bench.add_arguments, cli_bench.run),
    "router": (cli_services.add_router_arguments, cli_services.run_router),
    "status": (cli_services.add_status_arguments, cli_services.run_status),
    "eval": (cli_eval.add_arguments, cli_eval.run),
    "service": (cli_run.add_service_arguments, cli_run.run_service),
    "run": (cli_run.add_run_arguments, cli_run.run_pipeline),
    "recording": (cli_recording.add_arguments, cli_recording.run),
    "synth": (cli_synth.add_arguments, cli_synth.run),
    "replay": (cli_replay.add_arguments, cli_replay.run),
    "view": (cli_view.add_arguments, cli_view.run),
    "train-detector": (cli_train.add_arguments, cli_train.run),
    "train-persons": (cli_persons.add_arguments, cli_persons.run),
    "track-eval": (cli_track.add_arguments, cli_track.run),
    "fit-durations": (cli_durations.add_arguments, cli_durations.run),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stare",
        description="SCFG activity parsing and information-theoretic attention.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (add_arguments, run) in SUBCOMMANDS.items():
        summary = (run.__doc__ or "").strip().splitlines()[0] if run.__doc__ else None
        sub = commands.add_parser(name, help=summary, description=summary)
        add_arguments(sub)
        sub.set_defaults(_run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``stare`` with ``argv`` (default: the command line) and return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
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
