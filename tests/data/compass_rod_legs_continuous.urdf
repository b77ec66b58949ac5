<?xml version="1.0"?>
<!-- A hand-written compass walker the generator cannot produce: rod legs (m = 4 kg,
     l = 0.9 m, I_c = m l^2/12 = 0.27 kg m^2) with the centre of mass at a = 0.36 m from the
     foot, continuous joints about -y, the swing leg 0.15 m beside the stance leg (y) and
     pitched by 0.4 rad at zero joint angle, the hip mass M = 8 kg inside the stance leg
     link (combined: 12 kg, centre of mass 0.72 m above the foot, inertia
     0.27 + 4 (0.36)^2 + 8 (0.18)^2 = 1.0476 kg m^2 about it), and a marker frame at
     mid-leg on the swing leg. -->
<robot name="rod_walker">
  <link name="contact"/>
  <link name="stance_rod">
    <inertial>
      <origin xyz="0 0 0.72" rpy="0 0 0"/>
      <mass value="12"/>
      <inertia ixx="1.0476" ixy="0" ixz="0" iyy="1.0476" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="swing_rod">
    <inertial>
      <origin xyz="0 0 -0.54" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.27" ixy="0" ixz="0" iyy="0.27" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="knee_marker"/>
  <link name="foot_r"/>
  <joint name="j_ankle" type="continuous">
    <parent link="contact"/>
    <child link="stance_rod"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <joint name="j_hip" type="continuous">
    <parent link="stance_rod"/>
    <child link="swing_rod"/>
    <origin xyz="0 0.15 0.9" rpy="0 0.4 0"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <joint name="marker_mount" type="fixed">
    <parent link="swing_rod"/>
    <child link="knee_marker"/>
    <origin xyz="0 0 -0.45" rpy="0 0 0"/>
  </joint>
  <joint name="foot_mount" type="fixed">
    <parent link="swing_rod"/>
    <child link="foot_r"/>
    <origin xyz="0 0 -0.9" rpy="0 0 0"/>
  </joint>
</robot>
