<?xml version="1.0"?>
<!--
  Universal Robots UR5 (CB3), 6 DoF, kinematics only (no meshes, no inertials).

  Source of the numbers: ur_description (github.com/ros-industrial/universal_robot,
  ur_description/urdf/ur5.urdf.xacro, ROS kinetic/melodic "legacy" layout):
  d1 = 0.089159, shoulder_offset = 0.13585, elbow_offset = -0.1197,
  a2 = 0.425, a3 = 0.39225, d5 = 0.093 (link 4 -> 5), d6 = 0.09465,
  ee offset = 0.0823. These agree with UR's published DH table
  (d1 0.089159, a2 -0.425, a3 -0.39225, d4 0.10915 = 0.13585 - 0.1197 + 0.093,
  d5 0.09465, d6 0.0823).
  Limits: position +-2 pi rad except the elbow (+-pi rad, as in ur_description's
  limited variant); velocity 3.15 rad/s; effort 150 N m (joints 1-3) and
  28 N m (wrists).
  pi is written as 3.141592653589793 and pi/2 as 1.5707963267948966.

  Flange: ee_link (x axis out of the flange, as in ur_description). The
  ROS-Industrial tool0 frame (z out of the flange) is not included; it is
  ee_link rotated by a constant: in ur_description both hang off wrist_3_link
  at xyz 0 0.0823 0, ee_link with rpy 0 0 pi/2 and tool0 with rpy -pi/2 0 0.
-->
<robot name="ur5">
  <link name="base_link"/>
  <link name="shoulder_link"/>
  <link name="upper_arm_link"/>
  <link name="forearm_link"/>
  <link name="wrist_1_link"/>
  <link name="wrist_2_link"/>
  <link name="wrist_3_link"/>
  <link name="ee_link"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <origin xyz="0 0 0.089159" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.15" effort="150"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <origin xyz="0 0.13585 0" rpy="0 1.5707963267948966 0"/>
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.15" effort="150"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/>
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="3.15" effort="150"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <origin xyz="0 0 0.39225" rpy="0 1.5707963267948966 0"/>
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.15" effort="28"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <origin xyz="0 0.093 0" rpy="0 0 0"/>
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.15" effort="28"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <origin xyz="0 0 0.09465" rpy="0 0 0"/>
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.15" effort="28"/>
  </joint>
  <joint name="ee_fixed_joint" type="fixed">
    <origin xyz="0 0.0823 0" rpy="0 0 1.5707963267948966"/>
    <parent link="wrist_3_link"/>
    <child link="ee_link"/>
  </joint>
</robot>
