"""The conventions both sides of the Xt28 stack agree on: the ground floor of the package graph.

It depends on no other package of the stack; ``xt28_sim`` builds on it, ``xt28_waypoints`` on both,
``xt28_policy`` on all three (tested: ``tests/test_package_graph.py``).

* :mod:`xt28_msgs_py.layout`: the ROS-free facts: rates, joint names and order, the control period,
  command outcomes, the height map's shape, the articulation's limit, the target distance r_0, ``Pose2D``,
  the documented config field;
* :mod:`xt28_msgs_py.observation`: the 634-value observation's layout (no ROS);
* :mod:`xt28_msgs_py.pistons`: the suspension's arm angle <-> piston length <-> action conversion and its
  geometry (no ROS);
* :mod:`xt28_msgs_py.conventions`: topic and frame names, QoS profiles, joint order;
* :mod:`xt28_msgs_py.convert`: numpy <-> sensor_msgs / nav_msgs / geometry_msgs messages;
* :mod:`xt28_msgs_py.mcap_record`, :mod:`~xt28_msgs_py.recorder_node`, :mod:`~xt28_msgs_py.recovery`,
  :mod:`~xt28_msgs_py.run_log`: recording to MCAP and reading it back;
* :mod:`xt28_msgs_py.params`: ROS parameters declared from frozen config dataclasses;
* :mod:`xt28_msgs_py.errors`: the package's exceptions (root :class:`~xt28_msgs_py.errors.Xt28MsgsError`).
"""
