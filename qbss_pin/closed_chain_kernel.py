"""Compiled small-matrix algebra of the closed-chain forward dynamics.

The cell gets every arm quantity from Pinocchio (Jacobians, ``crba``, nonlinear effects,
bias accelerations); what is left is algebra on 3x3 blocks, where NumPy's per-call
overhead (about 1-5 us per operation) would cost several times the Pinocchio calls.
These two Numba kernels do that algebra in one call each. The equations are those of
:mod:`qbss_pin.cooperative_cell`; the tests check the result against a NumPy version of
the same formulas and against Pinocchio's ``constraintDynamics`` on the full model.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Relative determinant below which a 3x3 arm Jacobian counts as singular.
SINGULAR_DET = 1e-12


@njit(cache=True)
def _inv3(a: np.ndarray, out: np.ndarray) -> float:  # pragma: no cover - compiled
    """Invert the 3x3 matrix ``a`` into ``out`` by its adjugate; return det / |a|^3."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    scale = 0.0
    for i in range(3):
        for j in range(3):
            scale = max(scale, abs(a[i, j]))
    rel = det / scale**3 if scale > 0.0 else 0.0
    if abs(rel) < SINGULAR_DET:
        return rel
    inv_det = 1.0 / det
    out[0, 0] = c00 * inv_det
    out[1, 0] = c01 * inv_det
    out[2, 0] = c02 * inv_det
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) * inv_det
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) * inv_det
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) * inv_det
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) * inv_det
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) * inv_det
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) * inv_det
    return rel


@njit(cache=True)
def closed_chain_velocity(
    J1_full: np.ndarray,
    J2_full: np.ndarray,
    phi: float,
    grasp_offsets: np.ndarray,
    xd: np.ndarray,
) -> tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]:  # pragma: no cover - compiled
    """Planar Jacobians, their inverses, ``A = J_e^-1 J_o`` and ``qd = A xd_o``.

    Args:
        J1_full: 6x6 ``LOCAL_WORLD_ALIGNED`` frame Jacobian of end effector 1 (all joints).
        J2_full: Same for end effector 2.
        phi: Object orientation [rad].
        grasp_offsets: (2, 2) grasp points ``r_i`` in the object frame [m].
        xd: Object twist (3,) [m/s, m/s, rad/s].

    Returns:
        ``(J, J_inv, A, qd, rho, rel_det)``: (2, 3, 3) planar blocks, inverses, ``A``
        blocks, joint rates (6,) [rad/s], ``rho_i = R(phi) r_i`` (2, 2) [m] and the relative
        determinants (2,) (0 where singular, in which case ``J_inv``, ``A`` and ``qd`` are
        not valid).
    """
    c, s = np.cos(phi), np.sin(phi)
    rho = np.empty((2, 2))
    for i in range(2):
        rho[i, 0] = c * grasp_offsets[i, 0] - s * grasp_offsets[i, 1]
        rho[i, 1] = s * grasp_offsets[i, 0] + c * grasp_offsets[i, 1]
    J = np.empty((2, 3, 3))
    for j in range(3):
        J[0, 0, j] = J1_full[0, j]
        J[0, 1, j] = J1_full[1, j]
        J[0, 2, j] = J1_full[5, j]
        J[1, 0, j] = J2_full[0, 3 + j]
        J[1, 1, j] = J2_full[1, 3 + j]
        J[1, 2, j] = J2_full[5, 3 + j]
    J_inv = np.zeros((2, 3, 3))
    A = np.empty((2, 3, 3))
    qd = np.zeros(6)
    rel = np.empty(2)
    for i in range(2):
        rel[i] = _inv3(J[i], J_inv[i])
        if abs(rel[i]) < SINGULAR_DET:
            rel[i] = 0.0
            continue
        # A_i = J_i^-1 J_oi with J_oi = [[1, 0, -rho_y], [0, 1, rho_x], [0, 0, 1]]
        for r in range(3):
            A[i, r, 0] = J_inv[i, r, 0]
            A[i, r, 1] = J_inv[i, r, 1]
            A[i, r, 2] = -J_inv[i, r, 0] * rho[i, 1] + J_inv[i, r, 1] * rho[i, 0] + J_inv[i, r, 2]
            qd[3 * i + r] = A[i, r, 0] * xd[0] + A[i, r, 1] * xd[1] + A[i, r, 2] * xd[2]
    return J, J_inv, A, qd, rho, rel


