"""The course's environment under ``pickbus course run``: the ROS 1 modules, the Python packages,
the clamp the robot accepts.

- A course script (run by :mod:`pickbus.course.host`, with the drop-in folder on ``sys.path`` as
  ``pickbus course run`` puts it) imports ``roslib``, ``tf``, ``tf.transformations``,
  ``geometry_msgs.msg``, ``std_msgs.msg``, ``sensor_msgs.msg``, scipy and matplotlib, and uses them;
  a module that is missing ends it with the exact install line.
- ``tf.transformations`` keeps ROS's conventions (quaternions ``[x, y, z, w]``) on the
  ``transformations`` package; the listener's frames are the cell's (FK of the joint state, the
  world config) and the script's own; the broadcaster publishes onto the bus (a real router on
  127.0.0.1).
- The course clamp: a configuration beyond each joint's limit, on either side, clamped by the
  course layer, passes the bridge's own limit check, and so does the next move from a reading
  just beyond the limit.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

from pickbus.bridge.limits import CLAMP_MARGIN_RAD, check_positions, check_trajectory
from pickbus.bridge.sim.robot import spec_from_world
from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.course import CourseError, UnsupportedCall, numpy1, ros_msgs, tf_api
from pickbus.course import tf_transformations as tft
from pickbus.course.arm import COURSE_NEUTRAL, clamp_to_limits, move_trajectory
from pickbus.course.host import COMPAT_DIR, missing_module_text
from pickbus.course.session import CourseSession, install
from pickbus.errors import PickbusError
from pickbus.kin.fk import fk_frames, fk_tcp
from pickbus.kin.panda import PandaModel
from pickbus.world.config import load_world

TEAM = "blue"
WORLD = load_world()
MODEL = PandaModel.from_world(WORLD)

SCRIPT = '''\
import sys
import roslib
roslib.load_manifest("meam520_labs")
import numpy as np
import rospy
import tf
import tf.transformations
from tf.transformations import euler_from_quaternion, quaternion_from_euler, quaternion_matrix, euler_matrix
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Transform, TransformStamped, Vector3
from std_msgs.msg import Bool, Float64, Header, Int32, String
from sensor_msgs.msg import Image, JointState
import scipy
from scipy.spatial.transform import Rotation
from scipy.optimize import minimize
import matplotlib.pyplot as plt

rpy = (0.3, -0.4, 1.2)
q = quaternion_from_euler(*rpy)
assert np.allclose(euler_from_quaternion(q), rpy), euler_from_quaternion(q)
assert np.allclose(quaternion_matrix(q), euler_matrix(*rpy))
assert np.allclose(Rotation.from_quat(q).as_matrix(), quaternion_matrix(q)[:3, :3])  # both [x, y, z, w]
assert np.allclose(tf.transformations.quaternion_about_axis(np.pi, (0, 0, 1)), (0, 0, 1, 0))
assert abs(minimize(lambda x: (x[0] - 2.0) ** 2, [0.0]).x[0] - 2.0) < 1e-4
pose = PoseStamped(Header(frame_id="base"), Pose(Point(0.5, 0.0, 0.2), Quaternion(*q)))
assert pose.pose.position.x == 0.5 and pose.header.stamp.to_sec() == 0.0 and Quaternion().w == 0.0
ts = TransformStamped()
ts.child_frame_id = "block"
ts.transform.translation = Vector3(1, 2, 3)
js = JointState(name=["panda_joint1"], position=[0.1])
assert JointState().position == [] and Float64(2.5).data == 2.5 and String().data == "" and Bool(True).data
assert Int32().data == 0 and Image().encoding == "" and Transform().rotation.w == 0.0
try:
    from geometry_msgs.msg import AccelWithCovarianceStamped
except NotImplementedError as exc:
    assert "geometry_msgs.msg.AccelWithCovarianceStamped" in str(exc), exc
else:
    raise SystemExit("AccelWithCovarianceStamped should not be provided")
plt.plot([0, 1], [0, 1])
plt.show()   # off screen (Agg): returns at once
print("COMPAT-PATH", sys.path[1])
print("COMPAT-TF", tf.__file__)
print("COMPAT-OK", scipy.__version__)
'''


def _run_script(tmp_path: Path, text: str) -> tuple[subprocess.CompletedProcess[str], dict[str, object]]:
    labs = tmp_path / "labs" / "final"
    labs.mkdir(parents=True)
    script = labs / "final.py"
    script.write_text(text)
    report = tmp_path / "report.json"
    env = dict(os.environ, PICKBUS_COURSE_PARAMS=json.dumps({"team": TEAM}), PICKBUS_COURSE_REPORT=str(report))
    env.pop("MPLBACKEND", None)
    env.pop("PICKBUS_COURSE_TIME", None)
    p = subprocess.run([sys.executable, "-m", "pickbus.course.host", str(script)], capture_output=True, text=True,
                       timeout=120, env=env, cwd=tmp_path)
    return p, json.loads(report.read_text())


def test_course_script_imports_ros_modules_and_scipy(tmp_path: Path) -> None:
    p, report = _run_script(tmp_path, SCRIPT)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-4000:]
    assert report["exit_code"] == 0 and report["error"] == ""
    lines = dict(ln.split(" ", 1) for ln in p.stdout.splitlines() if ln.startswith("COMPAT-"))
    assert lines["COMPAT-PATH"] == str(COMPAT_DIR)          # where `pickbus course run` puts the drop-ins
    assert lines["COMPAT-TF"].startswith(str(COMPAT_DIR))   # the script's tf is the layer's
    assert "COMPAT-OK" in lines


def test_missing_module_reports_the_install_line(tmp_path: Path) -> None:
    p, report = _run_script(tmp_path, "import numpy\nimport pickbus_no_such_package_xyz\n")
    assert p.returncode == 1
    error = str(report["error"])
    assert "ModuleNotFoundError" in error and f"{sys.executable} -m pip install pickbus_no_such_package_xyz" in error
    assert "pip install pickbus_no_such_package_xyz" in p.stderr
    # a package constraints.txt pins: its exact version, installed with the constraints
    pins = tmp_path / "constraints.txt"
    pins.write_text("# pins\nscipy==1.17.1\nopencv-python-headless==5.1.0.95\n")
    assert missing_module_text("scipy.spatial", pins).endswith(f"pip install -c {pins} scipy==1.17.1")
    assert missing_module_text("cv2", pins).endswith(f"pip install -c {pins} opencv-python-headless==5.1.0.95")
    assert "does not provide" in missing_module_text("tf2_ros", pins)
    assert "not geometry_msgs.srv" in missing_module_text("geometry_msgs.srv", pins)
    # a submodule an installed package lacks: its version, no install line (reinstalling would not help)
    text = missing_module_text("numpy.lib.no_such_module", pins)
    assert text == (f"numpy {np.__version__} is installed but has no module numpy.lib.no_such_module: the script "
                    "was written for another version of numpy"), text


NUMPY1_SCRIPT = """
import numpy as np
from numpy.lib.polynomial import polyder, polyval
import numpy.lib.function_base as function_base
from numpy.lib.index_tricks import r_
assert (polyder([1.0, 2.0, 3.0]) == [2.0, 2.0]).all() and polyval([1.0, 0.0], 3.0) == 3.0
assert function_base.interp is np.interp and (r_[1, 2] == [1, 2]).all()
print("NUMPY1-OK")
"""


def test_numpy1_module_names_import_on_numpy2(tmp_path: Path) -> None:
    """The course machines' numpy 1.x names (``from numpy.lib.polynomial import polyder``, as a
    public solution's ``lib/rrt.py`` has it) import in a course script, numpy's own modules untouched."""
    p, report = _run_script(tmp_path, NUMPY1_SCRIPT)
    assert p.returncode == 0 and report["exit_code"] == 0, p.stdout[-2000:] + p.stderr[-4000:]
    assert "NUMPY1-OK" in p.stdout
    if int(np.__version__.split(".")[0]) >= 2:
        # every old name has its numpy 2 module in the installed numpy
        assert [m for m in numpy1.NUMPY1_MODULES.values() if importlib.util.find_spec(m) is None] == []
        spec = numpy1.Numpy1Finder().find_spec("numpy.lib.polynomial", None)
        assert spec is not None and np.lib._polynomial_impl.__spec__.name == "numpy.lib._polynomial_impl"
    assert numpy1.Numpy1Finder().find_spec("numpy.lib.no_such_module", None) is None


# -- tf.transformations: ROS's API and conventions ------------------------------------------------
ROS_TRANSFORMATIONS = (
    "identity_matrix translation_matrix translation_from_matrix reflection_matrix reflection_from_matrix "
    "rotation_matrix rotation_from_matrix scale_matrix scale_from_matrix projection_matrix projection_from_matrix "
    "clip_matrix shear_matrix shear_from_matrix decompose_matrix compose_matrix orthogonalization_matrix "
    "superimposition_matrix euler_matrix euler_from_matrix euler_from_quaternion quaternion_from_euler "
    "quaternion_about_axis quaternion_matrix quaternion_from_matrix quaternion_multiply quaternion_conjugate "
    "quaternion_inverse quaternion_slerp random_quaternion random_rotation_matrix Arcball arcball_map_to_sphere "
    "arcball_constrain_to_axis arcball_nearest_axis vector_norm unit_vector random_vector inverse_matrix "
    "concatenate_matrices is_same_transform _EPS _NEXT_AXIS _AXES2TUPLE _TUPLE2AXES").split()


def test_tf_transformations_has_ros_api_with_xyzw_quaternions() -> None:
    assert [n for n in ROS_TRANSFORMATIONS if not hasattr(tft, n)] == []
    h = math.sqrt(0.5)
    assert np.allclose(tft.quaternion_from_euler(0, 0, math.pi / 2), (0, 0, h, h))
    assert np.allclose(tft.quaternion_about_axis(math.pi / 2, (1, 0, 0)), (h, 0, 0, h))
    rng = np.random.default_rng(1)
    for axes in ("sxyz", "rzyx", "szxz", "ryxy"):
        a = rng.uniform(-1.4, 1.4, 3)
        q = tft.quaternion_from_euler(a[0], a[1], a[2], axes)
        back = tft.euler_from_quaternion(q, axes)
        if axes in ("sxyz", "rzyx"):     # no repeated axis, |middle angle| < pi/2: the same angles
            assert np.allclose(back, a)
        assert np.allclose(tft.euler_matrix(*back, axes=axes), tft.euler_matrix(*a, axes=axes))
        assert np.allclose(tft.quaternion_matrix(q), tft.euler_matrix(*a, axes=axes))
        qm = tft.quaternion_from_matrix(tft.euler_matrix(*a, axes=axes))
        assert np.allclose(qm, q) or np.allclose(qm, -q)
    q0, q1 = tft.random_quaternion(rng.random(3)), tft.random_quaternion(rng.random(3))
    assert np.allclose(tft.quaternion_matrix(tft.quaternion_multiply(q1, q0)),
                       tft.quaternion_matrix(q1) @ tft.quaternion_matrix(q0))
    assert np.allclose(tft.quaternion_multiply(q0, tft.quaternion_inverse(q0)), (0, 0, 0, 1))
    assert np.allclose(tft.quaternion_slerp(q0, q1, 0.0), q0) and np.allclose(tft.quaternion_slerp(q0, q1, 1.0), q1)
    assert np.allclose(tft.Arcball(q0).matrix(), tft.quaternion_matrix(q0))
    # ROS's positional arguments the package made keyword-only
    assert tft.clip_matrix(-1, 1, -1, 1, 1, 10, True).shape == (4, 4)
    assert np.allclose(tft.unit_vector([3.0, 4.0, 0.0], None), (0.6, 0.8, 0.0))
    assert np.allclose(tft.vector_norm([[3.0, 4.0], [0.0, 0.0]], 0), (3.0, 4.0))
    out = np.empty(2)
    tft.vector_norm([[3.0, 0.0], [4.0, 0.0]], 0, out)
    assert np.allclose(out, (5.0, 0.0))


def test_ros_messages_have_ros_fields_and_defaults() -> None:
    p = ros_msgs.PoseStamped()
    assert (p.header.seq, p.header.frame_id, p.header.stamp.to_sec()) == (0, "", 0.0)
    assert (p.pose.position.x, p.pose.orientation.w) == (0.0, 0.0)
    a, b = ros_msgs.JointState(), ros_msgs.JointState()
    a.position.append(1.0)
    assert b.position == []                       # no shared default lists
    assert ros_msgs.Point(1, 2, 3).z == 3 and ros_msgs.Quaternion(w=1.0).w == 1.0
    assert ros_msgs.GEOMETRY_MSGS["TransformStamped"]._type == "geometry_msgs/TransformStamped"  # type: ignore[attr-defined]
    with pytest.raises(NotImplementedError, match="sensor_msgs.msg.PointCloud2"):
        ros_msgs.unsupported_message("sensor_msgs", "PointCloud2")


# -- tf: the listener's frames and the broadcaster on the bus --------------------------------------
def _cell(q: np.ndarray | None) -> tf_api.CellFrames:
    return tf_api.CellFrames(TEAM, MODEL, WORLD.T_world_base(TEAM), WORLD.T_ee_camera, lambda t_s: q)


def test_listener_gives_the_cells_frames_and_the_scripts_own() -> None:
    tf_api.reset()
    q = np.array(COURSE_NEUTRAL)
    tr = tf_api.Transformer(cell=_cell(q))
    B = WORLD.T_world_base(TEAM)
    T_base_tcp = fk_tcp(q, MODEL)

    def matrix(target: str, source: str) -> np.ndarray:
        t, r = tr.lookupTransform(target, source, None)
        return tf_api.matrix_from(t, r)

    assert np.allclose(matrix("world", "base"), B)
    assert np.allclose(matrix("/world", "endeffector"), B @ T_base_tcp)
    assert np.allclose(matrix("panda_link0", "panda_link4"), fk_frames(q, MODEL)[3])
    assert np.allclose(matrix("base", "camera"), T_base_tcp @ WORLD.T_ee_camera)
    assert np.allclose(matrix("endeffector", "world"), np.linalg.inv(B @ T_base_tcp))
    # the script's own frame, hung on the end effector
    ts = ros_msgs.TransformStamped(ros_msgs.Header(frame_id="endeffector"), "grasp",
                                   ros_msgs.Transform(ros_msgs.Vector3(0, 0, 0.1), ros_msgs.Quaternion(0, 0, 0, 1)))
    tr.setTransform(ts)
    assert np.allclose(matrix("base", "grasp")[:3, 3], (T_base_tcp @ np.array([0, 0, 0.1, 1.0]))[:3])
    assert tr.frameExists("grasp") and f"{TEAM}/grasp" in tr.getFrameStrings()
    ps = tr.transformPose("base", ros_msgs.PoseStamped(ros_msgs.Header(frame_id="grasp"),
                                                      ros_msgs.Pose(orientation=ros_msgs.Quaternion(0, 0, 0, 1))))
    assert ps.header.frame_id == "base" and np.allclose([ps.pose.position.x, ps.pose.position.y, ps.pose.position.z],
                                                        matrix("base", "grasp")[:3, 3])
    with pytest.raises(tf_api.LookupException, match="nowhere"):
        tr.lookupTransform("world", "nowhere", None)
    assert issubclass(tf_api.TransformException, PickbusError) and not tr.canTransform("world", "nowhere")
    with pytest.raises(tf_api.ExtrapolationException):
        tf_api.Transformer(cell=_cell(None)).lookupTransform("world", "endeffector", None)
    with pytest.raises(UnsupportedCall, match="lookupTransformFull"):
        tr.lookupTransformFull("a", None, "b", None, "world")
    with pytest.raises(NotImplementedError, match="tf.MessageFilter"):
        tf_api.unsupported("MessageFilter")
    tf_api.reset()


def test_broadcaster_publishes_frames_onto_the_bus(router: str, cell: str) -> None:
    tf_api.reset()
    bus = BusConfig(cell=cell, connect=(router,))
    s = CourseSession(TEAM, bus, world=WORLD)
    install(s)
    got: list[FrameTransforms] = []
    try:
        with Node("tf-watch", bus) as watcher:
            watcher.subscribe(keys.STRATEGY_TF, FrameTransforms, got.append, arm=TEAM)
            br = tf_api.TransformBroadcaster()
            deadline = time.monotonic() + 20
            while not got and time.monotonic() < deadline:
                br.sendTransform((0.1, 0.2, 0.3), tft.quaternion_from_euler(0, 0, 0.5), None, "block", "world")
                time.sleep(0.1)
            assert got, "no FrameTransforms on the strategy's tf key"
            ft = got[0].transforms[0]
            assert (ft.parent_frame_id, ft.child_frame_id) == ("world", f"{TEAM}/block")
            assert np.allclose((ft.translation.x, ft.translation.y, ft.translation.z), (0.1, 0.2, 0.3))
            assert np.allclose((ft.rotation.x, ft.rotation.y, ft.rotation.z, ft.rotation.w),
                               tft.quaternion_from_euler(0, 0, 0.5))
            # this process's listeners see the frame at once
            t, _ = tf_api.Transformer(team=TEAM).lookupTransform("world", "block", None)
            assert np.allclose(t, (0.1, 0.2, 0.3))
            with pytest.raises(CourseError):
                br.sendTransform((0, 0, 0), (0, 0, 0, 0), None, "bad", "world")   # not a quaternion
    finally:
        install(None)
        s.close()
        tf_api.reset()


# -- the course clamp: a configuration the robot accepts --------------------------------------------
def test_clamped_configuration_passes_the_bridge_check_on_both_sides_of_every_joint() -> None:
    spec = spec_from_world(WORLD, 0.001)          # the sim bridge's own limits
    neutral = np.array(COURSE_NEUTRAL)
    for j in range(7):
        for side, limit in (("lower", MODEL.lower[j]), ("upper", MODEL.upper[j])):
            q = neutral.copy()
            q[j] = limit + (0.36 if side == "upper" else -0.36)
            warnings: list[str] = []
            goal = clamp_to_limits(q, MODEL.lower, MODEL.upper, warn=warnings.append)
            assert len(warnings) == 1 and f"for joint {j} violates" in warnings[0] and "Constraining" in warnings[0]
            verdict, _ = check_positions(spec, goal.tolist())
            assert verdict.ok, f"joint {j} {side}: {verdict.message}"
            assert abs(goal[j] - limit) == pytest.approx(CLAMP_MARGIN_RAD)       # as near as the robot keeps moving
            assert np.array_equal(np.delete(goal, j), np.delete(neutral, j))       # the other joints untouched
            # the move there, and the next one away from a reading just beyond the limit (encoder noise)
            v_there, _ = check_trajectory(spec, move_trajectory(neutral, goal, 0.15, MODEL), neutral)
            assert v_there.ok, f"joint {j} {side}: {v_there.message}"
            reading = goal.copy()
            reading[j] = limit + (2e-4 if side == "upper" else -2e-4)
            v_back, _ = check_trajectory(spec, move_trajectory(reading, neutral, 0.15, MODEL), reading)
            assert v_back.ok, f"joint {j} {side}: {v_back.message}"
    with pytest.raises(ValueError):
        clamp_to_limits([0.0] * 6, MODEL.lower, MODEL.upper)
