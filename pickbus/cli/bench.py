"""``pickbus bench <what> [--json]``: every benchmark prints human-readable lines, then (with
``--json``) one JSON object as the last line of stdout, so anyone can rerun and compare."""

from __future__ import annotations

import argparse
import importlib

HELP = "Run a benchmark; --json prints a JSON object as the last line of stdout."

#: what -> module with add_arguments(parser) and run(args) -> int. The one registry of benchmarks.
BENCHES: dict[str, str] = {
    "bus": "pickbus.cli.bench_bus",
    "scale": "pickbus.cli.bench_scale",
    "link": "pickbus.cli.bench_link",
    "sim": "pickbus.cli.bench_sim",
    "gateway": "pickbus.cli.bench_gateway",
    "ik": "pickbus.cli.bench_ik",
    "recorder": "pickbus.services.recorder.bench",
    "perception": "pickbus.services.perception.bench",
    "match": "pickbus.services.strategy.bench",
    "faults": "pickbus.cli.bench_faults",
    "security": "pickbus.cli.bench_security",
    "fuzz": "pickbus.cli.bench_fuzz",
    "determinism": "pickbus.cli.bench_determinism",
    "speed": "pickbus.cli.bench_speed",
    "tournament": "pickbus.cli.bench_tournament",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", choices=sorted(BENCHES), help="which benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own flags (see `pickbus bench X --help`)")


def run(args: argparse.Namespace) -> int:
    from pickbus.cli.main import OneLineParser

    mod = importlib.import_module(BENCHES[args.what])
    p = OneLineParser(prog=f"pickbus bench {args.what}", description=getattr(mod, "HELP", ""))
    mod.add_arguments(p)
    sub = p.parse_args(args.rest)
    return int(mod.run(sub) or 0)

