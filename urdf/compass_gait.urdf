<?xml version="1.0"?>
<robot name="compass_gait">
  <link name="stance_foot"/>
  <link name="stance_leg">
    <inertial>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="9.9999999999999998e-13" ixy="0" ixz="0" iyy="9.9999999999999998e-13" iyz="0" izz="9.9999999999999998e-13"/>
    </inertial>
  </link>
  <link name="hip_mass">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="9.9999999999999998e-13" ixy="0" ixz="0" iyy="9.9999999999999998e-13" iyz="0" izz="9.9999999999999998e-13"/>
    </inertial>
  </link>
  <link name="swing_leg">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="9.9999999999999998e-13" ixy="0" ixz="0" iyy="9.9999999999999998e-13" iyz="0" izz="9.9999999999999998e-13"/>
    </inertial>
  </link>
  <link name="swing_foot"/>
  <joint name="stance_ankle" type="revolute">
    <parent link="stance_foot"/>
    <child link="stance_leg"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="100"/>
  </joint>
  <joint name="hip_mass_joint" type="fixed">
    <parent link="stance_leg"/>
    <child link="hip_mass"/>
    <origin xyz="0 0 1" rpy="0 0 0"/>
  </joint>
  <joint name="hip" type="revolute">
    <parent link="stance_leg"/>
    <child link="swing_leg"/>
    <origin xyz="0 0 1" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="100"/>
  </joint>
  <joint name="swing_foot_joint" type="fixed">
    <parent link="swing_leg"/>
    <child link="swing_foot"/>
    <origin xyz="0 0 -1" rpy="0 0 0"/>
  </joint>
</robot>
