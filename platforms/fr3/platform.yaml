# Franka Research 3 + Franka Hand.
# Kinematics: fr3.urdf, the Panda description of example-robot-data (same chain, link lengths and meshes as the FR3)
# with the FR3's own joint limits written in; the overrides below repeat them (and add acceleration and jerk).
name: fr3
description: Franka Research 3 arm (7 DoF) with the Franka Hand parallel gripper (80 mm opening)

robot:
  urdf: fr3.urdf
  srdf: package://example-robot-data/robots/panda_description/srdf/panda.srdf
  base_pose: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
  base_links: [panda_link0]

arm:
  joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
  tcp:
    link: panda_hand
    offset: {xyz: [0.0, 0.0, 0.1034]}   # between the fingertips
  limits:   # FR3 datasheet: position (rad), velocity (rad/s), acceleration (rad/s^2), jerk (rad/s^3)
    panda_joint1: {lower: -2.7437, upper: 2.7437, velocity: 2.62, acceleration: 10.0, jerk: 5000.0}
    panda_joint2: {lower: -1.7837, upper: 1.7837, velocity: 2.62, acceleration: 10.0, jerk: 5000.0}
    panda_joint3: {lower: -2.9007, upper: 2.9007, velocity: 2.62, acceleration: 10.0, jerk: 5000.0}
    panda_joint4: {lower: -3.0421, upper: -0.1518, velocity: 2.62, acceleration: 10.0, jerk: 5000.0}
    panda_joint5: {lower: -2.8065, upper: 2.8065, velocity: 5.26, acceleration: 10.0, jerk: 5000.0}
    panda_joint6: {lower: 0.5445, upper: 4.5169, velocity: 4.18, acceleration: 10.0, jerk: 5000.0}
    panda_joint7: {lower: -3.0159, upper: 3.0159, velocity: 5.26, acceleration: 10.0, jerk: 5000.0}
  configurations:
    home: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]
    folded: [0.0, 1.2, 0.0, -3.0, 0.0, 0.6, 0.785398]   # known self-collision, checked by the test suite

ik:
  backend: pinocchio

gripper:
  kind: parallel
  joints: [panda_finger_joint1]          # panda_finger_joint2 mimics it in the URDF
  parallel: {max_width: 0.08, joint_per_width: 0.5}
  default_synergy: close
  synergies:
    open:  {preshape: {width: 0.08}, close: {width: 0.08}}
    close: {preshape: {width: 0.08}, close: {width: 0.0}}

driver:
  class: driver.py:FR3Driver
  transports:
    arm:  {kind: lcm, protocol: drake_panda, command_channel: franka_0_cmd, status_channel: franka_0_status}
    hand: {kind: lcm, protocol: joint, command_channel: franka_0_hand_cmd, status_channel: franka_0_hand_status, status_timeout: 0.25}

cameras:   # Intel RealSense D435 at 640x480; optical frame z forward, x right, y down
  front_45:
    {width: 640, height: 480, fx: 615.0, fy: 615.0, cx: 320.0, cy: 240.0,
     T_W_C: {xyz: [1.1, 0.0, 0.6], quat: [0.647249, 0.647249, -0.284726, -0.284726]}}
  top:
    {width: 640, height: 480, fx: 615.0, fy: 615.0, cx: 320.0, cy: 240.0,
     T_W_C: {xyz: [0.5, 0.0, 1.0], quat: [0.707107, -0.707107, 0.0, 0.0]}}
