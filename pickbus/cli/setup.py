"""``pickbus setup``: fetch the Menagerie Panda model (sha256-checked) and generate tag textures."""

from __future__ import annotations

import argparse

HELP = "Fetch the Panda model into the cache and generate the AprilTag textures. Idempotent."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--force", action="store_true", help="re-download and regenerate")


def run(args: argparse.Namespace) -> int:
    from pickbus.assets import fetch_panda_model

    path = fetch_panda_model(force=args.force)
    print(f"panda model: {path}")
    try:
        from pickbus.world.tags import generate_tag_textures
    except ImportError:
        return 0
    tag_dir = generate_tag_textures(force=args.force)
    print(f"tag textures: {tag_dir}")
    return 0
