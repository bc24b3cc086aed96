"""``stare view``: a recording in rerun, offline (`stare.services.view_offline`).

::

    stare view FILE.mcap [NEXT.mcap ...] (--save OUT.rrd | --serve | --spawn)
               [--camera CAM] [--grpc-port 9876] [--web-port 9090] [--bind 127.0.0.1]

The same view as the live viewer (``python -m stare.services.viewer``): boxes, the attended
window, per-track entropy and mutual-information series, posteriors, decisions. Exit
status 0; 1 when a file is damaged (what could be read is shown, and what was lost is
printed) or the output cannot be written; 2 for bad usage or a recording that cannot be
shown. rerun and mcap are
imported only when it runs.
"""

from __future__ import annotations

import argparse
import sys

from stare.cli.args import positive_int

PROG = "stare view"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE.mcap",
                        help="the recording (rotated files in order)")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--save", metavar="OUT.rrd", default=None, help="write a .rrd file")
    mode.add_argument("--serve", action="store_true",
                      help="serve gRPC + the web viewer on --bind until Ctrl-C")
    mode.add_argument("--spawn", action="store_true", help="start the desktop viewer")
    parser.add_argument("--camera", default=None, metavar="CAM",
                        help="which camera, when the recording holds several")
    parser.add_argument("--grpc-port", type=positive_int, default=9876, metavar="PORT",
                        help="--serve: gRPC port (default 9876)")
    parser.add_argument("--web-port", type=positive_int, default=9090, metavar="PORT",
                        help="--serve: web viewer port (default 9090)")
    parser.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                        help="--serve: the address to listen on (default 127.0.0.1, this "
                             "machine only; 0.0.0.0 serves camera pixels to the network "
                             "without authentication)")


def run(args: argparse.Namespace) -> int:
    """Show a recording in rerun (save a .rrd, serve it, or spawn the viewer)."""
    from stare.services.view_offline import ViewError, view  # rerun stays out of `import stare`

    try:
        summary = view(args.files, save=args.save, serve=args.serve, spawn=args.spawn,
                       camera=args.camera, grpc_port=args.grpc_port, web_port=args.web_port,
                       bind=args.bind, on_ready=lambda line: print(line, flush=True))
    except ViewError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, RuntimeError) as exc:  # unwritable output, a port in use, no viewer
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    if summary.damaged:  # shown as far as it goes, but not everything: say so in the status
        print(f"{PROG}: {len(summary.damaged)} damaged file(s): the view is incomplete",
              file=sys.stderr)
        return 1
    return 0
