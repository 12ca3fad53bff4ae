"""Joint helpers for spatial robots: kinds, limits, lock values, world axes.

Shared by the sub-chain (:mod:`~qbss_pin.model.subchain`) and the search for parallel joint
triples (:mod:`~qbss_pin.model.parallel_triples`). Angles [rad], prismatic positions [m].
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qbss_pin.errors import UnknownJointError

Array = NDArray[np.float64]

#: Pinocchio joint models that are one-DoF rotations (bounded and continuous).
REVOLUTE_KINDS = frozenset(
    {
        "JointModelRX",
        "JointModelRY",
        "JointModelRZ",
        "JointModelRevoluteUnaligned",
        "JointModelRUBX",
        "JointModelRUBY",
        "JointModelRUBZ",
        "JointModelRevoluteUnboundedUnaligned",
    }
)
#: Continuous joints: nq = 2 (cos, sin), nv = 1.
CONTINUOUS_KINDS = frozenset(
    {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}
)
#: Joint limits wider than this are sampled in [-pi, pi] (random check configurations) [rad].
WIDE_LIMITS = 2.0 * math.pi


def is_revolute(model: pin.Model, joint_id: int) -> bool:
    """Whether joint ``joint_id`` is a one-DoF revolute joint (bounded or continuous)."""
    return joint_id > 0 and model.joints[joint_id].shortname() in REVOLUTE_KINDS


def is_continuous(model: pin.Model, joint_id: int) -> bool:
    """Whether joint ``joint_id`` is a continuous (unbounded) revolute joint."""
    return joint_id > 0 and model.joints[joint_id].shortname() in CONTINUOUS_KINDS


def is_one_dof(model: pin.Model, joint_id: int) -> bool:
    """Whether joint ``joint_id`` has one degree of freedom (one value locks it)."""
    return model.joints[joint_id].nq == 1 or is_continuous(model, joint_id)


def joint_kind(model: pin.Model, joint_id: int) -> str:
    """Short kind of a joint for messages (``RY``, ``RevoluteUnaligned``, ``PX``, ...)."""
    return model.joints[joint_id].shortname().removeprefix("JointModel")


def joint_id(model: pin.Model, name: str, robot: str) -> int:
    """Index of the joint called ``name``.

    Raises:
        UnknownJointError: No such joint; the message lists the robot's joints and kinds.
    """
    if not model.existJointName(name):
        joints = ", ".join(
            f"{model.names[j]} ({joint_kind(model, j)})" for j in range(1, model.njoints)
        )
        raise UnknownJointError(f"robot {robot!r} has no joint {name!r}; its joints: {joints}")
    return int(model.getJointId(name))


def position_limits(model: pin.Model, joint_id: int) -> tuple[float, float]:
    """Position limits of a one-coordinate joint [rad or m]; ``(-inf, inf)`` if continuous."""
    joint = model.joints[joint_id]
    if joint.nq != 1:
        return -math.inf, math.inf
    return (
        float(model.lowerPositionLimit[joint.idx_q]),
        float(model.upperPositionLimit[joint.idx_q]),
    )


def neutral_lock_value(model: pin.Model, joint_id: int) -> float:
    """Default lock value of a one-DoF joint: its neutral value (0) projected onto its limits.

    ``pin.neutral`` ignores position limits (a Panda's joint 4, limited to [-3.07, -0.07] rad,
    has neutral 0); the projection keeps the default lock physically reachable.
    """
    lower, upper = position_limits(model, joint_id)
    return float(min(max(0.0, lower), upper))


def set_joint(model: pin.Model, q: Array, joint_id: int, value: float) -> None:
    """Write a one-DoF joint value [rad or m] into a configuration (cos, sin if continuous)."""
    joint = model.joints[joint_id]
    if joint.nq == 2:
        q[joint.idx_q : joint.idx_q + 2] = (math.cos(value), math.sin(value))
    else:
        q[joint.idx_q] = value


def get_joint(model: pin.Model, q: Array, joint_id: int) -> float:
    """The value [rad or m] of a one-DoF joint in a configuration."""
    joint = model.joints[joint_id]
    if joint.nq == 2:
        return math.atan2(q[joint.idx_q + 1], q[joint.idx_q])
    return float(q[joint.idx_q])


def joint_axes(model: pin.Model, data: pin.Data, q: Array, joint_ids: Sequence[int]) -> Array:
    """World-frame unit axes (k, 3) of revolute joints at configuration ``q``.

    The angular rows of the WORLD joint Jacobian (valid for every revolute joint type).
    """
    pin.computeJointJacobians(model, data, q)
    axes = np.empty((len(joint_ids), 3))
    for k, j in enumerate(joint_ids):
        column = model.joints[j].idx_v
        axes[k] = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.WORLD)[3:, column]
    return axes


def angles_to_first(axes: Array) -> tuple[Array, NDArray[np.int64]]:
    """Angles [rad] between axis 0 and each axis up to sign (in [0, pi/2]), and the signs.

    ``angle = atan2(|a_0 x a_k|, |a_0 . a_k|)``; the sign of ``a_0 . a_k`` says whether axis
    ``k`` is parallel (+1) or antiparallel (-1) to axis 0.
    """
    ref = axes[0]
    dots = axes @ ref
    crosses = np.linalg.norm(np.cross(axes, ref), axis=1)
    return np.arctan2(crosses, np.abs(dots)), np.where(dots >= 0.0, 1, -1)


def sample_joint(rng: np.random.Generator, lower: float, upper: float) -> float:
    """A random value within ``[lower, upper]``; limits wider than 2 pi are [-pi, pi] [rad]."""
    lo = lower if math.isfinite(lower) and lower > -WIDE_LIMITS else -math.pi
    hi = upper if math.isfinite(upper) and upper < WIDE_LIMITS else math.pi
    return float(rng.uniform(lo, hi))
