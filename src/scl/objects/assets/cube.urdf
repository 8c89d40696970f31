<?xml version="1.0"?>
<robot name="cube">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0162"/>
      <inertia ixx="2.43e-06" ixy="-0" ixz="-0" iyy="2.43e-06" iyz="-0" izz="2.43e-06"/>
    </inertial>
    <visual>
      <geometry><mesh filename="cube.obj"/></geometry>
      <material name="cube"><color rgba="0.95 0.75 0.1 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.03 0.03 0.03"/></geometry>
    </collision>
  </link>
</robot>
