description: >
  The reactive grasp: the pipeline of trees/grasp.yaml, but the object is tracked on the live camera in parallel
  with the approach, and the rest of the reach is re-adapted to the object's predicted pose and spliced into the
  running motion (another feasible trajectory when this one stops fitting; the target frozen in the last
  centimetres); the hand closes moving with the object. An object that moved out of every trajectory's reach (target_moved_away) or a track lost when the
  reach starts gets a fresh look and a new plan, as a grasp that closed on nothing does.

params:
  object: {type: str, required: true, doc: "catalogue name, alias or phrase: mug, 'the red mug', soup can"}
  attempts: {type: int, default: 4, doc: trajectories planned per look at the scene}
  looks: {type: int, default: 3, doc: detections tried before giving up}
  regrasps: {type: int, default: 3, doc: grasps tried (each after a fresh look)}
  strategy: {type: str, default: robust, doc: "robust | quality | diverse"}
  freeze: {type: float, default: 0.03, doc: "m: the target is frozen this close to the closing waypoint"}
  period: {type: float, default: 0.1, doc: "s between re-adaptations"}
  scale: {type: float, default: 0.8, doc: "fraction of the joint limits for the approach and the reach"}
  decimate: {type: int, default: 2, doc: "the live track reads every so many pixels (2: 320x240 of 640x480)"}

subtrees:
  perceive:
    description: One look at the scene, confirmed by tracking a few frames.
    params:
      object: {type: str, required: true}
      estimate: {type: key, required: true}
      pose: {type: key, required: true}
      hypotheses: {type: key, required: true}
    tree:
      sequence:
        memory: true
        children:
          - behaviour: Detect
            inputs: {object: "${object}"}
            outputs: {detection: "{detection}", frame: "{frame}"}
          - behaviour: EstimatePose
            inputs: {detection: "{detection}", frame: "{frame}"}
            outputs: {estimate: "${estimate}"}
          - behaviour: Track
            inputs: {estimate: "${estimate}"}
            outputs: {pose: "${pose}", hypotheses: "${hypotheses}"}

tree:
  sequence:
    name: grasp
    memory: true
    children:
      - behaviour: SelectRepertoire
        inputs: {object: "${object}"}
        outputs: {repertoire: "{repertoire}"}
      - retry:
          name: regrasp
          attempts: "${regrasps}"
          codes: [grasp_failed, target_moved_away, track_lost]
          child:
            sequence:
              memory: true
              children:
                - behaviour: ReturnHome
                  name: clear_view
                - retry:
                    name: look
                    attempts: "${looks}"
                    codes: [no_pose, track_lost, bad_pose]
                    child:
                      sequence:
                        memory: true
                        children:
                          - subtree: perceive
                            params: {object: "${object}", estimate: "{estimate}", pose: "{pose}",
                                     hypotheses: "{hypotheses}"}
                          - behaviour: Adapt
                            inputs: {repertoire: "{repertoire}", pose: "{pose}", hypotheses: "{hypotheses}"}
                            outputs: {adapted: "{adapted}", face_repertoire: "{repertoire}"}  # the resting face's
                - behaviour: Filter
                  inputs: {repertoire: "{repertoire}", adapted: "{adapted}", strategy: "${strategy}",
                           previous: "{tried}"}
                  outputs: {candidates: "{candidates}"}
                - retry:
                    name: next_trajectory
                    attempts: "${attempts}"
                    codes: [no_plan, no_ik, bad_trajectory]
                    child:
                      sequence:
                        memory: true
                        children:
                          - behaviour: Plan
                            inputs: {repertoire: "{repertoire}", candidates: "{candidates}", previous: "{tried}"}
                            outputs: {plan: "{plan}", choice: "{choice}", tried: "{tried}"}
                          - behaviour: WatchObject
                            inputs: {estimate: "{estimate}", pose: "{pose}"}
                            outputs: {watch: "{watch}"}
                          - parallel:
                              name: follow_while_tracking
                              policy: success_on_selected
                              selected: [follow]
                              children:
                                - behaviour: TrackObject
                                  name: track_live
                                  inputs: {watch: "{watch}", decimate: "${decimate}"}
                                - behaviour: Follow
                                  name: follow
                                  inputs: {plan: "{plan}", choice: "{choice}", repertoire: "{repertoire}",
                                           candidates: "{candidates}", watch: "{watch}", freeze: "${freeze}",
                                           period: "${period}", scale: "${scale}"}
                                  outputs: {followed: "{followed}", pose: "{grasped}"}  # closed on it
                          - behaviour: Lift
                            inputs: {plan: "{followed}"}
                          - behaviour: VerifyGrasp
                            inputs: {plan: "{followed}", pose: "{grasped}", object: "${object}"}
