<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>xt28_sim</name>
  <version>0.1.0</version>
  <description>PyBullet simulation of the Xt28 forwarder: vehicle, terrains, sensors, reward, Gymnasium env and the simulator node.</description>
  <maintainer email="maintainers@xt28.dev">XT28 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>xt28_msgs_py</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <!-- from PyPI (-pip keys): pinned in the repository's requirements.txt, installed by scripts/setup.sh -->
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>python3-gymnasium-pip</exec_depend>
  <exec_depend>python3-laspy-pip</exec_depend>
  <exec_depend>python3-lazrs-pip</exec_depend>
  <exec_depend>python3-open3d-pip</exec_depend>
  <exec_depend>python3-cloth-simulation-filter-pip</exec_depend>
  <exec_depend>python3-threadpoolctl-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
