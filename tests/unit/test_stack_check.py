"""Reading the stack from perception: standing count, top, blocks lying off it; a free new site;
the rebuild-or-go-on choice. Poses are those a look at a real sim stack gives (base frame, m)."""

from __future__ import annotations

import math

import numpy as np

from services.strategy.geometry import TeamGeometry
from services.strategy.observe import stack_from_views
from services.strategy.rebuild import free_site, rebuild_scores_more
from services.strategy.static import StaticTarget
from pickbus.world.config import load_world

WORLD = load_world()
GEO = TeamGeometry.from_world(WORLD, "blue")
E = WORLD.blocks.edge
SITE = GEO.stack_site()
TOP = float(SITE[2])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _on_stack(level: int, dxy: tuple[float, float] = (0.0, 0.0), yaw: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    return np.array([SITE[0] + dxy[0], SITE[1] + dxy[1], TOP + (level - 0.5) * E]), _rz(yaw)


def test_standing_stack_is_read_at_its_top_level() -> None:
    views = {"dynamic_3": _on_stack(10, (0.004, -0.003)), "dynamic_2": _on_stack(9)}
    s = stack_from_views(views, SITE[:2], TOP, E)
    assert s.standing == 10 and s.top == "dynamic_3" and not s.off_stack
    assert s.top_p is not None and abs(float(s.top_p[2]) - (TOP + 9.5 * E)) < 1e-9


def test_toppled_stack_reads_the_standing_part_and_the_fallen_blocks() -> None:
    lying = np.array([SITE[0] - 0.2, SITE[1] + 0.1, GEO.table_z + 0.5 * E])
    on_side = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # a side face up: still flat
    tilted = _rz(0.2) @ np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.5), -math.sin(0.5)], [0.0, math.sin(0.5), math.cos(0.5)]])
    views = {"static_blue_2": _on_stack(3), "dynamic_5": (lying, on_side),
             "dynamic_6": (lying + [0.1, 0.0, 0.0], tilted)}  # leaning on something: not pickable as it is
    s = stack_from_views(views, SITE[:2], TOP, E)
    assert s.standing == 3 and s.top == "static_blue_2"
    assert set(s.off_stack) == {"dynamic_5"}


def test_a_block_between_levels_or_off_axis_is_not_standing() -> None:
    p, R = _on_stack(5)
    views = {"dynamic_1": (p + [0.0, 0.0, 0.02], R), "dynamic_2": (p + [0.05, 0.0, 0.0], R)}
    s = stack_from_views(views, SITE[:2], TOP, E)
    assert s.standing == 0 and s.top is None
    assert set(s.off_stack) == {"dynamic_1", "dynamic_2"}


def test_new_site_avoids_blocks_lying_on_the_platform() -> None:
    blocker = np.array([SITE[0] + 0.01, SITE[1], TOP + 0.5 * E])
    site = free_site(GEO, SITE, [blocker])
    assert float(np.linalg.norm(site[:2] - blocker[:2])) >= 0.07
    assert float(np.max(np.abs(site[:2] - GEO.goal_xyz[:2]))) <= GEO.platform_half - 0.04 + 1e-9
    assert np.allclose(free_site(GEO, SITE, []), SITE)


def test_rebuild_when_it_scores_more() -> None:
    dyn = StaticTarget("dynamic_4", SITE.copy(), 0.0, 0.0)
    sta = StaticTarget("static_blue_1", SITE.copy(), 0.0, 0.0)
    assert rebuild_scores_more(dyn, turntable_left=5)      # 20 points a level, and quicker
    assert not rebuild_scores_more(sta, turntable_left=5)  # 10 points: the turntable's 20 win
    assert rebuild_scores_more(sta, turntable_left=0)      # nothing else left to stack
