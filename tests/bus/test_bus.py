"""The typed bus between real processes: pub/sub, bad samples, queries, liveliness, clock."""

from __future__ import annotations

import threading
import time
from typing import Callable

import pytest
import zenoh

from pickbus.bus import keys
from pickbus.bus.codec import encoding_for
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.errors import BusError, BusTimeout, KeyTypeError
from pickbus.v1 import camera_pb2, common_pb2, kinematics_pb2, robot_pb2


def _settle() -> None:
    time.sleep(0.3)  # let declarations propagate through the router


def test_typed_pub_sub_stamps_header(bus: BusConfig) -> None:
    with Node("a", bus) as a, Node("b", bus) as b:
        sub = b.subscribe(keys.JOINT_STATE, robot_pb2.JointState, arm="red")
        pub = a.publisher(keys.JOINT_STATE, robot_pb2.JointState, arm="red")
        _settle()
        for i in range(3):
            pub.put(robot_pb2.JointState(position=[float(i)] * 7), frame_id="blue/panda_link0")
        got = [sub.recv(timeout_s=2.0) for _ in range(3)]
        assert [m.header.seq for m in got] == [1, 2, 3]
        assert got[2].position[0] == 2.0
        assert got[0].header.frame_id == "blue/panda_link0"
        assert got[0].header.wall_ns > 0 and got[0].header.stamp_ns > 0


def test_bad_samples_are_counted_not_fatal(bus: BusConfig) -> None:
    k = keys.JOINT_TARGET.expr(bus.cell, arm="blue")
    with Node("rx", bus) as rx, Node("tx", bus) as tx:
        sub = rx.subscribe(keys.JOINT_TARGET, robot_pb2.JointTarget, arm="blue")
        _settle()
        # garbage bytes with the right encoding, a message of the wrong type, and plain bytes
        tx.session.put(k, b"\xff\xff\xff garbage", encoding=encoding_for(robot_pb2.JointTarget))
        tx.session.put(k, robot_pb2.GripperCommand(width=0.01).SerializeToString(),
                       encoding=encoding_for(robot_pb2.GripperCommand))
        tx.session.put(k, b"hello")
        tx.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm="blue").put(robot_pb2.JointTarget(command_id=7, position=[0.0] * 7))
        good = sub.recv(timeout_s=2.0)
        assert good.command_id == 7
        # the good target (control class: interactive priority, express) may overtake the raw puts
        deadline = time.monotonic() + 10.0
        while sub.rejected < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        c = rx.counters.snapshot()
        assert c.get("decode_error") == 1 and c.get("wrong_type") == 1 and c.get("bad_encoding") == 1
        assert sub.rejected == 3


def test_bounded_queue_latest_wins(bus: BusConfig) -> None:
    with Node("rx", bus, clock=False) as rx, Node("tx", bus, clock=False) as tx:
        sub = rx.subscribe(keys.CLOCK, common_pb2.Clock, queue_size=4)
        pub = tx.publisher(keys.CLOCK, common_pb2.Clock)
        _settle()
        for i in range(10):
            pub.put(common_pb2.Clock(sim_time_ns=i))
        deadline = time.monotonic() + 2
        while sub.received < 10 and time.monotonic() < deadline:
            time.sleep(0.01)
        q = sub.drain()
        assert [m.sim_time_ns for m in q] == [6, 7, 8, 9]
        assert sub.dropped == 6 and rx.counters.get("dropped") == 6


