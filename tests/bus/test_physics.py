"""The MuJoCo physics core on real MuJoCo with real offscreen rendering (no mocks).

Helpers here (DLS IK on mj_jacSite, modified-DH FK) are test scaffolding, not the project's
kinematics service.
"""

from __future__ import annotations

import math
from typing import Any, Iterator
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402
import pytest  # noqa: E402

from bridge.sim.physics import SimArm, SimCell  # noqa: E402
from pickbus.geometry import FloatArray  # noqa: E402
from pickbus.world import FACES, WorldConfig, load_world  # noqa: E402
from pickbus.world.tags import T_block_tag, block_texture_paths, tag_dictionary, tag_object_points  # noqa: E402


@pytest.fixture(scope="module")
def world() -> WorldConfig:
    return load_world()


# ----------------------------------------------------------------------------- helpers


def rot_angle(R: FloatArray) -> float:
    """Rotation angle of R, rad."""
    return math.acos(float(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))


def down_pose(p: npt.ArrayLike, yaw: float) -> FloatArray:
    """4x4 TCP pose at world point ``p`` with the TCP z axis pointing down and x at ``yaw``."""
    x = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = p
    return T


def ik(cell: SimCell, team: str, T_goal: FloatArray, q_seed: FloatArray, iters: int = 300) -> FloatArray:
    """Damped-least-squares IK of the TCP site on a scratch MjData (the cell is not touched)."""
    m = cell.model
    d = mujoco.MjData(m)
    d.qpos[:] = cell.data.qpos
    a = cell.arm(team).index
    lo, hi = cell.world.panda.lower, cell.world.panda.upper
    q = np.array(q_seed, dtype=float)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(iters):
        d.qpos[a.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        R = d.site_xmat[a.tcp_site].reshape(3, 3)
        e_p = T_goal[:3, 3] - d.site_xpos[a.tcp_site]
        e_r = 0.5 * sum(np.cross(R[:, i], T_goal[:3, i]) for i in range(3))
        err = np.concatenate([e_p, e_r])
        if np.linalg.norm(err) < 1e-6:
            break
        mujoco.mj_jacSite(m, d, jp, jr, a.tcp_site)
        J = np.vstack([jp, jr])[:, a.dof_adr]
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), err)
        q = np.clip(q + dq, lo, hi)
    return q


def move_to(cell: SimCell, arm: SimArm, q_goal: FloatArray, duration: float, settle: float = 0.3) -> None:
    """Cosine-interpolated joint move, then hold for ``settle`` s."""
    q0 = arm.position_target()
    steps = max(1, round(duration / cell.timestep / 5))
    for i in range(1, steps + 1):
        s = 0.5 - 0.5 * math.cos(math.pi * i / steps)
        arm.set_position_target(q0 + s * (q_goal - q0))
        cell.step(5)
    cell.step(round(settle / cell.timestep))


def grasp_yaw(T_world_block: FloatArray) -> float:
    """Yaw of a horizontal block axis (fingers close along the TCP y axis, so any such axis works)."""
    R = T_world_block[:3, :3]
    horiz = [R[:, i] for i in range(3) if abs(R[2, i]) < 0.5]
    return math.atan2(horiz[0][1], horiz[0][0])


def dh_tcp(world: WorldConfig, q: FloatArray) -> FloatArray:
    """Modified-DH (Craig) FK of the TCP in the base frame."""
    T = np.eye(4)
    rows = world.panda.dh_modified
    for i, (alpha, a, d) in enumerate(rows):
        theta = q[i] if i < 7 else 0.0
        ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
        T = T @ np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -sa * d], [st * sa, ct * sa, ca, ca * d], [0, 0, 0, 1]])
    return T @ world.panda.T_flange_tcp


# ----------------------------------------------------------------------------- settling, turntable, arm


@pytest.fixture(scope="module")
def settled(world: WorldConfig) -> tuple[SimCell, list[Any], float]:
    cell = SimCell(world, seed=11, teams=("blue",), camera=False)
    a0 = cell.turntable_angle()
    cell.step(round(1.0 / cell.timestep))
    return cell, cell.truth(), a0


def test_blocks_settle_on_their_supports(world: WorldConfig, settled: tuple[SimCell, list[Any], float]) -> None:
    cell, truth, _ = settled
    half = world.blocks.edge / 2
    c = cell.layout.turntable_centre
    for b in truth:
        place = cell.layout.block(b.block_id)
        if place.kind == "static":
            plat = cell.layout.platforms[place.support]
            assert abs(b.pos[2] - (plat.centre[2] + half)) < 2e-3, b
            assert np.all(np.abs(b.pos[:2] - plat.centre[:2]) < np.array(plat.size) / 2), b
            assert np.linalg.norm(b.pos[:2] - place.pos[:2]) < 1e-3, "static block slid"
        else:
            assert abs(b.pos[2] - (c[2] + half)) < 2e-3, b
            r = np.linalg.norm(b.pos[:2] - c[:2])
            r0 = np.linalg.norm(place.pos[:2] - c[:2])
            assert abs(r - r0) < 2e-3, "dynamic block slid radially"
        # still axis-aligned with gravity: some block axis is vertical
        assert np.max(np.abs(b.T_world_block[2, :3])) > 0.999, b


