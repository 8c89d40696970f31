<?xml version="1.0"?>
<robot name="ccuboid">
  <link name="base">
    <inertial>
      <origin xyz="-0.00348313234 0 -3.13288357e-20" rpy="0 0 0"/>
      <mass value="0.021122537"/>
      <inertia ixx="1.017966e-05" ixy="-0" ixz="6.84793926e-23" iyy="9.97492777e-06" iyz="6.6174449e-23" izz="2.96364833e-06"/>
    </inertial>
    <visual>
      <geometry><mesh filename="ccuboid.obj"/></geometry>
      <material name="ccuboid"><color rgba="0.55 0.3 0.75 1"/></material>
    </visual>
    <collision>
      <geometry><mesh filename="ccuboid_col_0.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_1.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_2.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_3.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_4.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_5.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_6.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_7.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_8.obj"/></geometry>
    </collision>
    <collision>
      <geometry><mesh filename="ccuboid_col_9.obj"/></geometry>
    </collision>
  </link>
</robot>
