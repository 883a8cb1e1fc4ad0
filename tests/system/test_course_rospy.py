"""``rospy.Publisher`` / ``rospy.Subscriber`` of the course layer (:mod:`pickbus.course.topics`).

- Against a real router, the bus messages published by a test node (what the sim would send): a
  Subscriber on the course's ``/joint_states`` gets ``sensor_msgs/JointState`` (the nine joints in
  Gazebo's order, the arm's seven positions, each finger half the gripper's opening) at the
  course's 100 Hz; ``/image_raw`` an ``rgb8`` Image of the frame's size (a JPEG frame decoded),
  ``/camera_info`` the intrinsics, ``/depth/depth/image_raw`` the middle camera's ``32FC1`` depth.
- The script's own topics: a Publisher's messages reach a Subscriber of the same name (with
  ``callback_args``) and a raw bus subscriber on the documented key (``RosMessage``, JSON); a
  latched one reaches a later Subscriber; ``queue_size`` keeps the newest (drops counted); a
  callback that raises is counted and the next message still comes; another type is dropped.
- Refusals: a Publisher on ``/joint_states`` (CourseError), a Subscriber of another type on a cell
  topic, on a course name the cell does not carry, with a class the layer lacks (UnsupportedCall).
- Under the secure profile the script's identity publishes and reads its own topics.
- A course script with ``rospy.Subscriber`` / ``Publisher`` under ``pickbus course run`` (lockstep):
  the arm's state before ENTER, every joint state of its 1.5 s at 100 Hz, camera frames, its own
  message back one step later.
(Messages round-tripping as JSON, no bus: tests/unit/test_course_rospy.py.)
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import cv2
import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.course import CourseError, UnsupportedCall, topics
from pickbus.course import ros_msgs as M
from pickbus.course.rospy_api import ROSException
from pickbus.course.session import CourseSession, install
from pickbus.security.acl import acl
from pickbus.testing.match_runner import last_json, run_course
from pickbus.testing.security import TestBus
from pickbus.v1 import camera_pb2, course_pb2, robot_pb2 as R
from pickbus.world.config import load_world

TEAM = "blue"
WORLD = load_world()


def until(cond: Callable[[], bool], action: Callable[[], object] = lambda: None, timeout_s: float = 15.0,
          period_s: float = 0.02) -> None:
    """Do ``action`` every ``period_s`` wall s until ``cond()`` (the subscriptions take a moment to
    reach the router); AssertionError after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "timed out"
        action()
        time.sleep(period_s)


@pytest.fixture()
def course(bus: BusConfig) -> Iterator[CourseSession]:
    """The script's session (not started: no bridge here) on a real router, as ``session()`` gives it."""
    s = CourseSession(TEAM, bus, world=WORLD)
    install(s)
    try:
        yield s
    finally:
        install(None)
        s.close()


def test_joint_states_are_the_courses_at_its_rate(course: CourseSession, bus: BusConfig) -> None:
    got: list[M.JointState] = []
    arm: list[M.JointState] = []
    fingers: list[M.JointState] = []
    topics.Subscriber("/joint_states", M.JointState, got.append, queue_size=10)
    topics.Subscriber("/franka_ros_interface/custom_franka_state_controller/joint_states", M.JointState, arm.append)
    topics.Subscriber("/franka_gripper/joint_states", M.JointState, fingers.append)
    q = [0.1, -0.7, 0.05, -2.3, 0.02, 1.6, 0.8]
    stamp = [1_000_000_000]
    with Node("fake-sim", bus) as sim:
        js_pub = sim.publisher(keys.JOINT_STATE, R.JointState, arm=TEAM)
        g_pub = sim.publisher(keys.GRIPPER_STATE, R.GripperState, arm=TEAM)

        def step() -> None:   # the bridge: a joint state every 2 ms of bus time, the gripper at 50 Hz
            if stamp[0] % 20_000_000 == 0:
                g = R.GripperState(width=0.06, speed=0.01, force=0.0)
                g.header.stamp_ns = stamp[0]
                g_pub.put(g)
            m = R.JointState(position=q, velocity=[0.5] * 7, effort_ext=[1.0] * 7)
            m.header.stamp_ns = stamp[0]
            js_pub.put(m)
            stamp[0] += 2_000_000

        until(lambda: len(got) >= 8 and len(arm) >= 3 and len(fingers) >= 2, step, period_s=0.002)
    m = got[-1]
    assert m.name == list(topics.SIM_JOINTS) and m.name[:3] == ["panda_finger_joint1", "panda_finger_joint2",
                                                               "panda_joint1"]
    by_name = dict(zip(m.name, m.position))
    assert [by_name[f"panda_joint{i}"] for i in range(1, 8)] == q
    assert by_name["panda_finger_joint1"] == by_name["panda_finger_joint2"] == pytest.approx(0.03)
    assert len(m.velocity) == len(m.effort) == 9 and m.velocity[2:] == [0.5] * 7 and m.effort[2:] == [1.0] * 7
    # the course's 100 Hz of bus time, stamped with the readings' bus time
    stamps = [g.header.stamp.to_nsec() for g in got]
    assert all(b - a >= 10_000_000 for a, b in zip(stamps, stamps[1:])), stamps
    assert all(s % 10_000_000 == 0 for s in stamps[1:]), stamps
    assert arm[-1].name == list(topics.ARM_JOINTS) and arm[-1].position == q
    assert fingers[-1].name == list(topics.FINGER_JOINTS) and fingers[-1].position == pytest.approx([0.03, 0.03])