def test_blocks_at_rest_sleep_and_a_moved_block_wakes_and_falls(world: WorldConfig) -> None:
    """Island sleeping (``world.sim.sleep``): the static blocks sleep once at rest (the turntable's
    ride on and stay awake), and a block lifted by hand is woken by ``forward`` and falls back."""
    assert world.sim.sleep
    cell = SimCell(world, seed=11, teams=("blue",), camera=False)
    cell.step(round(3.0 / cell.timestep))
    m, d = cell.model, cell.data
    static = [p.block_id for p in cell.layout.blocks if p.kind == "static"]
    dynamic = [p.block_id for p in cell.layout.blocks if p.kind != "static"]
    tree = {bid: int(m.body_treeid[m.body(f"block_{bid}").id]) for bid in static + dynamic}
    assert all(d.tree_awake[tree[b]] == 0 for b in static), "static blocks at rest sleep"
    assert all(d.tree_awake[tree[b]] == 1 for b in dynamic), "blocks on the turning disk stay awake"
    bid = static[0]
    adr = int(cell.index.block_qpos_adr[bid])
    z0 = float(d.qpos[adr + 2])
    d.qpos[adr + 2] = z0 + 0.1
    cell.forward()
    cell.step(round(0.5 / cell.timestep))
    assert abs(float(d.qpos[adr + 2]) - z0) < 2e-3, "the lifted block fell back onto its platform"


def test_turntable_turns_at_configured_speed(settled: tuple[SimCell, list[Any], float]) -> None:
    cell, truth, a0 = settled
    omega = (cell.turntable_angle() - a0) / cell.time
    assert omega == pytest.approx(cell.layout.turntable_speed, rel=0.05)
    # and the dynamic blocks ride along
    c = cell.layout.turntable_centre
    for b in truth:
        place = cell.layout.block(b.block_id)
        if place.kind == "dynamic":
            ang0 = math.atan2(place.pos[1] - c[1], place.pos[0] - c[0])
            ang = math.atan2(b.pos[1] - c[1], b.pos[0] - c[0])
            assert (ang - ang0 + math.pi) % (2 * math.pi) - math.pi == pytest.approx(omega * cell.time, abs=0.01)


def test_arm_holds_neutral(world: WorldConfig, settled: tuple[SimCell, list[Any], float]) -> None:
    cell, _, _ = settled
    arm = cell.arm("blue")
    assert np.max(np.abs(arm.q() - world.panda.q_neutral)) < 1e-3
    assert np.max(np.abs(arm.dq())) < 1e-3
    assert arm.gripper_width() == pytest.approx(0.08, abs=1e-3)


def test_tcp_site_matches_modified_dh(world: WorldConfig, settled: tuple[SimCell, list[Any], float]) -> None:
    cell, _, _ = settled
    T_world_base = world.robot("blue").T_world_base
    T_dh = T_world_base @ dh_tcp(world, cell.arm("blue").q())
    T_site = cell.hand_pose_world("blue")
    assert np.linalg.norm(T_dh[:3, 3] - T_site[:3, 3]) < 1e-4
    assert rot_angle(T_dh[:3, :3].T @ T_site[:3, :3]) < 1e-3


def test_set_position_target_tracks(world: WorldConfig) -> None:
    cell = SimCell(world, seed=2, teams=("blue",), camera=False)
    arm = cell.arm("blue")
    goal = world.panda.q_neutral + np.array([0.3, 0.2, -0.2, 0.3, 0.2, -0.3, 0.4])
    move_to(cell, arm, goal, duration=1.5, settle=1.0)
    assert np.max(np.abs(arm.q() - goal)) < 1e-3
    applied = arm.set_position_target(np.full(7, 10.0))
    assert np.allclose(applied, world.panda.upper)


def test_gripper_moves_at_commanded_speed(world: WorldConfig) -> None:
    cell = SimCell(world, seed=4, teams=("blue",), camera=False)
    arm = cell.arm("blue")
    assert arm.set_gripper(0.04, 500.0, speed=0.05) == (0.04, world.panda.gripper.max_force)
    cell.step(round(0.4 / cell.timestep))
    assert arm.gripper_width() == pytest.approx(0.08 - 0.05 * 0.4, abs=1.5e-3)
    assert arm.gripper_speed() == pytest.approx(-0.05, abs=5e-3) and arm.gripper_moving()
    cell.step(round(0.6 / cell.timestep))
    assert arm.gripper_width() == pytest.approx(0.04, abs=5e-4) and not arm.gripper_moving()


