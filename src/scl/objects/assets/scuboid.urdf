<?xml version="1.0"?>
<robot name="scuboid">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0081"/>
      <inertia ixx="7.59375e-07" ixy="-0" ixz="-0" iyy="7.59375e-07" iyz="-0" izz="1.215e-06"/>
    </inertial>
    <visual>
      <geometry><mesh filename="scuboid.obj"/></geometry>
      <material name="scuboid"><color rgba="0.2 0.75 0.35 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.03 0.03 0.015"/></geometry>
    </collision>
  </link>
</robot>
