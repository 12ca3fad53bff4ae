"""The plant layer's compiled kernels: the closed chain under motor torques, the disturbance.

The closed-chain mechanics of :mod:`qbss_pin.model.kernels` with the motors' torque
``tau = K_t I`` and armature circuits ``L dI/dt = v - R I - K_e qd`` (DESIGN section 2), the
exact sensitivity of the mechanics to the currents (for the implicit solvers' Jacobian), and
the paper's disturbance (84).

Layout of the mechanics block (:data:`MECHANICS_BLOCK` = 21 entries, one flat array so that a
call unboxes one argument): motor torques ``tau`` (6) [N m], object acceleration ``xdd_o`` (3)
[m/s^2, m/s^2, rad/s^2], grasp wrenches ``F`` (6) and their internal part ``F_I`` (6)
[N, N, N m]. The motor table is (4, 6): rows ``K_t`` [N m/A], ``R`` [ohm], ``L`` [H], ``K_e``
[V s/rad].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from qbss_pin.model.kernels import (
    closed_chain_acceleration_into,
    internal_force,
    internal_force_into,
    inv3,
)

#: Layout of the mechanics block: tau (6,), xdd (3,), F (6,), F_I (6,).
MECHANICS_BLOCK = 21


@njit(cache=True)
def plant_state_rate(
    J_inv: np.ndarray,
    A: np.ndarray,
    qd: np.ndarray,
    M: np.ndarray,
    h: np.ndarray,
    bias1: np.ndarray,
    bias2: np.ndarray,
    rho: np.ndarray,
    xd: np.ndarray,
    currents: np.ndarray,
    voltages: np.ndarray,
    tau_d: np.ndarray,
    constants: np.ndarray,
    motors: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Derivative (12,) of the plant state ``[x_o, xd_o, I]`` under held voltages.

    The mechanics of :func:`closed_chain_acceleration` with the motor torque ``K_t I`` and
    the armature circuits ``L dI/dt = v - R I - K_e qd``, fused for the sampled-data hot path.

    Args:
        J_inv: From :func:`closed_chain_velocity_into`.
        A: From :func:`closed_chain_velocity_into`.
        qd: From :func:`closed_chain_velocity_into` [rad/s].
        M: Joint-space inertia from ``crba``.
        h: Nonlinear effects ``C qd + G`` [N m].
        bias1: Classical acceleration (6,) of end effector 1 at ``qdd = 0``.
        bias2: Same for end effector 2.
        rho: Grasp points (2, 2) [m].
        xd: Object twist (3,).
        currents: Armature currents (6,) [A].
        voltages: Applied voltages (6,) [V].
        tau_d: Disturbance torques (6,) [N m].
        constants: The cell's kernel constants (see :func:`closed_chain_acceleration`).
        motors: (4, 6) rows ``K_t`` [N m/A], ``R`` [ohm], ``L`` [H], ``K_e`` [V s/rad].
        out: Output (12,): ``dy/dt``.
    """
    tau = np.empty(6)
    for k in range(6):
        tau[k] = motors[0, k] * currents[k] - tau_d[k]
    xdd = np.empty(3)
    F = np.empty(6)
    closed_chain_acceleration_into(
        J_inv, A, qd, M, h, bias1, bias2, rho, xd[2], tau, constants, xdd, F
    )
    for k in range(3):
        out[k] = xd[k]
        out[3 + k] = xdd[k]
    for k in range(6):
        out[6 + k] = (voltages[k] - motors[1, k] * currents[k] - motors[3, k] * qd[k]) / motors[
            2, k
        ]


