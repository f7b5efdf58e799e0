"""The controller's tick kernels compiled ahead of time (``numba.pycc``), so that a
controller process loads neither numba nor LLVM.

A controller calls three kernels per tick: :func:`~hipbi_ros.core.fast.fused.panda_step`
(the Panda's blended action) or :func:`~hipbi_ros.core.fast.planar_experts.planar_step` (the
point mass's), :func:`~hipbi_ros.core.fast.limiter.limit_into` (the command limiter) and
:func:`~hipbi_ros.core.fast.integrator.integrate_into` (the model's integration step); a
NORMAL tick runs them in one call (:mod:`~hipbi_ros.core.fast.tick`).
Loading them through numba costs the process numba itself and LLVM's code generator (about
110 MB resident, see the README's Speed section). :func:`build` compiles the same functions,
with the argument types the runtime uses (those of :func:`hipbi_ros.core.fast.warm_up`),
into the extension module ``_tick_aot`` beside this file; :func:`tick_kernel` returns its
functions when it is present and was built from the current sources, and numba's otherwise.

The module records :func:`~hipbi_ros.core.fast.source_hash` at build time: after any edit
of ``hipbi_ros/core/fast/`` it is stale, is not used (``aot_reason`` says why), and the
JIT kernels serve until it is rebuilt (``make setup`` builds it; or
``python -m hipbi_ros.core.fast.aot``). ``HIPBI_AOT=0`` in the environment keeps the JIT
kernels. Both compile the same numba code, so they give the same results to the bit
(``test/test_core_fast_aot.py``).

Unlike numba's dispatchers, the functions of a ``pycc`` module do not check their
arguments: a float32 or a strided array is read as if it were the compiled type (wrong
numbers or a crash). :func:`tick_kernel` therefore wraps each one in a check of every
argument against the signature it was compiled for (dtype, dimensions, C order; written
beside the module as ``_tick_aot.json``), about 5 us per call, and hands any call that
does not match to numba's kernel instead.
"""

from __future__ import annotations

import argparse
import importlib.machinery
import importlib.util
import inspect
import json
import os
import sys
import time
import warnings
from itertools import compress
from operator import is_not
from typing import Optional

import numpy as np

from hipbi_ros.core import fast

#: Module name of the compiled extension.
MODULE = "_tick_aot"
#: Environment switch: ``HIPBI_AOT=0`` never uses the ahead-of-time kernels.
ENV_SWITCH = "HIPBI_AOT"
#: (exported name, kernel module, function) of each tick kernel.
EXPORTS = (
    ("panda_step", "hipbi_ros.core.fast.fused", "panda_step"),
    ("panda_tick", "hipbi_ros.core.fast.tick", "panda_tick"),
    ("planar_step", "hipbi_ros.core.fast.planar_experts", "planar_step"),
    ("planar_tick", "hipbi_ros.core.fast.tick", "planar_tick"),
    ("limit_into", "hipbi_ros.core.fast.limiter", "limit_into"),
    ("integrate_into", "hipbi_ros.core.fast.integrator", "integrate_into"),
)
HERE = os.path.dirname(os.path.abspath(__file__))

_LOADED: list = []  # [(module or None, reason or None)]
_NEVER = object()  # no argument is this object: a position not checked yet


def _hash_int(tag: str) -> int:
    """The source hash as a non-negative int64 (what the module's ``source_hash()`` returns)."""
    return int(tag, 16) & ((1 << 62) - 1)


def module_path(directory: str = HERE) -> str:
    """Path of the extension module in ``directory``."""
    return os.path.join(directory, MODULE + importlib.machinery.EXTENSION_SUFFIXES[0])


def spec_path(directory: str = HERE) -> str:
    """Path of the argument signatures written beside the module."""
    return os.path.join(directory, MODULE + ".json")


#: Scalar kinds of the signatures (:func:`_arg_spec`) -> the Python type callers pass.
_SCALARS = {"bool": bool, "float": float, "int": int}


