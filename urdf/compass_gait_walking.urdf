<?xml version="1.0"?>
<robot name="compass_gait_walking">
  <link name="world"/>
  <link name="base_x_link"/>
  <link name="hip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="9.9999999999999998e-13" ixy="0" ixz="0" iyy="9.9999999999999998e-13" iyz="0" izz="9.9999999999999998e-13"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.050000000000000003"/></geometry>
    </visual>
  </link>
  <joint name="base_x" type="prismatic">
    <parent link="world"/>
    <child link="base_x_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1000000000" upper="1000000000" effort="0" velocity="100"/>
  </joint>
  <joint name="base_z" type="prismatic">
    <parent link="base_x_link"/>
    <child link="hip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1000000000" upper="1000000000" effort="0" velocity="100"/>
  </joint>
  <link name="left_leg">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="9.9999999999999998e-13" ixy="0" ixz="0" iyy="9.9999999999999998e-13" iyz="0" izz="9.9999999999999998e-13"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="1"/></geometry>
    </visual>
  </link>
  <link name="left_foot"/>
  <joint name="left_hip" type="revolute">
    <parent link="hip"/>
    <child link="left_leg"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="100"/>
  </joint>
  <joint name="left_foot_joint" type="fixed">
    <parent link="left_leg"/>
    <child link="left_foot"/>
    <origin xyz="0 0 -1" rpy="0 0 0"/>
  </joint>
  <link name="right_leg">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="9.9999999999999998e-13" ixy="0" ixz="0" iyy="9.9999999999999998e-13" iyz="0" izz="9.9999999999999998e-13"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="1"/></geometry>
    </visual>
  </link>
  <link name="right_foot"/>
  <joint name="right_hip" type="revolute">
    <parent link="hip"/>
    <child link="right_leg"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="100"/>
  </joint>
  <joint name="right_foot_joint" type="fixed">
    <parent link="right_leg"/>
    <child link="right_foot"/>
    <origin xyz="0 0 -1" rpy="0 0 0"/>
  </joint>
</robot>
