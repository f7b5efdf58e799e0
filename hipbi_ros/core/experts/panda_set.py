"""The paper's eight experts of the Franka Panda (Sec. V, "Manipulation Environment").

``goal`` (end-effector position), ``spheres`` and ``boxes`` (obstacles, with their velocities),
``floor``, ``self_collision`` (sphere pairs on non-adjacent links), ``joint_limits``,
``velocity_limits`` and ``damping``, in the order of the temperatures, with defaults tuned in
metres, seconds and radians. Scenario files override any field with
``experts.<name>.<field>``.
"""

from __future__ import annotations

from typing import Optional

from hipbi_ros.core.exceptions import ConfigError
from hipbi_ros.core.experts.boxes import BoxAvoidance
from hipbi_ros.core.experts.damping import Damping
from hipbi_ros.core.experts.floor import FloorAvoidance
from hipbi_ros.core.experts.goal import GoalAttractor
from hipbi_ros.core.experts.joint_limits import JointLimitAvoidance
from hipbi_ros.core.experts.self_collision import SelfCollisionAvoidance
from hipbi_ros.core.experts.spheres import SphereAvoidance
from hipbi_ros.core.experts.velocity_limits import VelocityLimits

EXPERT_NAMES = (
    "goal", "spheres", "boxes", "floor", "self_collision", "joint_limits", "velocity_limits",
    "damping",
)


def panda_experts(model, overrides: Optional[dict] = None) -> list:
    """The eight experts of the Panda, in :data:`EXPERT_NAMES` order.

    Args:
        model: the robot (its sphere table, self-collision pairs and enforced limits).
        overrides: ``{expert name: {field: value}}`` on top of the defaults below.
    """
    arm = [int(i) for i in model.arm_points]
    defaults = {
        "goal": (GoalAttractor, dict(gain=3.0, damping=4.0, softness=8.0, w_far=1.0,
                                     w_near=5.0, sigma=0.1, point=0)),
        "spheres": (SphereAvoidance, dict(weight=2.0, r_w=0.2, gain=6.0, length=0.04,
                                          damping=4.0, sigma_v=0.05, gate_eps=0.05,
                                          brake=4.0, points=arm)),
        "boxes": (BoxAvoidance, dict(weight=2.0, r_w=0.15, gain=6.0, length=0.04,
                                     damping=4.0, sigma_v=0.05, gate_eps=0.05, points=arm)),
        "floor": (FloorAvoidance, dict(points=arm)),
        "self_collision": (SelfCollisionAvoidance, dict(pairs=model.self_collision_pairs())),
        "joint_limits": (JointLimitAvoidance, dict(q_min=model.q_min, q_max=model.q_max)),
        "velocity_limits": (VelocityLimits, dict(v_max=model.v_max)),
        "damping": (Damping, dict(gain=2.0, weight=0.05)),
    }
    overrides = overrides or {}
    unknown = set(overrides) - set(EXPERT_NAMES)
    if unknown:
        raise ConfigError(
            f"experts: unknown expert(s) {sorted(unknown)}; expected {list(EXPERT_NAMES)}"
        )
    out = []
    for name in EXPERT_NAMES:
        cls, kw = defaults[name]
        kw = dict(kw, **overrides.get(name, {}))
        try:
            out.append(cls(name=name, **kw))
        except TypeError as e:
            raise ConfigError(f"experts.{name}: {e}") from None
    return out