def test_query_typed_and_errors(bus: BusConfig) -> None:
    with Node("svc", bus) as svc, Node("cli", bus) as cli:
        def handler(req: kinematics_pb2.FKRequest) -> kinematics_pb2.FKResponse:
            if len(req.q) != 7:
                return kinematics_pb2.FKResponse(code=kinematics_pb2.KIN_MALFORMED_REQUEST, message="need 7")
            return kinematics_pb2.FKResponse(code=kinematics_pb2.KIN_OK)

        svc.queryable(keys.FK, kinematics_pb2.FKRequest, kinematics_pb2.FKResponse, handler)
        _settle()
        ok = cli.query(keys.FK, kinematics_pb2.FKRequest(q=[0.0] * 7), kinematics_pb2.FKResponse)
        assert ok.code == kinematics_pb2.KIN_OK
        bad = cli.query(keys.FK, kinematics_pb2.FKRequest(q=[0.0]), kinematics_pb2.FKResponse)
        assert bad.code == kinematics_pb2.KIN_MALFORMED_REQUEST
        # a request of another type on the wire (sent raw: the node refuses to send it typed)
        with pytest.raises(KeyTypeError, match="carries pickbus.v1.FKRequest, not pickbus.v1.JointTarget"):
            cli.query(keys.FK, robot_pb2.JointTarget(), kinematics_pb2.FKResponse)
        replies = list(cli.session.get(keys.FK.expr(bus.cell), payload=robot_pb2.JointTarget().SerializeToString(),
                                       encoding=encoding_for(robot_pb2.JointTarget), timeout=2.0))
        assert replies and replies[0].err is not None and "wrong_type" in replies[0].err.payload.to_string()
        with pytest.raises(BusTimeout):
            cli.query(keys.IK, kinematics_pb2.IKRequest(), kinematics_pb2.IKResponse, timeout_s=0.3)  # nobody answers
        assert svc.counters.get("wrong_type") == 1


def _listed(node: Node, ok: Callable[[list[str]], bool], tries: int = 5) -> bool:
    return any(ok(node.live_services(timeout_s=10.0)) for _ in range(tries))


def test_liveliness_lists_services(bus: BusConfig) -> None:
    with Node("alpha", bus) as watcher:
        seen: list[tuple[str, bool]] = []
        events = {True: threading.Event(), False: threading.Event()}

        def on(name: str, alive: bool) -> None:
            seen.append((name, alive))
            if name == "beta":
                events[alive].set()

        watcher.watch_alive("*", on)
        beta = Node("beta", bus)
        assert events[True].wait(20.0), f"beta's token never seen: {seen}"
        # the query ends at the router's final reply: a long timeout costs nothing but covers a starved
        # router; asked again while it does not list beta yet (under three test workers one answer, once,
        # listed no token though the token had been seen)
        assert _listed(watcher, lambda names: "beta" in names), "beta's token never listed"
        beta.close()
        assert events[False].wait(20.0), f"beta's token never seen to vanish: {seen}"
        assert _listed(watcher, lambda names: "beta" not in names), "beta's token still listed"
        assert ("beta", True) in seen and ("beta", False) in seen


def test_bus_clock_follows_sim_time(bus: BusConfig) -> None:
    with Node("sim", bus, clock=False) as sim, Node("svc", bus) as svc:
        assert svc.clock.source == "wall"
        pub = sim.publisher(keys.CLOCK, common_pb2.Clock)
        _settle()
        pub.put(common_pb2.Clock(sim_time_ns=5_000_000_000))
        assert svc.clock.wait_for_sim(2.0)
        time.sleep(0.1)
        assert svc.clock.source == "sim" and svc.clock.now() == pytest.approx(5.0)
        # sleeping 1 s of bus time ends only when sim time advances, however fast
        done = threading.Event()

        def sleep_then_set() -> None:
            svc.clock.sleep(1.0)
            done.set()

        threading.Thread(target=sleep_then_set, daemon=True).start()
        time.sleep(0.2)
        assert not done.is_set()
        for t in range(5_100_000_000, 6_200_000_000, 100_000_000):
            pub.put(common_pb2.Clock(sim_time_ns=t))
        assert done.wait(2.0)


