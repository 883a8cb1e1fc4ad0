"""``pickbus demo``: the main job on the embedded default.

Default: one full match with the best strategy (``pickbus match``), writing ``match.json``,
``match.mp4`` (overview camera) and ``match.mcap`` (the whole bus) into ``--out``.

``--scripted``: a quick scripted pick of one static block over the bus (router, sim, kinematics,
gripper from compose.yaml), by a separate client process (this one) using only the client API and
the arm camera: spot the static platform, localise the nearest block from its top AprilTag, hover,
look again, descend, grasp, lift, carry it to the goal platform, place it, retreat. Writes
``camera.png`` (arm camera at the spotting pose), ``overview.png`` (fixed overview camera at the
end), the service logs and ``demo.json`` (also the last stdout line).

Both run on the local launcher's supervisor (:mod:`pickbus.launch`): a service that exits is
restarted by its compose restart policy and counted in the JSON's ``restarts``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.client import Arm, Gripper
from pickbus.launch import Stack, interrupt_on_term, load_graph
from pickbus.log import setup_logging
from pickbus.geometry import FloatArray as Arr, wrap_grasp_yaw
from pickbus.kin.poses import top_down_pose
from pickbus.v1 import camera_pb2, sim_pb2
from pickbus.world.config import WorldConfig, load_world
from pickbus.world.tags import T_block_tag, tag_dictionary, tag_object_points

HELP = "Run the demo job (router, sim, kinematics + a scripted pick over the bus); outputs under --out."

SERVICES = ("router", "sim", "kinematics", "gripper")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="runs", help="output folder (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--team", default="blue", choices=keys.ARMS)
    parser.add_argument("--speed", default="max", help="sim pacing: 1, 4, max")
    parser.add_argument("--scripted", action="store_true", help="the quick scripted single pick instead of a match")
    parser.add_argument("--strategy", default="predictive", help="match: the policy (default %(default)s)")
    parser.add_argument("--duration", type=float, default=240.0, help="match: length in sim seconds")


def _image(msg: camera_pb2.CameraImage) -> npt.NDArray[np.uint8]:
    return np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)


def _locate_top_tags(world: WorldConfig, img: npt.NDArray[np.uint8], msg: camera_pb2.CameraImage,
                     T_base_cam: Arr) -> list[tuple[int, Arr]]:
    """(block_id, T_base_block) of blocks whose top-face tag is seen (demo-grade; perception does it properly)."""
    det = cv2.aruco.ArucoDetector(tag_dictionary())
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
    if ids is None:
        return []
    K = np.array([[msg.intrinsics.fx, 0, msg.intrinsics.cx], [0, msg.intrinsics.fy, msg.intrinsics.cy], [0, 0, 1]])
    out = []
    for c, tid in zip(corners, ids.ravel()):
        if not world.is_block_tag(int(tid)):
            continue
        ok, rvec, tvec = cv2.solvePnP(tag_object_points(world.tags.edge), c.reshape(4, 2), K, None,
                                      flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            continue
        T_cam_tag = np.eye(4)
        T_cam_tag[:3, :3] = cv2.Rodrigues(rvec)[0]
        T_cam_tag[:3, 3] = tvec.ravel()
        T_base_tag = T_base_cam @ T_cam_tag
        if T_base_tag[2, 2] < 0.9:  # only tags facing up
            continue
        block_id, face = world.tag_info(int(tid))
        out.append((block_id, T_base_tag @ np.linalg.inv(T_block_tag(face, world.blocks.edge))))
    return out


def _pick_and_place(node: Node, world: WorldConfig, team: str, out: Path) -> dict[str, object]:
    arm, hand = Arm(node, team), Gripper(node, team)
    cam = node.subscribe(keys.CAMERA_IMAGE, camera_pb2.CameraImage, queue_size=1, arm=team)
    edge = world.blocks.edge
    plat = world.world_to_base(team, [*world.teams[team].static_platform_xy, world.platform.top_z])
    goal = world.world_to_base(team, [*world.teams[team].goal_platform_xy, world.platform.top_z])
    T_ee_cam = world.T_ee_camera
    hand.open()
    # spotting pose: camera (5 cm off the TCP) ~0.45 m above the static platform
    arm.move_to_pose(top_down_pose(plat[0] - 0.05, plat[1], plat[2] + 0.45, 0.0))
    node.clock.sleep(0.2)
    t_arrive = node.clock.now_ns()
    msg = cam.wait_latest(10.0, lambda m: m.header.stamp_ns > t_arrive)
    img = _image(msg)
    cv2.imwrite(str(out / "camera.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    blocks = _locate_top_tags(world, img, msg, arm.fk() @ T_ee_cam)
    if not blocks:
        return {"ok": False, "reason": "no block tag seen from the spotting pose"}
    block_id, T_b = min(blocks, key=lambda b: float(np.linalg.norm(b[1][:2, 3] - plat[:2])))
    p = T_b[:3, 3]
    yaw = wrap_grasp_yaw(float(np.arctan2(T_b[1, 0], T_b[0, 0])))
    # second look from the hover pose, as the report does
    arm.move_to_pose(top_down_pose(p[0] - 0.05, p[1], p[2] + 0.15, yaw))
    node.clock.sleep(0.2)
    t_arrive = node.clock.now_ns()
    msg = cam.wait_latest(10.0, lambda m: m.header.stamp_ns > t_arrive)
    refined = [b for b in _locate_top_tags(world, _image(msg), msg, arm.fk() @ T_ee_cam) if b[0] == block_id]
    if refined:
        T_b = refined[0][1]
        p = T_b[:3, 3]
        yaw = wrap_grasp_yaw(float(np.arctan2(T_b[1, 0], T_b[0, 0])))
    arm.move_to_pose(top_down_pose(p[0], p[1], p[2] + 0.15, yaw))
    arm.move_to_pose(top_down_pose(p[0], p[1], p[2], yaw), velocity_scale=0.3)
    held = hand.grasp(edge, force=40.0)
    arm.move_to_pose(top_down_pose(p[0], p[1], p[2] + 0.15, yaw), velocity_scale=0.5)
    if not held or not hand.is_grasped():
        return {"ok": False, "reason": "grasp failed", "block": world.block(block_id).name}
    place_z = goal[2] + edge / 2 + 0.003
    arm.move_to_pose(top_down_pose(goal[0], goal[1], place_z + 0.15, 0.0))
    arm.move_to_pose(top_down_pose(goal[0], goal[1], place_z, 0.0), velocity_scale=0.3)
    hand.open()
    arm.move_to_pose(top_down_pose(goal[0], goal[1], place_z + 0.15, 0.0))
    return {"ok": True, "block": world.block(block_id).name, "held": held}


def _match(args: argparse.Namespace, out: Path) -> int:
    from pickbus.cli import match

    from pickbus.cli.main import OneLineParser

    p = OneLineParser(prog="pickbus demo")
    match.add_arguments(p)
    margs = p.parse_args(["--seed", str(args.seed), "--team", args.team, "--strategy", args.strategy,
                          "--speed", args.speed, "--duration", str(args.duration),
                          "--record", str(out / "match.mcap"), "--video", str(out / "match.mp4"),
                          "--logs", str(out / "logs")])
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = match.run(margs)
    line = buf.getvalue().strip().splitlines()[-1] if buf.getvalue().strip() else "{}"
    (out / "match.json").write_text(line + "\n")
    print(line)
    return rc


def run(args: argparse.Namespace) -> int:
    setup_logging("demo", None, "text")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "match.mcap").exists() and not args.scripted:
        (out / "match.mcap").rename(out / f"match.{int(time.time())}.mcap")  # the recorder never overwrites
    if not args.scripted:
        return _match(args, out)
    world = load_world()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = "demo"
    t0 = time.monotonic()
    stack = Stack(endpoint, out / "logs", load_graph(), supervise=True, restart={"sim": "no"})
    overrides = {n: {"PICKBUS_CELL": cell, "PICKBUS_TEAMS": args.team} for n in SERVICES}
    overrides["sim"].update({"PICKBUS_SEED": str(args.seed), "PICKBUS_SPEED": args.speed})
    with interrupt_on_term(), stack:
        stack.start(list(SERVICES), overrides, {"sim": ["--overview-rate", "2"]})
        with Node("demo", BusConfig(cell=cell, connect=(endpoint,))) as node:
            if not node.clock.wait_for_sim(90.0):
                raise SystemExit(f"the sim did not start; see {out / 'logs' / 'sim.log'}")
            overview = node.subscribe(keys.OVERVIEW_IMAGE, camera_pb2.CameraImage, queue_size=1)
            truth = node.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth, queue_size=1)
            time.sleep(1.0)
            result = _pick_and_place(node, world, args.team, out)
            node.clock.sleep(1.0)
            ov = overview.wait_latest(30.0)
            cv2.imwrite(str(out / "overview.png"), cv2.cvtColor(_image(ov), cv2.COLOR_RGB2BGR))
            # referee-style check from ground truth (the pick itself never read it)
            t = truth.wait_latest(10.0)
            gxy = np.asarray(world.teams[args.team].goal_platform_xy)
            on_goal = [b.block_id for b in t.blocks
                       if np.linalg.norm([b.pose.position.x - gxy[0], b.pose.position.y - gxy[1]]) < 0.125
                       and b.pose.position.z > world.platform.top_z]
            result.update({"on_goal_platform": on_goal, "sim_time_s": round(node.clock.now(), 3),
                           "wall_time_s": round(time.monotonic() - t0, 1), "seed": args.seed, "team": args.team,
                           "outputs": [str(out / "camera.png"), str(out / "overview.png")],
                           "restarts": stack.restarts()})
    (out / "demo.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result))
    return 0 if result.get("ok") and result.get("on_goal_platform") else 1
