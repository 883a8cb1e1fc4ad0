"""``pickbus world``: the world config, or the layout the sim builds for a seed (as JSON)."""

from __future__ import annotations

import argparse
import json

HELP = "Print the world config (default) or the seeded layout of blocks and supports (--seed)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default=None, help="world config YAML (default: the packaged one)")
    parser.add_argument("--seed", type=int, default=None, help="print the layout for this seed")
    parser.add_argument("--perturb", action="store_true", help="with --seed: include the hidden perturbation")


def run(args: argparse.Namespace) -> int:
    from pickbus.world.config import load_world
    from pickbus.world.layout import sample_layout

    world = load_world(args.world) if args.world else load_world()
    if args.seed is None:
        print(json.dumps(world.to_dict(), indent=2, default=str))
        return 0
    lay = sample_layout(world, args.seed, perturb=args.perturb)
    out = {
        "seed": lay.seed,
        "perturbed": lay.perturbed,
        "turntable_speed": lay.turntable_speed,
        "turntable_centre": [round(float(v), 5) for v in lay.turntable_centre],
        "platforms": {n: [round(float(v), 5) for v in p.centre] for n, p in lay.platforms.items()},
        "blocks": [{"id": b.block_id, "name": world.block(b.block_id).name,
                    "pos": [round(float(v), 5) for v in b.pos], "quat_wxyz": [round(float(v), 5) for v in b.quat]}
                   for b in lay.blocks],
    }
    print(json.dumps(out, indent=2))
    return 0
