"""Kernel kind codes and parameter layouts of the compiled experts (no numba here: the
packing code of :mod:`~hipbi_ros.core.fast.panda` and :mod:`~hipbi_ros.core.fast.planar`
reads them without loading the kernels)."""

GOAL, SPHERES, BOXES, FLOOR, SELF_COLLISION, JOINT_LIMITS, DAMPING = range(7)
#: Kernel kind of :class:`~hipbi_ros.core.experts.curl.Curl` (after the Panda's codes).
CURL = 7
#: ``fpar`` columns of the distance experts.
DIST_FIELDS = ("weight", "r_w", "gain", "length", "damping", "sigma_v", "gate_eps", "max_metric",
               "brake", "max_damping")
#: ``fpar`` columns of the goal attractor.
GOAL_FIELDS = ("gain", "damping", "softness", "w_far", "w_near", "sigma")
#: ``fpar`` columns of damping / velocity limits (then 1.0 if ``v_max`` is set, else 0.0).
DAMP_FIELDS = ("gain", "weight", "ratio", "limit_gain", "limit_weight")
#: ``fpar`` columns of the curl expert.
CURL_FIELDS = ("sign", "gain", "softness", "weight")
#: Width of ``fpar``: the longest field list (damping / velocity limits add one flag column).
FPAR_COLUMNS = max(len(DIST_FIELDS), len(GOAL_FIELDS), len(DAMP_FIELDS) + 1, len(CURL_FIELDS))
#: Joints of the Panda: a compile-time constant, so that the 7 x 7 loops unroll.
NQ = 7
#: Joints (and workspace dimension) of the point mass: compile-time, so the loops unroll.
N2 = 2
