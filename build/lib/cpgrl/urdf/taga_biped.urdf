<?xml version="1.0"?>
<!-- Taga (1991) five-link planar biped; see urdf/README.md for provenance and units. -->
<robot name="taga_biped">
  <link name="world"/>
  <link name="slider">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
  </link>
  <link name="hip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="48.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.08"/></geometry>
      <material name="grey"><color rgba="0.4 0.4 0.4 1"/></material>
    </visual>
  </link>
  <link name="thigh_r">
    <inertial>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <mass value="7.0"/>
      <inertia ixx="0.14583333333333334" ixy="0" ixz="0" iyy="0.14583333333333334" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <geometry><cylinder length="0.5" radius="0.035"/></geometry>
      <material name="red"><color rgba="0.85 0.2 0.2 1"/></material>
    </visual>
  </link>
  <link name="shank_r">
    <inertial>
      <origin xyz="0 0 -0.3" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.12" ixy="0" ixz="0" iyy="0.12" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.3" rpy="0 0 0"/>
      <geometry><cylinder length="0.6" radius="0.03"/></geometry>
      <material name="red"><color rgba="0.85 0.2 0.2 1"/></material>
    </visual>
  </link>
  <link name="thigh_l">
    <inertial>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <mass value="7.0"/>
      <inertia ixx="0.14583333333333334" ixy="0" ixz="0" iyy="0.14583333333333334" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <geometry><cylinder length="0.5" radius="0.035"/></geometry>
      <material name="blue"><color rgba="0.2 0.3 0.85 1"/></material>
    </visual>
  </link>
  <link name="shank_l">
    <inertial>
      <origin xyz="0 0 -0.3" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.12" ixy="0" ixz="0" iyy="0.12" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.3" rpy="0 0 0"/>
      <geometry><cylinder length="0.6" radius="0.03"/></geometry>
      <material name="blue"><color rgba="0.2 0.3 0.85 1"/></material>
    </visual>
  </link>
  <joint name="hip_x" type="prismatic">
    <parent link="world"/>
    <child link="slider"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1e6" upper="1e6" effort="0" velocity="1e9"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="hip_z" type="prismatic">
    <parent link="slider"/>
    <child link="hip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1e6" upper="1e6" effort="0" velocity="1e9"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="hip_r" type="continuous">
    <parent link="hip"/>
    <child link="thigh_r"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" velocity="1e9"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="knee_r" type="revolute">
    <parent link="thigh_r"/>
    <child link="shank_r"/>
    <origin xyz="0 0 -0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="3.0" effort="0" velocity="1e9"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="hip_l" type="continuous">
    <parent link="hip"/>
    <child link="thigh_l"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" velocity="1e9"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="knee_l" type="revolute">
    <parent link="thigh_l"/>
    <child link="shank_l"/>
    <origin xyz="0 0 -0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="3.0" effort="0" velocity="1e9"/>
    <dynamics damping="0" friction="0"/>
  </joint>
</robot>
