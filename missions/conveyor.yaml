description: >
  Closed-loop grasping: the FR3 in simulation, the mug carried past on a conveyor at 2 cm/s, tracked on the live
  camera while the arm approaches, the rest of the reach re-adapted to where the mug will be.
platform: fr3
world:
  kind: sim
  camera: front_45
  objects:
    - name: mug
      pose: random
      motion: {kind: conveyor, speed: 0.02, direction: 90}
tasks:
  - tree: grasp_dynamic
    params: {object: mug}
    timeout: 300
