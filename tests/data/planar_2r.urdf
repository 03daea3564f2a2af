<?xml version="1.0"?>
<!-- Planar 2R arm for hand-checked identification tests: links of 1 m along x, joints about z.
     Written for stiffopt's tests (no third-party content). -->
<robot name="planar_2r">
  <link name="base"/>
  <link name="link_1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="link_2"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tip"/>
  <joint name="joint_1" type="revolute">
    <parent link="base"/><child link="link_1"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="1"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/><child link="link_2"/><origin xyz="1 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="1"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link_2"/><child link="tip"/><origin xyz="1 0 0" rpy="0 0 0"/>
  </joint>
</robot>
