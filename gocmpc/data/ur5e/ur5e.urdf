<?xml version="1.0"?>
<!-- UR5e from UR's published DH parameters: every link frame is a DH frame, so the
     flange link frame equals the analytic forward kinematics. Primitive collision
     shapes; a two-finger parallel gripper; "tcp" sits 0.09 m along the flange z. -->
<robot name="ur5e">
  <material name="grey"><color rgba="0.7 0.7 0.72 1"/></material>
  <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
  <material name="dark"><color rgba="0.2 0.2 0.2 1"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.0061" ixy="0" ixz="0" iyy="0.0061" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.08"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.08"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_pan" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="150" velocity="3.14159265359"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0.08125" rpy="0 0 0"/>
      <mass value="3.761"/>
      <inertia ixx="0.0116610588542" ixy="0" ixz="0" iyy="0.0116610588542" iyz="0" izz="0.0067698"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.08125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1625"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.08125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1625"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_lift" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.1625" rpy="1.57079632679 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="150" velocity="3.14159265359"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2125 0 0" rpy="0 1.57079632679 0"/>
      <mass value="8.058"/>
      <inertia ixx="0.1271639695" ixy="0" ixz="0" iyy="0.1271639695" iyz="0" izz="0.011748564"/>
    </inertial>
    <visual>
      <origin xyz="-0.2125 0 0" rpy="0 1.57079632679 0"/>
      <geometry><cylinder radius="0.054" length="0.425"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="-0.2125 0 0" rpy="0 1.57079632679 0"/>
      <geometry><cylinder radius="0.054" length="0.425"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0567"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0567"/></geometry>
    </collision>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265359" upper="3.14159265359" effort="150" velocity="3.14159265359"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.1961 0 0" rpy="0 1.57079632679 0"/>
      <mass value="2.846"/>
      <inertia ixx="0.0379219633867" ixy="0" ixz="0" iyy="0.0379219633867" iyz="0" izz="0.002881575"/>
    </inertial>
    <visual>
      <origin xyz="-0.1961 0 0" rpy="0 1.57079632679 0"/>
      <geometry><cylinder radius="0.045" length="0.3922"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="-0.1961 0 0" rpy="0 1.57079632679 0"/>
      <geometry><cylinder radius="0.045" length="0.3922"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04725"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04725"/></geometry>
    </collision>
  </link>
  <joint name="wrist_1" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="28" velocity="3.14159265359"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0 0.06665" rpy="0 0 0"/>
      <mass value="1.37"/>
      <inertia ixx="0.00257661494167" ixy="0" ixz="0" iyy="0.00257661494167" iyz="0" izz="0.001096"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06665" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1333"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.06665" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1333"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.042"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.042"/></geometry>
    </collision>
  </link>
  <joint name="wrist_2" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.1333" rpy="1.57079632679 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="28" velocity="3.14159265359"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0.04985" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.00159684308333" ixy="0" ixz="0" iyy="0.00159684308333" iyz="0" izz="0.00104"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04985" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.0997"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.04985" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.0997"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.042"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.042"/></geometry>
    </collision>
  </link>
  <joint name="wrist_3" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.0997" rpy="-1.57079632679 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="28" velocity="3.14159265359"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 0.0498" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="0.0004335032" ixy="0" ixz="0" iyy="0.0004335032" iyz="0" izz="0.00026353"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0498" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.0996"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0498" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.0996"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0399"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0399"/></geometry>
    </collision>
  </link>
  <joint name="flange_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/>
  </joint>
  <link name="flange">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
  </link>
  <joint name="flange_to_palm" type="fixed">
    <parent link="flange"/>
    <child link="gripper_palm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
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
