"""``stare recording``: look into the recorder's MCAP files.

::

    stare recording info FILE     channels (topic, schema, messages), totals, time range
    stare recording check FILE    read as far as possible; how much survived

``check`` exits 0 when the file is whole, 1 when it is damaged or truncated but messages
were recovered (reading resumes at the next good chunk after each damaged stretch, and
every stretch is listed), 2 when nothing could be read (not an MCAP file, missing).
``info`` exits 0 (a damaged file is scanned and shown as such), 2 for a missing file.
Chunks and records past 256 MiB are refused as damage before they are decompressed
(``STARE_MCAP_MAX_BYTES`` raises the limit).
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    p = actions.add_parser("info", help="channels, message counts and time range")
    p.add_argument("file", metavar="FILE")
    p = actions.add_parser("check", help="read a damaged file as far as it goes")
    p.add_argument("file", metavar="FILE")


def _print_channels(rec) -> None:
    rows = [(c.topic, f"{c.schema} ({c.schema_encoding})" if c.schema else "-",
             f"{c.messages}") for c in rec.channels]
    width = max([len("topic")] + [len(r[0]) for r in rows])
    swidth = max([len("schema")] + [len(r[1]) for r in rows])
    print(f"{'topic':<{width}}  {'schema':<{swidth}}  messages")
    for topic, schema, count in rows:
        print(f"{topic:<{width}}  {schema:<{swidth}}  {count:>8}")


def run(args: argparse.Namespace) -> int:
    """Inspect or check MCAP recordings."""
    # imported here, so that mcap stays out of `import stare`
    from stare.services.mcap_io.reader import format_ns, info, scan

    try:
        rec = info(args.file) if args.action == "info" else scan(args.file)
    except OSError as exc:
        print(f"stare recording: {exc.strerror or exc}: {args.file}", file=sys.stderr)
        return 2
    except ValueError as exc:  # a bad STARE_MCAP_MAX_BYTES
        print(f"stare recording: {exc}", file=sys.stderr)
        return 2
    print(f"file: {rec.path} ({rec.size} bytes)")
    if args.action == "info":
        _print_channels(rec)
        print(f"messages: {rec.messages} on {len(rec.channels)} channels")
        print(f"time range: {format_ns(rec.start_ns)} .. {format_ns(rec.end_ns)} "
              f"({rec.duration_s:.3f} s)")
        if not rec.whole:
            _print_damage(rec)
            print("(the counts are what could be read; see `stare recording check`)")
        return 0
    print(f"recovered: {rec.messages} messages on {len(rec.channels)} channels, "
          f"last at {format_ns(rec.end_ns)}")
    if rec.whole:
        print("whole: read to the footer")
        return 0
    _print_damage(rec)
    return 1 if rec.messages or rec.stopped_at else 2


def _print_damage(rec) -> None:
    lines = rec.damage_lines()
    print(f"damaged: {len(lines)} problem{'s' if len(lines) != 1 else ''} in {rec.size} bytes")
    for line in lines:
        print(f"damaged: {line}")
