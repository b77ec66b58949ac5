<?xml version="1.0"?>
<!-- A hand-written compass walker: the paper's point masses (m = 5 kg at mid-leg, M = 10 kg
     at the hip, l = 1 m), joints about +y with their own names, the hip mass a fixed child
     of the swing leg. -->
<robot name="plus_y_walker">
  <link name="ground_contact"/>
  <link name="leg_a">
    <inertial>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="leg_b">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="pelvis">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="toe_b"/>
  <joint name="ankle_pitch" type="revolute">
    <parent link="ground_contact"/>
    <child link="leg_a"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.3" upper="6.3" effort="100" velocity="100"/>
  </joint>
  <joint name="hip_pitch" type="revolute">
    <parent link="leg_a"/>
    <child link="leg_b"/>
    <origin xyz="0 0 1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.3" upper="6.3" effort="100" velocity="100"/>
  </joint>
  <joint name="pelvis_mount" type="fixed">
    <parent link="leg_b"/>
    <child link="pelvis"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="toe_mount" type="fixed">
    <parent link="leg_b"/>
    <child link="toe_b"/>
    <origin xyz="0 0 -1" rpy="0 0 0"/>
  </joint>
</robot>
