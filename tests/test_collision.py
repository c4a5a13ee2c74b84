"""Self- and environment collision through pinocchio + coal, cross-checked with pybullet where it can be."""

from __future__ import annotations

import numpy as np
import pytest

from qdgrasp.errors import KinematicsError, NotFoundError

from pybullet_oracle import PybulletRobot


def test_home_is_collision_free(platform):
    checker = platform.collision()
    checker.add_table(0.0)
    report = checker.check(platform.home)
    assert not report.in_collision, report.reason
    assert not checker.in_collision(platform.home)


def test_folded_configuration_is_self_collision(platform):
    assert "folded" in platform.config.arm.configurations, (
        "every platform declares a 'folded' configuration that self-collides (see platforms/template)"
    )
    checker = platform.collision()
    q = platform.configuration("folded")
    report = checker.check(q)
    assert report.in_collision and report.self_pairs and not report.environment_pairs
    assert checker.in_collision(q)
    # pybullet's convex hulls contain coal's meshes: a real mesh contact must show up there too
    robot = PybulletRobot(platform)
    try:
        robot.set(platform.gripper.posture(platform.gripper.default_synergy, 0.0))
        robot.set_arm(q)
        a, b = report.self_pairs[0]
        assert robot.closest_distance(a, b) <= 1e-3
    finally:
        robot.close()


def test_srdf_disabled_pairs_are_not_checked(platform):
    checker = platform.collision()
    links = checker._link_of
    for pair in checker.geom.collisionPairs:
        assert frozenset((links[pair.first], links[pair.second])) not in platform.description.disabled_pairs


def test_arm_pushed_into_the_table_is_environment_collision(platform):
    kin = platform.kinematics()
    checker = platform.collision()
    checker.add_table(0.0)
    T = kin.fk(platform.home)
    above, below = T.copy(), T.copy()
    above[:3, 3] = [0.45, 0.0, 0.30]
    below[:3, 3] = [0.45, 0.0, -0.05]
    q_above = kin.ik(above, q0=platform.home)
    q_below = kin.ik(below, q0=q_above.q)
    assert q_above.success and q_below.success
    assert not checker.in_collision(q_above.q)
    report = checker.check(q_below.q)
    assert report.in_collision
    assert any(body == "table" for _, body in report.environment_pairs), report.reason


def test_obstacles_can_be_added_moved_and_removed(platform):
    kin = platform.kinematics()
    checker = platform.collision()
    tcp = kin.fk(platform.home)
    checker.add_box("crate", [0.1, 0.1, 0.1], tcp)  # right where the hand is
    assert checker.in_collision(platform.home)
    far = np.eye(4)
    far[:3, 3] = [2.0, 2.0, 0.5]
    checker.move("crate", far)
    assert not checker.in_collision(platform.home)
    verts = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], float) - 0.03
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    checker.add_mesh("wedge", verts, faces, tcp)
    assert checker.check(platform.home).environment_pairs
    checker.remove("wedge")
    assert not checker.in_collision(platform.home)
    with pytest.raises(NotFoundError, match="crate"):
        checker.remove("wedge")
    with pytest.raises(KinematicsError, match="already exists"):
        checker.add_box("crate", [0.1, 0.1, 0.1], far)


def test_batched_collision_matches_single(platform):
    checker = platform.collision()
    checker.add_table(0.0)
    kin = platform.kinematics()
    Q = np.random.default_rng(7).uniform(kin.lower, kin.upper, (60, kin.n))
    batch = checker.in_collision_batch(Q)
    assert np.array_equal(batch, [checker.in_collision(q) for q in Q])
    assert batch.any() and not batch.all()
    first = int(np.argmax(batch))
    assert checker.first_collision(Q) == first and checker.first_collision(Q[~batch]) == -1