def _arg_spec(t) -> list:
    """A numba argument type as ``[kind, dtype, ndim]`` (kind "array" or a scalar kind)."""
    from numba import types

    if isinstance(t, types.Array):
        if t.layout != "C":
            raise TypeError(f"{t}: only C-ordered arrays are exported")
        return ["array", str(np.dtype(str(t.dtype))), int(t.ndim)]
    for kind, nb in (("bool", types.boolean), ("float", types.float64), ("int", types.int64)):
        if t == nb:
            return [kind, "", 0]
    raise TypeError(f"{t}: not an exported argument type")


class _Checked:
    """An ahead-of-time function behind a check of its arguments (see the module docstring);
    a call that does not match goes to numba's kernel (once-warned)."""

    def __init__(self, name: str, fn, spec: list):
        self.name, self._fn = name, fn
        self._spec = [(kind, np.dtype(dt) if kind == "array" else _SCALARS[kind], nd)
                      for kind, dt, nd in spec]
        self._jit = None
        # The arrays of the last call that matched, by position. A caller passes the same
        # constant and work arrays on every tick: those are checked once, the others
        # (state, context, temperatures) on every call. An array's dtype, dimensions and
        # order are fixed for the object's life (our code never assigns them in place).
        self._seen = [_NEVER] * len(self._spec)  # scalars stay _NEVER: checked every call

    def matches(self, args) -> bool:
        if len(args) != len(self._spec):
            return False
        seen, spec = self._seen, self._spec
        # Only the arguments that are not the objects checked last time are visited in
        # Python (the identity test runs in C): a tick has 60 arguments, about 8 of them new.
        for i in compress(range(len(args)), map(is_not, args, seen)):
            a = args[i]
            kind, t, nd = spec[i]
            if kind == "array":
                if (type(a) is not np.ndarray or a.dtype != t or a.ndim != nd
                        or not a.flags.c_contiguous):
                    return False
                seen[i] = a  # valid on its own, whatever the other arguments are
            elif type(a) is not t:
                return False
        return True

    def __call__(self, *args):
        if self.matches(args):
            return self._fn(*args)
        if self._jit is None:
            warnings.warn(f"{self.name}: arguments outside its ahead-of-time signature; "
                          "numba's kernel serves this call", RuntimeWarning, stacklevel=2)
            self._jit = _jit_kernel(self.name)
        return self._jit(*args)


