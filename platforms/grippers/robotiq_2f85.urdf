<?xml version="1.0"?>
<!-- A Robotiq 2F-85 class parallel gripper in primitive geometry, for `robot.attach` (docs/platforms.md).
     From Robotiq's published 2F-85 specifications: 85 mm stroke, 0.925 kg, 22 mm wide finger pads, a 75 mm
     coupling on the flange. The real gripper closes on a four-bar linkage; here each finger slides straight
     (0..0.0425 m), which is what a parallel-gripper grasp needs. The TCP sits between the pads 0.15 m above the
     flange. Inertias are those of the boxes and cylinder at the published masses. No meshes: nothing to license. -->
<robot name="robotiq_2f85">
  <link name="robotiq_2f85_base">
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="0.85"/>
      <inertia ixx="0.00142" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.000576"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.02"/></geometry>
      <material name="robotiq_black"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><box size="0.05 0.075 0.1"/></geometry>
      <material name="robotiq_black"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.02"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><box size="0.05 0.075 0.1"/></geometry>
    </collision>
  </link>
  <link name="robotiq_2f85_tcp"><!-- a frame: zero inertia stated, or pybullet would give it 1 kg and 1 kg m^2 -->
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <joint name="robotiq_2f85_tcp_joint" type="fixed">
    <parent link="robotiq_2f85_base"/>
    <child link="robotiq_2f85_tcp"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
  </joint>
  <link name="robotiq_2f85_left_pad">
    <inertial>
      <origin xyz="0 0.005 0.02" rpy="0 0 0"/>
      <mass value="0.0375"/>
      <inertia ixx="5.31e-06" ixy="0" ixz="0" iyy="6.51e-06" iyz="0" izz="1.82e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0.005 0.02" rpy="0 0 0"/>
      <geometry><box size="0.022 0.01 0.04"/></geometry>
      <material name="robotiq_grey"><color rgba="0.5 0.5 0.5 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0.005 0.02" rpy="0 0 0"/>
      <geometry><box size="0.022 0.01 0.04"/></geometry>
    </collision>
  </link>
  <link name="robotiq_2f85_right_pad">
    <inertial>
      <origin xyz="0 -0.005 0.02" rpy="0 0 0"/>
      <mass value="0.0375"/>
      <inertia ixx="5.31e-06" ixy="0" ixz="0" iyy="6.51e-06" iyz="0" izz="1.82e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.005 0.02" rpy="0 0 0"/>
      <geometry><box size="0.022 0.01 0.04"/></geometry>
      <material name="robotiq_grey"><color rgba="0.5 0.5 0.5 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 -0.005 0.02" rpy="0 0 0"/>
      <geometry><box size="0.022 0.01 0.04"/></geometry>
    </collision>
  </link>
  <joint name="robotiq_2f85_finger_joint" type="prismatic">
    <parent link="robotiq_2f85_base"/>
    <child link="robotiq_2f85_left_pad"/>
    <origin xyz="0 0 0.13" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.0425" effort="235" velocity="0.15"/>
  </joint>
  <joint name="robotiq_2f85_right_finger_joint" type="prismatic">
    <parent link="robotiq_2f85_base"/>
    <child link="robotiq_2f85_right_pad"/>
    <origin xyz="0 0 0.13" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.0425" effort="235" velocity="0.15"/>
    <mimic joint="robotiq_2f85_finger_joint" multiplier="1" offset="0"/>
  </joint>
</robot>