def _frame(encoding: str, w: int, h: int, rgb: np.ndarray | None = None) -> camera_pb2.CameraImage:
    E = camera_pb2.CameraImage
    img = E(width=w, height=h)
    img.header.stamp_ns = 2_000_000_000
    img.intrinsics.CopyFrom(camera_pb2.CameraIntrinsics(width=w, height=h, fx=500.0, fy=501.0, cx=w / 2, cy=h / 2))
    if encoding == "rgb8":
        assert rgb is not None
        img.encoding, img.step, img.data = E.RGB8, w * 3, rgb.tobytes()
    elif encoding == "jpeg":
        assert rgb is not None
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        img.encoding, img.data = E.JPEG, buf.tobytes()
    else:
        img.encoding, img.step = E.DEPTH_32FC1, w * 4
        img.data = np.full((h, w), 1.25, dtype="<f4").tobytes()
    return img


def test_the_cameras_are_images_and_camera_info(course: CourseSession, bus: BusConfig) -> None:
    w, h = 800, 448
    rgb = np.zeros((h, w, 3), dtype=np.uint8)
    rgb[:, :, 0] = 200            # red
    rgb[100:200, 300:400] = (0, 0, 255)
    images: list[M.Image] = []
    jpegs: list[M.Image] = []
    infos: list[M.CameraInfo] = []
    depth: list[M.Image] = []
    topics.Subscriber("/image_raw", M.Image, images.append, queue_size=1)
    topics.Subscriber("/camera_info", M.CameraInfo, infos.append, queue_size=1)
    topics.Subscriber("/depth/depth/image_raw", M.Image, depth.append, queue_size=1)
    with Node("fake-sim", bus) as sim:
        cam = sim.publisher(keys.CAMERA_IMAGE, camera_pb2.CameraImage, arm=TEAM)
        mid = sim.publisher(keys.MID_DEPTH, camera_pb2.CameraImage)
        raw, jpeg, d = _frame("rgb8", w, h, rgb), _frame("jpeg", w, h, rgb), _frame("depth", 64, 48)
        until(lambda: bool(images and infos and depth), lambda: (cam.put(raw), mid.put(d)), period_s=0.05)
        im = images[-1]
        topics.Subscriber("/camera/image_raw", M.Image, jpegs.append, queue_size=1)
        until(lambda: bool(jpegs), lambda: cam.put(jpeg), period_s=0.05)
    assert (im.width, im.height, im.encoding, im.step, im.is_bigendian) == (w, h, "rgb8", w * 3, 0)
    assert im.data == rgb.tobytes() and im.header.frame_id == "camera" and im.header.stamp.to_sec() == 2.0
    dec = np.frombuffer(jpegs[-1].data, dtype=np.uint8).reshape(h, w, 3)   # JPEG on the bus: rgb8 here
    assert jpegs[-1].encoding == "rgb8" and np.abs(dec.astype(int) - rgb.astype(int)).mean() < 3.0
    ci = infos[-1]
    assert (ci.width, ci.height, ci.distortion_model) == (w, h, "plumb_bob") and ci.D == [0.0] * 5
    assert ci.K == [500.0, 0.0, 400.0, 0.0, 501.0, 224.0, 0.0, 0.0, 1.0] and ci.P[:3] == [500.0, 0.0, 400.0]
    dm = depth[-1]
    assert (dm.width, dm.height, dm.encoding, dm.step) == (64, 48, "32FC1", 256)
    assert np.all(np.frombuffer(dm.data, dtype="<f4") == 1.25)


