"""Panda model: kinematics against PyBullet and finite differences, limits, input checks."""

import os

import numpy as np
import pybullet as pb
import pybullet_data
import pytest

from hipbi_ros.core.exceptions import ConfigError, NonFiniteError, ShapeError
from hipbi_ros.core.models.panda import (
    COLLISION_SPHERES,
    DDQ_MAX,
    DQ_MAX,
    EE_FRAME,
    Q_HOME,
    Q_MAX,
    Q_MIN,
    PandaModel,
    self_collision_pairs,
)

LINKS = [f"panda_link{i}" for i in range(1, 8)] + ["panda_hand", EE_FRAME]


@pytest.fixture(scope="module")
def model():
    return PandaModel()


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(7)
    q = rng.uniform(Q_MIN, Q_MAX, (12, 7))
    qd = rng.uniform(-DQ_MAX, DQ_MAX, (12, 7))
    return q, qd


@pytest.fixture(scope="module")
def bullet():
    cid = pb.connect(pb.DIRECT)
    robot = pb.loadURDF(
        os.path.join(pybullet_data.getDataPath(), "franka_panda/panda.urdf"),
        useFixedBase=True, physicsClientId=cid,
    )
    index = {
        pb.getJointInfo(robot, i, physicsClientId=cid)[12].decode(): i
        for i in range(pb.getNumJoints(robot, physicsClientId=cid))
    }
    yield cid, robot, index
    pb.disconnect(cid)


def test_link_frames_match_pybullet(model, states, bullet):
    cid, robot, index = bullet
    q = states[0]
    pos, rot = model.frame_poses(q, LINKS)
    for k in range(q.shape[0]):
        for j in range(7):
            pb.resetJointState(robot, j, q[k, j], physicsClientId=cid)
        for f in (9, 10):
            pb.resetJointState(robot, f, model.finger_opening, physicsClientId=cid)
        for i, name in enumerate(LINKS):
            ls = pb.getLinkState(robot, index[name], computeForwardKinematics=True,
                                 physicsClientId=cid)
            R = np.array(pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
            np.testing.assert_allclose(pos[k, i], ls[4], atol=1e-6, err_msg=name)
            np.testing.assert_allclose(rot[k, i], R, atol=1e-6, err_msg=name)


def test_end_effector_point_is_the_grasp_target(model, states):
    q, qd = states
    kin = model.kinematics(q, qd)
    pos, _ = model.frame_poses(q, [EE_FRAME])
    np.testing.assert_allclose(kin.points[:, 0], pos[:, 0], atol=1e-12)
    assert kin.radii[0] == 0.0 and np.all(kin.radii[1:] > 0)


def test_shapes_and_units(model, states):
    q, qd = states
    kin = model.kinematics(q, qd)
    P = 1 + len(COLLISION_SPHERES)
    assert kin.points.shape == (12, P, 3) and kin.J.shape == (12, P, 3, 7)
    assert kin.Jdot_qdot.shape == (12, P, 3) and kin.radii.shape == (P,)
    # Every point is within the arm's reach of the base [m].
    assert np.all(np.linalg.norm(kin.points, axis=-1) < 1.3)


def test_point_jacobians_match_finite_differences(model, states):
    q, qd = states
    kin = model.kinematics(q, qd)
    h = 1e-6
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        fd = (model.kinematics(q + e, qd).points - model.kinematics(q - e, qd).points) / (2 * h)
        np.testing.assert_allclose(kin.J[..., i], fd, atol=1e-7)


def test_point_velocity_is_jacobian_times_qdot(model, states):
    q, qd = states
    kin = model.kinematics(q, qd)
    np.testing.assert_allclose(kin.point_vel, np.einsum("kpdn,kn->kpd", kin.J, qd), atol=1e-12)


def test_jdot_qdot_matches_finite_differences_of_j_qdot(model, states):
    q, qd = states
    kin = model.kinematics(q, qd)
    h = 1e-6

    def j_qd(t):
        return model.kinematics(q + t * qd, qd).point_vel

    fd = (j_qd(h) - j_qd(-h)) / (2 * h)
    np.testing.assert_allclose(kin.Jdot_qdot, fd, atol=1e-6)


def test_batched_equals_looped_and_pinocchio(model, states):
    q, qd = states
    batch = model.kinematics(q, qd)
    ref = model.kinematics_reference(q[:4], qd[:4])
    for k in range(q.shape[0]):
        one = model.kinematics(q[k], qd[k])
        for f in ("points", "point_vel", "J", "Jdot_qdot"):
            np.testing.assert_allclose(getattr(one, f)[0], getattr(batch, f)[k], atol=1e-13)
    for f in ("points", "point_vel", "J", "Jdot_qdot"):
        np.testing.assert_allclose(getattr(batch, f)[:4], getattr(ref, f), atol=1e-12)


def test_sphere_table_covers_the_collision_meshes(model):
    mesh_dir = os.path.join(pybullet_data.getDataPath(), "franka_panda/meshes/collision")
    meshes = {f"panda_link{i}": f"link{i}.obj" for i in range(8)}
    meshes.update(panda_hand="hand.obj", panda_leftfinger="finger.obj",
                  panda_rightfinger="finger.obj")
    for link, fname in meshes.items():
        with open(os.path.join(mesh_dir, fname)) as f:
            v = np.array([[float(x) for x in ln.split()[1:4]] for ln in f if ln.startswith("v ")])
        if link == "panda_rightfinger":  # its collision origin is turned by pi about z
            v = v * [-1.0, -1.0, 1.0]
        specs = [s for s in COLLISION_SPHERES if s.link == link]
        c = np.array([s.center for s in specs])
        r = np.array([s.radius for s in specs])
        outside = np.min(np.linalg.norm(v[:, None] - c[None], axis=-1) - r, axis=1)
        # The base's spheres are lifted off the table: its bottom rim is covered to 5 cm.
        tol = 0.05 if link == "panda_link0" else 0.014
        assert outside.max() < tol, f"{link}: a mesh vertex lies {outside.max():.3f} m outside"


def test_self_collision_pairs_are_clear_at_home(model):
    pairs = self_collision_pairs()
    np.testing.assert_array_equal(pairs, model.self_collision_pairs())
    kin = model.kinematics(Q_HOME, np.zeros(7))
    p, r = kin.points[0], kin.radii
    s = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1) - r[pairs[:, 0]] - r[pairs[:, 1]]
    assert s.min() > 0.0
    assert np.all(model.point_bodies[pairs[:, 0]] != model.point_bodies[pairs[:, 1]])


