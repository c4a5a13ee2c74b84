<?xml version="1.0"?>
<!-- A Franka Hand class parallel gripper in primitive geometry, for `robot.attach` (docs/platforms.md).
     Dimensions from Franka's published hand description and datasheet: 0.73 kg hand, fingers 0.0584 m above the
     flange, each finger 0..0.04 m (80 mm opening), TCP between the fingertips 0.1034 m above the flange.
     Inertias are those of the collision boxes at the published masses. No meshes: nothing to license. -->
<robot name="franka_hand">
  <link name="franka_hand">
    <inertial>
      <origin xyz="0 0 0.029" rpy="0 0 0"/>
      <mass value="0.73"/>
      <inertia ixx="0.00274" ixy="0" ixz="0" iyy="0.000446" iyz="0" izz="0.00277"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.029" rpy="0 0 0"/>
      <geometry><box size="0.063 0.204 0.058"/></geometry>
      <material name="franka_hand_white"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.029" rpy="0 0 0"/>
      <geometry><box size="0.063 0.204 0.058"/></geometry>
    </collision>
  </link>
  <link name="franka_hand_tcp"><!-- a frame: zero inertia stated, or pybullet would give it 1 kg and 1 kg m^2 -->
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <joint name="franka_hand_tcp_joint" type="fixed">
    <parent link="franka_hand"/>
    <child link="franka_hand_tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
  <link name="franka_hand_leftfinger">
    <inertial>
      <origin xyz="0 0.01 0.027" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="4.15e-06" ixy="0" ixz="0" iyy="4.15e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0.01 0.027" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.054"/></geometry>
      <material name="franka_hand_grey"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0.01 0.027" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.054"/></geometry>
    </collision>
  </link>
  <link name="franka_hand_rightfinger">
    <inertial>
      <origin xyz="0 -0.01 0.027" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="4.15e-06" ixy="0" ixz="0" iyy="4.15e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.01 0.027" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.054"/></geometry>
      <material name="franka_hand_grey"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 -0.01 0.027" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.054"/></geometry>
    </collision>
  </link>
  <joint name="franka_hand_finger_joint1" type="prismatic">
    <parent link="franka_hand"/>
    <child link="franka_hand_leftfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="70" velocity="0.2"/>
  </joint>
  <joint name="franka_hand_finger_joint2" type="prismatic">
    <parent link="franka_hand"/>
    <child link="franka_hand_rightfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="70" velocity="0.2"/>
    <mimic joint="franka_hand_finger_joint1" multiplier="1" offset="0"/>
  </joint>
</robot>