def test_own_topics_reach_subscribers_and_the_bus(course: CourseSession, bus: BusConfig) -> None:
    got: list[tuple[M.PointStamped, Any]] = []
    raw: list[course_pb2.RosMessage] = []
    sub = topics.Subscriber("vis/trace", M.PointStamped, lambda m, a: got.append((m, a)), callback_args="mine")
    key = keys.STRATEGY_ROS.expr(bus.cell, TEAM, topic="vis/trace")
    assert sub.key == key == f"pickbus/{bus.cell}/strategy/{TEAM}/ros/vis/trace"
    with Node("watch", bus) as watch:
        watch.subscribe(keys.STRATEGY_ROS, course_pb2.RosMessage, raw.append, arm=TEAM, topic="**")
        pub = topics.Publisher("/vis/trace", M.PointStamped, queue_size=10)
        z: Any = np.float32(0.125)   # numpy values, as scripts put them in messages
        msg = M.PointStamped(M.Header(frame_id="base"), M.Point(0.5, np.float64(-0.25), z))
        until(lambda: bool(got and raw), lambda: pub.publish(msg))
        assert pub.get_num_connections() == 1
    m, arg = got[-1]
    assert arg == "mine" and (m.point.x, m.point.y, m.point.z) == (0.5, -0.25, 0.125)
    assert m.header.frame_id == "base" and m.header.seq >= 1
    r = raw[-1]
    assert r.type == "geometry_msgs/PointStamped" and r.header.frame_id == "base" and r.header.stamp_ns > 0
    assert json.loads(r.json)["point"] == {"x": 0.5, "y": -0.25, "z": 0.125}
    # publish takes the fields too, as rospy; another message type or after unregister: ROSException
    strings: list[str] = []
    topics.Subscriber("/chatter", M.String, lambda s: strings.append(s.data))
    chat = topics.Publisher("/chatter", M.String)
    until(lambda: "hi" in strings, lambda: chat.publish("hi"))
    with pytest.raises(ROSException):
        chat.publish(M.Int32(3))
    chat.unregister()
    with pytest.raises(ROSException):
        chat.publish("late")


def test_queue_latch_errors_and_types(course: CourseSession) -> None:
    # queue_size=1: while the callback is busy only the newest message waits; the others are counted
    started, release = threading.Event(), threading.Event()
    got: list[str] = []

    def slow(m: M.String) -> None:
        got.append(m.data)
        started.set()
        release.wait(10.0)

    sub = topics.Subscriber("/work", M.String, slow, queue_size=1)
    pub = topics.Publisher("/work", M.String)
    until(started.is_set, lambda: pub.publish("0"))
    base = sub.received
    for i in range(1, 6):
        pub.publish(str(i))
        until(lambda: sub.received >= base + i)
    release.set()
    until(lambda: len(got) >= 2 and got[-1] == "5")
    assert got == ["0", "5"] and sub.dropped >= 4 and sub.dropped == sub.received - 2 and sub.errors == 0
    sub.unregister()
    # a callback that raises is counted (and printed), the next message still comes
    ok: list[str] = []

    def picky(m: M.String) -> None:
        if m.data == "bad":
            raise ValueError("the script's bug")
        ok.append(m.data)

    psub = topics.Subscriber("/picky", M.String, picky)
    ppub = topics.Publisher("/picky", M.String)
    until(lambda: psub.errors >= 1, lambda: ppub.publish("bad"))
    until(lambda: bool(ok), lambda: ppub.publish("good"))
    assert course.node.counters.get("rospy_callback_error") >= 1
    # another ROS type on the name: dropped and counted, never handed to the callback
    ints: list[M.Int32] = []
    isub = topics.Subscriber("/picky", M.Int32, ints.append)
    until(lambda: isub.rejected >= 1, lambda: ppub.publish("x"))
    assert not ints and course.node.counters.get("rospy_wrong_type") >= 1
    # latched: a later subscriber of this process gets the last message at once
    topics.Publisher("/config", M.Float64, latch=True).publish(2.5)
    later: list[float] = []
    topics.Subscriber("/config", M.Float64, lambda m: later.append(m.data))
    until(lambda: later == [2.5])


def test_refusals_name_the_call(course: CourseSession) -> None:
    with pytest.raises(CourseError, match="/joint_states is the cell's topic"):
        topics.Publisher("/joint_states", M.JointState, queue_size=1)
    with pytest.raises(UnsupportedCall, match=r"carries sensor_msgs/JointState .*not sensor_msgs/Image"):
        topics.Subscriber("/joint_states", M.Image, lambda m: None)
    with pytest.raises(UnsupportedCall, match=r"rospy.Subscriber is not supported for topic '/gazebo/model_states'"):
        topics.Subscriber("/gazebo/model_states", M.Pose, lambda m: None)
    with pytest.raises(UnsupportedCall, match=r"Publisher is not supported for topic '/tf'.*TransformBroadcaster"):
        topics.Publisher("/tf", M.TransformStamped)
    with pytest.raises(UnsupportedCall, match="Marker is not a message class"):
        class Marker:   # a visualization_msgs class the layer lacks
            _type = "visualization_msgs/Marker"
        topics.Publisher("/vis/ellip", Marker)
    with pytest.raises(NotImplementedError, match="object"):
        topics.Subscriber("/mine", object, lambda m: None)
    with pytest.raises(ValueError, match="not a legal ROS name"):
        topics.Subscriber("/bad name", M.String)
    assert topics.resolve_name("vis//trace/") == "/vis/trace"
    from pickbus.course import rospy_api

    rospy_api.init_node("team_script")
    assert topics.resolve_name("~debug") == "/team_script/debug"


