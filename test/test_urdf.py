"""The URDF chain reader (hipbi_ros.core.models.urdf) against pinocchio, its errors, and a
Panda model that does not load pinocchio."""

import os
import subprocess
import sys

import numpy as np
import pytest

from hipbi_ros.core.exceptions import ConfigError
from hipbi_ros.core.models.panda import ARM_JOINTS, PandaModel, default_urdf_path
from hipbi_ros.core.models.urdf import UrdfChain, rpy_matrix

pin = pytest.importorskip("pinocchio")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _pin_reduced(opening):
    full = pin.buildModelFromUrdf(default_urdf_path())
    lock = [full.getJointId(n) for n in full.names[1:] if n not in ARM_JOINTS]
    q = pin.neutral(full)
    for jid in lock:
        q[full.joints[jid].idx_q] = opening
    return pin.buildReducedModel(full, lock, q)


@pytest.mark.parametrize("opening", [0.0, 0.013, 0.04])
def test_chain_constants_equal_pinocchio(opening):
    """Joint placements bit for bit; link frames (fixed joints composed) to 1e-12."""
    model = _pin_reduced(opening)
    chain = UrdfChain(default_urdf_path(), ARM_JOINTS, opening)
    parents, R, t, axes = chain.chain()
    np.testing.assert_array_equal(parents, np.array(model.parents[1:]))
    for i in range(7):
        place = model.jointPlacements[i + 1]
        # Bit for bit (urdfdom's quaternion route): the benchmarks' episodes stay the same.
        np.testing.assert_array_equal(R[i], place.rotation)
        np.testing.assert_array_equal(t[i], place.translation)
        np.testing.assert_allclose(axes[i], [0.0, 0.0, 1.0], atol=0)  # every Panda joint: z
    # Every link (fingers at the locked opening included) in its joint's frame.
    links = {j.child for j in chain.joints.values()} | {"panda_link0"}
    for link in sorted(links):
        f = model.frames[model.getFrameId(link)]
        j, Rl, tl = chain.link_frame(link)
        assert j == f.parentJoint, link
        np.testing.assert_allclose(Rl, f.placement.rotation, atol=1e-12, err_msg=link)
        np.testing.assert_allclose(tl, f.placement.translation, atol=1e-12, err_msg=link)


def test_rpy_matches_pinocchio():
    rng = np.random.default_rng(3)
    for rpy in rng.uniform(-np.pi, np.pi, (20, 3)):
        np.testing.assert_allclose(rpy_matrix(rpy), pin.rpy.rpyToMatrix(*rpy), atol=1e-12)


def _write(tmp_path, body):
    p = tmp_path / "robot.urdf"
    p.write_text(f'<robot name="r"><link name="a"/><link name="b"/>{body}</robot>')
    return str(p)


def test_errors_name_what_is_wrong(tmp_path):
    bad_xml = tmp_path / "bad.urdf"
    bad_xml.write_text("<robot><joint")
    with pytest.raises(ConfigError, match="not a readable URDF"):
        UrdfChain(str(bad_xml), ["j"], 0.0)
    ok = ('<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
          '<origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 0 1"/></joint>')
    with pytest.raises(ConfigError, match=r"lacks the joints \['k'\]"):
        UrdfChain(_write(tmp_path, ok), ["k"], 0.0)
    with pytest.raises(ConfigError, match="origin xyz: expected 3 finite numbers"):
        UrdfChain(_write(tmp_path, ok.replace('xyz="0 0 1"', 'xyz="0 nan 1"')), ["j"], 0.0)
    with pytest.raises(ConfigError, match="not revolute"):
        UrdfChain(_write(tmp_path, ok.replace("revolute", "prismatic")), ["j"], 0.0)
    with pytest.raises(ConfigError, match="neither moving nor locked"):
        UrdfChain(_write(tmp_path, ok.replace("revolute", "prismatic")), [], {})
    chain = UrdfChain(_write(tmp_path, ok), ["j"], 0.0)
    with pytest.raises(ConfigError, match="no link 'c'"):
        chain.link_frame("c")
    assert chain.link_frame("b")[0] == 1 and chain.link_frame("a")[0] == 0


def test_panda_model_without_pinocchio():
    """Building the model, its kinematics and its compiled tick load no pinocchio (the
    controller's memory); the reference kinematics still do, on first use."""
    code = (
        "import sys, numpy as np\n"
        "from hipbi_ros.core.models.panda import PandaModel, Q_HOME\n"
        "m = PandaModel()\n"
        "k = m.kinematics(Q_HOME[None], np.zeros((1, 7)))\n"
        "m.frame_poses(Q_HOME[None], ['panda_hand'])\n"
        "assert 'pinocchio' not in sys.modules, 'pinocchio loaded'\n"
        "r = m.kinematics_reference(Q_HOME[None], np.zeros((1, 7)))\n"
        "assert 'pinocchio' in sys.modules\n"
        "print(float(np.abs(k.points - r.points).max()))\n")
    env = dict(os.environ, PYTHONPATH=ROOT)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout.strip()) < 1e-12


def test_frame_poses_equal_pinocchio():
    m = PandaModel(finger_opening=0.02)
    model = m.pin_model
    data = model.createData()
    rng = np.random.default_rng(0)
    q = rng.uniform(m.q_min, m.q_max, (5, 7))
    names = ["panda_link3", "panda_hand", "panda_leftfinger", "panda_grasptarget"]
    pos, rot = m.frame_poses(q, names)
    for k in range(5):
        pin.framesForwardKinematics(model, data, q[k])
        for i, n in enumerate(names):
            oMf = data.oMf[model.getFrameId(n)]
            np.testing.assert_allclose(pos[k, i], oMf.translation, atol=1e-12)
            np.testing.assert_allclose(rot[k, i], oMf.rotation, atol=1e-12)


def test_robot_point_offsets_equal_pinocchio_bit_for_bit():
    m = PandaModel()
    model, _, frames = m._pinocchio()
    offsets = np.array([model.frames[f].placement.translation for f in frames])
    joints = np.array([model.frames[f].parentJoint for f in frames])
    np.testing.assert_array_equal(offsets, m._point_offset)
    np.testing.assert_array_equal(joints, m._point_joint)
