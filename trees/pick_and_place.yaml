description: Grasp an object, carry it to a place on the table, set it down, release it and go home.

params:
  object: {type: str, required: true}
  place: {type: list, required: true, doc: "[x, y] or [x, y, yaw] of the object on the table, world frame"}
  attempts: {type: int, default: 4}
  strategy: {type: str, default: robust, doc: "robust (a grasp that survives disturbance, for the carry) | quality | diverse"}

tree:
  sequence:
    name: pick_and_place
    memory: true
    children:
      - subtree: grasp
        name: grasp
        params: {object: "${object}", attempts: "${attempts}", strategy: "${strategy}"}
      - behaviour: MoveObject
        inputs: {plan: "{/grasp/plan}", pose: "{/grasp/pose}", place: "${place}"}
      - behaviour: ReturnHome
        name: retreat