# ----------------------------------------------------------------------------- grasp


def test_scripted_grasp_lifts_a_static_block(world: WorldConfig) -> None:
    cell = SimCell(world, seed=5, teams=("blue",), camera=False)
    arm = cell.arm("blue")
    cell.step(100)
    block = next(b for b in cell.truth() if b.kind == "static" and b.team == "blue")
    T_b = block.T_world_block
    yaw = grasp_yaw(T_b)
    above = down_pose(block.pos + [0, 0, 0.10], yaw)
    at = down_pose(block.pos, yaw)
    q_above = ik(cell, "blue", above, world.panda.q_neutral)
    q_at = ik(cell, "blue", at, q_above)
    arm.set_gripper(0.08, 70.0)
    move_to(cell, arm, q_above, duration=2.0)
    move_to(cell, arm, q_at, duration=1.0)
    assert np.linalg.norm(cell.hand_pose_world("blue")[:3, 3] - block.pos) < 5e-3
    arm.set_gripper(0.0, 40.0)
    cell.step(round(1.0 / cell.timestep))
    width = arm.gripper_width()
    assert width == pytest.approx(world.blocks.edge, abs=1e-3)
    assert arm.gripper_force() == pytest.approx(40.0, rel=0.05)
    z0 = cell.truth()[block.block_id].pos[2]
    move_to(cell, arm, q_above, duration=1.0, settle=0.5)
    lifted = cell.truth()[block.block_id]
    assert lifted.pos[2] - z0 == pytest.approx(0.10, abs=5e-3)
    tcp = cell.hand_pose_world("blue")[:3, 3]
    assert np.linalg.norm(lifted.pos - tcp) < 5e-3, "block slipped in the hand"
    assert arm.gripper_width() == pytest.approx(width, abs=1e-3)
    # the payload shows up as external torque
    assert np.linalg.norm(arm.tau_ext()) > 0.1


# ----------------------------------------------------------------------------- rendering


@pytest.fixture(scope="module")
def looking_down(world: WorldConfig) -> Iterator[SimCell]:
    """A cell whose blue camera looks straight down at the blue static platform from ~0.35 m (its
    renderers closed after the module's tests: one left to the garbage collector frees its EGL
    context on whatever thread runs it, an unraisable EGL_BAD_ACCESS)."""
    cell = SimCell(world, seed=3, teams=("blue",), camera=True)
    plat = cell.layout.platforms["blue/static"].centre
    T_ee_cam = cell.T_ee_camera("blue")
    # put the camera (not the TCP) over the platform centre, 0.35 m up
    T_goal = down_pose([0, 0, 0], math.pi / 2)
    cam_offset = T_goal[:3, :3] @ T_ee_cam[:3, 3]
    T_goal[:3, 3] = plat + np.array([0, 0, 0.35]) - cam_offset
    q = ik(cell, "blue", T_goal, world.panda.q_neutral)
    move_to(cell, cell.arm("blue"), q, duration=1.5, settle=0.5)
    with cell:
        yield cell


def test_camera_image_and_intrinsics(world: WorldConfig, looking_down: SimCell) -> None:
    img = looking_down.render_camera("blue")
    assert img.shape == (448, 800, 3) and img.dtype == np.uint8
    assert img.std() > 10, "blank image"
    fx, fy, cx, cy, w, h = looking_down.camera_intrinsics("blue")
    assert (w, h) == (800, 448)
    assert fx == pytest.approx(world.camera_fx, rel=1e-3) and fx == pytest.approx(494, abs=1)
    assert (cx, cy) == (399.5, 223.5)
    T_cam = looking_down.T_world_camera("blue")
    T_expect = looking_down.hand_pose_world("blue") @ looking_down.T_ee_camera("blue")
    assert np.allclose(T_cam, T_expect, atol=1e-6)
    ov = looking_down.render_overview(640, 360)
    assert ov.shape == (360, 640, 3) and ov.std() > 10


def _detect(img: npt.NDArray[np.uint8]) -> tuple[list[FloatArray], list[int]]:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(tag_dictionary(), params)
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
    if ids is None:
        return [], []
    return [np.asarray(c, dtype=np.float64).reshape(4, 2) for c in corners], [int(i) for i in ids.ravel()]


