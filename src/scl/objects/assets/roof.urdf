<?xml version="1.0"?>
<robot name="roof">
  <link name="base">
    <inertial>
      <origin xyz="2.87221116e-19 -1.43610558e-19 -0.00138465243" rpy="0 0 0"/>
      <mass value="0.00921581951"/>
      <inertia ixx="8.76418049e-07" ixy="-2.48154184e-23" ixz="3.57268588e-24" iyy="1.05112229e-06" iyz="-2.35379293e-25" izz="1.55707717e-06"/>
    </inertial>
    <visual>
      <geometry><mesh filename="roof.obj"/></geometry>
      <material name="roof"><color rgba="0.1 0.7 0.7 1"/></material>
    </visual>
    <collision>
      <geometry><mesh filename="roof_col_0.obj"/></geometry>
    </collision>
  </link>
</robot>
