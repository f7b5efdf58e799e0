"""The controller's tick kernels compiled ahead of time (``hipbi_ros.core.fast.aot``).

They must equal numba's JIT kernels to the bit on the controller's inputs, be refused when
built from other sources, and keep numba out of a controller process.
"""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from hipbi_ros.core import fast
from hipbi_ros.core.fast import aot

pytestmark = pytest.mark.skipif(not fast.available(), reason="numba is not installed")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The module built into a temporary directory from the current sources."""
    out = tmp_path_factory.mktemp("aot")
    aot.build(str(out))
    mod, reason = aot.load_from(str(out))
    assert mod is not None, reason
    return out, mod


def _panda_calls(rng, n):
    from hipbi_ros.core.experts.panda_set import panda_experts
    from hipbi_ros.core.fast.panda import PandaFastPath, context_arrays
    from hipbi_ros.core.models.panda import DQ_MAX, Q_MAX, Q_MIN, PandaModel
    from hipbi_ros.core.types import Boxes, Context, Spheres

    model = PandaModel()
    path = PandaFastPath(model, panda_experts(model))
    c, t = path.consts, path.table
    for _ in range(n):
        q = rng.uniform(Q_MIN, Q_MAX, (1, 7))
        qd = rng.uniform(-1.0, 1.0, (1, 7)) * DQ_MAX
        pts = model.kinematics(q, qd).points[0]
        M = int(rng.integers(0, 6))
        sph = Spheres(pts[rng.integers(1, 34, M)] + rng.normal(0, 0.08, (M, 3)),
                      rng.uniform(0.03, 0.1, M), rng.normal(0, 0.3, (M, 3)))
        bx = Boxes(pts[rng.integers(1, 34, 2)] + rng.normal(0, 0.1, (2, 3)),
                   rng.uniform(0.02, 0.1, (2, 3)), np.zeros((2, 3)))
        ctx = Context(pts[0] + rng.normal(0, 0.2, 3), spheres=sph, boxes=bx,
                      floor_height=float(pts[1:, 2].min() - 0.05))
        beta = rng.dirichlet(np.ones(8))[None]
        work = [np.empty((1, 34, 3)), np.empty((1, 34, 3)), np.empty((1, 34, 3, 7)),
                np.empty((1, 34, 3)), np.empty((1, 8, 7, 7)), np.empty((1, 8, 7)),
                np.empty((1, 7)), np.zeros(1), np.empty(1, dtype=np.int64),
                np.empty((1, 7, 7)), np.empty((1, 7))]
        yield [q, qd, c.w_a, c.w_b, c.w_c, c.w_t, c.axis, c.parents, c.support,
               c.point_joint, c.point_offset, c.radii, c.anchor, c.reach, t.kinds, t.fpar,
               t.vpar, t.span, t.idx, *context_arrays(ctx), beta, 1e-6,
               np.ascontiguousarray(model.a_max, dtype=float), False, *work]


def _run(kernel, args):
    args = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    kernel(*args)
    return [a for a in args if isinstance(a, np.ndarray)]


def test_the_panda_tick_equals_the_jit_kernel_to_the_bit(built):
    from hipbi_ros.core.fast.fused import panda_step

    _, mod = built
    rng = np.random.default_rng(4)
    moved = 0
    for args in _panda_calls(rng, 60):
        jit, ahead = _run(panda_step, args), _run(mod["panda_step"], args)
        for i in (-5, -3, -2, -1):  # action, status, blended A and b
            np.testing.assert_array_equal(ahead[i], jit[i])
        moved += bool(np.any(jit[-5]))
    assert moved > 50


def test_the_planar_tick_and_the_limiter_equal_the_jit_kernels(built):
    from hipbi_ros.core.fast.limiter import limit_into
    from hipbi_ros.core.fast.planar_experts import planar_step

    _, mod = built
    rng = np.random.default_rng(7)
    for _ in range(200):
        z = [rng.normal(size=2) for _ in range(3)] + [
            np.full(2, np.nan) if rng.random() < 0.2 else rng.normal(0, 3, 2)]
        lim = [-np.ones(2), np.ones(2), np.ones(2), 2 * np.ones(2), 10 * np.ones(2),
               1.2 * np.ones(2), 2.5 * np.ones(2)]
        args = [*z, 0.01, *lim, np.empty(2)]
        np.testing.assert_array_equal(_run(mod["limit_into"], args)[-1],
                                      _run(limit_into, args)[-1])
    from hipbi_ros.core.experts.boxes import BoxAvoidance
    from hipbi_ros.core.experts.curl import Curl
    from hipbi_ros.core.experts.damping import Damping
    from hipbi_ros.core.experts.goal import GoalAttractor
    from hipbi_ros.core.experts.spheres import SphereAvoidance
    from hipbi_ros.core.fast.planar import PlanarFastPath, planar_context
    from hipbi_ros.core.models.point_mass import PointMass
    from hipbi_ros.core.types import Boxes, Context, Spheres

    path = PlanarFastPath(PointMass(radius=1.0), [GoalAttractor(), Curl(), SphereAvoidance(),
                                                 BoxAvoidance(), Damping(v_max=np.ones(2))])
    t, (radii, a_max) = path.table, path._model_arrays()[:2]
    for _ in range(100):
        q, qd = rng.uniform(0, 100, (1, 2)), rng.normal(0, 3, (1, 2))
        ctx = Context(rng.uniform(0, 100, 2),
                      spheres=Spheres(q + rng.normal(0, 20, (4, 2)), rng.uniform(2, 8, 4),
                                      rng.normal(0, 1, (4, 2))),
                      boxes=Boxes(q + rng.normal(0, 20, (1, 2)), np.full((1, 2), 5.0),
                                  np.zeros((1, 2))))
        jac, acc, _, _ = path._constants(1)
        args = [t.kinds, t.fpar, t.vpar, t.span, t.idx, q.reshape(1, 1, 2),
                qd.reshape(1, 1, 2), jac, acc, qd, radii, *planar_context(ctx),
                rng.dirichlet(np.ones(5))[None], 1e-6, a_max, True, np.empty((1, 5, 2, 2)),
                np.empty((1, 5, 2)), np.empty((1, 2)), np.zeros(1), np.empty(1, np.int64),
                np.empty((1, 2, 2)), np.empty((1, 2))]
        jit, ahead = _run(planar_step, args), _run(mod["planar_step"], args)
        for x, y in zip(ahead[-7:], jit[-7:]):
            np.testing.assert_array_equal(x, y)


def test_arguments_outside_the_signature_go_to_numba_not_to_the_compiled_code(built):
    """pycc's functions do not check their arguments (a float32 array crashes them): the
    wrapper does, and such a call is served by numba's kernel, with a warning."""
    from hipbi_ros.core.fast.limiter import limit_into

    _, mod = built
    checked = mod["limit_into"]
    one, z = np.ones(2), np.zeros(2)
    good = [z, z, z, np.array([5.0, -5.0]), 0.01, -one, one, one, one, 10 * one, one, one,
            np.empty(2)]
    assert checked.matches(good)
    bad_cases = {
        "float32": [np.zeros(2, np.float32)] + good[1:],
        "strided": [np.zeros(4)[::2]] + good[1:],
        "2-D": [np.zeros((1, 2))] + good[1:],
        "int dt": good[:4] + [1] + good[5:],
        "list": [[0.0, 0.0]] + good[1:],
        "too few": good[:-1],
        "None array": [None] + good[1:],
        "None scalar": good[:4] + [None] + good[5:],
    }
    for what, args in bad_cases.items():
        assert not checked.matches(args), what
        assert checked.matches(good), what  # a refused call leaves the checked ones valid
    strided = np.array([0.3, 9.0, -0.2, 9.0])[::2]  # read as contiguous it would be wrong
    out, ref = np.empty(2), np.empty(2)
    with pytest.warns(RuntimeWarning, match="outside its ahead-of-time signature"):
        checked(strided, *good[1:-1], out)
    limit_into(np.ascontiguousarray(strided), *good[1:-1], ref)
    np.testing.assert_array_equal(out, ref)


