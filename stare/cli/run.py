"""``stare service`` and ``stare run``: the attention loop as separate processes.

::

    stare service NAME [FLAGS ...]        # one service: annotations, simdetector, parser,
                                          # attention (FLAGS: see stare service NAME --help)
    stare run PIPELINE.yaml [--set NODE.PARAM=VALUE ...] [--connect ENDPOINT]
              [--max-restarts N] [--replay FILE.mcap ...] [--without NODE ...]

``run`` starts a router on a free loopback port (or uses ``--connect``) and every node of
the pipeline file as its own process (see `stare.services.launcher.run`); it exits 0 when the source
has played its clip. ``--replay`` puts a recording in place of the pipeline's source side
and ``--without`` leaves a node out (`stare.services.pipeline_edits`). Bad settings (an
unknown node or parameter in ``--set``, a bad value) print one ``stare run: error: ...``
line and exit 2. zenoh is imported only when a command runs.
"""

from __future__ import annotations

import argparse
import sys

SERVICE_NAMES = ("annotations", "simdetector", "parser", "attention", "recorder", "viewer",
                 "ingest", "tracker", "eptz", "detector", "replay")


def add_service_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=SERVICE_NAMES, help="the service to run")
    parser.add_argument("flags", nargs=argparse.REMAINDER,
                        help="the service's settings (stare service NAME --help)")


def run_service(args: argparse.Namespace) -> int:
    """Run one service process; it joins the local `stare router` unless told otherwise.

    The services: annotations, ingest, tracker, eptz, detector, simdetector, parser,
    attention, recorder, viewer, replay (``stare service NAME --help`` lists its
    settings)."""
    import importlib

    from stare.services.pipeline import SERVICES
    from stare.services.runtime.config import ConfigError, load_config

    module_name, class_name = SERVICES[args.name]
    module = importlib.import_module(module_name)
    prog = f"stare service {args.name}"
    try:
        config = load_config(getattr(module, class_name), args.flags, prog=prog)
    except ConfigError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as stop:  # --help
        return int(stop.code or 0)
    return int(module.main(config))


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("pipeline", metavar="PIPELINE.yaml", help="the pipeline file")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        dest="sets", help="override a node's parameter (repeatable)")
    parser.add_argument("--connect", metavar="ENDPOINT", default=None,
                        help="use this router instead of starting one")
    parser.add_argument("--replay", action="append", default=[], metavar="FILE.mcap",
                        help="replay this recording in place of the pipeline's source "
                             "nodes (annotations, ingest, tracker); repeatable: rotated "
                             "files in order")
    parser.add_argument("--without", action="append", default=[], metavar="NODE",
                        help="leave this node out (e.g. the viewer); repeatable")
    parser.add_argument("--max-restarts", type=int, default=3, metavar="N",
                        help="restarts of a crashed node before giving up (default 3)")
    parser.add_argument("--hang-timeout", type=float, default=60.0, metavar="SECONDS",
                        help="restart a node that is alive but has not sent a heartbeat "
                             "for this long (default 60; 0: off)")


def run_pipeline(args: argparse.Namespace) -> int:
    """Run a pipeline file: a router and every node as its own process."""
    from stare.services.launcher.run import launch
    from stare.services.pipeline import PipelineError, apply_sets, check_parameters, load_pipeline

    prog = "stare run"
    if args.max_restarts < 0:
        print(f"{prog}: error: --max-restarts must be >= 0", file=sys.stderr)
        return 2
    if not args.hang_timeout >= 0:
        print(f"{prog}: error: --hang-timeout must be >= 0 (0: off)", file=sys.stderr)
        return 2
    try:
        pipeline = apply_sets(load_pipeline(args.pipeline), args.sets)
        if args.replay:
            from stare.services.pipeline_edits import replay_into

            pipeline = replay_into(pipeline, args.replay)
        if args.without:
            from stare.services.pipeline_edits import without_nodes

            pipeline = without_nodes(pipeline, args.without)
        extra = ["--connect", args.connect] if args.connect else []
        check_parameters(pipeline, extra)
        if pipeline.security is not None:  # unreadable secrets fail here, not as timeouts
            from stare.services.runtime.security import SecurityError

            try:
                pipeline.security.check_files()
            except SecurityError as exc:
                raise PipelineError(str(exc)) from None
    except PipelineError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    return launch(pipeline, connect=args.connect, max_restarts=args.max_restarts,
                  hang_timeout=args.hang_timeout)
