<?xml version="1.0"?>
<robot name="pyramid">
  <link name="base">
    <inertial>
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <mass value="0.0108"/>
      <inertia ixx="9e-07" ixy="-0" ixz="-0" iyy="2.16e-06" iyz="-0" izz="1.98e-06"/>
    </inertial>
    <visual>
      <geometry><mesh filename="pyramid.obj"/></geometry>
      <material name="pyramid"><color rgba="0.85 0.35 0.55 1"/></material>
    </visual>
    <collision>
      <geometry><mesh filename="pyramid_col_0.obj"/></geometry>
    </collision>
  </link>
</robot>
