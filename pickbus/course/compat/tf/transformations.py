"""``tf.transformations``: every name of ROS's ``transformations.py`` (quaternions ``[x, y, z,
w]``), from :mod:`pickbus.course.tf_transformations`."""

from pickbus.course.tf_transformations import *  # noqa: F401,F403
from pickbus.course.tf_transformations import __all__ as __all__  # noqa: F401
from pickbus.course.tf_transformations import _AXES2TUPLE, _EPS, _NEXT_AXIS, _TUPLE2AXES  # noqa: F401
