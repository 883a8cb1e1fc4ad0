"""The course framework on the bus: run a course solution's ``labs/final/final.py`` unchanged.

Course solutions are written against a ROS package (``core.interfaces.ArmController``,
``core.interfaces.ObjectDetector``, ``core.utils``, ``rospy``). This package gives them the same
names and behaviour on pickbus; ``pickbus course run`` (:mod:`pickbus.cli.course`) starts the
match graph with the script as the team's strategy process.

- :mod:`.compat` holds the drop-in modules the runner puts on ``PYTHONPATH``: ``core`` (with
  ``core.interfaces``, ``core.utils``, ``core.safety``), ``rospy``, ``roslib``, ``tf``,
  ``geometry_msgs``, ``std_msgs`` and ``sensor_msgs``. They are thin: everything they do is here
  (:mod:`.tf_api`, :mod:`.tf_transformations`, :mod:`.ros_msgs` for the ROS 1 ones).
- :mod:`.session`: the script's one bus session (node ``strategy-<team>``), the start gate
  (ENTER), the arm lease token, the joint-state history.
- :mod:`.arm`: ``ArmController``; :mod:`.detector`: ``ObjectDetector``; :mod:`.names`: the one
  name table (world ``static_<team>_<i>`` / ``dynamic_<i>`` <-> course ``cube{N}_static`` /
  ``cube{N}_dynamic``); :mod:`.moves`: the course's move timing and its trajectory; :mod:`.safety`:
  the course's table check; :mod:`.utils`: ``trans`` ... ``transform``; :mod:`.rospy_api`: the
  ``rospy`` stand-in, with :mod:`.topics` (``rospy.Publisher`` / ``Subscriber``: the cell's joint
  states and cameras under the course's ROS names, the script's own topics); :mod:`.params`: the parameters given to the runner; :mod:`.lifecycle`:
  shutdown; :mod:`.host`: the process that runs the script; :mod:`.numpy1`: the numpy 1.x module
  names (``numpy.lib.polynomial``, ...) the course's machines had.

Frames: the course's ``H_camera_block`` is the block in the camera's optical frame; perception
publishes ``T_base_block`` (arm base frame); the layer converts with the joint state at the
image's stamp: ``H_camera_block = inv(FK(q) @ T_ee_camera) @ T_base_block``.
"""

from pickbus.errors import PickbusError

__all__ = ["CourseError", "UnsupportedCall"]


class CourseError(PickbusError):
    """The course layer cannot do what the script asked (no robot state, a refused setting)."""


class UnsupportedCall(CourseError, NotImplementedError):
    """The script called a course or ROS API the pickbus course layer does not provide."""
