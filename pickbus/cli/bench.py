"""``pickbus bench <what> [--json]``: every benchmark prints human-readable lines, then (with
``--json``) one JSON object as the last line of stdout, so anyone can rerun and compare.

A thin registry: the benchmarks are the modules of :mod:`pickbus.bench` (one per ``what``)."""

from __future__ import annotations

import argparse
import importlib
from typing import Any

HELP = "Run a benchmark; --json prints a JSON object as the last line of stdout."

#: what -> module with add_arguments(parser) and run(args) -> int. The one registry of benchmarks.
BENCHES: dict[str, str] = {
    "bus": "pickbus.bench.bus",
    "scale": "pickbus.bench.scale",
    "link": "pickbus.bench.link",
    "sim": "pickbus.bench.sim",
    "gateway": "pickbus.bench.gateway",
    "ik": "pickbus.bench.ik",
    "recorder": "pickbus.bench.recorder",
    "perception": "pickbus.bench.perception",
    "match": "pickbus.bench.match",
    "faults": "pickbus.bench.faults",
    "security": "pickbus.bench.security",
    "fuzz": "pickbus.bench.fuzz",
    "determinism": "pickbus.bench.determinism",
    "speed": "pickbus.bench.speed",
    "tournament": "pickbus.bench.tournament",
    "report": "pickbus.cli.bench_report",   # not a benchmark: the tables of the results in bench/*.json
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", choices=sorted(BENCHES), help="which benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own flags (see `pickbus bench X --help`)")


def bench_parser(what: str, **kwargs: Any) -> tuple[Any, argparse.ArgumentParser]:
    """(the module of benchmark ``what``, the parser ``pickbus bench <what>`` builds); ``kwargs`` go
    to the parser (e.g. ``formatter_class``)."""
    from pickbus.cli.main import OneLineParser

    mod = importlib.import_module(BENCHES[what])
    p = OneLineParser(prog=f"pickbus bench {what}", description=getattr(mod, "HELP", ""), **kwargs)
    mod.add_arguments(p)
    return mod, p


def run(args: argparse.Namespace) -> int:
    mod, p = bench_parser(args.what)
    sub = p.parse_args(args.rest)
    return int(mod.run(sub) or 0)
