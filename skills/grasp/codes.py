"""The grasp skill's failure codes, registered through the ``qdgrasp.failure_codes`` entry point (pyproject.toml).

Trees retry on these (trees/grasp.yaml) and the executive reports them; a behaviour failing with a code not listed
here is a bug that ``Leaf.fail`` refuses.
"""

CODES: dict[str, str] = {
    "no_context": "the behaviour runs without a SkillContext (run it from the mission executive)",
    "driver_fault": "the driver refused a command, lost its connection or reported a fault",
    "camera_lost": "the camera sends no frames (stalled, unplugged, its process dead)",
    "not_found": "the named object is not in view",
    "ambiguous_name": "the object name matches several known objects",
    "unknown_object": "the object name matches no known object",
    "no_pose": "no pose hypothesis explains the detected region",
    "track_lost": "the pose estimate does not hold over the tracking frames",
    "no_repertoire": "the platform has no repertoire for the object",
    "no_face_repertoire": "the object rests on a face none of the platform's repertoires for it covers",
    "bad_pose": "the estimated object pose is impossible (under the table)",
    "no_feasible_trajectory": "no trajectory of the repertoire is feasible at the object's pose",
    "no_more_candidates": "every feasible trajectory was tried",
    "no_plan": "the motion planner found no collision-free path",
    "no_ik": "no inverse-kinematics solution for a target pose",
    "bad_trajectory": "a motion does not start where the arm is, or the driver rejected its samples",
    "blocked": "the arm stopped short of the grasp's start: something is in the way (the object nearer than seen)",
    "grasp_failed": "the gripper closed on nothing, or the object stayed where it was",
    "target_moved_away": "the object moved where no trajectory of the repertoire is feasible: look and plan again",
    "sim_check_failed": "none of the candidates checked grasps in a physics copy of the perceived scene",
}
