<?xml version="1.0"?>
<!-- The suite on the robot: needle.launch.xml with the driver on SocketCAN (can0 by default;
     the actuator simulator never runs on it).

       ros2 launch needle_planner robot.launch.xml record:=true bag:=out/patient_session -->
<launch>
  <arg name="channel" default="can0" description="the robot's CAN channel"/>
  <arg name="record" default="false" description="record the session with needle-record"/>
  <arg name="bag" default="needle_session"
       description="the bag directory the recorder creates (refused if it exists)"/>
  <include file="$(find-pkg-share needle_planner)/launch/needle.launch.xml">
    <arg name="interface" value="socketcan"/>
    <arg name="channel" value="$(var channel)"/>
    <arg name="record" value="$(var record)"/>
    <arg name="bag" value="$(var bag)"/>
  </include>
</launch>
