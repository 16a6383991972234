<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>xt28_waypoints</name>
  <version>0.1.0</version>
  <description>Routes for the Xt28 and the waypoint node that sequences their targets.</description>
  <maintainer email="maintainers@xt28.dev">XT28 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>xt28_sim</exec_depend>
  <exec_depend>xt28_msgs_py</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
