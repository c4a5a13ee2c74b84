description: >
  The main job: the FR3 in simulation, the mug at a random reachable pose on the table, perceived from the
  simulated RealSense, grasped with a repertoire trajectory and lifted.
platform: fr3
world:
  kind: sim
  camera: front_45
  objects:
    - {name: mug, pose: random}
tasks:
  - tree: grasp
    params: {object: mug}
    timeout: 90
