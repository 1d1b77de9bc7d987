<?xml version="1.0"?>
<!-- The suite on a full ROS 2 Jazzy install: the planner and the driver with their parameter
     files; the console stand-in and the recorder when asked. Simulated actuator by default.

       ros2 launch needle_planner needle.launch.xml
       ros2 launch needle_planner needle.launch.xml record:=true bag:=out/session1
       ros2 launch needle_planner needle.launch.xml console:=true scenario:=my.yaml
       ros2 launch needle_planner robot.launch.xml          (the robot: SocketCAN on can0)

     The driver is a lifecycle node and starts unconfigured, as after `ros2 run`: Jazzy's XML
     launch has no lifecycle action, so configure and activate it yourself
     (`ros2 lifecycle set /driver configure`, then `activate`).

     Every node gets the loopback-only Fast DDS profile (dds_profile): planner, driver, console
     and recorder talk on this host only. For two hosts give the profile that scripts/run
     generates for this host from a hosts file (config/deploy/). -->
<launch>
  <arg name="interface" default="virtual"
       description="the driver's python-can interface: virtual (the simulated actuator) or socketcan (the robot)"/>
  <arg name="channel" default="can0" description="the driver's CAN channel"/>
  <arg name="console" default="false"
       description="start the console stand-in, which publishes the scenario's waypoints once"/>
  <arg name="scenario" default="$(find-pkg-share needle_planner)/config/scenarios/both_ways.yaml"
       description="the console's scenario file"/>
  <arg name="record" default="false" description="record the session with needle-record"/>
  <arg name="bag" default="needle_session"
       description="the bag directory the recorder creates (refused if it exists)"/>
  <arg name="dds_profile" default="$(find-pkg-share needle_planner)/config/fastdds_loopback.xml"
       description="the Fast DDS profile of every node (default: loopback only)"/>

  <!-- As scripts/env.sh sets them: the profile alone decides the transports. -->
  <set_env name="RMW_IMPLEMENTATION" value="rmw_fastrtps_cpp"/>
  <set_env name="FASTRTPS_DEFAULT_PROFILES_FILE" value="$(var dds_profile)"/>
  <set_env name="ROS_AUTOMATIC_DISCOVERY_RANGE" value="SYSTEM_DEFAULT"/>
  <unset_env name="ROS_LOCALHOST_ONLY"/>
  <unset_env name="ROS_STATIC_PEERS"/>
  <unset_env name="FASTDDS_BUILTIN_TRANSPORTS"/>
  <unset_env name="ROS_DISCOVERY_SERVER"/>

  <node pkg="needle_planner" exec="planner" name="planner" output="screen">
    <param from="$(find-pkg-share needle_planner)/config/planner.yaml"/>
  </node>

  <node pkg="needle_planner" exec="driver" name="driver" output="screen">
    <param from="$(find-pkg-share needle_planner)/config/driver.yaml"/>
    <param name="interface" value="$(var interface)"/>
    <param name="channel" value="$(var channel)"/>
  </node>

  <node pkg="needle_planner" exec="needle-console" name="console" output="screen"
        if="$(var console)" args="$(var scenario)"/>

  <node pkg="needle_planner" exec="needle-record" name="needle_record" output="screen"
        if="$(var record)" args="--output $(var bag)"/>
</launch>