@njit(cache=True)
def closed_chain_acceleration(
    J_inv: np.ndarray,
    A: np.ndarray,
    qd: np.ndarray,
    M: np.ndarray,
    h: np.ndarray,
    bias1: np.ndarray,
    bias2: np.ndarray,
    rho: np.ndarray,
    omega: float,
    tau: np.ndarray,
    M_o: np.ndarray,
    G_o: np.ndarray,
    J_r: np.ndarray,
    B_r: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Object acceleration and grasp wrenches of the closed chain.

    Solves ``M_c xdd = A^T (b - Mbar qdd_0) - G_o`` with ``b = tau - h - B_r qd``,
    ``qdd_0 = J_e^-1 (Jdot_o xd_o - Jdot_e qd)``, then ``qdd = A xdd + qdd_0`` and
    ``F = J_e^-T (b - Mbar qdd)``.

    Args:
        J_inv, A, qd: From :func:`closed_chain_velocity`.
        M: 6x6 joint-space inertia from ``crba`` (block diagonal).
        h: Nonlinear effects ``C qd + G`` (6,) [N m].
        bias1, bias2: Spatial vectors (6,) of the end-effector classical accelerations at
            ``qdd = 0``, world-aligned (linear first).
        rho: (2, 2) grasp points relative to the object origin [m].
        omega: Object angular rate [rad/s].
        tau: Joint torques minus disturbance torques (6,) [N m].
        M_o: Object inertia (3x3); G_o: object gravity wrench (3,).
        J_r, B_r: Reflected rotor inertia and damping per joint (6,).

    Returns:
        ``(xdd_o, F)``: (3,) [m/s^2, m/s^2, rad/s^2] and (6,) [N, N, N m].
    """
    w2 = omega * omega
    b = np.empty(6)
    qdd0 = np.empty(6)
    for i in range(2):
        bias = bias1 if i == 0 else bias2
        # Jdot_oi xd_o - Jdot_i qd_i
        w0 = -w2 * rho[i, 0] - bias[0]
        w1 = -w2 * rho[i, 1] - bias[1]
        w5 = -bias[5]
        for r in range(3):
            k = 3 * i + r
            qdd0[k] = J_inv[i, r, 0] * w0 + J_inv[i, r, 1] * w1 + J_inv[i, r, 2] * w5
            b[k] = tau[k] - h[k] - B_r[k] * qd[k]
    # Mbar blocks
    Mb = np.empty((2, 3, 3))
    for i in range(2):
        for r in range(3):
            for c in range(3):
                Mb[i, r, c] = M[3 * i + r, 3 * i + c]
            Mb[i, r, r] += J_r[3 * i + r]
    M_c = M_o.copy()
    rhs = -G_o.copy()
    for i in range(2):
        MA = np.zeros((3, 3))
        y = np.empty(3)
        for r in range(3):
            acc = b[3 * i + r]
            for c in range(3):
                acc -= Mb[i, r, c] * qdd0[3 * i + c]
                for k in range(3):
                    MA[r, c] += Mb[i, r, k] * A[i, k, c]
            y[r] = acc
        for r in range(3):
            for c in range(3):
                s = 0.0
                for k in range(3):
                    s += A[i, k, r] * MA[k, c]
                M_c[r, c] += s
            s = 0.0
            for k in range(3):
                s += A[i, k, r] * y[k]
            rhs[r] += s
    M_c_inv = np.empty((3, 3))
    _inv3(M_c, M_c_inv)
    xdd = M_c_inv @ rhs
    F = np.empty(6)
    for i in range(2):
        qdd = np.empty(3)
        for r in range(3):
            qdd[r] = qdd0[3 * i + r] + A[i, r, 0] * xdd[0] + A[i, r, 1] * xdd[1] + A[i, r, 2] * xdd[2]
        z = np.empty(3)
        for r in range(3):
            s = b[3 * i + r]
            for c in range(3):
                s -= Mb[i, r, c] * qdd[c]
            z[r] = s
        for r in range(3):  # F_i = J_i^-T z
            F[3 * i + r] = J_inv[i, 0, r] * z[0] + J_inv[i, 1, r] * z[1] + J_inv[i, 2, r] * z[2]
    return xdd, F
