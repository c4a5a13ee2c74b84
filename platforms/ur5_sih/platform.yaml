# Universal Robots UR5 (CB3) + a 5-finger SIH-like hand (sih_hand.urdf in this folder) on the tool flange.
name: ur5_sih
description: UR5 arm (6 DoF) with a Schunk SIH-like 5-finger hand driven through four grasp synergies

robot:
  urdf: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
  srdf: package://example-robot-data/robots/ur_description/srdf/ur5.srdf
  attach:
    - urdf: sih_hand.urdf
      srdf: sih_hand.srdf
      parent_link: tool0
      pose: {xyz: [0.0, 0.0, 0.01], rpy: [0.0, 0.0, 0.0]}   # 10 mm flange adapter
  base_pose: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
  base_links: [base_link]

arm:
  joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
  tcp:
    link: sih_palm
    offset: {xyz: [0.015, 0.05, 0.12]}   # grasp centre, in front of the palm between thumb and fingers
  limits:   # UR5 CB3: +-2 pi, elbow +-pi, ~pi rad/s
    shoulder_pan_joint: {velocity: 3.14, acceleration: 8.0}
    shoulder_lift_joint: {velocity: 3.14, acceleration: 8.0}
    elbow_joint: {lower: -3.14159, upper: 3.14159, velocity: 3.14, acceleration: 8.0}
    wrist_1_joint: {velocity: 3.14, acceleration: 8.0}
    wrist_2_joint: {velocity: 3.14, acceleration: 8.0}
    wrist_3_joint: {velocity: 3.14, acceleration: 8.0}
  configurations:
    home: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
    folded: [0.0, -1.5708, 2.9, -1.5708, -1.5708, 0.0]   # known self-collision, checked by the test suite

ik:
  backend: pinocchio

gripper:
  kind: synergy
  joints: [index_flexion, middle_flexion, ring_flexion, thumb_opposition, thumb_flexion]  # little + distals mimic
  default_synergy: all_hand
  synergies:   # thumb opposition held at the pre-shape (about -pi/2) while closing; idle fingers stay curled
    thumb_index:
      preshape: {thumb_opposition: -1.571, thumb_flexion: 0.2, index_flexion: -0.2, middle_flexion: -1.5, ring_flexion: -1.5}
      close:    {thumb_opposition: -1.571, thumb_flexion: 1.2, index_flexion: -1.3, middle_flexion: -1.5, ring_flexion: -1.5}
    thumb_middle:
      preshape: {thumb_opposition: -1.571, thumb_flexion: 0.2, index_flexion: -1.5, middle_flexion: -0.2, ring_flexion: -1.5}
      close:    {thumb_opposition: -1.571, thumb_flexion: 1.2, index_flexion: -1.5, middle_flexion: -1.3, ring_flexion: -1.5}
    thumb_index_middle:
      preshape: {thumb_opposition: -1.571, thumb_flexion: 0.2, index_flexion: -0.2, middle_flexion: -0.2, ring_flexion: -1.5}
      close:    {thumb_opposition: -1.571, thumb_flexion: 1.2, index_flexion: -1.3, middle_flexion: -1.3, ring_flexion: -1.5}
    all_hand:
      preshape: {thumb_opposition: -1.571, thumb_flexion: 0.1, index_flexion: -0.1, middle_flexion: -0.1, ring_flexion: -0.1}
      close:    {thumb_opposition: -1.571, thumb_flexion: 1.2, index_flexion: -1.4, middle_flexion: -1.4, ring_flexion: -1.4}

driver:
  class: driver.py:UR5SIHDriver
  transports:
    arm:  {kind: lcm, protocol: joint, command_channel: ur5_0_cmd, status_channel: ur5_0_status}
    hand:
      kind: can
      protocol: sih
      interface: udp_multicast
      channel: 239.74.163.2
      bitrate: 1000000
      node_ids: {command: 0x101, status: 0x181, heartbeat: 0x701}
      status_timeout: 0.25   # hand status at 100 Hz; the arm keeps its 150 ms status timeout

cameras:   # Intel RealSense D455 at 640x480
  side:   # beside the table, 0.55 m up, looking 45 degrees down at the work area (about 0.7 m away)
    {width: 640, height: 480, fx: 390.0, fy: 390.0, cx: 320.0, cy: 240.0, depth_noise: d455,
     T_W_C: {xyz: [0.55, -0.55, 0.5], quat: [0.906841, 0.041135, -0.019008, -0.419029]}}
