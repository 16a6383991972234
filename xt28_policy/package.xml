<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>xt28_policy</name>
  <version>0.1.0</version>
  <description>PPO controller of the Xt28: model, training, curriculum, export, evaluation and the policy node.</description>
  <maintainer email="maintainers@xt28.dev">XT28 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>xt28_sim</exec_depend>
  <exec_depend>xt28_msgs_py</exec_depend>
  <exec_depend>xt28_waypoints</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <!-- from PyPI (-pip keys): pinned in the repository's requirements.txt, installed by scripts/setup.sh -->
  <exec_depend>python3-gymnasium-pip</exec_depend>
  <exec_depend>python3-torch-pip</exec_depend>
  <exec_depend>python3-stable-baselines3-pip</exec_depend>
  <exec_depend>python3-ray-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
