<?xml version="1.0"?>
<package format="3">
  <name>kinova_jaco2_moveit_config</name>
  <version>0.1.0</version>
  <description>MoveIt configuration of the Kinova Jaco2 (j2s6s200) of example-robot-data, for binpick's tests and
    docs: a MoveIt config package in the layout the setup assistant writes (.setup_assistant, config/).</description>
  <maintainer email="binpick@example.org">binpick</maintainer>
  <license>BSD-3-Clause</license>
  <exec_depend>example-robot-data</exec_depend>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