@njit(cache=True)
def plant_mechanics_into(
    J_inv: np.ndarray,
    A: np.ndarray,
    qd: np.ndarray,
    M: np.ndarray,
    h: np.ndarray,
    bias1: np.ndarray,
    bias2: np.ndarray,
    rho: np.ndarray,
    omega: float,
    currents: np.ndarray,
    tau_d: np.ndarray,
    constants: np.ndarray,
    motors: np.ndarray,
    tau: np.ndarray,
    xdd: np.ndarray,
    F: np.ndarray,
    F_I: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Motor torques ``tau = K_t I`` and the closed-chain mechanics under ``tau - tau_d``.

    :func:`closed_chain_acceleration_into` with the motor torque and the internal force
    (:func:`internal_force`) computed in the same call (the plant's hot path).

    Args:
        J_inv: From :func:`closed_chain_velocity_into`.
        A: From :func:`closed_chain_velocity_into`.
        qd: From :func:`closed_chain_velocity_into` [rad/s].
        M: Joint-space inertia from ``crba``.
        h: Nonlinear effects ``C qd + G`` [N m].
        bias1: Classical acceleration (6,) of end effector 1 at ``qdd = 0``.
        bias2: Same for end effector 2.
        rho: Grasp points (2, 2) [m].
        omega: Object angular rate [rad/s].
        currents: Armature currents (6,) [A].
        tau_d: Disturbance torques (6,) [N m].
        constants: The cell's kernel constants (see :func:`closed_chain_acceleration`).
        motors: (4, 6) rows ``K_t`` [N m/A], ``R`` [ohm], ``L`` [H], ``K_e`` [V s/rad].
        tau: Output (6,): motor torques at the joints ``K_t I`` [N m].
        xdd: Output (3,): object acceleration [m/s^2, m/s^2, rad/s^2].
        F: Output (6,): grasp wrenches on the object [N, N, N m].
        F_I: Output (6,): their internal part ``(I_6 - pinv(J_o^T) J_o^T) F`` [N, N, N m].
    """
    tau_net = np.empty(6)
    for k in range(6):
        tau[k] = motors[0, k] * currents[k]
        tau_net[k] = tau[k] - tau_d[k]
    closed_chain_acceleration_into(
        J_inv, A, qd, M, h, bias1, bias2, rho, omega, tau_net, constants, xdd, F
    )
    internal_force_into(rho, F, F_I)


@njit(cache=True)
def current_sensitivity(
    J_inv: np.ndarray,
    A: np.ndarray,
    M: np.ndarray,
    rho: np.ndarray,
    constants: np.ndarray,
    motors: np.ndarray,
) -> np.ndarray:  # pragma: no cover - compiled
    """Exact derivatives of ``xdd_o`` and of the internal force ``F_I`` by the currents.

    The currents enter the mechanics only through ``tau = K_t I``, linearly: with
    ``b = tau - h - B_r qd`` (so ``db/dI = diag(K_t)``) the equations of
    :func:`closed_chain_acceleration` give ``M_c dxdd/dI = A^T diag(K_t)``,
    ``dqdd/dI = A dxdd/dI``, ``dF_i/dI = J_i^-T (db_i/dI - Mbar_i dqdd_i/dI)`` and
    ``dF_I/dI = (I_6 - pinv(J_o^T) J_o^T) dF/dI`` (the projector of :func:`internal_force`).

    Args:
        J_inv: From :func:`closed_chain_velocity_into`.
        A: From :func:`closed_chain_velocity_into`.
        M: Joint-space inertia from ``crba``.
        rho: Grasp points (2, 2) [m].
        constants: The cell's kernel constants (see :func:`closed_chain_acceleration`).
        motors: (4, 6) motor table (row 0: ``K_t`` [N m/A]).

    Returns:
        (9, 6): rows 0-2 ``dxdd_o/dI`` [m/(s^2 A), rad/(s^2 A)], rows 3-8 ``dF_I/dI``
        [N/A, N m/A].
    """
    M_o = constants[0:9].reshape(3, 3)
    J_r = constants[12:18]
    Mb = np.empty((2, 3, 3))
    for i in range(2):
        for r in range(3):
            for c in range(3):
                Mb[i, r, c] = M[3 * i + r, 3 * i + c]
            Mb[i, r, r] += J_r[3 * i + r]
    M_c = M_o.copy()  # M_c = M_o + sum_i A_i^T Mbar_i A_i, as in the acceleration kernel
    for i in range(2):
        MA = np.zeros((3, 3))
        for r in range(3):
            for c in range(3):
                for k in range(3):
                    MA[r, c] += Mb[i, r, k] * A[i, k, c]
        for r in range(3):
            for c in range(3):
                s = 0.0
                for k in range(3):
                    s += A[i, k, r] * MA[k, c]
                M_c[r, c] += s
    M_c_inv = np.empty((3, 3))
    inv3(M_c, M_c_inv)
    out = np.zeros((9, 6))
    # d rhs / dI_k = A_i[r, :]^T K_t[k] for k = 3 i + r; dxdd/dI = M_c^-1 d rhs/dI
    for i in range(2):
        for r in range(3):
            k = 3 * i + r
            for a in range(3):
                s = 0.0
                for c in range(3):
                    s += M_c_inv[a, c] * A[i, r, c]
                out[a, k] = s * motors[0, k]
    dF = np.zeros((6, 6))
    for i in range(2):
        for k in range(6):
            dqdd = np.empty(3)
            for r in range(3):
                dqdd[r] = A[i, r, 0] * out[0, k] + A[i, r, 1] * out[1, k] + A[i, r, 2] * out[2, k]
            dz = np.empty(3)
            for r in range(3):
                s = motors[0, k] if k == 3 * i + r else 0.0
                for c in range(3):
                    s -= Mb[i, r, c] * dqdd[c]
                dz[r] = s
            for r in range(3):  # dF_i = J_i^-T dz
                dF[3 * i + r, k] = (
                    J_inv[i, 0, r] * dz[0] + J_inv[i, 1, r] * dz[1] + J_inv[i, 2, r] * dz[2]
                )
    for k in range(6):
        out[3:, k] = internal_force(rho, dF[:, k].copy())
    return out


@njit(cache=True)
def plant_state_rate_block(
    velocity: np.ndarray,
    M: np.ndarray,
    h: np.ndarray,
    bias1: np.ndarray,
    bias2: np.ndarray,
    y: np.ndarray,
    voltages: np.ndarray,
    tau_d: np.ndarray,
    constants: np.ndarray,
    motors: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """:func:`plant_state_rate` from a velocity block and the plant state ``y`` (12,)."""
    plant_state_rate(
        velocity[18:36].reshape(2, 3, 3), velocity[36:54].reshape(2, 3, 3), velocity[54:60], M,
        h, bias1, bias2, velocity[60:64].reshape(2, 2), y[3:6], y[6:12], voltages, tau_d,
        constants, motors, out,
    )  # fmt: skip


@njit(cache=True)
def plant_mechanics_block(
    velocity: np.ndarray,
    M: np.ndarray,
    h: np.ndarray,
    bias1: np.ndarray,
    bias2: np.ndarray,
    y: np.ndarray,
    tau_d: np.ndarray,
    constants: np.ndarray,
    motors: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """:func:`plant_mechanics_into` from a velocity block and ``y`` into a mechanics block."""
    plant_mechanics_into(
        velocity[18:36].reshape(2, 3, 3), velocity[36:54].reshape(2, 3, 3), velocity[54:60], M,
        h, bias1, bias2, velocity[60:64].reshape(2, 2), y[5], y[6:12], tau_d, constants, motors,
        out[0:6], out[6:9], out[9:15], out[15:21],
    )  # fmt: skip


@njit(cache=True)
def paper_disturbance_into(
    t: float, a: float, out: NDArray[np.float64]
) -> None:  # pragma: no cover
    """(84) scaled by ``a``: ``[0.4 cos 2t, 0.1 sin t + cos 2t, 0.2 sin t]`` on both arms."""
    s, c2 = math.sin(t), math.cos(2.0 * t)
    d1, d2, d3 = a * 0.4 * c2, a * (0.1 * s + c2), a * 0.2 * s
    out[0], out[1], out[2] = d1, d2, d3
    out[3], out[4], out[5] = d1, d2, d3


@njit(cache=True)
def paper_pattern_into(
    t: float, arm_joints: np.ndarray, scales: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """(84) repeated along each arm, times the per-joint scales, into ``out`` (n,) [N m].

    ``[0.4 cos 2t, 0.1 sin t + cos 2t, 0.2 sin t]`` on joints ``0, 1, 2, 3, ...`` of each arm
    (joint ``j`` takes entry ``j mod 3``), each times ``scales[k]``: what
    ``PaperDisturbance._pattern_into`` computes, bitwise.
    """
    s, c2 = math.sin(t), math.cos(2.0 * t)
    k = 0
    for arm in range(arm_joints.shape[0]):
        for j in range(arm_joints[arm]):
            r = j % 3
            if r == 0:
                signal = 0.4 * c2
            elif r == 1:
                signal = 0.1 * s + c2
            else:
                signal = 0.2 * s
            out[k] = signal * scales[k]
            k += 1