def test_integrate_clips_to_the_official_limits_not_the_urdf(model):
    urdf_hi = model.pin_model.upperPositionLimit
    assert np.all(urdf_hi[[0, 3, 5]] > Q_MAX[[0, 3, 5]])  # the trap: the URDF is wider
    np.testing.assert_array_equal(model.q_max, Q_MAX)
    np.testing.assert_array_equal(model.q_min, Q_MIN)
    dt = 0.01
    q = (Q_MAX - 1e-3)[None]
    qd = (0.5 * DQ_MAX)[None]
    q1, qd1, a1 = model.integrate(q, qd, np.full((1, 7), 1e3), dt)
    np.testing.assert_array_equal(q1[0], Q_MAX)  # clamped at the official limit
    np.testing.assert_array_equal(qd1[0], 0.0)  # the velocity that pushes out is removed
    # Acceleration and velocity clipping, away from the position limits.
    q = Q_HOME[None]
    _, qd2, a2 = model.integrate(q, np.zeros((1, 7)), np.full((1, 7), -1e3), dt)
    np.testing.assert_allclose(a2[0], -DDQ_MAX)
    _, qd3, _ = model.integrate(q, (0.999 * DQ_MAX)[None], (DDQ_MAX)[None], dt)
    np.testing.assert_allclose(qd3[0], DQ_MAX)
    # Lower side, and a margin.
    m2 = PandaModel(margin=0.05)
    q4, qd4, _ = m2.integrate(Q_MIN[None] + 0.06, -DQ_MAX[None], np.zeros((1, 7)), 0.1)
    np.testing.assert_allclose(q4[0], Q_MIN + 0.05)
    np.testing.assert_array_equal(qd4[0], 0.0)


def test_bad_inputs_raise_named_errors(model):
    with pytest.raises(ShapeError, match=r"expected q and qd of shape \(K, 7\)"):
        model.kinematics(np.zeros((2, 6)), np.zeros((2, 6)))
    with pytest.raises(ShapeError, match="state"):
        model.kinematics(np.zeros((2, 7)), np.zeros((3, 7)))
    with pytest.raises(NonFiniteError, match="q: expected finite values, got 1 NaN/inf"):
        model.kinematics(np.r_[np.nan, np.zeros(6)], np.zeros(7))
    with pytest.raises(NonFiniteError, match="qd"):
        model.kinematics(np.zeros(7), np.full(7, np.inf))
    with pytest.raises(ShapeError, match=r"a: expected shape \(1, 7\), got \(1, 3\)"):
        model.integrate(Q_HOME, np.zeros(7), np.zeros(3), 0.01)
    with pytest.raises(ConfigError, match="dt"):
        model.integrate(Q_HOME, np.zeros(7), np.zeros(7), 0.0)
    with pytest.raises(ConfigError, match="urdf_path: no such file"):
        PandaModel(urdf_path="/nonexistent/panda.urdf")
    with pytest.raises(ConfigError, match="finger_opening"):
        PandaModel(finger_opening=0.1)
    with pytest.raises(ConfigError, match="frames: unknown frame 'no_link'"):
        model.frame_poses(Q_HOME, ["no_link"])
