"""``pickbus mcap recover IN OUT`` / ``pickbus mcap check FILE``: MCAP file tools.

``recover`` rewrites a recording cut off by a crash (SIGKILL, power loss, full disk) as a valid,
indexed file: every complete chunk is kept, a truncated tail or a chunk failing its CRC is
dropped and reported. ``check`` reads a file end to end (CRCs, summary, indexes) and exits 1 if
anything is wrong. The CLI verb: flags in, a report on stdout (text or ``--json``) and the exit
code out; the work is :func:`pickbus.mcap.recover.recover` and :func:`pickbus.mcap.check.check`.
"""

from __future__ import annotations

import argparse
import json
import sys

from pickbus.mcap.check import check
from pickbus.mcap.recover import recover
from pickbus.mcap.writer import OutputError

__all__ = ["HELP", "add_arguments", "run"]

HELP = "MCAP file tools: recover a crashed recording (recover IN OUT), verify a file (check FILE)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="cmd", metavar="CMD", required=True)
    r = sub.add_parser("recover", help="rewrite a truncated/crashed MCAP file with a summary and indexes",
                       description="Rewrite IN (possibly truncated) as OUT, a valid indexed MCAP file. OUT must not exist.")
    r.add_argument("input", metavar="IN")
    r.add_argument("output", metavar="OUT")
    r.add_argument("--json", action="store_true", help="print a JSON report")
    c = sub.add_parser("check", help="verify CRCs, summary and indexes of an MCAP file",
                       description="Read FILE end to end; exit 1 if it is truncated, unindexed or corrupt.")
    c.add_argument("file")
    c.add_argument("--json", action="store_true")


def _recover(args: argparse.Namespace) -> int:
    try:
        rep, counts = recover(args.input, args.output)
    except OutputError as exc:
        print(f"pickbus mcap recover: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"pickbus mcap recover: error: {args.input}: {exc}", file=sys.stderr)
        return 2
    report = {"input": args.input, "output": args.output, "messages": sum(counts.values()),
              "chunks_ok": rep.chunks_ok, "chunks_bad": rep.chunks_bad, "truncated": rep.truncated,
              "truncated_bytes": rep.truncated_bytes, "had_summary": rep.has_footer, "errors": rep.errors,
              "topics": counts}
    if args.json:
        print(json.dumps(report))
    else:
        print(f"recovered {report['messages']} messages on {len(counts)} channels from {rep.chunks_ok} chunks "
              f"into {args.output}")
        if rep.truncated:
            print(f"dropped an incomplete tail of {rep.truncated_bytes} bytes")
        if rep.chunks_bad:
            print(f"dropped {rep.chunks_bad} corrupt chunks")
        for e in rep.errors[:10]:
            print(f"  {e}")
    return 0


def _check(args: argparse.Namespace) -> int:
    rep = check(args.file)
    scanned, problems = rep.scan, rep.problems
    if args.json:
        print(json.dumps({"file": args.file, "ok": rep.ok, "records": rep.records, "messages": scanned.messages,
                          "chunks": scanned.chunks_ok, "problems": problems}))
    else:
        print(f"{args.file}: {'ok' if rep.ok else 'PROBLEMS'} ({scanned.messages} messages, {scanned.chunks_ok} chunks)")
        for p in problems:
            print(f"  {p}")
    return 0 if rep.ok else 1


def run(args: argparse.Namespace) -> int:
    if args.cmd == "recover":
        return _recover(args)
    return _check(args)
