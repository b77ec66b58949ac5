<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>compass_dmoc_ros</name>
  <version>0.1.0</version>
  <description>
    ROS 2 node gait_publisher: streams compass_dmoc gaits (DMOC optima and limit cycles of
    the compass gait biped) as a walking biped: sensor_msgs/JointState, actuator torques as
    std_msgs/Float64MultiArray, the steps as a trajectory_msgs/JointTrajectory, the robot as
    robot_description, optionally visualization_msgs/MarkerArray; std_srvs/Trigger services
    start, stop and reset.
    Needs the compass_dmoc Python library (pip install compass_dmoc).
  </description>
  <maintainer email="compass-dmoc@users.noreply.github.com">compass_dmoc developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
