<?xml version="1.0"?>
<robot name="cylinder">
  <link name="base">
    <inertial>
      <origin xyz="1.30396642e-19 4.17269256e-19 0" rpy="0 0 0"/>
      <mass value="0.0253742918"/>
      <inertia ixx="9.03552118e-06" ixy="-1.03397577e-24" ixz="1.65436123e-23" iyy="9.03552118e-06" iyz="3.30872245e-23" izz="2.8464673e-06"/>
    </inertial>
    <visual>
      <geometry><mesh filename="cylinder.obj"/></geometry>
      <material name="cylinder"><color rgba="0.15 0.55 0.9 1"/></material>
    </visual>
    <collision>
      <geometry><cylinder radius="0.015" length="0.06"/></geometry>
    </collision>
  </link>
</robot>
