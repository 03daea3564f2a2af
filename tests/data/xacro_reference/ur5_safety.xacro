<?xml version="1.0"?>
<!-- stiffopt test wrapper (not third-party): ros-industrial's ur5 macro with a prefix, safety
     limits and another transmission interface, found as a sibling package of this folder. -->
<robot xmlns:xacro="http://wiki.ros.org/xacro" name="ur5_safety">
  <xacro:arg name="prefix" default="left_"/>
  <xacro:include filename="$(find ur_description)/urdf/inc/ur5_macro.xacro"/>
  <xacro:ur5_robot prefix="$(arg prefix)" safety_limits="true" safety_pos_margin="${0.1 + 0.05}"
                   transmission_hw_interface="hardware_interface/VelocityJointInterface"/>
</robot>
