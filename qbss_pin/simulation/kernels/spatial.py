"""The compiled checks of the spatial sampled-data loop (:mod:`qbss_pin.simulation.spatial_loop`).

The spatial loop's other arithmetic (RK4 stages and combination, the Euler controller
update) is that of :mod:`~qbss_pin.simulation.kernels.stepping`, which is not tied to the
planar state layout. These are the two checks whose NumPy form is layout-specific:

- :func:`spatial_state_within`: the bound checks of ``_SpatialLoop.check_state`` in one pass
  (a state that fails is checked again by the NumPy code, which names the failure);
- :func:`condition_numbers_into`: the arms' Jacobians' 2-norm condition numbers, as
  ``numpy.linalg.cond`` (the ratio of the extreme singular values, by one-sided Jacobi:
  a few microseconds for a 6 x 7 Jacobian, where a LAPACK call costs several times that);
- :func:`closure_residual_of`: ``SpatialCell.closure_residual`` from the end effectors'
  placements (the forward kinematics stays Pinocchio's), the rotation errors through the
  ``log3`` of :mod:`~qbss_pin.control.spatial_kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from qbss_pin.control.spatial_kernels import log3_into

Array = NDArray[np.float64]


@njit(cache=True)
def spatial_state_within(
    Y: Array, twist_axes: Array, twist_start: int, current_start: int, current_stop: int,
    controller_start: int, bounds: Array,
) -> bool:  # fmt: skip  # pragma: no cover - compiled
    """Whether the state ``Y`` of a spatial loop is finite and within ``bounds``.

    Args:
        Y: ``[p, quaternion, V (k), s, sd, I, z]``.
        twist_axes: ``S^T`` (6, k): the twist on all six axes from its task axes.
        twist_start: Index of ``V`` in ``Y``.
        current_start: Index of the first current.
        current_stop: One past the last current.
        controller_start: Index of the first controller state.
        bounds: The largest object speed [m/s], angular rate [rad/s], current [A] and
            controller state, as ``_SpatialLoop.check_state`` compares them.
    """
    for i in range(Y.shape[0]):
        if not np.isfinite(Y[i]):
            return False
    k = twist_axes.shape[1]
    linear = 0.0
    angular = 0.0
    for r in range(6):
        value = 0.0
        for c in range(k):
            value += twist_axes[r, c] * Y[twist_start + c]
        if r < 3:
            linear += value * value
        else:
            angular += value * value
    current = 0.0
    for i in range(current_start, current_stop):
        current = max(current, abs(Y[i]))
    state = 0.0
    for i in range(controller_start, Y.shape[0]):
        state = max(state, abs(Y[i]))
    return (
        math.sqrt(linear) <= bounds[0]
        and math.sqrt(angular) <= bounds[1]
        and current <= bounds[2]
        and state <= bounds[3]
    )


@njit(cache=True)
def singular_value_extremes(J: Array) -> tuple[float, float]:  # pragma: no cover - compiled
    """The largest and the smallest of the ``min(m, n)`` singular values of ``J`` (m, n).

    One-sided (Hestenes) Jacobi on the rows of ``J`` (its columns if ``m > n``): pairs of
    them are rotated until they are orthogonal to machine precision; the singular values
    are then their norms (with high relative accuracy, which is what a condition number
    near a singularity needs).
    """
    A = J.copy() if J.shape[0] <= J.shape[1] else J.T.copy()
    p, length = A.shape
    eps = 2.220446049250313e-16
    for _ in range(80):
        rotated = False
        for i in range(p - 1):
            for j in range(i + 1, p):
                alpha = beta = gamma = 0.0
                for k in range(length):
                    alpha += A[i, k] * A[i, k]
                    beta += A[j, k] * A[j, k]
                    gamma += A[i, k] * A[j, k]
                if abs(gamma) <= eps * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for k in range(length):
                    a_i, a_j = A[i, k], A[j, k]
                    A[i, k] = c * a_i - s * a_j
                    A[j, k] = s * a_i + c * a_j
        if not rotated:
            break
    largest, smallest = 0.0, np.inf
    for i in range(p):
        norm = 0.0
        for k in range(length):
            norm += A[i, k] * A[i, k]
        norm = math.sqrt(norm)
        largest, smallest = max(largest, norm), min(smallest, norm)
    return largest, smallest


@njit(cache=True)
def condition_numbers_into(J1: Array, J2: Array, out: Array) -> None:  # pragma: no cover
    """``out = [cond(J1), cond(J2)]``: largest over smallest singular value (inf if singular).

    ``numpy.linalg.cond``'s value (:func:`singular_value_extremes`); NaN for a Jacobian with
    a non-finite entry (NumPy gives NaN there too).
    """
    for i, J in enumerate((J1, J2)):
        finite = True
        for r in range(J.shape[0]):
            for c in range(J.shape[1]):
                if not np.isfinite(J[r, c]):
                    finite = False
        if not finite:
            out[i] = np.nan
            continue
        largest, smallest = singular_value_extremes(J)
        out[i] = np.inf if smallest == 0.0 else largest / smallest


@njit(cache=True)
def closure_residual_of(
    R_o: Array, p_o: Array, grasp_rotations: Array, grasp_positions: Array, R1: Array,
    p1: Array, R2: Array, p2: Array,
) -> float:  # fmt: skip  # pragma: no cover - compiled
    """``SpatialCell.closure_residual``: the largest grasp error [m | rad], from the placements.

    Args:
        R_o: The object's rotation (3, 3).
        p_o: Its position (3,) [m].
        grasp_rotations: ``object_M_grasp_i`` rotations (2, 3, 3).
        grasp_positions: Their translations (2, 3) [m].
        R1: ``world_M_ee_1`` rotation (3, 3), from the forward kinematics.
        p1: Its translation (3,) [m].
        R2: ``world_M_ee_2`` rotation.
        p2: Its translation.

    Returns:
        ``max_i max(|dp_i|, |log3(dR_i)|)`` of ``world_M_ee_i^-1 world_M_object
        object_M_grasp_i``.
    """
    worst = 0.0
    rotation = np.empty((3, 3))
    log = np.empty(3)
    for i in range(2):
        R_e, p_e = (R1, p1) if i == 0 else (R2, p2)
        R_g = np.zeros((3, 3))  # the grasp's target: R_o R_gi, p_o + R_o p_gi
        p_g = np.empty(3)
        for r in range(3):
            for c in range(3):
                for m in range(3):
                    R_g[r, c] += R_o[r, m] * grasp_rotations[i, m, c]
            p_g[r] = p_o[r] + (R_o[r, 0] * grasp_positions[i, 0]
                                + R_o[r, 1] * grasp_positions[i, 1]
                                + R_o[r, 2] * grasp_positions[i, 2])  # fmt: skip
        translation = 0.0  # ee^-1 grasp: R_e^T (p_g - p_e), R_e^T R_g
        for r in range(3):
            value = 0.0
            for m in range(3):
                value += R_e[m, r] * (p_g[m] - p_e[m])
            translation += value * value
            for c in range(3):
                acc = 0.0
                for m in range(3):
                    acc += R_e[m, r] * R_g[m, c]
                rotation[r, c] = acc
        log3_into(rotation, log)
        angle = math.sqrt(log[0] * log[0] + log[1] * log[1] + log[2] * log[2])
        worst = max(worst, math.sqrt(translation), angle)
    return worst
