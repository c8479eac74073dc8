<?xml version="1.0"?>
<!--
  CRANE-X7 7-DoF arm with a pen hand, written for efb_pin from the numbers of the
  fact sheet (see README.md in this folder). Primitive shapes only: no maker's mesh or xacro.
  Units: m, kg, kg*m^2, rad, rad/s, N*m.
-->
<robot name="crane_x7_pen">
  <material name="arm_white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="servo_black"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="hand_blue"><color rgba="0.25 0.45 0.85 1"/></material>
  <material name="pen_red"><color rgba="0.85 0.15 0.15 1"/></material>

  <link name="world"/>
  <joint name="base_link_to_world_joint" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
  </joint>
  <link name="base_link"/>

  <joint name="crane_x7_mounting_plate_joint" type="fixed">
    <parent link="base_link"/>
    <child link="crane_x7_mounting_plate_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="crane_x7_mounting_plate_link">
    <visual>
      <origin xyz="-0.015 0 0.0025" rpy="0 0 0"/>
      <geometry><box size="0.130 0.100 0.005"/></geometry>
      <material name="servo_black"/>
    </visual>
  </link>

  <joint name="crane_x7_shoulder_fixed_part_mount_joint" type="fixed">
    <parent link="crane_x7_mounting_plate_link"/>
    <child link="crane_x7_shoulder_fixed_part_link"/>
    <origin xyz="0 0 0.005" rpy="0 0 0"/>
  </joint>
  <link name="crane_x7_shoulder_fixed_part_link">
    <inertial>
      <origin xyz="-6.73e-3 -1.00e-6 1.79e-2" rpy="0 0 0"/>
      <mass value="0.388"/>
      <inertia ixx="3.25e-4" ixy="1.20e-9" ixz="-4.71e-5" iyy="4.83e-4" iyz="1.95e-8" izz="5.86e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.050" length="0.050"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.050" length="0.050"/></geometry>
    </collision>
  </link>

  <!-- J1 shoulder pan -->
  <joint name="crane_x7_shoulder_fixed_part_pan_joint" type="revolute">
    <parent link="crane_x7_shoulder_fixed_part_link"/>
    <child link="crane_x7_shoulder_revolute_part_link"/>
    <origin xyz="0 0 0.036" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.97132" upper="2.97132" velocity="4.81710873" effort="4.1"/>
    <dynamics damping="0.0501" friction="0.05"/>
  </joint>
  <link name="crane_x7_shoulder_revolute_part_link">
    <inertial>
      <origin xyz="2.43e-4 -1.05e-4 4.70e-2" rpy="0 0 0"/>
      <mass value="0.253"/>
      <inertia ixx="1.79e-4" ixy="-7.32e-8" ixz="8.89e-7" iyy="1.76e-4" iyz="6.23e-7" izz="8.96e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0296" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0334" length="0.0295"/></geometry>
      <material name="arm_white"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.064" rpy="1.570795 0 0"/>
      <geometry><cylinder radius="0.034" length="0.0491"/></geometry>
      <material name="servo_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0296" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0334" length="0.0295"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.064" rpy="1.570795 0 0"/>
      <geometry><cylinder radius="0.034" length="0.0491"/></geometry>
    </collision>
  </link>

  <!-- J2 shoulder tilt (axis -y: positive q2 leans the arm toward -x) -->
  <joint name="crane_x7_shoulder_revolute_part_tilt_joint" type="revolute">
    <parent link="crane_x7_shoulder_revolute_part_link"/>
    <child link="crane_x7_upper_arm_fixed_part_link"/>
    <origin xyz="0 0 0.064" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.570795" upper="1.570795" velocity="4.81710873" effort="10.6"/>
    <dynamics damping="0.0" friction="0.05"/>
  </joint>
  <link name="crane_x7_upper_arm_fixed_part_link">
    <inertial>
      <origin xyz="3.10e-5 1.90e-5 3.42e-2" rpy="1.570795 0 0"/>
      <mass value="0.136"/>
      <inertia ixx="1.68e-4" ixy="2.05e-8" ixz="-4.00e-7" iyy="9.62e-5" iyz="6.24e-8" izz="1.34e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder radius="0.033" length="0.070"/></geometry>
      <material name="servo_black"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.0325" rpy="0 0 0"/>
      <geometry><cylinder radius="0.033" length="0.065"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0325" rpy="0 0 0"/>
      <geometry><cylinder radius="0.033" length="0.065"/></geometry>
    </collision>
  </link>

  <!-- J3 upper-arm twist (held at its centre by position control in this study) -->
  <joint name="crane_x7_upper_arm_revolute_part_twist_joint" type="revolute">
    <parent link="crane_x7_upper_arm_fixed_part_link"/>
    <child link="crane_x7_upper_arm_revolute_part_link"/>
    <origin xyz="0 0 0.065" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.570795" upper="1.570795" velocity="4.81710873" effort="4.1"/>
    <dynamics damping="0.242" friction="0.05"/>
  </joint>
  <link name="crane_x7_upper_arm_revolute_part_link">
    <inertial>
      <origin xyz="-1.37e-2 -8.10e-5 9.52e-2" rpy="0 0 0"/>
      <mass value="0.321"/>
      <inertia ixx="1.82e-3" ixy="7.54e-7" ixz="-3.73e-5" iyy="1.88e-3" iyz="4.15e-6" izz="1.59e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.034" length="0.228"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.034" length="0.228"/></geometry>
    </collision>
  </link>

  <!-- J4 elbow (axis -y) -->
  <joint name="crane_x7_upper_arm_revolute_part_rotate_joint" type="revolute">
    <parent link="crane_x7_upper_arm_revolute_part_link"/>
    <child link="crane_x7_lower_arm_fixed_part_link"/>
    <origin xyz="0 0 0.185" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.80718" upper="0.04141" velocity="4.81710873" effort="4.1"/>
    <dynamics damping="0.0" friction="0.05"/>
  </joint>
  <link name="crane_x7_lower_arm_fixed_part_link">
    <inertial>
      <origin xyz="-9.39e-3 6.40e-5 8.04e-2" rpy="1.570795 0 0"/>
      <mass value="0.222"/>
      <inertia ixx="4.89e-4" ixy="-3.90e-6" ixz="8.29e-8" iyy="1.14e-4" iyz="2.82e-6" izz="5.03e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder radius="0.031" length="0.062"/></geometry>
      <material name="servo_black"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.0675" rpy="0 0 0"/>
      <geometry><cylinder radius="0.031" length="0.135"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0675" rpy="0 0 0"/>
      <geometry><cylinder radius="0.031" length="0.135"/></geometry>
    </collision>
  </link>

  <!-- J5 forearm twist -->
  <joint name="crane_x7_lower_arm_fixed_part_joint" type="revolute">
    <parent link="crane_x7_lower_arm_fixed_part_link"/>
    <child link="crane_x7_lower_arm_revolute_part_link"/>
    <origin xyz="0 0 0.121" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.77343" upper="2.77343" velocity="4.81710873" effort="4.1"/>
    <dynamics damping="0.040" friction="0.05"/>
  </joint>
  <link name="crane_x7_lower_arm_revolute_part_link">
    <inertial>
      <origin xyz="-8.40e-5 4.62e-4 6.37e-2" rpy="0 0 0"/>
      <mass value="0.207"/>
      <inertia ixx="2.90e-4" ixy="1.00e-7" ixz="-4.77e-7" iyy="2.57e-4" iyz="-1.69e-5" izz="8.75e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0645" rpy="0 0 0"/>
      <geometry><cylinder radius="0.030" length="0.129"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0645" rpy="0 0 0"/>
      <geometry><cylinder radius="0.030" length="0.129"/></geometry>
    </collision>
  </link>

  <!-- J6 wrist tilt (axis -y) -->
  <joint name="crane_x7_lower_arm_revolute_part_joint" type="revolute">
    <parent link="crane_x7_lower_arm_revolute_part_link"/>
    <child link="crane_x7_wrist_link"/>
    <origin xyz="0 0 0.129" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.570795" upper="1.570795" velocity="4.81710873" effort="4.1"/>
    <dynamics damping="0.0391" friction="0.05"/>
  </joint>
  <link name="crane_x7_wrist_link">
    <inertial>
      <origin xyz="6.10e-3 8.26e-4 -3.55e-3" rpy="1.570795 0 0"/>
      <mass value="0.140"/>
      <inertia ixx="4.01e-5" ixy="-2.91e-6" ixz="6.39e-7" iyy="6.13e-5" iyz="-4.90e-7" izz="7.35e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder radius="0.0425" length="0.057"/></geometry>
      <material name="servo_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder radius="0.0425" length="0.057"/></geometry>
    </collision>
  </link>

  <!-- J7 wrist roll: its child is the flange the pen hand is bolted to -->
  <joint name="crane_x7_wrist_joint" type="revolute">
    <parent link="crane_x7_wrist_link"/>
    <child link="crane_x7_gripper_base_link"/>
    <origin xyz="0 0 0.019" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96365" upper="2.97132" velocity="4.81710873" effort="4.1"/>
    <dynamics damping="0.05" friction="0.05"/>
  </joint>
  <!-- The two-finger gripper is removed (its 0.121 kg base and 0.0297 kg fingers are not here):
       the flange frame stays, massless, and carries the pen hand below. -->
  <link name="crane_x7_gripper_base_link"/>

  <!-- Cross-structured pen hand: 0.080 kg, drawn as a 0.06 x 0.06 x 0.03 m box -->
  <joint name="pen_holder_joint" type="fixed">
    <parent link="crane_x7_gripper_base_link"/>
    <child link="pen_holder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="pen_holder_link">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.080"/>
      <inertia ixx="3.0e-5" ixy="0" ixz="0" iyy="3.0e-5" iyz="0" izz="4.8e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.060 0.020 0.030"/></geometry>
      <material name="hand_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.020 0.060 0.030"/></geometry>
      <material name="hand_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.060 0.060 0.030"/></geometry>
    </collision>
  </link>

  <!-- Felt marker: 0.012 kg, a cylinder r = 0.0075 m, 0.12 m long, on the J7 axis -->
  <joint name="pen_joint" type="fixed">
    <parent link="pen_holder_link"/>
    <child link="pen_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="pen_link">
    <inertial>
      <origin xyz="0 0 0.060" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="1.457e-5" ixy="0" ixz="0" iyy="1.457e-5" iyz="0" izz="3.375e-7"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.060" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0075" length="0.120"/></geometry>
      <material name="pen_red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.060" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0075" length="0.120"/></geometry>
    </collision>
  </link>

  <!-- The pen tip: 0.120 m from the J7 flange along its z axis -->
  <joint name="pen_tip_joint" type="fixed">
    <parent link="pen_link"/>
    <child link="pen_tip"/>
    <origin xyz="0 0 0.120" rpy="0 0 0"/>
  </joint>
  <link name="pen_tip"/>
</robot>