def test_broad_phase_agrees_with_the_exhaustive_test(platform):
    """The fast path (bounding boxes first) and every pair tested exactly give the same verdicts, also for
    contacts switched off after the checker was built."""
    checker = platform.collision()
    checker.add_table(0.0)
    box = np.eye(4)
    box[:3, 3] = (platform.T_W_B @ [0.45, 0.0, 0.35, 1.0])[:3]
    checker.add_box("crate", [0.2, 0.2, 0.2], box)
    kin = platform.kinematics()
    Q = np.random.default_rng(3).uniform(kin.lower, kin.upper, (400, kin.n)) * 0.5 + platform.home * 0.5
    for allowed in (False, True):
        checker.allow_contact("crate", checker.gripper_links(), allowed=allowed)
        fast = checker.in_collision_batch(Q)
        exact = [checker.in_collision(q, exhaustive=True) for q in Q]
        assert np.array_equal(fast, exact)
        assert fast.any() and not fast.all()


def test_bad_configuration_is_rejected(platform):
    checker = platform.collision()
    with pytest.raises(KinematicsError, match="shape"):
        checker.in_collision(np.zeros(platform.n_arm + 2))
    with pytest.raises(KinematicsError, match="finite"):
        checker.in_collision(np.full(platform.n_arm, np.nan))


def test_synergies_move_only_gripper_joints_within_limits(platform):
    g = platform.gripper
    robot = PybulletRobot(platform)
    try:
        robot.set_arm(platform.home)
        robot.set(g.posture(g.default_synergy, 0.0))
        gripper_links = _links_moved_by(robot, g.joints)
        before = {link: robot.link_pose(link) for link in robot.link if link not in gripper_links}
        for syn in g.synergy_names:
            for closing in (0.0, 0.5, 1.0):
                posture = g.posture(syn, closing)
                assert set(posture) == set(g.joints)
                assert not set(posture) & set(platform.arm_joints)
                for j, v in posture.items():
                    lo, hi, _ = platform.description.joint_limits[j]
                    assert lo - 1e-9 <= v <= hi + 1e-9, f"{syn}: {j}={v} outside [{lo}, {hi}]"
                robot.set(posture)
                for link, T in before.items():
                    np.testing.assert_allclose(robot.link_pose(link), T, atol=1e-9, err_msg=link)
        # and the closing target really differs from the pre-shape for every synergy that closes
        for syn in g.synergy_names:
            pre, end = g.actuated_targets(syn, "preshape"), g.actuated_targets(syn, "close")
            assert syn == "open" or any(abs(pre[j] - end[j]) > 1e-3 for j in pre)
    finally:
        robot.close()


def _links_moved_by(robot, joints) -> set[str]:
    """Links downstream of the given joints (pybullet link i is the child of joint i)."""
    import pybullet as pb

    moved = {robot.joint[j] for j in joints}
    changed = True
    while changed:
        changed = False
        for i in range(pb.getNumJoints(robot.body, physicsClientId=robot.client)):
            parent = pb.getJointInfo(robot.body, i, physicsClientId=robot.client)[16]
            if parent in moved and i not in moved:
                moved.add(i)
                changed = True
    return {name for name, i in robot.link.items() if i in moved}


def test_unknown_synergy_lists_the_known_ones(platform):
    with pytest.raises(NotFoundError, match=platform.gripper.synergy_names[0]):
        platform.gripper.posture("jazz_hands")


def _link_centre(checker, link: str, q) -> np.ndarray:
    """The world position of the centre of ``link``'s first collision geometry's bounding box at arm ``q``."""
    import pinocchio as pin

    full = checker._full_q(q)
    pin.updateGeometryPlacements(checker.model, checker.data, checker.geom, checker.gdata, full)
    k = next(i for i in range(checker.n_robot_geoms) if checker._link_of[i] == link)
    shape = checker.geom.geometryObjects[k].geometry
    shape.computeLocalAABB()
    centre = checker.gdata.oMg[k].act(np.asarray(shape.aabb_center, float))
    return (checker.platform.T_W_B @ np.append(centre, 1.0))[:3]


