"""The course's environment under ``pickbus course run``: the ROS 1 modules, the Python packages,
the tf broadcaster on the bus.

- A course script (run by :mod:`pickbus.course.host`, with the drop-in folder on ``sys.path`` as
  ``pickbus course run`` puts it) imports ``roslib``, ``tf``, ``tf.transformations``,
  ``geometry_msgs.msg``, ``std_msgs.msg``, ``sensor_msgs.msg``, scipy and matplotlib, and uses them;
  a module that is missing ends it with the exact install line.
- The broadcaster publishes onto the bus (a real router on 127.0.0.1).

In process, no bus (tests/unit/test_course_compat.py): ``tf.transformations`` keeps ROS's
conventions, ROS messages, the listener's frames, the course clamp the robot accepts.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.course import CourseError, numpy1, tf_api
from pickbus.course import tf_transformations as tft
from pickbus.course.host import COMPAT_DIR, missing_module_text
from pickbus.course.session import CourseSession, install
from pickbus.world.config import load_world

TEAM = "blue"
WORLD = load_world()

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


# -- tf: the broadcaster on the bus ---------------------------------------------------------------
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
