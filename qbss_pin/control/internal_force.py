"""The internal-force loop (17)-(18): what the desired internal force may be, and its sampling.

The paper closes the internal-force loop with a proportional law (18),
``F_Ic = K_I (F_Id - F_I) + F_Id``, mapped to the voltages by (17). This module holds what every
controller that uses the loop shares: the check that ``F_Id`` is internal
(:func:`internal_force_demand`) and the exact stability bound of (18) under a zero-order hold
(:func:`internal_force_sample_bound`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.control.trajectories import Trajectory
from qbss_pin.errors import ParameterError
from qbss_pin.model.cooperative_cell import CooperativeCell

Array = NDArray[np.float64]


def internal_force_demand(
    cell: CooperativeCell, trajectory: Trajectory, F_Id: ArrayLike | None
) -> Array:
    """``F_Id`` (6,) [N, N, N m] checked and projected onto the internal subspace of (17)-(18).

    (17)-(18) assume that the desired internal force lies in the null space of ``J_o^T``: a
    component that ``J_o^T`` does not annihilate would push the object, and ``F_I``, always
    internal, could never reach it. ``F_Id`` is constant in world axes, so it is checked at
    the desired pose at ``t = 0``: a relative external part above 1e-9 is refused (the message
    gives it), and the rounding-level rest is projected away with
    ``I - pinv(J_o^T) J_o^T``. (For a path that turns the object, a constant world-axes
    ``F_Id`` stays internal only where the grasp points keep their directions.)

    Raises:
        ParameterError: Wrong shape, non-finite entries, or an external component.
    """
    value = np.zeros(6) if F_Id is None else np.asarray(F_Id, dtype=float)
    if value.shape != (6,) or not np.all(np.isfinite(value)):
        raise ParameterError(f"F_Id must have 6 finite components, got {value!r}")
    if not np.any(value):
        return value
    x_d = np.asarray(trajectory.evaluate(0.0)[0], dtype=float)
    P = cell.internal_force_projector(x_d)
    internal = P @ value
    external = value - internal
    if np.linalg.norm(external) > 1e-9 * np.linalg.norm(value):
        raise ParameterError(
            f"F_Id = {value.tolist()} [N, N, N m] is not an internal force at the desired "
            f"pose x_d(0) = {x_d.tolist()}: J_o^T F_Id = "
            f"{(cell.grasp_matrix(x_d).T @ value).tolist()} would push the object (its "
            f"internal part is {internal.tolist()}); give F_Id with J_o^T F_Id = 0, e.g. "
            f"equal and opposite forces along the line between the grasp points"
        )
    return internal


def internal_force_sample_bound(motor: object, rate: float) -> tuple[float, float]:
    """``(a, K_I limit)`` of the paper's law (18) sampled at ``rate`` [Hz] with a zero-order hold.

    The one-sample model of the motor electrics and the rigid grasp: a held voltage step
    reaches the current with ``a = exp(-R T / L)`` per period ``T = 1 / rate``, and the
    internal force is algebraic in the torques, so (18) gives ``f+ = (a - (1 - a) G) f`` with
    ``G = K_I K_m / (r R)``; stable if and only if ``(1 - a) G < 1 + a``, i.e.
    ``K_I < (1 + a) / (1 - a) r R / K_m``.

    Args:
        motor: A :class:`~qbss_pin.model.motor.DCMotor` (``resistance`` [ohm],
            ``inductance`` [H], ``joint_torque_per_ampere`` ``K_m / r`` [N m/A]).
        rate: Controller rate [Hz], > 0.

    Returns:
        ``a`` (dimensionless) and the largest stable ``K_I`` (dimensionless).

    Examples:
        >>> import qbss_pin as qp
        >>> a, limit = qp.internal_force_sample_bound(qp.DCMotor(), 1000.0)  # 1 kHz
        >>> round(a, 3), round(limit, 3)
        (0.717, 0.373)
    """
    a = math.exp(-motor.resistance / (rate * motor.inductance))  # type: ignore[attr-defined]
    b = motor.joint_torque_per_ampere / motor.resistance  # type: ignore[attr-defined]
    return a, (1.0 + a) / ((1.0 - a) * b)