def test_a_module_built_from_other_sources_is_refused(built, tmp_path):
    out, _ = built
    here = os.path.dirname(os.path.abspath(fast.__file__))
    copy = tmp_path / "fast"
    shutil.copytree(here, copy, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    assert aot.load_from(str(out), str(copy))[0] is not None
    with open(copy / "experts.py", "a") as f:
        f.write("\n# edited\n")
    mod, reason = aot.load_from(str(out), str(copy))
    assert mod is None and "other sources" in reason
    mod, reason = aot.load_from(str(tmp_path))
    assert mod is None and "not built" in reason


def test_the_switch_and_the_fallback_give_the_jit_kernel(monkeypatch):
    from hipbi_ros.core.fast.fused import panda_step

    monkeypatch.setattr(aot, "_LOADED", [])
    monkeypatch.setenv(aot.ENV_SWITCH, "0")
    assert aot.tick_kernel("panda_step") is panda_step
    assert aot.aot_reason() == "HIPBI_AOT=0"
    with pytest.raises(KeyError, match="tick kernel"):
        aot.tick_kernel("nope")


def test_a_controller_process_runs_without_numba():
    """With the in-tree module built (``make setup`` builds it), a controller's imports,
    warm-up and ticks, Panda and point mass, never load numba (nor LLVM)."""
    if aot.load() is None:
        if os.environ.get("CI"):
            pytest.fail(f"CI: the ahead-of-time module must be built: {aot.aot_reason()}")
        pytest.skip(aot.aot_reason())
    code = (
        "import sys, numpy as np\n"
        "import hipbi_ros.nodes.controller\n"
        "from hipbi_ros import scenario as scen\n"
        "from hipbi_ros.core import fast\n"
        "from hipbi_ros.core.models.panda import Q_HOME\n"
        "from hipbi_ros.core.types import Context\n"
        "for name, q, goal in (('panda_dynamic', Q_HOME, [0.4, 0.0, 0.4]),\n"
        "                      ('maze', np.array([10.0, 10.0]), [50.0, 50.0])):\n"
        "    s = scen.build(scen.scenario_params(name))\n"
        "    fast.warm_up(which='panda' if q.size == 7 else 'planar', rollout=False)\n"
        "    assert s.policy.fast_path() is not None, s.policy.fast_reason\n"
        "    E = s.policy.num_experts\n"
        "    a = s.policy.action(q, 0.0 * q, Context(np.array(goal)), np.full(E, 1.0 / E))\n"
        "    assert np.all(np.isfinite(a)) and np.any(a), a\n"
        "print('numba' in sys.modules, 'llvmlite' in sys.modules)\n")
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "False False", r.stdout


def test_the_build_command_works_beside_a_current_module(tmp_path):
    """``python -m hipbi_ros.core.fast.aot`` (what ``make setup`` runs) also when a current
    module is already loadable: the build must still warm numba's kernels, not use it."""
    env = dict(os.environ, PYTHONPATH=ROOT)
    for _ in range(2):  # the second run has the first one's module beside it
        r = subprocess.run([sys.executable, "-m", "hipbi_ros.core.fast.aot", "--out",
                            str(tmp_path)], capture_output=True, text=True, env=env, cwd=ROOT,
                           timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
    assert aot.load_from(str(tmp_path))[0] is not None
