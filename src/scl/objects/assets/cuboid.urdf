<?xml version="1.0"?>
<robot name="cuboid">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0324"/>
      <inertia ixx="1.215e-05" ixy="-0" ixz="-0" iyy="1.215e-05" iyz="-0" izz="4.86e-06"/>
    </inertial>
    <visual>
      <geometry><mesh filename="cuboid.obj"/></geometry>
      <material name="cuboid"><color rgba="0.85 0.15 0.15 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.03 0.03 0.06"/></geometry>
    </collision>
  </link>
</robot>
