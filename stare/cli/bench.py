"""``stare bench``: run a benchmark and print its figures (a thin wrapper).

::

    stare bench parser [--quick] [--repeat R] [--case NAME ...] [--budget S] [--json OUT]
    stare bench loop [--tracks 10,100,500] [--shards 1,2] [--steps N] [--quick] [--budget S]
                     [--json OUT]
    stare bench soak [--tracks 40] [--minutes 20] [--max-states 64] [--quick] [--json OUT]
    stare bench synth [--quick] [--json OUT]
    stare bench recording [--quick] [--repeat R] [--case tracks|frames] [--json OUT]
    stare bench frontend [--quick] [--repeat R] [--json OUT]
    stare bench detector [--quick] [--repeat R] [--json OUT]
    stare bench accounting [--quick] [--repeat R] [--json OUT]

The benchmarks live in the repository's ``benchmarks`` package (not part of
the installed ``stare`` package), e.g. ``benchmarks/bench_parser.py`` for
``stare bench parser`` and ``benchmarks/bench_loop.py`` for ``stare bench loop`` (the
services over Zenoh on loopback); it is imported from the source tree this ``stare``
runs from. A benchmark prints figures and asserts nothing about speed, so
its exit status is 0 unless the options are bad (status 2).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from types import ModuleType

from stare.cli.args import positive_float, positive_int

PROG = "stare bench"
SUITES = ("parser", "loop", "soak", "synth", "recording", "frontend", "detector",
          "accounting")
ROOT = Path(__file__).resolve().parents[2]


def load_suite(name: str) -> ModuleType:
    """The module ``benchmarks.bench_<name>`` of the source tree holding this package."""
    if name not in SUITES:
        raise ValueError(f"unknown benchmark {name!r}; choose from {', '.join(SUITES)}")
    if not (ROOT / "benchmarks" / f"bench_{name}.py").is_file():
        raise FileNotFoundError(
            f"benchmarks/bench_{name}.py is not in {ROOT}: the benchmarks need a source checkout "
            "(pip install -e .)")
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    return importlib.import_module(f"benchmarks.bench_{name}")


def _track_counts(text: str) -> list[int]:
    counts = [part.strip() for part in text.split(",")]
    if not counts or any(not part for part in counts):
        raise argparse.ArgumentTypeError(f"expected track counts like 10,100,500, got {text!r}")
    return [positive_int(part) for part in counts]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("suite", choices=SUITES, help="which benchmark to run")
    parser.add_argument("--quick", action="store_true",
                        help="1 run per case and shorter inputs (a smoke test)")
    parser.add_argument("--repeat", type=positive_int, default=None, metavar="R",
                        help="timed runs per case; the figures are medians (default 3, "
                             "--quick 1)")
    parser.add_argument("--case", action="append", default=None, metavar="NAME",
                        help="run only this case: a case name or a prefix of one at a '/' "
                             "(e.g. virat-10k, ss/a200, room). Repeatable")
    parser.add_argument("--budget", type=positive_float, default=300.0, metavar="SECONDS",
                        help="seconds per case before its input is cut short (default 300)")
    parser.add_argument("--json", metavar="OUT", default=None,
                        help="also write the figures to OUT as JSON")
    parser.add_argument("--tracks", type=_track_counts, default=None, metavar="N,N,...",
                        help="loop: people at once, one run each (default 10,100,500)")
    parser.add_argument("--shards", type=_track_counts, default=None, metavar="S,S,...",
                        help="loop: parser shard counts, one run each per track count "
                             "(default 1)")
    parser.add_argument("--steps", type=positive_int, default=None, metavar="N",
                        help="loop: steps per run (default 50, 20 for 500+ tracks; "
                             "--quick 10)")
    parser.add_argument("--minutes", type=positive_int, default=None, metavar="M",
                        help="soak: simulated minutes (default 20; --quick 2)")
    parser.add_argument("--max-states", type=positive_int, default=64, metavar="N",
                        help="soak: the parser's --max-states (default 64)")


def run(args: argparse.Namespace) -> int:
    """Run a benchmark and print the figures (not a test: it asserts nothing)."""
    try:
        suite = load_suite(args.suite)
        if args.suite == "soak":
            if args.repeat is not None or args.case is not None or args.steps is not None:
                raise ValueError("--repeat, --case and --steps are not options of the soak")
            if args.tracks is not None and len(args.tracks) != 1:
                raise ValueError("the soak takes one --tracks count")
            suite.run(tracks=args.tracks[0] if args.tracks else 40,
                      minutes=args.minutes or 20, max_states=args.max_states,
                      quick=args.quick, json_path=args.json,
                      budget=None if args.budget == 300.0 else args.budget)
        elif args.suite == "recording":  # recorder and replay throughput over Zenoh
            if args.tracks is not None or args.steps is not None:
                raise ValueError("--tracks and --steps are options of the loop benchmark")
            suite.run(quick=args.quick, repeat=args.repeat, cases=args.case,
                      json_path=args.json)
        elif args.suite == "frontend":  # decode vs ingest vs ingest + tracker + eptz fps
            if args.tracks is not None or args.steps is not None or args.case is not None:
                raise ValueError("--tracks, --steps and --case are not options of frontend")
            suite.run(quick=args.quick, repeat=args.repeat, json_path=args.json)
        elif args.suite in ("detector", "accounting"):  # CPU per call, in-process
            if args.tracks is not None or args.steps is not None or args.case is not None:
                raise ValueError(f"--tracks, --steps and --case are not options of "
                                 f"{args.suite}")
            suite.run(quick=args.quick, repeat=args.repeat, json_path=args.json)
        elif args.suite == "synth":  # rendering speed of `stare synth`, one core
            suite.run(quick=args.quick, json_path=args.json, budget=args.budget)
        elif args.suite == "loop":
            if args.repeat is not None or args.case is not None:
                raise ValueError("--repeat and --case are options of the parser benchmark")
            suite.run(tracks=args.tracks, steps=args.steps, quick=args.quick,
                      shards=args.shards, json_path=args.json, budget=args.budget)
        else:
            if args.tracks is not None or args.steps is not None:
                raise ValueError("--tracks and --steps are options of the loop benchmark")
            suite.run(quick=args.quick, repeat=args.repeat, cases=args.case,
                      json_path=args.json, budget=args.budget)
    except (ValueError, FileNotFoundError, RuntimeError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    return 0
