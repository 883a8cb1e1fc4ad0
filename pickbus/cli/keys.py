"""``pickbus keys``: the key table, the contract between services (also in docs/reference/keys.md)."""

from __future__ import annotations

import argparse

from pickbus.bus.keys import KEYS, markdown_table

HELP = "Print the key table: key, type, direction, rate, producer, units."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--markdown", action="store_true", help="as the Markdown table of docs/reference/keys.md")


def run(args: argparse.Namespace) -> int:
    if args.markdown:
        print(markdown_table())
        return 0
    for k in KEYS:
        print(f"{k.template:48s} {k.kind:6s} {k.type_text:40s} {k.rate_text}")
    return 0
