"""Numerical inverse kinematics of one spatial arm: damped least squares on the SE(3) frame error.

The error of the end-effector frame ``f`` against the target ``d`` is the local twist
``e = log6(oMf^-1 oMd)`` (6,) [m, rad]. Each iteration takes the damped least-squares step

    J_e = Jlog6(oMd^-1 oMf) J_local,   dq = J_e^T (J_e J_e^T + lambda I)^-1 e
             + k_N (I - pinv(J_e) J_e) (q_home - q)

(the second term pulls the self-motion of a redundant arm toward the seed, in the exact null
space of ``J_e``, so it does not disturb the frame error), limits the step to ``max_step``
[rad] in norm and clips ``q`` to the joint limits.

Branch choice (documented, deterministic): the iteration starts at the seed (the arm's
:attr:`~qbss_pin.model.spatial_arm.SpatialArm.home` unless given) and the result is the
solution this iteration reaches from it; for a redundant arm, the null-space term makes it the
solution near the seed's posture. Along a path, seed each pose with the previous solution.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ParameterError, UnreachablePoseError

Array = NDArray[np.float64]
_LOCAL = pin.ReferenceFrame.LOCAL
# the Pinocchio functions of one iteration, looked up once
_joint_jacobians = pin.computeJointJacobians
_frame_placement = pin.updateFramePlacement
_frame_jacobian = pin.getFrameJacobian
_log6, _jlog6 = pin.log6, pin.Jlog6


def arm_ik(
    model: pin.Model,
    data: pin.Data,
    frame_id: int,
    target: pin.SE3,
    seed: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    arm_label: int = 1,
    tolerance: float = 1e-12,
    max_iter: int = 500,
    damping: float = 1e-10,
    null_gain: float = 1.0,
    max_step: float = 0.5,
    fixed: int | None = None,
) -> Array:
    """Joint angles (n,) [rad] that put frame ``frame_id`` at ``target`` (in the model's frame).

    Args:
        model: The arm's Pinocchio model (in its root frame).
        data: A data of ``model``.
        frame_id: The end-effector frame.
        target: Desired placement of the frame in the model's root frame.
        seed: Starting joint angles (n,) [rad]; also the posture of the null-space term.
        lower: Lower joint limits (n,) [rad]; every iterate is clipped to them.
        upper: Upper joint limits (n,) [rad].
        arm_label: Arm number (1 or 2) for the error message.
        tolerance: Convergence threshold on ``|log6|`` [m, rad mixed].
        max_iter: Iteration limit.
        damping: ``lambda`` of the damped least squares [1].
        null_gain: ``k_N`` of the posture term [1].
        max_step: Largest joint step per iteration (2-norm) [rad].
        fixed: A joint (index) held at its seed value (a redundant arm's self-motion
            coordinate): the others are solved, a square problem for a 7-joint arm.

    Raises:
        UnreachablePoseError: The error does not fall below ``tolerance`` (out of reach, or
            only reachable outside the joint limits); ``shortfall`` is the remaining error.
    """
    q = np.clip(np.asarray(seed, dtype=float).copy(), lower, upper)
    home = q.copy()
    if q.shape != (model.nq,):
        raise ParameterError(f"the IK seed must have shape ({model.nq},), got {q.shape}")
    n = model.nq
    if fixed is not None and not (0 <= int(fixed) < n):
        raise ParameterError(f"fixed = {fixed!r}: a joint index in 0..{n - 1}")
    free = np.array([j for j in range(n) if j != fixed])
    n_free = len(free)
    all_free = n_free == n
    damped = damping * np.eye(6)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    error_norm = np.inf
    for _ in range(max_iter):
        # one kinematic pass: the joint placements and Jacobians, then the frame's
        _joint_jacobians(model, data, q)
        iMd = _frame_placement(model, data, frame_id).actInv(target)
        err = _log6(iMd).vector
        error_norm = math.sqrt(float(err @ err))
        J_full = _jlog6(iMd.inverse()) @ _frame_jacobian(model, data, frame_id, _LOCAL)
        J = J_full if all_free else J_full[:, free]
        solved = J.T @ np.linalg.solve(J @ J.T + damped, err)
        if all_free:
            step = solved
        else:
            step = np.zeros(n)
            step[free] = solved
        if n_free > 6:  # self-motion toward the seed's posture, in the exact null space of J
            step[free] += null_gain * (np.eye(n_free) - np.linalg.pinv(J) @ J) @ (home - q)[free]
        norm = math.sqrt(float(step @ step))
        if error_norm < tolerance and norm < tolerance:
            return q
        if norm > max_step:
            step *= max_step / norm
        q = np.minimum(np.maximum(q + step, lower), upper)  # np.clip, without its overhead
    if error_norm < tolerance:
        return q
    raise UnreachablePoseError(
        f"arm {arm_label}: inverse kinematics did not reach the grasp pose within the joint "
        f"limits from the seed {np.round(home, 4).tolist()} (remaining |log6| {error_norm:.3g}; "
        "out of reach, or give another seed)",
        arm=arm_label,
        shortfall=error_norm,
    )
