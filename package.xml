<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>robo_teleop</name>
  <version>0.1.0</version>
  <description>
    A teleoperated robot arm as a ROS 2 node graph: a modelled haptic master
    device, a PyBullet slave arm, kinematics, trajectories, a 1 kHz bilateral
    controller and an MCAP recorder.
  </description>
  <maintainer email="dev@robo-teleop.invalid">robo_teleop developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- slave_sim's physics (robo_teleop/sim); a pip key: rosdep installs PyPI's pybullet -->
  <exec_depend>python3-pybullet-pip</exec_depend>
  <!-- the bags' ROS 2 decoder (robo_teleop/bag.py); a pip key too -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- CPU per process in the loop bench and the tests -->
  <exec_depend>python3-psutil</exec_depend>
  <!-- No rosdep key: the MCAP reader/writer robo_teleop/bag.py imports, PyPI's "mcap"
       (mcap-ros2-support brings it; pip install -r requirements.txt installs all) -->
  <!-- No rosdep key for the Python SDK: the Foxglove WebSocket server live_view imports
       as "foxglove", PyPI's "foxglove-sdk" (requirements.txt). The apt packages
       ros-jazzy-foxglove-bridge and ros-jazzy-foxglove-msgs are other things. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
