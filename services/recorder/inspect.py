"""``pickbus inspect FILE.mcap [--json] [--scan] [--full]``: the CLI verb that says what a recording holds.

Input: the flags. Output: the summary of :func:`pickbus.mcap.inspect.summarize` on stdout (text
from :func:`pickbus.mcap.inspect.format_text`, or one JSON object); exit 0, 1 for a file without
an index (summarised from a scan), 2 for a file that cannot be read.
"""

from __future__ import annotations

import argparse
import json
import sys

from pickbus.mcap.inspect import format_text, summarize

__all__ = ["HELP", "add_arguments", "run"]

HELP = "Summarise an MCAP recording: duration, channels (counts, rates, schemas), sequence gaps, metadata."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="the MCAP file")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--scan", action="store_true",
                        help="recompute sequence gaps from the messages (decompresses the whole file)")
    parser.add_argument("--full", action="store_true", help="print metadata values in full")


def run(args: argparse.Namespace) -> int:
    try:
        d = summarize(args.file, scan_messages=args.scan)
    except (OSError, ValueError) as exc:
        text = str(exc) if args.file in str(exc) else f"{args.file}: {exc}"
        print(f"pickbus inspect: error: {text}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(d))
    else:
        print(format_text(d, args.full))
    if not d.get("indexed"):  # summarised from a scan: say so, and exit non-zero (as `pickbus mcap check`)
        print(f"pickbus inspect: error: {args.file} is truncated (no index, {d.get('truncated_bytes', 0)} bytes of "
              f"incomplete tail); run `pickbus mcap recover {args.file} FIXED.mcap`", file=sys.stderr)
        return 1
    return 0
