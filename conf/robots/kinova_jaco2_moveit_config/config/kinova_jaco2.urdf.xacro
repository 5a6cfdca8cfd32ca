<?xml version="1.0"?>
<!-- The Jaco2 (j2s6s200) of example-robot-data on a mount of configurable height. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="kinova_jaco2">
  <xacro:arg name="mount_height" default="0.0"/>
  <link name="world"/>
  <joint name="world_to_mount" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 $(arg mount_height)" rpy="0 0 0"/>
  </joint>
  <xacro:include filename="$(find example-robot-data)/robots/kinova_description/robots/kinova.urdf"/>
</robot>
