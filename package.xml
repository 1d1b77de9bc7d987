<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>needle_planner</name>
  <version>0.1.0</version>
  <description>Motion planning and drive software for a tendon-driven ribbon needle: constant-curvature plans through waypoints, and the driver that turns them into tendon force over CAN.</description>
  <maintainer email="ribbon-planner@example.org">Ribbon planner developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>needle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- launch/*.launch.xml: ros2 launch with its XML frontend and launch_ros's <node>. -->
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>launch_xml</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools-pip</exec_depend>
  <!-- Run dependencies with no rosdep key (pip only, pinned in requirements.txt, which
       scripts/setup installs): mcap (recordings), crccheck (the CAN checksum, through
       cantools). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- Test dependencies from requirements.txt alone: rosbags, mcap-ros2-support (recordings
       read by other readers), ruff (the linter). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
