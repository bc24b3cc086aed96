"""``stare replay``: publish a recording back onto Zenoh (`stare.services.replay`).

::

    stare replay FILE.mcap [NEXT.mcap ...] [--keys KEY_EXPR ...]
                 [--speed X | --speed max | --lockstep] [--parser-shards N]
                 [--connect ENDPOINT] [--camera CAM] [--wait-for SERVICE ...]

The files come first; every flag after them is a setting of the replay service
(``stare replay FILE --help`` lists them). By default the tracks, previews and frames are
replayed at the recorded pace while the rest of the loop runs live. It prints how many
messages were sent and dropped; exit status 0 when nothing was dropped, 1 when something
was (or a file was damaged), 2 for bad settings. zenoh is imported only when it runs.
"""

from __future__ import annotations

import argparse
import sys

PROG = "stare replay"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("args", nargs=argparse.REMAINDER, metavar="FILE.mcap ... [FLAGS]",
                        help="the recording(s), then the replay's settings "
                             "(stare replay FILE --help)")


def split(args: list[str]) -> tuple[list[str], list[str]]:
    """(files, flags): the leading arguments that are not flags, and the rest."""
    files: list[str] = []
    for i, arg in enumerate(args):
        if arg.startswith("-"):
            return files, args[i:]
        files.append(arg)
    return files, []


def run(args: argparse.Namespace) -> int:
    """Replay a recording onto Zenoh (timed, --speed max, or --lockstep with the loop)."""
    from stare.services.replay import ReplayConfig, main
    from stare.services.runtime.config import ConfigError, load_config

    files, flags = split(list(args.args))
    if not files and not any(f in ("-h", "--help", "--recording") for f in flags):
        print(f"{PROG}: error: give the recording: {PROG} FILE.mcap [FLAGS]", file=sys.stderr)
        return 2
    argv = [a for f in files for a in ("--recording", f)] + flags
    try:
        config = load_config(ReplayConfig, argv, prog=PROG)
    except ConfigError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as stop:  # --help
        return int(stop.code or 0)
    return int(main(config))
