"""Compiled small-matrix algebra of the closed-chain forward dynamics.

The cell gets every arm quantity from Pinocchio (Jacobians, ``crba``, nonlinear effects,
bias accelerations); what is left is algebra on 3x3 blocks, where NumPy's per-call
overhead (about 1-5 us per operation) would cost several times the Pinocchio calls.
These two Numba kernels do that algebra in one call each. The equations are those of
:mod:`qbss_pin.model.cooperative_cell`; the tests check the result against a NumPy version of
the same formulas and against Pinocchio's ``constraintDynamics`` on the full model.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

#: Relative determinant below which a 3x3 arm Jacobian counts as singular.
SINGULAR_DET = 1e-12


@njit(cache=True)
def inv3(a: np.ndarray, out: np.ndarray) -> float:  # pragma: no cover - compiled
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
def _matvec3(a: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """``out = a x`` for a 3x3 ``a``, summed left to right (``out`` may not alias ``x``).

    In place of ``a @ x``, which Numba hands to BLAS: a call costs about 70 ns here, and its
    rounding depends on the BLAS kernel the machine picks.
    """
    for r in range(3):
        out[r] = a[r, 0] * x[0] + a[r, 1] * x[1] + a[r, 2] * x[2]


@njit(cache=True)
def _grasp_points(phi: float, grasp_offsets: np.ndarray) -> np.ndarray:  # pragma: no cover
    """``rho_i = R(phi) r_i`` (2, 2) [m]: grasp points relative to the object origin."""
    c, s = np.cos(phi), np.sin(phi)
    rho = np.empty((2, 2))
    for i in range(2):
        rho[i, 0] = c * grasp_offsets[i, 0] - s * grasp_offsets[i, 1]
        rho[i, 1] = s * grasp_offsets[i, 0] + c * grasp_offsets[i, 1]
    return rho


@njit(cache=True)
def closed_chain_velocity_into(
    J1_full: np.ndarray,
    J2_full: np.ndarray,
    phi: float,
    grasp_offsets: np.ndarray,
    xd: np.ndarray,
    J: np.ndarray,
    J_inv: np.ndarray,
    A: np.ndarray,
    qd: np.ndarray,
    rho: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Planar Jacobians, their inverses, ``A = J_e^-1 J_o`` and ``qd = A xd_o``, in place.

    Returning arrays from a compiled function costs about 0.4 us each (boxing them into
    NumPy arrays); passing preallocated outputs costs about 0.05 us each.

    Args:
        J1_full: 6x6 ``LOCAL_WORLD_ALIGNED`` frame Jacobian of end effector 1 (all joints).
        J2_full: Same for end effector 2.
        phi: Object orientation [rad].
        grasp_offsets: (2, 2) grasp points ``r_i`` in the object frame [m].
        xd: Object twist (3,) [m/s, m/s, rad/s].
        J: Output (2, 3, 3): planar Jacobian blocks.
        J_inv: Output (2, 3, 3): their inverses.
        A: Output (2, 3, 3): blocks of ``A = J_e^-1 J_o``.
        qd: Output (6,): joint rates ``qd = A xd_o`` [rad/s].
        rho: Output (2, 2): grasp points ``rho_i = R(phi) r_i`` [m].

    Returns:
        0, or the arm (1 or 2) whose Jacobian is singular (then ``J_inv``, ``A`` and ``qd``
        are not valid).
    """
    c, s = np.cos(phi), np.sin(phi)
    for i in range(2):
        rho[i, 0] = c * grasp_offsets[i, 0] - s * grasp_offsets[i, 1]
        rho[i, 1] = s * grasp_offsets[i, 0] + c * grasp_offsets[i, 1]
    for j in range(3):
        J[0, 0, j] = J1_full[0, j]
        J[0, 1, j] = J1_full[1, j]
        J[0, 2, j] = J1_full[5, j]
        J[1, 0, j] = J2_full[0, 3 + j]
        J[1, 1, j] = J2_full[1, 3 + j]
        J[1, 2, j] = J2_full[5, 3 + j]
    singular = 0
    for i in range(2):
        rel = inv3(J[i], J_inv[i])
        if abs(rel) < SINGULAR_DET:
            if singular == 0:
                singular = i + 1
            for r in range(3):
                qd[3 * i + r] = 0.0
            continue
        # A_i = J_i^-1 J_oi with J_oi = [[1, 0, -rho_y], [0, 1, rho_x], [0, 0, 1]]
        for r in range(3):
            A[i, r, 0] = J_inv[i, r, 0]
            A[i, r, 1] = J_inv[i, r, 1]
            A[i, r, 2] = -J_inv[i, r, 0] * rho[i, 1] + J_inv[i, r, 1] * rho[i, 0] + J_inv[i, r, 2]
            qd[3 * i + r] = A[i, r, 0] * xd[0] + A[i, r, 1] * xd[1] + A[i, r, 2] * xd[2]
    return singular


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
    constants: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Object acceleration and grasp wrenches of the closed chain.

    Solves ``M_c xdd = A^T (b - Mbar qdd_0) - G_o`` with ``b = tau - h - B_r qd``,
    ``qdd_0 = J_e^-1 (Jdot_o xd_o - Jdot_e qd)``, then ``qdd = A xdd + qdd_0`` and
    ``F = J_e^-T (b - Mbar qdd)``.

    Args:
        J_inv: Inverse planar Jacobian blocks (2, 3, 3), from :func:`closed_chain_velocity_into`.
        A: Blocks of ``J_e^-1 J_o`` (2, 3, 3), from :func:`closed_chain_velocity_into`.
        qd: Joint rates (6,) [rad/s], from :func:`closed_chain_velocity_into`.
        M: 6x6 joint-space inertia from ``crba`` (block diagonal).
        h: Nonlinear effects ``C qd + G`` (6,) [N m].
        bias1: Spatial vector (6,) of end effector 1's classical acceleration at
            ``qdd = 0``, world-aligned, linear part first [m/s^2, rad/s^2].
        bias2: Same for end effector 2.
        rho: (2, 2) grasp points relative to the object origin [m].
        omega: Object angular rate [rad/s].
        tau: Joint torques minus disturbance torques (6,) [N m].
        constants: The cell's constants (24,): object inertia ``M_o`` (3x3, row-major)
            [kg, kg m^2], object gravity wrench ``G_o`` (3,) [N, N, N m], reflected rotor
            inertia ``J_r`` (6,) [kg m^2] and damping ``B_r`` (6,) [N m s/rad] per joint.

    Returns:
        ``(xdd_o, F)``: (3,) [m/s^2, m/s^2, rad/s^2] and (6,) [N, N, N m].
    """
    xdd = np.empty(3)
    F = np.empty(6)
    closed_chain_acceleration_into(
        J_inv, A, qd, M, h, bias1, bias2, rho, omega, tau, constants, xdd, F
    )
    return xdd, F


@njit(cache=True)
def object_space_terms(
    J_inv: np.ndarray,
    A: np.ndarray,
    M: np.ndarray,
    C: np.ndarray,
    G: np.ndarray,
    Jdot1_full: np.ndarray,
    Jdot2_full: np.ndarray,
    rho: np.ndarray,
    omega: float,
    constants: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The object-space model ``(M_c, C_c, G_c)`` from the arms' joint-space terms.

    With ``A_i = J_i^-1 J_o,i`` (so ``qd_i = A_i xd_o``), ``Mbar_i = M_i + J_r,i`` and
    ``Cbar_i = C_i + B_r,i`` (the reflected rotor inertia and damping on the diagonal):
    ``M_c = M_o + sum_i A_i^T Mbar_i A_i``, ``C_c = sum_i A_i^T (Cbar_i A_i + Mbar_i Adot_i)``
    with ``Adot_i = J_i^-1 (Jdot_o,i - Jdot_i A_i)``, and ``G_c = G_o + sum_i A_i^T G_i``.

    Args:
        J_inv: Inverse planar Jacobian blocks (2, 3, 3), from :func:`closed_chain_velocity_into`.
        A: Blocks of ``J_e^-1 J_o`` (2, 3, 3), from :func:`closed_chain_velocity_into`.
        M: 6x6 joint-space inertia from ``crba`` (block diagonal) [kg m^2].
        C: 6x6 Coriolis matrix from ``computeCoriolisMatrix`` (block diagonal) [kg m^2/s].
        G: Generalized gravity (6,) [N m].
        Jdot1_full: 6x6 ``LOCAL_WORLD_ALIGNED`` frame Jacobian time variation of end
            effector 1 (all joints).
        Jdot2_full: Same for end effector 2.
        rho: (2, 2) grasp points relative to the object origin [m].
        omega: Object angular rate [rad/s].
        constants: The cell's constants (see :func:`closed_chain_acceleration`).

    Returns:
        ``M_c`` (3x3) [kg, kg m, kg m^2], ``C_c`` (3x3) and ``G_c`` (3,) [N, N, N m].
    """
    M_c = constants[0:9].reshape(3, 3).copy()
    G_c = constants[9:12].copy()
    J_r = constants[12:18]
    B_r = constants[18:24]
    C_c = np.zeros((3, 3))
    rows = (0, 1, 5)
    for i in range(2):
        o = 3 * i
        Jd_full = Jdot1_full if i == 0 else Jdot2_full
        Mb = np.empty((3, 3))
        Cb = np.empty((3, 3))
        Jd = np.empty((3, 3))
        for r in range(3):
            for c in range(3):
                Mb[r, c] = M[o + r, o + c]
                Cb[r, c] = C[o + r, o + c]
                Jd[r, c] = Jd_full[rows[r], o + c]
            Mb[r, r] += J_r[o + r]
            Cb[r, r] += B_r[o + r]
        Ai = A[i]
        # Jdot_o,i xd_o has -omega rho_i in its linear rows: column 2 of Jdot_o,i
        D = np.zeros((3, 3))
        D[0, 2] = -omega * rho[i, 0]
        D[1, 2] = -omega * rho[i, 1]
        D -= Jd @ Ai
        A_dot = J_inv[i] @ D
        At = Ai.T
        M_c += At @ Mb @ Ai
        C_c += At @ (Cb @ Ai + Mb @ A_dot)
        for r in range(3):
            s = 0.0
            for k in range(3):
                s += At[r, k] * G[o + k]
            G_c[r] += s
    return M_c, C_c, G_c


