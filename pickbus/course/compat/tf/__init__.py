"""``tf``: ROS 1's tf on pickbus (:mod:`pickbus.course.tf_api`); ``tf.transformations`` is ROS's
``transformations.py`` on the PyPI ``transformations`` package
(:mod:`pickbus.course.tf_transformations`). Any other name raises ``NotImplementedError`` naming
the call."""

from typing import Any

from pickbus.course.tf_api import (ConnectivityException, ExtrapolationException, LookupException,
                                   TransformBroadcaster, Transformer, TransformerROS, TransformException,
                                   TransformListener, unsupported)

from . import transformations

Exception = TransformException  # noqa: A001  # tf.Exception, as ROS names it

__all__ = ["ConnectivityException", "Exception", "ExtrapolationException", "LookupException", "TransformBroadcaster",
           "Transformer", "TransformerROS", "TransformListener", "transformations"]


def __getattr__(name: str) -> Any:
    return unsupported(name)