def load_from(directory: str = HERE, sources: str = HERE):
    """Import the extension from ``directory`` if it was built from the sources in
    ``sources``; returns ``({name: checked function} or None, reason or None)``."""
    path = module_path(directory)
    if not os.path.isfile(path):
        return None, f"{os.path.relpath(path)} is not built (python -m hipbi_ros.core.fast.aot)"
    try:
        spec = importlib.util.spec_from_file_location(f"hipbi_ros.core.fast.{MODULE}", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    except Exception as e:  # noqa: BLE001 - a broken build falls back to the JIT kernels
        return None, f"{os.path.relpath(path)} does not load ({type(e).__name__}: {e})"
    want = _hash_int(fast.source_hash(sources))
    if mod.source_hash() != want:
        return None, (f"{os.path.relpath(path)} was built from other sources than "
                      "hipbi_ros/core/fast/ now holds (rebuild: python -m "
                      "hipbi_ros.core.fast.aot)")
    missing = [name for name, _, _ in EXPORTS if not hasattr(mod, name)]
    if missing:
        return None, f"{os.path.relpath(path)} lacks {missing}"
    try:
        with open(spec_path(directory)) as f:
            spec = json.load(f)
        if spec.get("source_hash") != want:
            raise ValueError("built from other sources")
        checked = {name: _Checked(name, getattr(mod, name), spec["args"][name])
                   for name, _, _ in EXPORTS}
    except (OSError, ValueError, KeyError, TypeError) as e:
        return None, f"{os.path.relpath(spec_path(directory))}: {type(e).__name__}: {e}"
    return checked, None


def load():
    """The checked functions of this package's extension module, ``{name: callable}``, or
    None (cached; see :func:`aot_reason`)."""
    if not _LOADED:
        if os.environ.get(ENV_SWITCH, "1").strip().lower() in ("0", "false", "no", "off"):
            _LOADED.append((None, f"{ENV_SWITCH}=0"))
        else:
            _LOADED.append(load_from())
    return _LOADED[0][0]


def aot_reason() -> Optional[str]:
    """Why the ahead-of-time kernels are not used; None when they are."""
    load()
    return _LOADED[0][1]


def tick_kernel(name: str):
    """The tick kernel ``name`` (one of :data:`EXPORTS`): ahead-of-time compiled, behind
    its argument check, when :func:`load` has it; else numba's JIT dispatcher (which
    imports numba)."""
    checked = load()
    if checked is not None and name in checked:
        return checked[name]
    return _jit_kernel(name)


def _jit_kernel(name: str):
    for exported, module, function in EXPORTS:
        if exported == name:
            return getattr(importlib.import_module(module), function)
    raise KeyError(f"tick kernel: expected one of {[e[0] for e in EXPORTS]}, got {name!r}")


def build(directory: str = HERE, verbose: bool = False) -> str:
    """Compile the tick kernels into ``directory``/_tick_aot; returns the module's path.

    The argument types are taken from the JIT kernels after the warm-up of the controller's
    kernels (the runtime's types: the tests hold that nothing else compiles), so the
    exported functions accept exactly what the controller passes.
    """
    from numba import types

    from hipbi_ros.core.fast.integrator import warm_up_integrator
    from hipbi_ros.core.fast.limiter import warm_up_limiter
    from hipbi_ros.core.fast.panda import warm_up_kernels
    from hipbi_ros.core.fast.planar import warm_up_planar_kernels

    with warnings.catch_warnings():  # pycc is "pending deprecation" since numba 0.57
        warnings.simplefilter("ignore")
        from numba.pycc import CC

    # Warm the JIT kernels, not a module built before: the loader's state is that of the
    # package module (under ``python -m`` this file also runs as __main__, a second copy).
    from hipbi_ros.core.fast import aot as package

    saved = list(package._LOADED)
    package._LOADED[:] = [(None, "building the ahead-of-time module")]
    try:
        warm_up_limiter()
        warm_up_integrator()
        warm_up_kernels(rollout=False)
        warm_up_planar_kernels(rollout=False)
    finally:
        package._LOADED[:] = saved
    tag = _hash_int(fast.source_hash(HERE))
    cc = CC(MODULE)
    cc.output_dir = directory
    cc.verbose = verbose
    specs = {}
    for exported, module, function in EXPORTS:
        dispatcher = getattr(importlib.import_module(module), function)
        if len(dispatcher.signatures) != 1:
            raise RuntimeError(f"{module}.{function}: expected one compiled signature after "
                               f"warm_up, got {len(dispatcher.signatures)}")
        names = list(inspect.signature(dispatcher.py_func).parameters)
        specs[exported] = [_arg_spec(t) for t in dispatcher.signatures[0]]
        scope = {"kernel": dispatcher}
        exec(f"def {exported}({', '.join(names)}):\n    kernel({', '.join(names)})\n", scope)
        cc.export(exported, types.void(*dispatcher.signatures[0]))(scope[exported])
    scope = {}
    exec(f"def source_hash():\n    return {tag}\n", scope)
    cc.export("source_hash", "i8()")(scope["source_hash"])
    cc.compile()
    with open(spec_path(directory), "w") as f:
        json.dump({"source_hash": tag, "args": specs}, f, indent=1)
    return module_path(directory)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hipbi_ros.core.fast.aot",
                                description="Compile the controller's tick kernels ahead of "
                                            "time (numba.pycc).")
    p.add_argument("--out", default=HERE, help="output directory (default: beside this file)")
    p.add_argument("--verbose", action="store_true")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    try:
        path = build(a.out, a.verbose)
    except Exception as e:  # noqa: BLE001 - optional: the JIT kernels still serve
        print(f"ahead-of-time tick kernels not built ({type(e).__name__}: {e}); the "
              "controller will use numba's JIT kernels", file=sys.stderr)
        return 1
    print(f"ahead-of-time tick kernels in {os.path.relpath(path)} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
