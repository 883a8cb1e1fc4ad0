"""Run the IK benchmark without the console script: ``python bench/ik.py [--json] [--n N]``.
Same as ``pickbus bench ik`` (the code lives in :mod:`pickbus.cli.bench_ik`)."""

from __future__ import annotations

import argparse
import sys

from pickbus.cli import bench_ik


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench/ik.py", description=bench_ik.HELP)
    bench_ik.add_arguments(parser)
    return bench_ik.run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
