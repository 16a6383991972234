"""The conventions both sides of the Xt28 stack agree on.

* :mod:`xt28_msgs_py.conventions`: topic and frame names, QoS profiles, joint order;
* :mod:`xt28_msgs_py.convert`: numpy <-> sensor_msgs / nav_msgs / geometry_msgs messages;
* :mod:`xt28_msgs_py.observation`: the latest messages -> the environment's 634-value observation;
* :mod:`xt28_msgs_py.params`: ROS parameters declared from frozen config dataclasses;
* :mod:`xt28_msgs_py.errors`: the package's exceptions (root :class:`~xt28_msgs_py.errors.Xt28MsgsError`).
"""
