"""``pickbus send``: command an arm from the shell (a separate process on the bus).

  pickbus send joints --arm blue 0 -0.785 0 -2.356 0 1.571 0.785
  pickbus send gripper --arm blue move 0.08
  pickbus send gripper --arm blue grasp 0.05 --force 40
  pickbus send stop --arm blue
  pickbus send recover --arm blue       # clear a reflex (libfranka automatic error recovery)

Waits for the bridge's ``command_result`` and prints it; exit code 0 if accepted, 3 if refused.
A joint target or gripper command is sent under the arm's exclusive lease: ``send`` acquires it
(``--takeover`` takes it from its holder deliberately) and releases it once answered (the arm goes
on); while another service holds it (a strategy in a match) it fails with exit code 3 and a message
naming the holder. A stop needs no lease.
"""

from __future__ import annotations

import argparse
import json
import time

from google.protobuf import json_format

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node, Subscriber
from pickbus.client.lease import LeaseError, lease_for
from pickbus.v1 import robot_pb2

INTERMIXED = True
HELP = "Send a joint target, a gripper command, a stop or a recover to an arm and print the bridge's answer."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", choices=("joints", "gripper", "stop", "recover"))
    parser.add_argument("values", nargs="*", help="joints: 7 angles (rad); gripper: move|grasp|stop|homing [width]")
    parser.add_argument("--arm", default="blue", choices=keys.ARMS)
    parser.add_argument("--speed", type=float, default=0.1, help="gripper speed, m/s")
    parser.add_argument("--force", type=float, default=40.0, help="grasp force, N")
    parser.add_argument("--velocity-scale", type=float, default=1.0)
    parser.add_argument("--wait", action="store_true", help="joints: wait for ARRIVED")
    parser.add_argument("--timeout", type=float, default=5.0, help="wall seconds to wait for the answer")
    parser.add_argument("--takeover", action="store_true",
                        help="take the arm's lease from its holder (who sees it on lease_state)")
    parser.add_argument("--cell", default=None)
    parser.add_argument("--router", default=None)


def run(args: argparse.Namespace) -> int:
    cfg = BusConfig.from_env(cell=args.cell, connect=args.router)
    cid = time.time_ns() // 1000 % (1 << 53)
    with Node("cli-send", cfg) as node:   # its liveliness token renews the lease while it runs
        res = node.subscribe(keys.COMMAND_RESULT, robot_pb2.CommandResult, arm=args.arm)
        motion = node.subscribe(keys.MOTION_STATE, robot_pb2.MotionState, arm=args.arm)
        time.sleep(0.3)
        lease = lease_for(node, args.arm)
        lease_id = ""
        if args.what != "stop":
            try:
                lease_id = lease.acquire(takeover=args.takeover)
            except LeaseError as exc:
                print(json.dumps({"error": f"no lease on arm {args.arm}: {exc.message}", "code": exc.code,
                                  "holder": lease.holder}))
                return 3
            except Exception as exc:   # no bridge answering the lease query
                print(json.dumps({"error": f"cannot ask robot/{args.arm} for its lease: {exc}"}))
                return 2
        try:
            return _send(args, node, res, motion, cid, lease_id)
        finally:
            lease.release()   # the arm goes on; a vanished holder would brake it


def _send(args: argparse.Namespace, node: Node, res: "Subscriber[robot_pb2.CommandResult]",
          motion: "Subscriber[robot_pb2.MotionState]", cid: int, lease_id: str) -> int:
    G = robot_pb2.GripperCommand
    if args.what == "joints":
        target = robot_pb2.JointTarget(command_id=cid, position=[float(v) for v in args.values],
                                       velocity_scale=args.velocity_scale, lease=lease_id)
        node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm=args.arm).put(target)
    elif args.what == "gripper":
        modes = {"move": G.MOVE, "grasp": G.GRASP, "stop": G.STOP, "homing": G.HOMING}
        mode = modes.get(args.values[0] if args.values else "", G.MODE_UNSPECIFIED)
        width = float(args.values[1]) if len(args.values) > 1 else 0.0
        grip = G(command_id=cid, mode=mode, width=width, speed=args.speed, force=args.force,
                 epsilon_inner=0.01, epsilon_outer=0.01, lease=lease_id)
        node.publisher(keys.GRIPPER_COMMAND, G, arm=args.arm).put(grip)
    elif args.what == "recover":
        node.publisher(keys.RECOVER, robot_pb2.RecoverCommand, arm=args.arm).put(
            robot_pb2.RecoverCommand(command_id=cid, lease=lease_id))
    else:
        node.publisher(keys.STOP, robot_pb2.StopCommand, arm=args.arm).put(
            robot_pb2.StopCommand(command_id=cid))
    deadline = time.monotonic() + args.timeout
    answer = None
    while time.monotonic() < deadline:
        try:
            r = res.recv(timeout_s=max(0.01, deadline - time.monotonic()))
        except Exception:
            break
        if r.command_id == cid:
            answer = r
            break
    if answer is None:
        print(json.dumps({"error": f"no answer from robot/{args.arm} within {args.timeout} s"}))
        return 2
    print(json.dumps(json_format.MessageToDict(answer)))
    if answer.accepted and args.what == "joints" and args.wait:
        m = motion.wait_latest(args.timeout * 6, lambda s: s.command_id == cid and s.phase == robot_pb2.MotionState.ARRIVED)
        print(json.dumps(json_format.MessageToDict(m)))
    return 0 if answer.accepted else 3
