"""World config, tags and seeded layouts (no MuJoCo needed)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from pickbus.errors import ConfigError
from pickbus.world import FACES, TEAMS, WorldConfig, load_world
from pickbus.world.config import default_world_path
from pickbus.world.layout import Layout, rot_from_rpy, sample_layout
from pickbus.world.tags import (
    T_block_tag,
    block_tag_transforms,
    face_image,
    generate_tag_textures,
    tag_dictionary,
)


@pytest.fixture(scope="module")
def world() -> WorldConfig:
    return load_world()


# ----------------------------------------------------------------------------- config


def test_challenge_numbers(world: WorldConfig) -> None:
    assert world.robot("red").base_pos_world.tolist() == [0.0, -0.990, 0.0]
    assert world.robot("blue").base_pos_world.tolist() == [0.0, 0.990, 0.0]
    assert world.teams["blue"].static_platform_xy == (0.562, 1.159)
    assert world.teams["blue"].goal_platform_xy == (0.562, 0.821)
    assert world.teams["red"].goal_platform_xy == (0.562, -0.821)
    assert world.platform.top_z == 0.200 and world.turntable.top_z == 0.200
    assert world.turntable.radius == 0.3048 and world.turntable.speed == 0.0523
    assert world.blocks.edge == 0.0508 and world.tags.edge == 0.0377
    assert world.camera_fx == pytest.approx(494, abs=0.5)
    assert world.panda.neutral == (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
    assert world.match.duration == 240.0
    expected = np.array([[0, -1, 0, 0.05], [1, 0, 0, 0], [0, 0, 1, -0.06], [0, 0, 0, 1]], dtype=float)
    assert np.allclose(world.T_ee_camera, expected)


def test_world_to_base_matches_challenge(world: WorldConfig) -> None:
    p = world.world_to_base("blue", [0.562, 1.159, 0.2])
    assert np.allclose(p, [0.562, 0.169, 0.2])
    assert np.allclose(world.world_to_base("red", [0.562, -0.821, 0.2]), [0.562, 0.169, 0.2])
    pts = np.random.default_rng(0).normal(size=(5, 3))
    assert np.allclose(world.base_to_world("red", world.world_to_base("red", pts)), pts)


def test_unknown_key_rejected_with_valid_keys() -> None:
    with pytest.raises(ConfigError) as e:
        load_world(overrides={"turntable": {"sped": 0.1}})
    msg = str(e.value)
    assert "sped" in msg and "valid keys" in msg
    for key in ("centre_xy", "radius", "thickness", "top_z", "speed"):
        assert key in msg
    with pytest.raises(ConfigError, match="valid keys: version, frames"):
        load_world(overrides={"bogus": 1})


def test_bad_values_rejected(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="expected a number"):
        load_world(overrides={"turntable": {"speed": "fast"}})
    with pytest.raises(ConfigError, match="unique"):
        load_world(overrides={"tags": {"dynamic_ids": [[0, 1, 2, 3, 4, 5]] * 8}})
    raw = yaml.safe_load(default_world_path().read_text())
    del raw["camera"]["rate_hz"]
    p = tmp_path / "w.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="missing key"):
        load_world(p)
    with pytest.raises(ConfigError, match="not found"):
        load_world(tmp_path / "nope.yaml")


def test_overrides_apply() -> None:
    w = load_world(overrides={"turntable": {"speed": 0.1}, "teams": {"blue": {"goal_platform_xy": [0.562, 0.731]}}})
    assert w.turntable.speed == 0.1
    assert w.teams["blue"].goal_platform_xy == (0.562, 0.731)
    assert w.teams["red"].goal_platform_xy == (0.562, -0.821)


def test_tag_lookup(world: WorldConfig) -> None:
    seen: set[int] = set()
    for b in world.block_specs:
        tags = world.face_tags(b.block_id)
        assert len(tags) == 6
        for face, tag in enumerate(tags):
            assert world.tag_info(tag) == (b.block_id, face)
            seen.add(tag)
    assert len(seen) == 96
    static = {t for b in world.block_specs if b.kind == "static" for t in b.tag_ids}
    dynamic = {t for b in world.block_specs if b.kind == "dynamic" for t in b.tag_ids}
    assert max(static) < min(dynamic)
    assert [b.block_id for b in world.block_specs if b.team == "red"] == [0, 1, 2, 3]
    with pytest.raises(ConfigError, match="0-47, 100-147"):
        world.tag_info(300)


# ----------------------------------------------------------------------------- tags


def test_face_textures_detectable(world: WorldConfig) -> None:
    det = cv2.aruco.ArucoDetector(tag_dictionary())
    for block_id in (0, 7, 8, 15):
        for face in range(6):
            tag = world.face_tags(block_id)[face]
            img = face_image(tag, world.block_rgb(block_id), world.tags.texture_px, world.tags.edge, world.blocks.edge)
            assert img.shape == (128, 128, 3)
            big = cv2.copyMakeBorder(img, 32, 32, 32, 32, cv2.BORDER_CONSTANT, value=(90, 90, 90))
            _, ids, _ = det.detectMarkers(cv2.cvtColor(big, cv2.COLOR_RGB2GRAY))
            assert ids is not None and ids.ravel().tolist() == [tag]


def test_face_texture_geometry(world: WorldConfig) -> None:
    px = world.tags.texture_px
    img = face_image(0, world.blocks.static_rgb, px, world.tags.edge, world.blocks.edge)
    row = img[px // 2, :, 0].astype(float) / 255
    # black square spans tag edge / block edge of the face (area-sampled, so count darkness)
    cell = px * world.tags.edge / 8 / world.blocks.edge
    margin = (px - 10 * cell) / 2
    assert img[0, 0].tolist() == [round(c * 255) for c in world.blocks.static_rgb]
    assert row[int(margin) + 2] == 1.0, "white quiet zone"
    assert row[int(margin + cell) + 2] == 0.0, "black border"


def test_generate_tag_textures_idempotent(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PICKBUS_CACHE", str(tmp_path))
    w = load_world(overrides={"tags": {"texture_px": 32}})
    d = generate_tag_textures(world=w)
    files = sorted(d.glob("*.png"))
    assert d == tmp_path / "tags" and len(files) == 96
    mtimes = [f.stat().st_mtime_ns for f in files]
    generate_tag_textures(world=w)
    assert [f.stat().st_mtime_ns for f in files] == mtimes


def test_T_block_tag_is_a_face_frame(world: WorldConfig) -> None:
    Ts = block_tag_transforms(world.blocks.edge)
    normals = {"+x": [1, 0, 0], "-x": [-1, 0, 0], "+y": [0, 1, 0], "-y": [0, -1, 0], "+z": [0, 0, 1], "-z": [0, 0, -1]}
    for f, name in enumerate(FACES):
        T = Ts[f]
        assert np.allclose(T, T_block_tag(f, world.blocks.edge))
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.linalg.det(T[:3, :3]) == pytest.approx(1)
        assert np.allclose(T[:3, 2], normals[name])
        assert np.allclose(T[:3, 3], np.array(normals[name]) * world.blocks.edge / 2)


# ----------------------------------------------------------------------------- layout


def _same(a: Layout, b: Layout) -> bool:
    return all(np.array_equal(x.pos, y.pos) and np.array_equal(x.quat, y.quat) for x, y in zip(a.blocks, b.blocks))


def test_layout_deterministic(world: WorldConfig) -> None:
    assert _same(sample_layout(world, 42), sample_layout(world, 42))
    assert not _same(sample_layout(world, 42), sample_layout(world, 43))
    p1, p2 = sample_layout(world, 42, perturb=True), sample_layout(world, 42, perturb=True)
    assert _same(p1, p2) and p1.turntable_speed == p2.turntable_speed
    assert p1.turntable_speed != sample_layout(world, 43, perturb=True).turntable_speed


@pytest.mark.parametrize("seed", range(20))
def test_static_blocks_on_their_grid(world: WorldConfig, seed: int) -> None:
    lay = sample_layout(world, seed)
    b = world.blocks
    for team in TEAMS:
        plat = lay.platforms[f"{team}/static"]
        mine = [p for p in lay.blocks if p.kind == "static" and p.team == team]
        assert len(mine) == b.static.per_team
        offsets = set()
        for p in mine:
            d = p.pos[:2] - plat.centre[:2]
            grid = np.sign(d) * b.static.grid_offset
            assert np.all(np.abs(d - grid) <= b.static.noise + 1e-12)
            offsets.add(tuple(np.sign(d)))
            assert p.pos[2] == pytest.approx(plat.centre[2] + b.edge / 2 + world.sim.block_clearance)
            assert p.support == plat.name
        assert len(offsets) == 4, "one block per grid cell"


@pytest.mark.parametrize("seed", range(20))
def test_dynamic_blocks_on_the_turntable(world: WorldConfig, seed: int) -> None:
    lay = sample_layout(world, seed)
    d = world.blocks.dynamic
    c = lay.turntable_centre
    dyn = [p for p in lay.blocks if p.kind == "dynamic"]
    assert len(dyn) == d.count
    for i, p in enumerate(dyn):
        v = p.pos[:2] - c[:2]
        assert d.radius - d.radius_noise <= np.linalg.norm(v) <= d.radius + d.radius_noise
        assert np.linalg.norm(v) + world.blocks.edge / math.sqrt(2) < world.turntable.radius
        slot = 2 * math.pi / d.count
        u = math.remainder(math.atan2(v[1], v[0]) - slot * i, 2 * math.pi) / slot
        assert abs(u) <= d.angle_jitter + 1e-9
        assert p.team is None and p.support == "turntable"


def test_orientations(world: WorldConfig) -> None:
    lay = sample_layout(world, 7)
    for p in lay.blocks:
        roll, pitch, yaw = p.rpy
        assert roll in world.blocks.orientation.roll_pitch_choices
        assert pitch in world.blocks.orientation.roll_pitch_choices
        assert 0 <= yaw < 2 * math.pi
        assert np.linalg.norm(p.quat) == pytest.approx(1.0)
        R = rot_from_rpy(*p.rpy)
        assert np.max(np.abs(R[2])) == pytest.approx(1.0), "a block axis is vertical"
    up_faces = {int(np.argmax(np.abs(rot_from_rpy(*p.rpy)[2]))) for s in range(10) for p in sample_layout(world, s).blocks}
    assert up_faces == {0, 1, 2}, "x, y and z axes all end up vertical for some blocks"


def test_perturbation(world: WorldConfig) -> None:
    nominal = sample_layout(world, 9)
    assert nominal.turntable_speed == world.turntable.speed
    assert all(np.allclose(nominal.T_ee_camera[t], world.T_ee_camera) for t in TEAMS)
    pert = sample_layout(world, 9, perturb=True)
    p, q = world.perturb, pert.perturbation
    assert abs(q.turntable_speed_factor - 1) <= p.turntable_speed_frac
    assert np.all(np.abs(q.turntable_centre_dxy) <= p.turntable_centre)
    assert all(abs(dz) <= p.platform_height for dz in q.platform_dz.values())
    for t in TEAMS:
        d = q.camera_delta[t]
        assert np.all(np.abs(d[:3, 3]) <= p.camera_pos)
        angle = math.degrees(math.acos((np.trace(d[:3, :3]) - 1) / 2))
        assert 0 < angle <= math.sqrt(3) * p.camera_rot_deg
        assert np.allclose(pert.T_ee_camera[t], world.T_ee_camera @ d)
        g = pert.platforms[f"{t}/goal"].centre[:2] - np.array(world.teams[t].goal_platform_xy)
        assert np.all(np.abs(g) <= p.goal_xy) and np.any(g != 0)
    # the block draws are the same; they move with their supports
    for a, b in zip(nominal.blocks, pert.blocks):
        assert np.array_equal(a.quat, b.quat)
        ref_a = nominal.turntable_centre if a.support == "turntable" else nominal.platforms[a.support].centre
        ref_b = pert.turntable_centre if b.support == "turntable" else pert.platforms[b.support].centre
        assert np.allclose(a.pos - ref_a, b.pos - ref_b)


def test_island_sleeping_is_a_world_choice_that_lets_resting_blocks_skip_the_physics() -> None:
    """``sim.sleep`` (on in the challenge world since session 18) puts the blocks that rest on their
    platforms to sleep: far fewer contacts a step, and the blocks stay where they lay."""
    import dataclasses

    import mujoco

    from bridge.sim.physics import SimCell

    world = load_world()
    assert world.sim.sleep is True
    contacts = {}
    for sleep in (False, True):
        w = dataclasses.replace(world, sim=dataclasses.replace(world.sim, sleep=sleep))
        cell = SimCell(w, seed=1, teams=("blue",), camera=False)
        assert bool(cell.model.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_SLEEP)) is sleep
        cell.step(1500)
        before = [b.pos.copy() for b in cell.truth()]
        cell.step(500)
        contacts[sleep] = int(cell.data.ncon)
        moved = max(float(np.abs(b.pos - p).max()) for b, p in zip(cell.truth(), before) if b.kind == "static")
        assert moved < 1e-4, f"sleep={sleep}: a static block moved {moved} m at rest"
    assert contacts[True] < contacts[False] * 0.75, contacts