@njit(cache=True)
def closed_chain_acceleration_into(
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
    constants: np.ndarray,
    xdd: np.ndarray,
    F: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """:func:`closed_chain_acceleration` writing ``xdd_o`` (3,) and ``F`` (6,) into outputs."""
    M_o = constants[0:9].reshape(3, 3)
    G_o = constants[9:12]
    J_r = constants[12:18]
    B_r = constants[18:24]
    w2 = omega * omega
    # every temporary is a view of one scratch array (one allocation instead of twenty)
    work = np.empty(69)
    b = work[0:6]
    qdd0 = work[6:12]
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
    Mb = work[12:30].reshape(2, 3, 3)
    for i in range(2):
        for r in range(3):
            for c in range(3):
                Mb[i, r, c] = M[3 * i + r, 3 * i + c]
            Mb[i, r, r] += J_r[3 * i + r]
    M_c = work[30:39].reshape(3, 3)
    rhs = work[39:42]
    for r in range(3):
        rhs[r] = -G_o[r]
        for c in range(3):
            M_c[r, c] = M_o[r, c]
    MA = work[42:51].reshape(3, 3)
    y = work[51:54]
    for i in range(2):
        for r in range(3):
            for c in range(3):
                MA[r, c] = 0.0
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
    M_c_inv = work[54:63].reshape(3, 3)
    inv3(M_c, M_c_inv)
    _matvec3(M_c_inv, rhs, xdd)
    qdd = work[63:66]
    z = work[66:69]
    for i in range(2):
        for r in range(3):
            qdd[r] = (
                qdd0[3 * i + r] + A[i, r, 0] * xdd[0] + A[i, r, 1] * xdd[1] + A[i, r, 2] * xdd[2]
            )
        for r in range(3):
            s = b[3 * i + r]
            for c in range(3):
                s -= Mb[i, r, c] * qdd[c]
            z[r] = s
        for r in range(3):  # F_i = J_i^-T z
            F[3 * i + r] = J_inv[i, 0, r] * z[0] + J_inv[i, 1, r] * z[1] + J_inv[i, 2, r] * z[2]


#: Layout of one row of the IK parameter table built by :func:`ik_parameters`.
IK_FIELDS = (
    "p1x",
    "p1y",
    "p1th",
    "t2x",
    "t2y",
    "t2th",
    "t3x",
    "t3y",
    "t3th",
    "eix",
    "eiy",
    "eith",
    "a2",
    "a3",
    "alpha2",
    "alpha3",
    "elbow",
    "rx",
    "ry",
    "psi",
    "s1",
    "s2",
    "s3",
    "c1",
    "c2",
    "c3",
)


@njit(cache=True)
def _wrap(angle: float) -> float:  # pragma: no cover - compiled
    wrapped = angle - 2.0 * np.pi * np.floor((angle + np.pi) / (2.0 * np.pi))
    return np.pi if wrapped <= -np.pi else wrapped


@njit(cache=True)
def _wrap_about(angle: float, centre: float) -> float:  # pragma: no cover - compiled
    """``angle`` wrapped to ``(centre - pi, centre + pi]`` [rad]."""
    return centre + _wrap(angle - centre)


@njit(cache=True)
def closed_chain_ik(
    x_o: np.ndarray, table: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """Closed-form inverse kinematics of both arms for object pose ``x_o``.

    The same algorithm as :meth:`qbss_pin.model.planar_arm.PlanarArm.ik` (which is the readable
    reference and produces the error messages), compiled for the simulation hot path.

    Args:
        x_o: Object pose (3,) [m, m, rad].
        table: (2, 26) per-arm parameters in the order of :data:`IK_FIELDS`: the planar
            chain, the elbow branch, the grasp, the joint signs ``s_i`` and the wrap
            centres ``c_i`` [rad].

    Returns:
        ``(q, cos_beta)``: joint angles (6,) [rad], ``q_i = s_i theta_i`` wrapped to
        ``(c_i - pi, c_i + pi]`` (``(-pi, pi]`` for the shipped planar arms), and the cosine of
        each elbow angle (2,); ``|cos_beta| > 1`` means the arm cannot reach (``q`` invalid).
    """
    q = np.zeros(6)
    cos_betas = np.empty(2)
    closed_chain_ik_into(x_o, table, q, cos_betas)
    return q, cos_betas


@njit(cache=True)
def closed_chain_ik_into(
    x_o: np.ndarray, table: np.ndarray, q: np.ndarray, cos_betas: np.ndarray
) -> bool:  # pragma: no cover - compiled
    """:func:`closed_chain_ik` writing ``q`` (6,) and ``cos_beta`` (2,) into outputs.

    Only ``x_o[0:3]`` is read: a longer array that starts with the pose (the plant state)
    will do.

    Returns:
        Whether both arms reach (``-1 <= cos_beta <= 1``, false also for NaN); where an arm
        is out of reach its three entries of ``q`` are left as they were.
    """
    reachable = True
    c, s = np.cos(x_o[2]), np.sin(x_o[2])
    for i in range(2):
        p = table[i]
        # grasp pose of end effector i
        gx = x_o[0] + c * p[17] - s * p[18]
        gy = x_o[1] + s * p[17] + c * p[18]
        gth = x_o[2] + p[19]
        # link-3 frame = grasp pose * ee_inverse
        cg, sg = np.cos(gth), np.sin(gth)
        fx = gx + cg * p[9] - sg * p[10]
        fy = gy + sg * p[9] + cg * p[10]
        fth = gth + p[11]
        dx, dy = fx - p[0], fy - p[1]
        a2, a3 = p[12], p[13]
        cos_beta = (dx * dx + dy * dy - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
        cos_betas[i] = cos_beta
        if not (-1.0 <= cos_beta <= 1.0):  # also NaN
            reachable = False
        if cos_beta < -1.0 or cos_beta > 1.0:
            continue
        beta = p[16] * np.arccos(cos_beta)
        theta2 = p[5]
        q2 = beta - theta2 - p[15] + p[14]
        c2, s2 = np.cos(theta2 + q2), np.sin(theta2 + q2)
        ux = p[3] + c2 * p[6] - s2 * p[7]
        uy = p[4] + s2 * p[6] + c2 * p[7]
        angle1 = np.arctan2(dy, dx) - np.arctan2(uy, ux)
        # planar angles theta_i; the joint angles are q_i = s_i theta_i
        q[3 * i] = _wrap_about(p[20] * (angle1 - p[2]), p[23])
        q[3 * i + 1] = _wrap_about(p[21] * q2, p[24])
        q[3 * i + 2] = _wrap_about(p[22] * (fth - angle1 - (theta2 + q2) - p[8]), p[25])
    return reachable


@njit(cache=True)
def closed_chain_ik_rows(
    poses: np.ndarray, table: np.ndarray, q: np.ndarray, cos_betas: np.ndarray
) -> int:  # pragma: no cover - compiled
    """:func:`closed_chain_ik_into` for each row of ``poses`` (n, 3), up to the first out of reach.

    Writes ``q`` (n, 6) [rad] and ``cos_betas`` (n, 2) row by row.

    Returns:
        The first row an arm cannot reach (its ``q`` row is not valid), or ``n``.
    """
    for k in range(poses.shape[0]):
        if not closed_chain_ik_into(poses[k], table, q[k], cos_betas[k]):
            return k
    return poses.shape[0]


@njit(cache=True)
def arm_condition_numbers_rows(
    q: np.ndarray, table: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """:func:`condition_numbers` of both arms' planar Jacobians at each row of ``q`` (n, 6).

    The Jacobians come from the planar chain of the IK ``table`` (see
    :func:`closed_chain_ik`), not from Pinocchio: joint ``j`` of an arm turns about its
    origin ``o_j`` with the rate ``s_j qd_j``, so its column at the end effector's point
    ``e`` is ``s_j (-(e_y - o_jy), e_x - o_jx, 1)`` (rows ``x, y, theta``).

    Args:
        q: Joint angles (n, 6) [rad].
        table: (2, 26) per-arm parameters in the order of :data:`IK_FIELDS`.
        out: Condition numbers (n, 2), written (inf where an arm is singular).
    """
    J = np.empty((2, 3, 3))
    origins = np.empty((3, 2))
    u = np.empty((3, 3))
    for k in range(q.shape[0]):
        for i in range(2):
            p = table[i]
            # link 1: joint 1 at the chain's origin, turned by theta_1 = s_1 q_1
            angle = p[2] + p[20] * q[k, 3 * i]
            origins[0, 0], origins[0, 1] = p[0], p[1]
            c, s = np.cos(angle), np.sin(angle)
            origins[1, 0] = p[0] + c * p[3] - s * p[4]
            origins[1, 1] = p[1] + s * p[3] + c * p[4]
            angle += p[5] + p[21] * q[k, 3 * i + 1]
            c, s = np.cos(angle), np.sin(angle)
            origins[2, 0] = origins[1, 0] + c * p[6] - s * p[7]
            origins[2, 1] = origins[1, 1] + s * p[6] + c * p[7]
            angle += p[8] + p[22] * q[k, 3 * i + 2]  # the link-3 frame's orientation
            # end effector: link 3 * inverse(ee_inverse); its angle is angle - eith
            c, s = np.cos(angle - p[11]), np.sin(angle - p[11])
            ex = origins[2, 0] - (c * p[9] - s * p[10])
            ey = origins[2, 1] - (s * p[9] + c * p[10])
            for j in range(3):
                sign = p[20 + j]
                J[i, 0, j] = -sign * (ey - origins[j, 1])
                J[i, 1, j] = sign * (ex - origins[j, 0])
                J[i, 2, j] = sign
            out[k, i] = _condition_number3(J[i], u)


@njit(cache=True)
def internal_force(rho: np.ndarray, F: np.ndarray) -> np.ndarray:  # pragma: no cover
    """``F_I = (I_6 - pinv(J_o^T) J_o^T) F`` for grasp points ``rho`` (2, 2) [m], ``F`` (6,)."""
    out = np.empty(6)
    internal_force_into(rho, F, out)
    return out


@njit(cache=True)
def internal_force_into(
    rho: np.ndarray, F: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """:func:`internal_force` writing ``F_I`` (6,) into ``out`` (which may not alias ``F``)."""
    # J_o^T J_o = [[2, 0, -sum rho_y], [0, 2, sum rho_x], [-sum rho_y, sum rho_x, 2 + sum |rho|^2]]
    work = np.zeros(21)  # G (3x3), y (3), G_inv (3x3)
    G = work[0:9].reshape(3, 3)
    y = work[9:12]
    for i in range(2):
        rx, ry = rho[i, 0], rho[i, 1]
        fx, fy, mz = F[3 * i], F[3 * i + 1], F[3 * i + 2]
        G[0, 0] += 1.0
        G[1, 1] += 1.0
        G[0, 2] -= ry
        G[1, 2] += rx
        G[2, 2] += 1.0 + rx * rx + ry * ry
        y[0] += fx
        y[1] += fy
        y[2] += -ry * fx + rx * fy + mz
    G[2, 0] = G[0, 2]
    G[2, 1] = G[1, 2]
    G_inv = work[12:21].reshape(3, 3)
    inv3(G, G_inv)
    s = work[0:3]  # G is no longer needed
    _matvec3(G_inv, y, s)  # the object-moving part, as an object wrench distributed by pinv(J_o^T)
    for k in range(6):
        out[k] = F[k]
    for i in range(2):
        rx, ry = rho[i, 0], rho[i, 1]
        out[3 * i] -= s[0] - ry * s[2]
        out[3 * i + 1] -= s[1] + rx * s[2]
        out[3 * i + 2] -= s[2]


@njit(cache=True)
def _grasp_gram_inverse(rho: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``(J_o^T J_o)^-1`` (3x3) for grasp points ``rho`` (2, 2) [m]."""
    G = np.zeros((3, 3))
    for i in range(2):
        rx, ry = rho[i, 0], rho[i, 1]
        G[0, 0] += 1.0
        G[1, 1] += 1.0
        G[0, 2] -= ry
        G[1, 2] += rx
        G[2, 2] += 1.0 + rx * rx + ry * ry
    G[2, 0] = G[0, 2]
    G[2, 1] = G[1, 2]
    G_inv = np.empty((3, 3))
    inv3(G, G_inv)
    return G_inv


@njit(cache=True)
def _condition_number3(a: np.ndarray, u: np.ndarray) -> float:  # pragma: no cover - compiled
    """2-norm condition number of the 3x3 ``a`` (inf if singular); ``u`` (3, 3): scratch.

    The singular values come from one-sided Jacobi (Hestenes): plane rotations orthogonalise
    the columns of a copy of ``a`` until every pair is orthogonal to working precision; the
    singular values are then the column norms, to high relative accuracy (the small one
    included).
    """
    for i in range(3):
        for j in range(3):
            u[i, j] = a[i, j]
    for _ in range(60):
        rotated = False
        for p in range(2):
            for q in range(p + 1, 3):
                alpha = u[0, p] * u[0, p] + u[1, p] * u[1, p] + u[2, p] * u[2, p]
                beta = u[0, q] * u[0, q] + u[1, q] * u[1, q] + u[2, q] * u[2, q]
                gamma = u[0, p] * u[0, q] + u[1, p] * u[1, q] + u[2, p] * u[2, q]
                if abs(gamma) <= 2.2e-16 * np.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                c = 1.0 / np.sqrt(1.0 + t * t)
                s = c * t
                for i in range(3):
                    up, uq = u[i, p], u[i, q]
                    u[i, p] = c * up - s * uq
                    u[i, q] = s * up + c * uq
        if not rotated:
            break
    # largest / smallest column norm, as sorting them would give it: inf when the smallest
    # is 0 or every norm is NaN, NaN when only some are
    largest, smallest, numbers, nan = 0.0, np.inf, 0, False
    for j in range(3):
        norm = np.sqrt(u[0, j] * u[0, j] + u[1, j] * u[1, j] + u[2, j] * u[2, j])
        if np.isnan(norm):
            nan = True
            continue
        numbers += 1
        largest = max(largest, norm)
        smallest = min(smallest, norm)
    if numbers == 0 or not smallest > 0.0:
        return np.inf
    return np.nan if nan else largest / smallest


@njit(cache=True)
def condition_numbers(J: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """2-norm condition numbers of the planar Jacobian blocks ``J`` (2, 3, 3) (inf if singular)."""
    out = np.empty(2)
    u = np.empty((3, 3))
    for i in range(2):
        out[i] = _condition_number3(J[i], u)
    return out


@njit(cache=True)
def frame_condition_numbers(
    J1_full: np.ndarray, J2_full: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """:func:`condition_numbers` of the planar blocks of two 6x6 frame Jacobians.

    Args:
        J1_full: 6x6 ``LOCAL_WORLD_ALIGNED`` frame Jacobian of end effector 1 (all joints).
        J2_full: Same for end effector 2.
    """
    J = np.empty((2, 3, 3))
    for j in range(3):
        J[0, 0, j] = J1_full[0, j]
        J[0, 1, j] = J1_full[1, j]
        J[0, 2, j] = J1_full[5, j]
        J[1, 0, j] = J2_full[0, 3 + j]
        J[1, 1, j] = J2_full[1, 3 + j]
        J[1, 2, j] = J2_full[5, 3 + j]
    return condition_numbers(J)


@njit(cache=True)
def closure_errors(
    oMf1: np.ndarray,
    oMf2: np.ndarray,
    x_o: np.ndarray,
    grasp_offsets: np.ndarray,
    grasp_angles: np.ndarray,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Loop-closure errors between the end effectors and the grasp poses.

    Args:
        oMf1: 4x4 homogeneous placement of end effector 1 (Pinocchio forward kinematics).
        oMf2: Same for end effector 2.
        x_o: Object pose (3,) [m, m, rad].
        grasp_offsets: (2, 2) grasp points ``r_i`` in the object frame [m].
        grasp_angles: (2,) end-effector orientations ``psi_i`` relative to the object [rad].

    Returns:
        ``(max_i |p_ei - p_gi|, phi_e1 - phi_g1, phi_e2 - phi_g2)`` [m, rad, rad], the
        angles not yet wrapped.
    """
    x, y, phi = x_o[0], x_o[1], x_o[2]
    c, s = np.cos(phi), np.sin(phi)
    distance = 0.0
    angles = np.empty(2)
    for i in range(2):
        T = oMf1 if i == 0 else oMf2
        rx, ry = grasp_offsets[i, 0], grasp_offsets[i, 1]
        dx = T[0, 3] - (x + c * rx - s * ry)
        dy = T[1, 3] - (y + s * rx + c * ry)
        angles[i] = np.arctan2(T[1, 0], T[0, 0]) - phi - grasp_angles[i]
        distance = max(distance, np.hypot(dx, dy))
    return distance, angles[0], angles[1]


@njit(cache=True)
def task_space_voltages_from_jacobians(
    J: np.ndarray, phi: float, grasp_offsets: np.ndarray, u: np.ndarray, F_Ic: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """The voltage map (17) from planar Jacobian blocks ``J`` (2, 3, 3).

    ``v = J_e^T F_Ic + J_e^T pinv(J_o^T) u`` (6,) [V], with the grasp matrix at object
    orientation ``phi`` [rad] and grasp offsets ``r_i`` (2, 2) [m].
    """
    rho = _grasp_points(phi, grasp_offsets)
    w = np.empty(3)
    _matvec3(_grasp_gram_inverse(rho), u, w)
    v = np.empty(6)
    for i in range(2):
        rx, ry = rho[i, 0], rho[i, 1]
        f0 = w[0] - ry * w[2] + F_Ic[3 * i]
        f1 = w[1] + rx * w[2] + F_Ic[3 * i + 1]
        f5 = w[2] + F_Ic[3 * i + 2]
        for j in range(3):
            v[3 * i + j] = J[i, 0, j] * f0 + J[i, 1, j] * f1 + J[i, 2, j] * f5
    return v


#: Largest deviation from a revolute joint about the world z axis that
#: :func:`is_planar_z_chain` accepts (its Jacobian column's z-linear, x- and y-angular rows,
#: and ``1 - |z-angular|``).
PLANAR_Z_TOLERANCE = 1e-12


@njit(cache=True)
def planar_chain_bias_into(
    J1_full: np.ndarray, J2_full: np.ndarray, qd: np.ndarray, bias: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Both end effectors' classical accelerations at ``qdd = 0``, in closed form, in place.

    For a chain of revolute joints about the world z axis (the planar cells' arms), the drift
    ``Jdot qd`` of the end point is centripetal only: with ``d_k = p_e - p_k`` the lever of
    joint ``k`` (read from its Jacobian column, ``v_k = s_k z x d_k``, ``s_k = +-1`` the axis'
    sign) and ``Omega_k = sum_{m <= k} s_m qd_m`` the rate of the link after it,
    ``a = -sum_k Omega_k^2 (d_k - d_{k+1})`` (``d_4 = 0``); the angular drift is zero (parallel
    axes). The same numbers as Pinocchio's ``getFrameClassicalAcceleration`` after
    ``forwardKinematics(q, qd, 0)`` (a test checks it to roundoff on every shipped planar cell),
    without those three calls.

    Args:
        J1_full: 6x6 ``LOCAL_WORLD_ALIGNED`` frame Jacobian of end effector 1 (all joints).
        J2_full: Same for end effector 2.
        qd: Joint rates (6,) [rad/s].
        bias: Output (2, 6): each end effector's classical acceleration
            ``[linear (3) [m/s^2], angular (3) [rad/s^2]]``, world axes.
    """
    for i in range(2):
        Jf = J1_full if i == 0 else J2_full
        rate_sq_before = 0.0
        rate = 0.0
        ax = 0.0
        ay = 0.0
        for k in range(3):
            col = 3 * i + k
            sign = Jf[5, col]
            rate += sign * qd[col]
            rate_sq = rate * rate
            # -sum_k Omega_k^2 (d_k - d_{k+1}) = -sum_k (Omega_k^2 - Omega_{k-1}^2) d_k
            weight = rate_sq - rate_sq_before
            ax -= weight * (sign * Jf[1, col])  # d_x = s v_y
            ay -= weight * (-sign * Jf[0, col])  # d_y = -s v_x
            rate_sq_before = rate_sq
        bias[i, 0] = ax
        bias[i, 1] = ay
        for r in range(2, 6):
            bias[i, r] = 0.0


def is_planar_z_chain(J1_full: np.ndarray, J2_full: np.ndarray) -> bool:
    """Each arm's three joints are revolute about +-z at this configuration (see above).

    Parallel revolute axes stay parallel in every configuration, so one check at any ``q``
    decides whether :func:`planar_chain_bias_into` applies to a cell.
    """
    for i, Jf in enumerate((J1_full, J2_full)):
        cols = Jf[:, 3 * i : 3 * i + 3]
        if np.abs(cols[2:5]).max() > PLANAR_Z_TOLERANCE:
            return False
        if np.abs(np.abs(cols[5]) - 1.0).max() > PLANAR_Z_TOLERANCE:
            return False
    return True


# ---------------------------------------------------------------------- packed hot path
# Numba unboxes every array argument of a call (about 80 ns each); the hot path passes the
# velocity-level outputs and the mechanics outputs as one flat block each, whose named
# views the caller made once (:class:`VelocityBuffers`, ``plant._MechanicsBuffers``).

#: Layout of the velocity block: J (2, 3, 3), J_inv (2, 3, 3), A (2, 3, 3), qd (6,), rho (2, 2).
VELOCITY_BLOCK = 64


class VelocityBuffers(NamedTuple):
    """Outputs of :func:`closed_chain_velocity_into` as views of one block (reused)."""

    block: np.ndarray  # (VELOCITY_BLOCK,)
    J: np.ndarray  # (2, 3, 3) planar Jacobian blocks
    J_inv: np.ndarray  # (2, 3, 3) their inverses
    A: np.ndarray  # (2, 3, 3) blocks of J_e^-1 J_o
    qd: np.ndarray  # (6,) joint rates [rad/s]
    rho: np.ndarray  # (2, 2) grasp points [m]


def velocity_buffers() -> VelocityBuffers:
    """A zeroed velocity block and its named views."""
    block = np.zeros(VELOCITY_BLOCK)
    return VelocityBuffers(
        block,
        block[0:18].reshape(2, 3, 3),
        block[18:36].reshape(2, 3, 3),
        block[36:54].reshape(2, 3, 3),
        block[54:60],
        block[60:64].reshape(2, 2),
    )


@njit(cache=True)
def closed_chain_velocity_block(
    J1_full: np.ndarray,
    J2_full: np.ndarray,
    state: np.ndarray,
    grasp_offsets: np.ndarray,
    block: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`closed_chain_velocity_into` writing into a velocity block (see VELOCITY_BLOCK).

    ``state`` starts with the object pose and twist (the plant state ``y`` will do): the
    orientation is ``state[2]``, the twist ``state[3:6]``.
    """
    return closed_chain_velocity_into(
        J1_full, J2_full, state[2], grasp_offsets, state[3:6], block[0:18].reshape(2, 3, 3),
        block[18:36].reshape(2, 3, 3), block[36:54].reshape(2, 3, 3), block[54:60],
        block[60:64].reshape(2, 2),
    )  # fmt: skip


@njit(cache=True)
def closed_chain_velocity_bias_block(
    J1_full: np.ndarray,
    J2_full: np.ndarray,
    state: np.ndarray,
    grasp_offsets: np.ndarray,
    block: np.ndarray,
    bias: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`closed_chain_velocity_block`, then :func:`planar_chain_bias_into` at its ``qd``.

    One compiled call for the velocity level and both end effectors' drifts (``bias`` (2, 6));
    for chains :func:`is_planar_z_chain` accepts. ``bias`` is not written when an arm is
    singular (the returned arm, as :func:`closed_chain_velocity_into`).
    """
    singular = closed_chain_velocity_block(J1_full, J2_full, state, grasp_offsets, block)
    if singular == 0:
        planar_chain_bias_into(J1_full, J2_full, block[54:60], bias)
    return singular
