"""The course framework on the bus (``pickbus course run``, :mod:`pickbus.course`).

- A course-style solution (``tests/course_solution``: the template's shape, its own FK/IK in
  ``lib/``) runs unchanged through ``pickbus course run`` (lockstep, the default) and scores > 0
  (the whole match graph, real processes). The script's clock: tests/system/test_course_clock.py.
- A script calling a ``rospy`` API the layer lacks fails with a message naming the call.
- The course classes against a real sim and gripper service (in this process, as a script uses
  them): two threads moving the arm and the gripper together; ``safe_move_to_position`` refusing a
  configuration below the table (nothing moves); two threads commanding the arm client at once.
The layer's pure parts (the name table, the course's transform conventions, the move timing, the
camera-frame conversion, rospy parameters and time): tests/unit/test_course.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from pickbus.bus.config import BusConfig, free_port
from pickbus.course import rospy_api
from pickbus.course.arm import ArmController
from pickbus.course.safety import lowest_point
from pickbus.course.session import CourseSession, install
from pickbus.launch import Stack, load_graph
from pickbus.testing.alive import wait_alive
from pickbus.testing.match_runner import run_course

ROOT = Path(__file__).resolve().parents[2]
SOLUTION = ROOT / "tests" / "course_solution" / "labs" / "final" / "final.py"
TEAM = "blue"


# -- the whole thing: a course solution through `pickbus course run` ------------------------------
def test_course_solution_runs_unchanged_and_scores(tmp_path: Path) -> None:
    """The test solution, not one line changed for pickbus, stacks at least one static block."""
    logs = tmp_path / "logs"
    p, script_log = run_course(SOLUTION, ["--seed", "1", "--duration", "30"], logs, tmp_path, TEAM, timeout_s=1500)
    assert p.returncode == 0, f"{p.stderr[-3000:]}\n--- script:\n{script_log[-3000:]}"
    r = p.json()
    assert r["score"] > 0 and r["static_stacked"] >= 1, f"{r}\n--- script:\n{script_log[-3000:]}"
    exit_ = r["script_exit"]
    assert isinstance(exit_, dict) and exit_["started"] is True, r
    # the script saw the course's prompt, and its start move ran once the match started
    assert "Press ENTER to begin" in script_log and "match started: move to" in script_log
    assert "stacked cube" in script_log
    # lockstep (the default): the script's clock is the bus's, so however fast the machine ran (the
    # real-time factor is reported) the script saw the course's world: no warning
    rtf = r["real_time_factor"]
    assert isinstance(rtf, float) and rtf > 0
    assert r["real_time"] is (rtf >= 0.9)
    assert r["clock"] == "lockstep" and r["time_calls"] == "bus" and "warning" not in r, r


def test_unsupported_rospy_call_fails_naming_it(tmp_path: Path) -> None:
    """A script asking rospy for what the stand-in lacks stops with NotImplementedError naming it."""
    labs = tmp_path / "labs" / "final"
    labs.mkdir(parents=True)
    script = labs / "final.py"
    script.write_text("import rospy\n"
                      "team = rospy.get_param('team')\n"
                      "rospy.init_node('team_script')\n"
                      "rospy.Subscriber('/block_detections', object, lambda m: None)\n")
    report = tmp_path / "report.json"
    env = dict(os.environ, PICKBUS_COURSE_PARAMS=json.dumps({"team": TEAM}), PICKBUS_COURSE_REPORT=str(report))
    p = subprocess.run([sys.executable, "-m", "pickbus.course.host", str(script)], capture_output=True, text=True,
                       timeout=120, env=env)
    assert p.returncode == 1
    assert "rospy.Subscriber is not supported" in p.stderr
    r = json.loads(report.read_text())
    assert r["exit_code"] == 1 and "rospy.Subscriber" in r["error"] and r["started"] is False
    assert "NotImplementedError" in p.stderr or "UnsupportedCall" in r["error"]
    with pytest.raises(NotImplementedError, match="rospy.wait_for_service"):
        rospy_api.unsupported("wait_for_service")


# -- the course classes on a real sim ------------------------------------------------------------
@pytest.fixture(scope="module")
def course() -> Iterator[CourseSession]:
    """Router, sim (no camera) and the gripper service; a course session (started) in this process."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = "coursetest"
    logs = Path(tempfile.mkdtemp(prefix="pickbus-course-test-"))
    services = ["router", "sim", "gripper"]
    st = Stack(endpoint, logs, load_graph())
    env = {n: {"PICKBUS_CELL": cell, "PICKBUS_TEAMS": TEAM} for n in services}
    env["sim"].update({"PICKBUS_SEED": "2", "PICKBUS_SPEED": "2"})
    st.start(services, env, {"sim": ["--no-camera"]})
    s: CourseSession | None = None
    try:
        s = CourseSession(TEAM, BusConfig(cell=cell, connect=(endpoint,)))
        if not s.node.clock.wait_for_sim(90.0):
            raise AssertionError("sim did not start: " + (logs / "sim.log").read_text()[-2000:])
        if "gripper" not in wait_alive(s.node, {"gripper"}, timeout_s=60.0):
            raise AssertionError("the gripper service did not come up: " + (logs / "gripper.log").read_text()[-2000:])
        s.start()   # ENTER: the lease (the sim runs already: no barrier here)
        install(s)
        yield s
    finally:
        install(None)
        if s is not None:
            s.close()
        codes = st.stop()
    assert all(c == 0 for c in codes.values()), f"unclean shutdown: {codes}"