def test_the_scripts_identity_publishes_and_reads_its_own_topics_under_secure(tmp_path: Path) -> None:
    rules = {r["id"]: r["key_exprs"] for r in acl("c")["rules"]}
    assert "pickbus/c/strategy/blue/ros/**" in rules["strategy-blue:pub"]
    assert "pickbus/c/strategy/blue/ros/**" in rules["strategy-blue:sub"]
    assert not any("/red/" in e for e in rules["strategy-blue:pub"] + rules["strategy-blue:sub"])
    with TestBus(tmp_path, cell="rossecure", secure=True) as tb:
        s = CourseSession(TEAM, tb.config(f"strategy-{TEAM}"), world=WORLD)
        install(s)
        try:
            got: list[str] = []
            raw: list[course_pb2.RosMessage] = []
            topics.Subscriber("/vis/status", M.String, lambda m: got.append(m.data))
            with Node("tests", tb.config("tests")) as w, Node("strategy-red", tb.config("strategy-red")) as red:
                w.subscribe(keys.STRATEGY_ROS, course_pb2.RosMessage, raw.append, arm=TEAM, topic="**")
                pub = topics.Publisher("/vis/status", M.String)
                until(lambda: "blue" in got and bool(raw), lambda: pub.publish("blue"))
                # the other team's script cannot write into this one's topics
                forged = red.publisher(keys.STRATEGY_ROS, course_pb2.RosMessage, arm=TEAM, topic="vis/status")
                for _ in range(5):
                    forged.put(course_pb2.RosMessage(type="std_msgs/String", json='{"data": "red"}'))
                time.sleep(1.0)
            assert "red" not in got
        finally:
            install(None)
            s.close()


SCRIPT = '''\
import json
import rospy
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import String

rospy.init_node("team_script")
joints, images, infos, echo = [], [], [], []
rospy.Subscriber("/joint_states", JointState, lambda m: joints.append((m.header.stamp.to_nsec(), m.name)),
                 queue_size=1)
rospy.Subscriber("/image_raw", Image, lambda m: images.append((m.width, m.height, m.encoding, len(m.data))),
                 queue_size=1)
rospy.Subscriber("/camera_info", CameraInfo, lambda m: infos.append(m.K))
rospy.Subscriber("/team/status", String, lambda m: echo.append((rospy.get_time(), m.data)))
pub = rospy.Publisher("/team/status", String, queue_size=1)
while not joints:          # the arm before ENTER, as the course's running world gave it
    rospy.sleep(0.05)
before = len(joints)
input("Press ENTER to begin")
rospy.sleep(1.0)
pub.publish("hello")
rospy.sleep(0.5)
stamps = [s for s, _ in joints if s < 1_500_000_000]
print(json.dumps({"before": before, "stamps": stamps, "names": joints[-1][1], "image": images[-1],
                  "n_images": len(images), "K": infos[-1], "echo": echo}))
'''


def test_a_course_script_subscribes_and_publishes_under_course_run(tmp_path: Path) -> None:
    """Lockstep (the default): the arm's joint state before ENTER (the held world); then the
    callbacks run on registered threads, so the script sees every joint state of the course's
    100 Hz, and its own message one sim step after it sent it."""
    script = tmp_path / "labs" / "final" / "final.py"
    script.parent.mkdir(parents=True)
    script.write_text(SCRIPT)
    logs = tmp_path / "logs"
    p, log = run_course(script, ["--seed", "1", "--duration", "3"], logs, tmp_path, TEAM, timeout_s=300)
    assert p.returncode == 0, f"{p.stderr[-3000:]}\n--- script:\n{log[-3000:]}"
    r = last_json(log)
    assert r is not None, log[-3000:]
    assert r["before"] >= 1 and r["stamps"] == [i * 10_000_000 for i in range(150)]
    assert r["names"] == list(topics.SIM_JOINTS)
    assert r["image"] == [800, 448, "rgb8", 800 * 448 * 3] and r["n_images"] >= 40
    assert r["K"][0] > 0 and r["K"][2] > 0 and r["K"][8] == 1.0
    assert r["echo"] == [[pytest.approx(1.002), "hello"]]
