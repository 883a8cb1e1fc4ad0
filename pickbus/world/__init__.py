"""The challenge world: its configuration (``challenge.yaml``), tags, seeded layouts, MuJoCo model.

Import the light parts from here (config, layout, tag lookups); :mod:`pickbus.world.mjcf` imports
MuJoCo and is imported on demand.
"""

from pickbus.world.config import FACES, TEAMS, BlockSpec, TeamRobot, WorldConfig, load_world

__all__ = ["FACES", "TEAMS", "BlockSpec", "TeamRobot", "WorldConfig", "load_world"]
