"""FK against pybullet, IK success and limits, batched vs single verdicts, and the other backends."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qdgrasp.errors import KinematicsError, NotFoundError
from qdgrasp.platforms.kinematics.solver import rotation_log

from pybullet_oracle import PybulletRobot

N_TARGETS = 200


def random_configurations(kin, n, seed=0):
    return np.random.default_rng(seed).uniform(kin.lower, kin.upper, (n, kin.n))


def rotation_angle(Ra, Rb):
    return np.arccos(np.clip((np.trace(Ra.T @ Rb, axis1=-2, axis2=-1) - 1) / 2, -1, 1))


def test_fk_matches_pybullet(platform):
    kin = platform.kinematics()
    robot = PybulletRobot(platform)
    try:
        robot.set(platform.gripper.posture(platform.gripper.default_synergy, 0.0))
        Q = random_configurations(kin, 50, seed=1)
        batch = kin.fk(Q)
        for q, T_batch in zip(Q, batch, strict=True):
            robot.set_arm(q)
            T_ref = robot.tcp_pose()
            T = kin.fk(q)
            assert np.linalg.norm(T[:3, 3] - T_ref[:3, 3]) < 1e-6
            assert rotation_angle(T[:3, :3], T_ref[:3, :3]) < 1e-5
            np.testing.assert_allclose(T_batch, T, atol=1e-12)
    finally:
        robot.close()


def test_batch_jacobian_matches_pinocchio_and_finite_differences(platform):
    kin = platform.kinematics()
    Q = random_configurations(kin, 20, seed=2)
    J_batch = kin.jacobian(Q)
    eps = 1e-6
    for q, Jb in zip(Q, J_batch, strict=True):
        J = kin.jacobian(q)
        np.testing.assert_allclose(Jb, J, atol=1e-12)
        T0 = kin.fk(q)
        for i in range(kin.n):
            dq = np.zeros(kin.n)
            dq[i] = eps
            T1 = kin.fk(q + dq)
            np.testing.assert_allclose((T1[:3, 3] - T0[:3, 3]) / eps, J[:3, i], atol=1e-5)
            w = pin.log3(T1[:3, :3] @ T0[:3, :3].T) / eps
            np.testing.assert_allclose(w, J[3:, i], atol=1e-5)


@pytest.mark.parametrize("angle", [0.0, 1e-8, 0.3, 2.0, np.pi - 1e-6, np.pi])
def test_rotation_log_matches_pinocchio(angle):
    rng = np.random.default_rng(5)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = pin.exp3(axis * angle)
        out = np.empty(3)
        rotation_log(R, out)
        np.testing.assert_allclose(pin.exp3(out), R, atol=1e-9)
        assert np.linalg.norm(out) == pytest.approx(angle, abs=1e-7)


def test_ik_solves_random_reachable_targets_within_limits(platform):
    kin = platform.kinematics()
    Q = random_configurations(kin, N_TARGETS, seed=3)
    targets = kin.fk(Q)
    results = [kin.ik(T) for T in targets]
    success = np.array([r.success for r in results])
    assert success.mean() >= 0.99, f"IK solved only {success.mean():.1%}"
    for r, T in zip(results, targets, strict=True):
        assert kin.within_limits(r.q), "an IK result left the joint limits"
        if r.success:  # verify independently of the solver's own error bookkeeping
            T_sol = kin.fk(r.q)
            assert np.linalg.norm(T_sol[:3, 3] - T[:3, 3]) < 1e-3
            assert rotation_angle(T_sol[:3, :3], T[:3, :3]) < np.radians(1.0)

    batch = kin.ik_batch(targets)
    assert np.all(kin.within_limits(batch.q))
    assert np.array_equal(batch.success, success), "batched and single IK disagree"
    np.testing.assert_allclose(batch.q[success], np.array([r.q for r in results])[success], atol=1e-9)


def test_ik_warm_start_stays_near_the_seed(platform):
    kin = platform.kinematics()
    q = platform.home
    T = kin.fk(q + 0.02)
    res = kin.ik(T, q0=q)
    assert res.success
    assert np.abs(res.q - (q + 0.02)).max() < 0.05  # the nearby branch, not another IK solution
    assert res.iterations <= 10


def test_ik_reports_unreachable_targets(platform):
    kin = platform.kinematics()
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]  # metres beyond any arm here
    res = kin.ik(T)
    assert not res.success
    assert res.position_error > 1.0
    assert kin.within_limits(res.q)


def test_restarts_cap_the_work_on_unreachable_targets(platform):
    """An unreachable target costs one attempt per start; ``restarts`` caps the random ones (the filter's warm
    starts along a trajectory need none)."""
    kin = platform.kinematics()
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]
    p = kin.params
    none, all_ = kin.ik(T, restarts=0), kin.ik(T)
    assert not none.success and not all_.success
    assert none.iterations == (1 + p.local_restarts) * p.max_iterations
    assert all_.iterations == (1 + p.local_restarts + p.restarts) * p.max_iterations
    reachable = kin.fk(platform.home + 0.1)
    assert kin.ik(reachable, platform.home, restarts=0).success
    with pytest.raises(KinematicsError, match="restarts"):
        kin.ik(T, restarts=-1)


def test_the_reach_bound_is_sound(platform):
    """No reachable pose is ever declared beyond reach; a target metres away is."""
    kin = platform.kinematics()
    T = kin.fk(random_configurations(kin, 2000, seed=9))
    assert not kin.beyond_reach(T).any()
    far = T[:3].copy()
    far[:, :3, 3] += [3.0, 0.0, 0.0]
    assert kin.beyond_reach(far).all()


@pytest.mark.parametrize("backend", ["placo", "pybullet"])
def test_other_backends_agree(platform, backend):
    ref = platform.kinematics()
    kin = platform.kinematics(backend)
    Q = random_configurations(ref, 20, seed=4)
    for q in Q[:5]:
        assert np.linalg.norm(kin.fk(q)[:3, 3] - ref.fk(q)[:3, 3]) < 1e-6
        np.testing.assert_allclose(kin.jacobian(q), ref.jacobian(q), atol=1e-5)
    targets = ref.fk(Q)
    res = kin.ik_batch(targets)
    assert np.all(kin.within_limits(res.q))
    assert res.success.mean() >= 0.8
    for q, ok, T in zip(res.q, res.success, targets, strict=True):
        if ok:
            assert np.linalg.norm(ref.fk(q)[:3, 3] - T[:3, 3]) < 1e-3


def test_bad_input_is_rejected_clearly(platform):
    kin = platform.kinematics()
    with pytest.raises(KinematicsError, match="NaN"):
        kin.fk(np.full(kin.n, np.nan))
    with pytest.raises(KinematicsError, match="shape"):
        kin.fk(np.zeros(kin.n + 1))
    T = kin.fk(platform.home)
    bad = T.copy()
    bad[0, 3] = np.nan
    with pytest.raises(KinematicsError, match="NaN"):
        kin.ik(bad)
    skew = T.copy()
    skew[:3, :3] *= 1.5
    with pytest.raises(KinematicsError, match="orthonormal"):
        kin.ik(skew)
    with pytest.raises(KinematicsError, match="shape"):
        kin.ik_batch(T)
    with pytest.raises(NotFoundError, match="pinocchio, placo, pybullet"):
        platform.kinematics("trac_ik")


def test_models_are_parsed_once_and_data_is_per_object(platform):
    """``kinematics()`` / ``collision()`` share the immutable models (no URDF parse per call, also for a
    ``with_endpoints`` copy) but never their mutable state: an environment body added to one checker is not in
    another, and each kinematics object has its own pinocchio data."""
    k1, k2 = platform.kinematics(), platform.with_endpoints(lcm_url="udpm://239.255.76.67:7667?ttl=0").kinematics()
    assert k1.model is k2.model and k1.chain is k2.chain and k1.data is not k2.data
    c1, c2 = platform.collision(), platform.collision()
    assert c1.model is c2.model and c1.geom is not c2.geom
    c1.add_table(0.0)
    assert "table" in c1.bodies and c2.bodies == {} and not c2.geom.existGeometryName("table")
    assert len(c2.geom.collisionPairs) == c2.n_self_pairs < len(c1.geom.collisionPairs)


def test_serial_and_parallel_kernels_agree(platform):
    """Batches below ``PARALLEL_MIN`` run a serially compiled kernel, larger ones the parallel one: same answers."""
    from qdgrasp.platforms.kinematics.chain import PARALLEL_MIN

    kin = platform.kinematics()
    T = kin.fk(random_configurations(kin, 2 * PARALLEL_MIN, seed=7))
    big = kin.ik_batch(T, restarts=2)
    small = [kin.ik_batch(T[i : i + 1], restarts=2) for i in range(len(T))]
    np.testing.assert_array_equal(big.q, np.vstack([s.q for s in small]))
    np.testing.assert_array_equal(big.success, np.concatenate([s.success for s in small]))