def _T_cam_tag(corners: FloatArray, K: FloatArray, edge: float) -> FloatArray:
    ok, rvec, tvec = cv2.solvePnP(tag_object_points(edge), corners, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    assert ok
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return T


def test_tags_detected_and_T_block_tag_consistent(world: WorldConfig, looking_down: SimCell) -> None:
    cell = looking_down
    img = cell.render_camera("blue")
    corners, ids = _detect(img)
    ours = [i for i in ids if world.is_block_tag(i)]
    assert len(ours) >= 1, f"no block tag detected (got {ids})"
    fx, fy, cx, cy, _, _ = cell.camera_intrinsics("blue")
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    T_world_cam = cell.T_world_camera("blue")
    truth = cell.truth()
    checked = 0
    for c, tag in zip(corners, ids):
        if not world.is_block_tag(tag):
            continue
        block_id, face = world.tag_info(tag)
        T_expect = truth[block_id].T_world_block @ T_block_tag(face, world.blocks.edge)
        T_seen = T_world_cam @ _T_cam_tag(c, K, world.tags.edge)
        assert np.linalg.norm(T_seen[:3, 3] - T_expect[:3, 3]) < 0.01, (tag, T_seen, T_expect)
        assert math.degrees(rot_angle(T_seen[:3, :3].T @ T_expect[:3, :3])) < 5.0, (tag, T_seen, T_expect)
        checked += 1
    assert checked >= 1


def test_cube_texture_mapping_all_faces(world: WorldConfig) -> None:
    """Every face of a textured cube, seen head-on, shows its own tag in the pose T_block_tag says."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 800, 448
    block_id = 9
    spec.add_texture(name="t", type=mujoco.mjtTexture.mjTEXTURE_CUBE,
                     cubefiles=[str(p) for p in block_texture_paths(world, block_id)])
    mat = spec.add_material(name="m", specular=0.0, shininess=0.0)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "t"
    h = world.blocks.edge / 2
    q_block = [0.8, 0.2, -0.3, 0.4]
    q_block = list(np.array(q_block) / np.linalg.norm(q_block))
    body = spec.worldbody.add_body(name="b", pos=[0.1, -0.2, 0.3], quat=q_block)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[h, h, h], material="m")
    spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], castshadow=False)
    fovy = world.camera_fovy_deg
    for f in range(6):
        T_tag = T_block_tag(f, world.blocks.edge)
        # MuJoCo camera 0.2 m out along the tag normal, looking back at it, image up = tag y
        pos = T_tag[:3, 3] + 0.2 * T_tag[:3, 2]
        R = np.stack([T_tag[:3, 0], T_tag[:3, 1], T_tag[:3, 2]], axis=1)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, R.reshape(9))
        body.add_camera(name=f"c{f}", pos=list(pos), quat=list(q), fovy=fovy)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    r = mujoco.Renderer(model, 448, 800)
    f_px = 224 / math.tan(math.radians(fovy) / 2)
    K = np.array([[f_px, 0, 399.5], [0, f_px, 223.5], [0, 0, 1.0]])
    Rb = np.zeros(9)
    mujoco.mju_quat2Mat(Rb, np.array(q_block))
    T_world_block = np.eye(4)
    T_world_block[:3, :3] = Rb.reshape(3, 3)
    T_world_block[:3, 3] = [0.1, -0.2, 0.3]
    try:
        for f in range(6):
            r.update_scene(data, camera=f"c{f}")
            corners, ids = _detect(r.render())
            assert ids == [world.face_tags(block_id)[f]], f"face {FACES[f]}: saw {ids}"
            cam = model.camera(f"c{f}").id
            T_wc = np.eye(4)
            T_wc[:3, :3] = data.cam_xmat[cam].reshape(3, 3)
            T_wc[:3, 3] = data.cam_xpos[cam]
            T_seen = T_wc @ np.diag([1.0, -1, -1, 1]) @ _T_cam_tag(corners[0], K, world.tags.edge)
            T_expect = T_world_block @ T_block_tag(f, world.blocks.edge)
            assert np.linalg.norm(T_seen[:3, 3] - T_expect[:3, 3]) < 3e-3, FACES[f]
            assert math.degrees(rot_angle(T_seen[:3, :3].T @ T_expect[:3, :3])) < 2.0, FACES[f]
    finally:
        r.close()


def test_two_teams_build_and_step(world: WorldConfig) -> None:
    with SimCell(world, seed=1, teams=("red", "blue"), camera=True, perturb=True) as cell:
        cell.step(50)
        for team in ("red", "blue"):
            arm = cell.arm(team)
            assert np.max(np.abs(arm.q() - world.panda.q_neutral)) < 1e-3
            base = world.robot(team).base_pos_world
            T_base_tcp = np.linalg.inv(world.robot(team).T_world_base) @ cell.hand_pose_world(team)
            assert np.linalg.norm(T_base_tcp[:3, 3] - dh_tcp(world, arm.q())[:3, 3]) < 1e-4, base
            assert not np.allclose(cell.T_ee_camera(team), world.T_ee_camera)  # perturbed extrinsics
            assert cell.render_camera(team).shape == (448, 800, 3)
        assert cell.layout.turntable_speed != world.turntable.speed
