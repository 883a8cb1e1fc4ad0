"""The drop-in modules a course solution imports: ``core``, ``rospy``, ``roslib``, ``tf``
(``tf.transformations``), ``geometry_msgs``, ``std_msgs``, ``sensor_msgs``.

``pickbus course run`` puts this folder on the script's ``PYTHONPATH`` (before the solution's own
repository, whose ``core/`` would need ROS), so ``from core.interfaces import ArmController`` and
``import rospy`` resolve here. The modules only re-export :mod:`pickbus.course`.
"""