def test_endpoints_are_declared_from_the_key_table(bus: BusConfig) -> None:
    with Node("decl", bus, clock=False, liveliness=False) as node:
        pub = node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm="red")
        assert pub.key == f"pickbus/{bus.cell}/robot/red/joint_target"
        # the row's type is the only one a key carries: a mismatch fails at declaration, naming both
        with pytest.raises(KeyTypeError, match=r"'joint_state' \(pickbus/.*/robot/blue/joint_state\) carries "
                                               r"pickbus.v1.JointState, not pickbus.v1.JointTarget"):
            node.publisher(keys.JOINT_STATE, robot_pb2.JointTarget, arm="blue")
        with pytest.raises(KeyTypeError, match="carries pickbus.v1.GripperResult, not pickbus.v1.FKResponse"):
            node.queryable(keys.GRIPPER_ACTION, robot_pb2.GripperCommand, kinematics_pb2.FKResponse,
                           lambda r: kinematics_pb2.FKResponse(), arm="red")
        with pytest.raises(KeyTypeError, match="is a query key"):
            node.subscribe(keys.FK, kinematics_pb2.FKRequest)
        with pytest.raises(KeyTypeError, match="is a pub key"):
            node.query(keys.CLOCK, common_pb2.Clock(), common_pb2.Clock)
        with pytest.raises(KeyError, match="needs an arm"):
            node.subscribe(keys.JOINT_STATE, robot_pb2.JointState)
        with pytest.raises(KeyError, match="concrete key"):
            node.publisher(keys.JOINT_STATE, robot_pb2.JointState, arm="*")
        with pytest.raises(KeyTypeError):  # a message of another type than the publisher's
            pub.put(robot_pb2.StopCommand())  # type: ignore[arg-type]
        every_arm = node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, arm="*")
        assert every_arm.key == f"pickbus/{bus.cell}/robot/*/joint_state"


def test_traffic_classes_reach_the_wire_as_zenoh_priorities(bus: BusConfig) -> None:
    """A command crosses the router at interactive priority and express, an image at the lowest data
    priority: a router's queue never holds a joint target behind camera frames."""
    got: dict[str, zenoh.Sample] = {}

    def keep(name: str) -> Callable[[zenoh.Sample], None]:
        return lambda sample: None if name in got else got.update({name: sample})

    with Node("a", bus) as a:
        session = a.session
        subs = [session.declare_subscriber(keys.key(row, bus.cell, arm="red"), keep(row.name))
                for row in (keys.JOINT_TARGET, keys.JOINT_STATE, keys.CAMERA_IMAGE)]
        with Node("b", bus) as b:
            target = b.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm="red")
            state = b.publisher(keys.JOINT_STATE, robot_pb2.JointState, arm="red")
            image = b.publisher(keys.CAMERA_IMAGE, camera_pb2.CameraImage, arm="red")
            _settle()
            target.put(robot_pb2.JointTarget())
            state.put(robot_pb2.JointState())
            image.put(camera_pb2.CameraImage())
            deadline = time.monotonic() + 5.0
            while len(got) < 3 and time.monotonic() < deadline:
                time.sleep(0.05)
        for s in subs:
            s.undeclare()
    assert got["joint_target"].priority == zenoh.Priority.INTERACTIVE_HIGH and got["joint_target"].express
    assert got["joint_state"].priority == zenoh.Priority.DATA_HIGH
    assert got["camera_image"].priority == zenoh.Priority.DATA_LOW


def test_a_query_on_a_closed_session_is_a_bus_error(bus: BusConfig) -> None:
    """A thread still asking when its node closes (a lease check at shutdown) gets the library's
    BusError, never zenoh's own exception escaping its thread."""
    node = Node("closing", bus)
    node.session.close()
    with pytest.raises(BusError, match="closed"):
        node.query(keys.LEASE, robot_pb2.LeaseRequest(action=robot_pb2.LeaseRequest.QUERY), robot_pb2.LeaseReply,
                   arm="red", timeout_s=1.0)
    node.close()
