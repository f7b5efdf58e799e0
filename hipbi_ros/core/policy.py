"""The blended reactive policy: experts pulled back through a robot model and blended.

``BlendedPolicy.action(q, qd, ctx, beta)`` is the paper's low level: the most likely action of
the weighted product of experts (Eq. 1) for temperatures ``beta``. RMPflow is this policy with
fixed weights; HiPBI's planner chooses ``beta``.

A Panda with the eight experts of :mod:`hipbi_ros.core.experts.panda_set` (any order, any
subset, any parameters) is evaluated by the compiled kernels of :mod:`hipbi_ros.core.fast`,
which reproduce the numpy code of the model and experts (the reference) to rounding; so is the
planar worlds' point mass with the experts of :data:`hipbi_ros.core.fast.planar.KINDS` (goal,
curl, circles, boxes, damping); any other model, expert or context is evaluated by the
reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from hipbi_ros.core import fast as fast_pkg
from hipbi_ros.core.blending import blend, blend_unchecked, check_beta, stack_pullbacks
from hipbi_ros.core.exceptions import ConfigError
from hipbi_ros.core.experts.base import params_epoch
from hipbi_ros.core.models.base import RobotModel
from hipbi_ros.core.models.panda import PandaModel
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.types import Context, Kinematics, Pullback


class PolicyStep(NamedTuple):
    """One evaluation of the policy on a batch (a rollout's integration step).

    Attributes:
        action: blended accelerations clipped to the model's limits, (K, n).
        logdet: ``log |det(sum_e beta_e A_e + 1e-9 I)|``, (K,), or None if not asked.
        kinematics: the kinematics at the states (its points serve the rollout's cost).
    """

    action: np.ndarray
    logdet: Optional[np.ndarray]
    kinematics: Kinematics


@dataclass
class BlendedPolicy:
    """A robot model with its experts.

    Attributes:
        model: the robot.
        experts: the E experts, in the order of the temperatures.
        ridge: relative ridge of the solve.
        fast: compiled path: None = when it applies (unless ``HIPBI_FAST=0`` in the
            environment), False = always the numpy reference, True = required (ConfigError
            naming the reason if it does not apply).
    """

    model: RobotModel
    experts: list
    ridge: float = 1e-6
    fast: Optional[bool] = None
    _fast_cache: tuple = field(default=(None, None, None), init=False, repr=False,
                               compare=False)

    def __post_init__(self):
        names = [e.name for e in self.experts]
        if len(set(names)) != len(names):
            raise ConfigError(f"experts: names must be unique, got {names}")
        if not names:
            raise ConfigError("experts: need at least one expert")
        if self.fast not in (None, True, False):
            raise ConfigError(f"fast: expected None, True or False, got {self.fast!r}")
        self.fast_path()  # raises now if fast=True cannot be served

    @property
    def names(self) -> list:
        """Expert names, in the order of the temperatures."""
        return [e.name for e in self.experts]

    @property
    def num_experts(self) -> int:
        return len(self.experts)

    # ---------------------------------------------------------------------------- fast path
    def fast_path(self):
        """The compiled path serving this policy now, or None (the numpy reference).

        Rebuilt when the model, the expert list or any expert attribute changed.
        """
        if self.fast is False or (self.fast is None and not fast_pkg.env_enabled()):
            return None
        key = (params_epoch(), id(self.model), [id(e) for e in self.experts])
        cached_key, path, _ = self._fast_cache
        if cached_key == key:
            return path
        reason = None
        path = None
        # --- planar point mass (hipbi_ros.core.fast.planar); the Panda's branch follows.
        if type(self.model) is PointMass:
            if not fast_pkg.tick_available():
                reason = f"numba is not importable ({fast_pkg.import_error()})"
            else:
                from hipbi_ros.core.fast.panda import Unsupported
                from hipbi_ros.core.fast.planar import PlanarFastPath

                try:
                    path = PlanarFastPath(self.model, self.experts)
                except Unsupported as e:
                    reason = str(e)
        # --- end planar
        elif type(self.model) is not PandaModel:  # before importing numba (slow to load)
            reason = f"model: {type(self.model).__name__} is neither a PandaModel nor a PointMass"
        elif not fast_pkg.tick_available():
            reason = f"numba is not importable ({fast_pkg.import_error()})"
        else:
            from hipbi_ros.core.fast.panda import PandaFastPath, Unsupported

            try:
                path = PandaFastPath(self.model, self.experts)
            except Unsupported as e:
                reason = str(e)
        if path is None and self.fast is True:
            raise ConfigError(f"fast: the compiled path does not apply: {reason}")
        self._fast_cache = (key, path, reason)
        return path

    @property
    def fast_reason(self) -> Optional[str]:
        """Why the compiled path does not serve this policy (None when it does, or when the
        reference was asked for by ``fast=False`` / ``HIPBI_FAST=0``)."""
        self.fast_path()
        return self._fast_cache[2]

    # ------------------------------------------------------------------------- evaluation
    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> Kinematics:
        """``model.kinematics(q, qd)``, compiled when the fast path serves this policy."""
        path = self.fast_path()
        if path is None:
            return self.model.kinematics(q, qd)
        q, qd = self.model.check_state(q, qd)
        return path.kinematics(q, qd)

    def pullbacks(self, q: np.ndarray, qd: np.ndarray, ctx: Context) -> Pullback:
        """Stacked pullbacks A (K, E, n, n), b (K, E, n) at the batch of states."""
        return self.pullbacks_at(self.kinematics(q, qd), ctx)

    def pullbacks_at(self, kin, ctx: Context) -> Pullback:
        """:meth:`pullbacks` from kinematics already evaluated (the rollouts reuse them)."""
        path = self.fast_path()
        if path is not None:
            pb = path.pullbacks_at(kin, ctx)
            if pb is not None:
                return pb
        return stack_pullbacks([e.pullback(kin, ctx) for e in self.experts])

    def step(self, q, qd, ctx: Context, beta: np.ndarray, want_logdet: bool = False
             ) -> PolicyStep:
        """Blended, clipped action of a batch for temperatures already checked as (K, E).

        Args:
            q, qd: (K, n) finite states (e.g. a rollout's, which the model keeps finite).
            ctx: world context.
            beta: (K, E) temperatures (:func:`~hipbi_ros.core.blending.check_beta`).
            want_logdet: also return ``log |det(sum_e beta_e A_e + 1e-9 I)|`` (K,).
        """
        path = self.fast_path()
        if path is not None:
            q, qd = self.model.check_state(q, qd)
            out = path.step(q, qd, ctx, beta, self.ridge, want_logdet)
            if out is not None:
                return PolicyStep(out[0], out[1], out[2])
        kin = self.model.kinematics(q, qd)
        pb = self.pullbacks_at(kin, ctx)
        a = self.model.clip_acceleration(blend_unchecked(pb, beta, self.ridge))
        ld = None
        if want_logdet:
            A = np.einsum("ke,kenm->knm", beta, pb.A) + 1e-9 * np.eye(self.model.dof)
            ld = np.linalg.slogdet(A)[1]
        return PolicyStep(a, ld, kin)

    def action(self, q, qd, ctx: Context, beta) -> np.ndarray:
        """Joint accelerations of the blended policy, (K, n), clipped to the model's limits.

        Args:
            q, qd: (K, n) or (n,) state.
            ctx: world context.
            beta: (E,) or (K, E) temperatures.
        """
        q, qd = self.model.check_finite_state(q, qd)
        path = self.fast_path()
        if path is not None:
            beta_k = check_beta(beta, self.num_experts, q.shape[0])
            if hasattr(path, "action"):  # the Panda's lean tick entry point
                a = path.action(q, qd, ctx, beta_k, self.ridge)
                if a is not None:
                    return a
            else:
                out = path.step(q, qd, ctx, beta_k, self.ridge)
                if out is not None:
                    return out[0]
        a = blend(self.pullbacks(q, qd, ctx), beta, self.ridge)
        return self.model.clip_acceleration(a)