def test_contact_allowed_for_the_hand_is_refused_for_every_other_link(platform):
    """What a closing grasp switches off (the hand against the object: the filter's and the follow's joins onto the
    closing waypoint) must leave every arm link checked: an object inside the forearm is a collision still."""
    checker = platform.collision()
    hand = checker.gripper_links()
    with_geometry = {checker._link_of[i] for i in range(checker.n_robot_geoms)}
    arm_links = sorted(with_geometry - hand - set(platform.config.robot.base_links))
    assert arm_links and hand & with_geometry
    q = platform.home
    box = np.eye(4)
    tested = {"hand": 0, "arm": 0}
    for links, kind in ((sorted(hand & with_geometry), "hand"), (arm_links[len(arm_links) // 2 :], "arm")):
        for link in links:
            box[:3, 3] = _link_centre(checker, link, q)
            checker.add_box("object", [0.3, 0.005, 0.005], box)  # a rod through the link: meshes are surfaces
            try:
                hit = {a for a, b in checker.check(q).environment_pairs if b == "object"}
                if link not in hit:
                    continue  # the rod missed this link's own surface (its box's centre outside a hollow link)
                checker.allow_contact("object", hand, allowed=True)
                still = {a for a, b in checker.check(q).environment_pairs if b == "object"}
                if kind == "hand":
                    assert not still & hand, f"{link}: the hand's contact was allowed, yet {still & hand} reported"
                else:
                    assert link in still, f"{link} inside the object passed once the hand's contact was allowed"
                    assert checker.in_collision(q)
                checker.allow_contact("object", hand, allowed=False)
                assert link in {a for a, b in checker.check(q).environment_pairs if b == "object"}
                tested[kind] += 1
            finally:
                checker.remove("object")
    assert tested["hand"] and tested["arm"], f"links with the box inside them: {tested}"


def _box_near(checker, link: str, q, gap: float) -> None:
    """A 2 cm cube named "shelf" placed ``gap`` from ``link``'s collision geometry at arm ``q`` (moved along the
    nearest points a distance query gives)."""
    import pinocchio as pin

    T = np.eye(4)
    T[:3, 3] = _link_centre(checker, link, q) - np.array([0.0, 0.0, 0.3])
    checker.add_box("shelf", [0.02, 0.02, 0.02], T)
    pin.computeDistances(checker.model, checker.data, checker.geom, checker.gdata, checker._full_q(q))
    gid = checker.geom.getGeometryId("shelf")
    k, dist = min(
        (
            (k, checker.gdata.distanceResults[k].min_distance)
            for k, p in enumerate(checker.geom.collisionPairs)
            if p.second == gid and checker._link_of[p.first] == link
        ),
        key=lambda kd: kd[1],
    )
    res = checker.gdata.distanceResults[k]
    towards = np.asarray(res.getNearestPoint1()) - np.asarray(res.getNearestPoint2())  # base frame, box -> link
    T[:3, 3] += checker.platform.T_W_B[:3, :3] @ (towards * (1 - gap / dist))
    checker.move("shelf", T)


def test_keep_clear_counts_the_arm_near_a_body_as_colliding_and_leaves_the_hand_free(platform):
    """The filter keeps the arm 1 cm off the table (FilterConfig.table_clearance): a body 5 mm from a forearm link
    is no collision, a collision once the arm keeps 1 cm from it, and never for a finger (nor the wrist's links)."""
    checker = platform.collision()
    q = platform.home
    hand = checker.wrist_and_hand_links()
    assert checker.gripper_links() < hand
    with_geometry = {checker._link_of[i] for i in range(checker.n_robot_geoms)}
    arm = sorted(with_geometry - hand - set(platform.config.robot.base_links))
    finger = sorted(hand & with_geometry)[-1]
    for link, is_hand in ((arm[len(arm) // 2], False), (finger, True)):
        _box_near(checker, link, q, 0.005)
        try:
            assert link not in {a for a, b in checker.check(q).environment_pairs if b == "shelf"}
            checker.keep_clear("shelf", 0.01)
            near = {a for a, b in checker.check(q).environment_pairs if b == "shelf"}
            if is_hand:
                assert not near & hand, f"{near & hand} kept 1 cm away, though the hand may approach"
            else:
                assert link in near and checker.in_collision(q), f"{link} 5 mm from the body passed a 1 cm clearance"
            checker.keep_clear("shelf", 0.0)
            assert link not in {a for a, b in checker.check(q).environment_pairs if b == "shelf"}
        finally:
            checker.remove("shelf")
    with pytest.raises(NotFoundError, match="no environment body 'shelf'"):
        checker.keep_clear("shelf", 0.01)
    checker.add_table(0.0)
    with pytest.raises(KinematicsError, match="clearance from 'table'"):
        checker.keep_clear("table", float("nan"))