def test_two_threads_move_arm_and_gripper_together(course: CourseSession) -> None:
    arm = ArmController()
    q0 = arm.get_positions()
    q1 = q0 + np.array([0.35, 0.0, 0.0, 0.25, 0.0, 0.25, 0.0])
    grips: list[bool] = []
    errors: list[BaseException] = []

    def move() -> None:
        try:
            arm.safe_move_to_position(q1, timeout=30.0)
        except BaseException as exc:  # reported below
            errors.append(exc)

    def grip() -> None:
        try:
            grips.append(arm.exec_gripper_cmd(0.02))
            grips.append(arm.exec_gripper_cmd(0.07))
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=move), threading.Thread(target=grip)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    assert not any(t.is_alive() for t in threads)
    assert grips == [True, True]
    assert float(np.max(np.abs(arm.get_positions() - q1))) < 0.01
    assert abs(float(sum(arm.get_gripper_state()["position"])) - 0.07) < 0.004
    arm.safe_move_to_position(q0, timeout=30.0)


def test_arm_client_answers_each_thread(course: CourseSession) -> None:
    """Two threads sending arm commands at once each get their own command's answer."""
    q = course.joint_state().q
    got: list[int] = []
    errors: list[BaseException] = []

    def send(offset: float) -> None:
        try:
            for k in range(6):
                got.append(course.arm.move_to_joints(q + offset * (k % 2), velocity_scale=0.2, wait=False))
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=send, args=(d,)) for d in (0.02, -0.02)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    assert len(set(got)) == 12
    course.arm.move_to_joints(q, timeout_s=30.0)


def test_streamed_targets_move_the_arm_and_stop_when_the_stream_stops(course: CourseSession) -> None:
    """safe_set_joint_positions_velocities on joint_stream: small steps at 50 Hz follow; a jump is refused."""
    arm = ArmController()
    q0 = arm.get_positions()
    clock = course.node.clock
    for k in range(1, 41):   # 0.2 rad on joint 1 in 40 steps of 5 mrad, 20 ms of bus time apart
        arm.safe_set_joint_positions_velocities(q0 + np.array([0.005 * k, 0, 0, 0, 0, 0, 0]), np.zeros(7))
        clock.sleep(0.02, wall_timeout_s=5.0)
    clock.sleep(1.0, wall_timeout_s=30.0)   # the stream has stopped: the arm brakes and holds
    q1 = arm.get_positions()
    assert abs(q1[0] - (q0[0] + 0.2)) < 0.02
    arm.safe_set_joint_positions_velocities(q1 + np.array([0.5, 0, 0, 0, 0, 0, 0]), np.zeros(7))   # too far
    clock.sleep(0.5, wall_timeout_s=30.0)
    assert float(np.max(np.abs(arm.get_positions() - q1))) < 2e-3
    arm.safe_move_to_position(q0, timeout=30.0)


def test_safe_move_refuses_below_the_table(course: CourseSession, capsys: pytest.CaptureFixture[str]) -> None:
    arm = ArmController()
    q_bad = [0.0, 1.5, 0.0, -0.9, 0.0, 2.6, 0.785]
    assert lowest_point(q_bad)[1] < 0.0  # the hand would be in the table
    q_before = arm.get_positions()
    arm.safe_move_to_position(q_bad)
    assert "Robot will hit the table" in capsys.readouterr().out
    course.node.clock.sleep(1.0, wall_timeout_s=30.0)
    assert float(np.max(np.abs(arm.get_positions() - q_before))) < 2e-3
