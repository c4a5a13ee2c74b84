description: >
  The paper's grasp pipeline (detect, estimate, track, adapt, filter, plan, execute, verify) with its recoveries:
  re-detect when the track does not hold, the next trajectory when planning fails, a fresh look at the scene when
  the grasp closed on nothing, a bounded number of attempts of each.

params:
  object: {type: str, required: true, doc: "catalogue name, alias or phrase: mug, 'the red mug', soup can"}
  attempts: {type: int, default: 4, doc: trajectories planned per look at the scene}
  looks: {type: int, default: 3, doc: detections tried before giving up}
  regrasps: {type: int, default: 3, doc: grasps tried (each after a fresh look)}
  sim_check: {type: str, default: auto, doc: "auto (on in simulation worlds) | on | off: the top candidates replayed in a physics copy of the perceived scene first"}
  strategy: {type: str, default: robust, doc: "robust (robustness score, then quality) | quality | diverse"}

subtrees:
  perceive:
    description: One look at the scene, confirmed by tracking a few frames.
    params:
      object: {type: str, required: true}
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
            outputs: {estimate: "{estimate}"}
          - behaviour: Track
            inputs: {estimate: "{estimate}"}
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
          codes: [grasp_failed, sim_check_failed, blocked]  # a fresh look: another estimate, candidates checked again
          child:
            sequence:
              memory: true
              children:
                - behaviour: ReturnHome
                  name: clear_view
                - retry:
                    name: look
                    attempts: "${looks}"
                    codes: [no_pose, track_lost, bad_pose]  # not_found: a calibrated decision, final in one look
                    child:
                      sequence:
                        memory: true
                        children:
                          - subtree: perceive
                            params: {object: "${object}", pose: "{pose}", hypotheses: "{hypotheses}"}
                          - behaviour: Adapt
                            inputs: {repertoire: "{repertoire}", pose: "{pose}", hypotheses: "{hypotheses}"}
                            outputs: {adapted: "{adapted}", face_repertoire: "{repertoire}"}  # the resting face's
                - behaviour: Filter
                  inputs: {repertoire: "{repertoire}", adapted: "{adapted}", strategy: "${strategy}",
                           previous: "{tried}"}
                  outputs: {candidates: "{candidates}"}
                - behaviour: SimCheck
                  inputs: {repertoire: "{repertoire}", candidates: "{candidates}", mode: "${sim_check}"}
                  outputs: {checked: "{candidates}"}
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
                          - behaviour: Execute
                            inputs: {plan: "{plan}"}
                          - behaviour: CloseGripper
                            inputs: {plan: "{plan}"}
                          - behaviour: Lift
                            inputs: {plan: "{plan}"}
                          - behaviour: VerifyGrasp
                            inputs: {plan: "{plan}", pose: "{pose}", object: "${object}"}
