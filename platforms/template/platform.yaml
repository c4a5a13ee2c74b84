# Platform template: copy it with `qdgrasp platform new NAME` (or `--from fr3` / `--from ur5_sih`), then edit.
# Every field is described below; the full schema is docs/platform.schema.json. Units are SI (m, rad, s),
# frames follow REP-103. As shipped, this file describes a Panda arm + hand, so a fresh copy validates at once.

# Unique platform name: lower case, digits and underscores; must equal the folder name.
name: template
# One line for `qdgrasp platform list`.
description: A new robot platform (edit me)

robot:
  # The robot description. A path relative to this folder, an absolute path, or package://PKG/... resolved in
  # the example-robot-data package and then in ROS_PACKAGE_PATH.
  urdf: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  # Optional SRDF whose <disable_collisions> pairs are never checked (adjacent links, pairs that never meet).
  srdf: package://example-robot-data/robots/panda_description/srdf/panda.srdf
  # Optional extra descriptions mounted rigidly on a link (e.g. a hand on the flange); each may bring an SRDF.
  # qdgrasp ships two grippers: qdgrasp://grippers/franka_hand.urdf and qdgrasp://grippers/robotiq_2f85.urdf
  # (each with its .srdf; docs/platforms.md lists their joints and TCP links):
  # attach:
  #   - {urdf: my_hand.urdf, srdf: my_hand.srdf, parent_link: tool0, pose: {xyz: [0, 0, 0.01], rpy: [0, 0, 0]}}
  attach: []
  # Pose of the robot base in the world frame (T_W_B): xyz plus rpy (rad) or quat [x, y, z, w].
  base_pose: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
  # Links that rest on the support surface (table): never checked against it.
  base_links: [panda_link0]

arm:
  # The arm's joints from base to tip (the IK chain). Every other joint is locked for kinematics.
  joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
  # The tool centre point: a URDF link plus an optional offset; trajectories and IK targets refer to it.
  tcp:
    link: panda_hand
    offset: {xyz: [0.0, 0.0, 0.1034]}
  # Per-joint overrides of the URDF limits where the real robot differs (any subset of the keys):
  # lower/upper (rad or m), velocity (/s), acceleration (/s^2), jerk (/s^3).
  limits:
    panda_joint1: {velocity: 2.175, acceleration: 10.0}
  # Used when a joint has no acceleration limit above (rad/s^2).
  default_acceleration: 5.0
  # Named arm configurations (values in arm.joints order). 'home' is required and must be collision-free.
  # 'folded' is optional: a configuration known to self-collide, which the test suite uses to check the model.
  configurations:
    home: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]
    folded: [0.0, 1.2, 0.0, -3.0, 0.0, 0.6, 0.785398]

ik:
  # pinocchio (default: fast, batched), placo (QP with hard limits), pybullet (simulation only, slow), or a
  # backend another package registers (entry-point group qdgrasp.ik_backends).
  backend: pinocchio
  # Optional solver parameters (defaults shown):
  params: {position_tolerance: 1.0e-4, orientation_tolerance: 1.0e-3, max_iterations: 30, restarts: 64}

gripper:
  # parallel (a width) or synergy (named postures of a multi-finger hand), or a kind another package registers
  # (entry-point group qdgrasp.grippers; its settings go under 'options:').
  kind: parallel
  # Actuated gripper joints. URDF <mimic> joints follow them automatically.
  joints: [panda_finger_joint1]
  # parallel only: full opening (m) and joint value per metre of opening (0.5 for two symmetric fingers).
  parallel: {max_width: 0.08, joint_per_width: 0.5}
  # The synergy used when none is named (defaults to the first one).
  default_synergy: close
  # Each synergy: a pre-shape (held during the approach) and a closing target. Keys are actuated joints, or
  # 'width' for a parallel gripper. Values must lie within the URDF joint limits.
  synergies:
    open:  {preshape: {width: 0.08}, close: {width: 0.08}}
    close: {preshape: {width: 0.08}, close: {width: 0.0}}

driver:
  # The driver class in this folder, 'file.py:ClassName'; it must subclass qdgrasp.platforms.driver.Driver.
  class: driver.py:TemplateDriver
  # Settings of the driver class, checked by its pydantic model 'Options' if it declares one:
  # options: {}
  # Named transports the driver opens, each by its protocol: drake_panda and joint (kind: lcm), sih (kind: can), or
  # one another package registers (entry-point group qdgrasp.transports).
  # LCM: url, command_channel, status_channel, status_timeout.
  # CAN: interface (virtual, udp_multicast, socketcan, ...), channel, bitrate, node_ids {name: id}.
  transports:
    arm: {kind: lcm, protocol: joint, url: "udpm://239.255.76.67:7667?ttl=0", command_channel: robot_cmd, status_channel: robot_status}

# RGB-D cameras: pinhole intrinsics (pixels) and the extrinsic T_W_C (hand-eye calibration) of the optical frame
# (z forward, x right, y down). depth_noise: none, d435 or d455.
cameras:
  front:
    {width: 640, height: 480, fx: 615.0, fy: 615.0, cx: 320.0, cy: 240.0, depth_noise: d435,
     T_W_C: {xyz: [1.1, 0.0, 0.6], quat: [0.647249, 0.647249, -0.284726, -0.284726]}}

# Where the object rests while a repertoire is trained (qdgrasp train; --object-xy overrides it), world frame:
# training: {object_xy: [0.55, 0.0], object_yaw: 0.0}
