"""The Pinocchio-call floor of the closed-chain dynamics, shared by the benchmarks.

The nine bare Pinocchio calls :meth:`CooperativeCell.chain_terms` makes per evaluation, at one
state; a benchmark times them in the same run as the code it compares with them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from qbss_pin import CooperativeCell

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def forward_dynamics_floor(
    cell: CooperativeCell, q: np.ndarray, qd: np.ndarray
) -> Callable[[], None]:
    """A callable making the bare Pinocchio calls of one closed-chain evaluation."""
    model, data = cell.model, cell.data
    f1, f2 = cell.ee_frame_ids
    zeros = np.zeros(6)

    def floor() -> None:
        pin.computeJointJacobians(model, data, q)
        pin.getFrameJacobian(model, data, f1, LWA)
        pin.getFrameJacobian(model, data, f2, LWA)
        pin.forwardKinematics(model, data, q, qd, zeros)
        _ = pin.getFrameClassicalAcceleration(model, data, f1, LWA).vector
        _ = pin.getFrameClassicalAcceleration(model, data, f2, LWA).vector
        pin.crba(model, data, q)
        pin.nonLinearEffects(model, data, q, qd)

    return floor
