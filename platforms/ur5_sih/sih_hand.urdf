<?xml version="1.0"?>
<!-- SIH-like 5-finger right hand (Schunk SIH proportions; phalanges as cylinders). Generated once; edit freely.
     Palm frame: x across the palm (index side +x), y out of the palm (palmar side), z along the fingers.
     Actuated: index, middle, ring (little coupled), thumb opposition, thumb flexion; distal joints mimic. -->
<robot name="sih_hand">
  <material name="sih_grey"><color rgba="0.25 0.25 0.28 1"/></material>
  <link name="sih_palm">
    <inertial><origin xyz="0 0 0"/><mass value="0.35"/><inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/></inertial>
    <visual><origin xyz="0.006 0 0.072"/><geometry><box size="0.094 0.032 0.112"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0.006 0 0.072"/><geometry><box size="0.094 0.032 0.112"/></geometry></collision>
  </link>
  <link name="sih_index_proximal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0 0 0.02400" rpy="0 0 0"/><geometry><cylinder radius="0.0085" length="0.04800"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0 0 0.02400" rpy="0 0 0"/><geometry><cylinder radius="0.0085" length="0.04800"/></geometry></collision>
  </link>
  <joint name="index_flexion" type="revolute">
    <parent link="sih_palm"/><child link="sih_index_proximal"/>
    <origin xyz="0.0435 0.0 0.141" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
  </joint>
  <link name="sih_index_distal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0 0 0.02100" rpy="0 0 0"/><geometry><cylinder radius="0.0076500000000000005" length="0.04200"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0 0 0.02100" rpy="0 0 0"/><geometry><cylinder radius="0.0076500000000000005" length="0.04200"/></geometry></collision>
  </link>
  <joint name="index_distal" type="revolute">
    <parent link="sih_index_proximal"/><child link="sih_index_distal"/>
    <origin xyz="0 0 0.048" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
    <mimic joint="index_flexion" multiplier="1" offset="0"/>
  </joint>
  <link name="sih_middle_proximal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0 0 0.02625" rpy="0 0 0"/><geometry><cylinder radius="0.0085" length="0.05250"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0 0 0.02625" rpy="0 0 0"/><geometry><cylinder radius="0.0085" length="0.05250"/></geometry></collision>
  </link>
  <joint name="middle_flexion" type="revolute">
    <parent link="sih_palm"/><child link="sih_middle_proximal"/>
    <origin xyz="0.0187 0.0 0.141" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
  </joint>
  <link name="sih_middle_distal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0 0 0.02250" rpy="0 0 0"/><geometry><cylinder radius="0.0076500000000000005" length="0.04500"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0 0 0.02250" rpy="0 0 0"/><geometry><cylinder radius="0.0076500000000000005" length="0.04500"/></geometry></collision>
  </link>
  <joint name="middle_distal" type="revolute">
    <parent link="sih_middle_proximal"/><child link="sih_middle_distal"/>
    <origin xyz="0 0 0.0525" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
    <mimic joint="middle_flexion" multiplier="1" offset="0"/>
  </joint>
  <link name="sih_ring_proximal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0 0 0.02400" rpy="0 0 0"/><geometry><cylinder radius="0.008" length="0.04800"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0 0 0.02400" rpy="0 0 0"/><geometry><cylinder radius="0.008" length="0.04800"/></geometry></collision>
  </link>
  <joint name="ring_flexion" type="revolute">
    <parent link="sih_palm"/><child link="sih_ring_proximal"/>
    <origin xyz="-0.0069 0.0 0.134" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
  </joint>
  <link name="sih_ring_distal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0 0 0.02100" rpy="0 0 0"/><geometry><cylinder radius="0.007200000000000001" length="0.04200"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0 0 0.02100" rpy="0 0 0"/><geometry><cylinder radius="0.007200000000000001" length="0.04200"/></geometry></collision>
  </link>
  <joint name="ring_distal" type="revolute">
    <parent link="sih_ring_proximal"/><child link="sih_ring_distal"/>
    <origin xyz="0 0 0.048" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
    <mimic joint="ring_flexion" multiplier="1" offset="0"/>
  </joint>
  <link name="sih_little_proximal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0 0 0.02000" rpy="0 0 0"/><geometry><cylinder radius="0.0075" length="0.04000"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0 0 0.02000" rpy="0 0 0"/><geometry><cylinder radius="0.0075" length="0.04000"/></geometry></collision>
  </link>
  <joint name="little_flexion" type="revolute">
    <parent link="sih_palm"/><child link="sih_little_proximal"/>
    <origin xyz="-0.032 0.0 0.125" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
    <mimic joint="ring_flexion" multiplier="1" offset="0"/>
  </joint>
  <link name="sih_little_distal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0 0 0.01700" rpy="0 0 0"/><geometry><cylinder radius="0.00675" length="0.03400"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0 0 0.01700" rpy="0 0 0"/><geometry><cylinder radius="0.00675" length="0.03400"/></geometry></collision>
  </link>
  <joint name="little_distal" type="revolute">
    <parent link="sih_little_proximal"/><child link="sih_little_distal"/>
    <origin xyz="0 0 0.04" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
    <mimic joint="ring_flexion" multiplier="1" offset="0"/>
  </joint>
  <link name="sih_thumb_metacarpal">
    <inertial><origin xyz="0 0 0"/><mass value="0.03"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0.01250 0 0" rpy="0 1.570796 0"/><geometry><cylinder radius="0.01" length="0.02500"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0.01250 0 0" rpy="0 1.570796 0"/><geometry><cylinder radius="0.01" length="0.02500"/></geometry></collision>
  </link>
  <joint name="thumb_opposition" type="revolute">
    <parent link="sih_palm"/><child link="sih_thumb_metacarpal"/>
    <origin xyz="0.034 0.019 0.08" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-1.571" upper="0.0" effort="2.0" velocity="3.0"/>
  </joint>
  <link name="sih_thumb_proximal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0.01950 0 0" rpy="0 1.570796 0"/><geometry><cylinder radius="0.009" length="0.03900"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0.01950 0 0" rpy="0 1.570796 0"/><geometry><cylinder radius="0.009" length="0.03900"/></geometry></collision>
  </link>
  <joint name="thumb_flexion" type="revolute">
    <parent link="sih_thumb_metacarpal"/><child link="sih_thumb_proximal"/>
    <origin xyz="0.025 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="1.571" effort="2.0" velocity="3.0"/>
  </joint>
  <link name="sih_thumb_distal">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0.01600 0 0" rpy="0 1.570796 0"/><geometry><cylinder radius="0.0085" length="0.03200"/></geometry><material name="sih_grey"/></visual>
    <collision><origin xyz="0.01600 0 0" rpy="0 1.570796 0"/><geometry><cylinder radius="0.0085" length="0.03200"/></geometry></collision>
  </link>
  <joint name="thumb_distal" type="revolute">
    <parent link="sih_thumb_proximal"/><child link="sih_thumb_distal"/>
    <origin xyz="0.039 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="1.571" effort="2.0" velocity="3.0"/>
    <mimic joint="thumb_flexion" multiplier="1" offset="0"/>
  </joint>
</robot>
