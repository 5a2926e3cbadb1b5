<?xml version="1.0"?>
<!-- A floating parallel gripper for point agents: the base link frame is the flange
     (tool along +z); the backend moves it with a fixed constraint. -->
<robot name="point_gripper">
  <material name="grey"><color rgba="0.7 0.7 0.72 1"/></material>
  <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
  <material name="dark"><color rgba="0.2 0.2 0.2 1"/></material>
  <link name="gripper_palm">
    <inertial>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.00015" iyz="0" izz="0.0008"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><box size="0.05 0.16 0.02"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><box size="0.05 0.16 0.02"/></geometry>
    </collision>
  </link>
  <joint name="finger_left" type="prismatic">
    <parent link="gripper_palm"/>
    <child link="finger_left_link"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.065" effort="40" velocity="0.2"/>
  </joint>
  <link name="finger_left_link">
    <inertial>
      <origin xyz="0 0.006 0.045" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="2e-05" ixy="0" ixz="0" iyy="2e-05" iyz="0" izz="2e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0.006 0.045" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.09"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0.006 0.045" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.09"/></geometry>
    </collision>
  </link>
  <joint name="finger_right" type="prismatic">
    <parent link="gripper_palm"/>
    <child link="finger_right_link"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.065" effort="40" velocity="0.2"/>
  </joint>
  <link name="finger_right_link">
    <inertial>
      <origin xyz="0 -0.006 0.045" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="2e-05" ixy="0" ixz="0" iyy="2e-05" iyz="0" izz="2e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.006 0.045" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.09"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 -0.006 0.045" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.09"/></geometry>
    </collision>
  </link>
  <joint name="tcp_joint" type="fixed">
    <parent link="gripper_palm"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.09" rpy="0 0 0"/>
  </joint>
  <link name="tcp">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/>
    </inertial>
  </link>
</robot>
