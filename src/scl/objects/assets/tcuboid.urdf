<?xml version="1.0"?>
<robot name="tcuboid">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0162"/>
      <inertia ixx="5.16375e-06" ixy="-0" ixz="-0" iyy="6.075e-06" iyz="-0" izz="1.51875e-06"/>
    </inertial>
    <visual>
      <geometry><mesh filename="tcuboid.obj"/></geometry>
      <material name="tcuboid"><color rgba="0.95 0.5 0.15 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.03 0.015 0.06"/></geometry>
    </collision>
  </link>
</robot>
