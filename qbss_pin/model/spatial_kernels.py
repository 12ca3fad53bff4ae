"""Compiled kernels of the spatial cell's hot path: warm-started closed-chain IK and dynamics.

The spatial plant evaluates, at every right-hand side, the closed-chain IK with the
self-motion joints held (:meth:`~qbss_pin.model.spatial_cell.SpatialCell.ik_at_self_motion`),
the joint rates ``J_e qd = J_o V`` and the forward dynamics of
:mod:`~qbss_pin.model.spatial_cell`. In Python that is about a hundred NumPy and Pinocchio
calls on 6x6 and 12x12 blocks. These kernels do it in one call, :func:`spatial_mechanics`
(:mod:`~qbss_pin.model.spatial_fast_path` drives them), made of:

- :func:`spatial_joint_state`: the object pose from the state's quaternion, the serial
  chains' forward kinematics and ``LOCAL_WORLD_ALIGNED`` frame Jacobians (from the joint
  placements and axes of the cell's Pinocchio model), Newton iterations on the frame error
  ``log6(oMf^-1 oMd)`` of :mod:`~qbss_pin.model.spatial_ik` from the warm start (same
  tolerance), the joint rates, and the frames' classical acceleration at ``qdd = 0``
  (``Jdot_e qd``). It gives up (a status, not an answer) whenever the Python path could
  behave differently: no convergence in :data:`FAST_ITERATIONS`, a step beyond ``max_step``
  or out of the joint limits, a Jacobian whose condition number may exceed the singular
  threshold. The caller then runs the Python path, which gives the same answer or raises the
  same error.
- :func:`arm_inertia_and_bias`: each arm's joint-space inertia and ``C qd + G`` (what
  Pinocchio's ``crba`` and ``nonLinearEffects`` give; tested against them), from the same
  kinematics and the bodies' inertias.
- :func:`spatial_chain_dynamics`: the forward dynamics of the module docstring of
  :mod:`~qbss_pin.model.spatial_cell` for six task axes, with Cholesky factors per arm
  (``Mbar`` is block diagonal, ``Lambda_e^-1 = J_e Mbar^-1 J_e^T`` symmetric positive
  definite) in place of inverses, and the internal part of the grasp wrenches.
- :func:`spatial_state_rate`: the plant's state derivative ``[pdot, quaternion rate, Vdot,
  sd, sdd, dI/dt]`` from those outputs.

Layout of the joint-state block (:data:`JOINT_STATE_BLOCK` entries, one flat array):
``J`` (2, 6, 7) the arms' frame Jacobians (world axes, an arm's columns first, zero padded),
``Jdot qd`` (2, 6), the object rotation ``R`` (3, 3) and position (3,), its unit quaternion
``(x, y, z, w)`` with ``w >= 0`` (4,), the grasp points ``rho_i`` (2, 3) [m]. Layout of the
dynamics block: ``Vdot`` (6), ``F`` (12), ``F_I`` (12), ``qdd`` (n).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Newton iterations the warm-started IK may take before it leaves the pose to the Python path.
FAST_ITERATIONS = 8
#: Offsets in the joint-state block.
J_AT, JDQD_AT, R_AT, P_AT, QUAT_AT, RHO_AT = 0, 84, 96, 105, 108, 112
JOINT_STATE_BLOCK = 118
#: Offsets in the dynamics block (``qdd`` from ``QDD_AT``).
VDOT_AT, F_AT, F_I_AT, QDD_AT = 0, 6, 18, 30
#: Statuses: done, or why the Python path must take the state.
OK, BAD_POSE, IK_NOT_FAST, SINGULAR, NOT_DEFINITE = 0, 1, 2, 3, 4
#: Entries of the int layout: arm sizes, self-motion joints (-1: none), state offsets.
N1, N2, FIXED1, FIXED2, TWIST_AT, S_AT, SD_AT, I_AT = 0, 1, 2, 3, 4, 5, 6, 7
#: Entries of the float parameters: IK tolerance [m, rad], max step [rad], singular
#: condition number, object mass [kg], gravity [m/s^2], object inertia (9) [kg m^2].
TOL, MAX_STEP, SINGULAR_COND, MASS, GRAVITY, INERTIA = 0, 1, 2, 3, 4, 5
PARAMETERS = 14


@njit(cache=True)
def _cross(
    a0: float, a1: float, a2: float, b0: float, b1: float, b2: float
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """``a x b`` of two 3-vectors given by components."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def _lu_factor(a: np.ndarray, n: int, piv: np.ndarray) -> bool:  # pragma: no cover
    """LU with partial pivoting of ``a[:n, :n]`` in place; False on a zero pivot."""
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        piv[k] = p
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                a[k, j], a[p, j] = a[p, j], a[k, j]
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            a[i, k] *= inv
            f = a[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
    return True


@njit(cache=True)
def _lu_solve(lu: np.ndarray, n: int, piv: np.ndarray, b: np.ndarray) -> None:  # pragma: no cover
    """Solve ``A x = b`` in place from :func:`_lu_factor`'s factors."""
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= lu[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= lu[i, j] * b[j]
        b[i] = s / lu[i, i]


@njit(cache=True)
def _one_norm_condition(a: np.ndarray, n: int, lu: np.ndarray, piv: np.ndarray) -> float:
    """``|a|_1 |a^-1|_1`` of ``a[:n, :n]`` (inf when singular); ``lu`` holds its LU after.

    ``cond_2 <= n cond_1``, so ``n`` times this bounds the 2-norm condition number that the
    Python path tests (``numpy.linalg.cond``).
    """  # pragma: no cover - compiled
    norm = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += abs(a[i, j])
            lu[i, j] = a[i, j]
        norm = max(norm, s)
    if not _lu_factor(lu, n, piv):
        return math.inf
    e = np.empty(n)
    inv_norm = 0.0
    for j in range(n):
        for i in range(n):
            e[i] = 0.0
        e[j] = 1.0
        _lu_solve(lu, n, piv, e)
        s = 0.0
        for i in range(n):
            s += abs(e[i])
        inv_norm = max(inv_norm, s)
    return norm * inv_norm


@njit(cache=True)
def _cholesky(a: np.ndarray, n: int) -> bool:  # pragma: no cover - compiled
    """Lower Cholesky factor of the symmetric ``a[:n, :n]`` in place; False if not definite."""
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / d
    return True


@njit(cache=True)
def _cholesky_solve(l_: np.ndarray, n: int, b: np.ndarray) -> None:  # pragma: no cover
    """Solve ``L L^T x = b`` in place."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= l_[i, k] * b[k]
        b[i] = s / l_[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= l_[k, i] * b[k]
        b[i] = s / l_[i, i]


@njit(cache=True)
def _log6(R: np.ndarray, p: np.ndarray, out: np.ndarray) -> bool:  # pragma: no cover
    """``log6`` (6,) ``[v; w]`` of the placement ``(R, p)``, as Pinocchio's; False past 3 rad."""
    vx = 0.5 * (R[2, 1] - R[1, 2])
    vy = 0.5 * (R[0, 2] - R[2, 0])
    vz = 0.5 * (R[1, 0] - R[0, 1])
    s = math.sqrt(vx * vx + vy * vy + vz * vz)  # sin(theta)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)  # cos(theta)
    theta = math.atan2(s, c)
    if theta > 3.0:
        return False
    scale = theta / s if s > 1e-300 else 1.0
    wx, wy, wz = vx * scale, vy * scale, vz * scale
    t2 = theta * theta
    if theta < 1e-4:
        alpha = 1.0 - t2 / 12.0 - t2 * t2 / 720.0
        beta = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    else:
        st, ct = math.sin(theta), math.cos(theta)
        alpha = theta * st / (2.0 * (1.0 - ct))
        beta = 1.0 / t2 - st / (2.0 * theta * (1.0 - ct))
    cx, cy, cz = _cross(wx, wy, wz, p[0], p[1], p[2])
    wp = wx * p[0] + wy * p[1] + wz * p[2]
    out[0] = alpha * p[0] - 0.5 * cx + beta * wp * wx
    out[1] = alpha * p[1] - 0.5 * cy + beta * wp * wy
    out[2] = alpha * p[2] - 0.5 * cz + beta * wp * wz
    out[3], out[4], out[5] = wx, wy, wz
    return True


@njit(cache=True)
def chain_kinematics(
    q: np.ndarray,
    start: int,
    n: int,
    chain: np.ndarray,
    frame: np.ndarray,
    R_f: np.ndarray,
    p_f: np.ndarray,
    axes: np.ndarray,
    origins: np.ndarray,
    J: np.ndarray,
    rotations: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Forward kinematics and the ``LOCAL_WORLD_ALIGNED`` frame Jacobian of one serial arm.

    Args:
        q: All joint angles (n_total,) [rad]; the arm's are ``q[start:start + n]``.
        start: The arm's first joint in ``q``.
        n: Its joint count.
        chain: Per joint of the cell (n_total, 15): the joint's placement in its parent's
            frame (rotation row-major (9), translation (3) [m]) and its axis (3); the arm's
            first joint's parent is the world.
        frame: The end-effector frame's placement in the last joint's frame (12,).
        R_f: Out: the frame's rotation (3, 3), world axes.
        p_f: Out: its position (3,) [m].
        axes: Out: the joints' axes in world axes (n, 3).
        origins: Out: the joints' origins (n, 3) [m].
        J: Out: the frame Jacobian (6, n) [m/rad, 1]: ``[a_j x (p_f - p_j); a_j]``.
        rotations: Out: the joints' (bodies') rotations (n, 3, 3), world axes.
    """
    Rw = np.eye(3)
    pw = np.zeros(3)
    Rn = np.empty((3, 3))
    Rot = np.empty((3, 3))
    for j in range(n):
        row = chain[start + j]
        # joint frame = world_M_parent * parent_M_joint
        for r in range(3):
            pn = pw[r]
            for c in range(3):
                pn += Rw[r, c] * row[9 + c]
            origins[j, r] = pn
        for r in range(3):
            for c in range(3):
                Rn[r, c] = Rw[r, 0] * row[c] + Rw[r, 1] * row[3 + c] + Rw[r, 2] * row[6 + c]
        ax, ay, az = row[12], row[13], row[14]
        for r in range(3):
            axes[j, r] = Rn[r, 0] * ax + Rn[r, 1] * ay + Rn[r, 2] * az
        angle = q[start + j]
        cs, sn = math.cos(angle), math.sin(angle)
        v = 1.0 - cs
        Rot[0, 0] = cs + v * ax * ax
        Rot[0, 1] = v * ax * ay - sn * az
        Rot[0, 2] = v * ax * az + sn * ay
        Rot[1, 0] = v * ay * ax + sn * az
        Rot[1, 1] = cs + v * ay * ay
        Rot[1, 2] = v * ay * az - sn * ax
        Rot[2, 0] = v * az * ax - sn * ay
        Rot[2, 1] = v * az * ay + sn * ax
        Rot[2, 2] = cs + v * az * az
        for r in range(3):
            pw[r] = origins[j, r]
            for c in range(3):
                Rw[r, c] = Rn[r, 0] * Rot[0, c] + Rn[r, 1] * Rot[1, c] + Rn[r, 2] * Rot[2, c]
                rotations[j, r, c] = Rw[r, c]
    for r in range(3):
        pn = pw[r]
        for c in range(3):
            pn += Rw[r, c] * frame[9 + c]
            R_f[r, c] = Rw[r, 0] * frame[c] + Rw[r, 1] * frame[3 + c] + Rw[r, 2] * frame[6 + c]
        p_f[r] = pn
    for j in range(n):
        a0, a1, a2 = axes[j, 0], axes[j, 1], axes[j, 2]
        l0, l1, l2 = _cross(a0, a1, a2, p_f[0] - origins[j, 0], p_f[1] - origins[j, 1],
                            p_f[2] - origins[j, 2])  # fmt: skip
        J[0, j], J[1, j], J[2, j] = l0, l1, l2
        J[3, j], J[4, j], J[5, j] = a0, a1, a2


@njit(cache=True)
def _classical_drift(
    qd: np.ndarray, start: int, n: int, p_f: np.ndarray, axes: np.ndarray,
    origins: np.ndarray, out: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """``Jdot qd`` (6,): the frame origin's classical acceleration and the angular one, qdd = 0.

    With ``w_j = sum_{i <= j} a_i qd_i`` and ``v(x) = sum_i a_i x (x - p_i) qd_i`` (the
    velocity of a point ``x`` of the last body carried by joints before it)::

        a_f = sum_i [(w_{i-1} x a_i) x (p_f - p_i) + a_i x (v_f - v_{p_i})] qd_i
        alpha_f = sum_i (w_{i-1} x a_i) qd_i
    """
    # the frame's velocity
    vf0 = vf1 = vf2 = 0.0
    for i in range(n):
        c0, c1, c2 = _cross(axes[i, 0], axes[i, 1], axes[i, 2], p_f[0] - origins[i, 0],
                            p_f[1] - origins[i, 1], p_f[2] - origins[i, 2])  # fmt: skip
        r = qd[start + i]
        vf0 += c0 * r
        vf1 += c1 * r
        vf2 += c2 * r
    w0 = w1 = w2 = 0.0  # w_{i-1}
    acc = np.zeros(6)
    for i in range(n):
        r = qd[start + i]
        a0, a1, a2 = axes[i, 0], axes[i, 1], axes[i, 2]
        # velocity of joint i's origin (on body i-1)
        vp0 = vp1 = vp2 = 0.0
        for l in range(i):
            c0, c1, c2 = _cross(axes[l, 0], axes[l, 1], axes[l, 2],
                                origins[i, 0] - origins[l, 0], origins[i, 1] - origins[l, 1],
                                origins[i, 2] - origins[l, 2])  # fmt: skip
            rl = qd[start + l]
            vp0 += c0 * rl
            vp1 += c1 * rl
            vp2 += c2 * rl
        d0, d1, d2 = _cross(w0, w1, w2, a0, a1, a2)  # the axis' rate
        e0, e1, e2 = _cross(d0, d1, d2, p_f[0] - origins[i, 0], p_f[1] - origins[i, 1],
                            p_f[2] - origins[i, 2])  # fmt: skip
        g0, g1, g2 = _cross(a0, a1, a2, vf0 - vp0, vf1 - vp1, vf2 - vp2)
        acc[0] += (e0 + g0) * r
        acc[1] += (e1 + g1) * r
        acc[2] += (e2 + g2) * r
        acc[3] += d0 * r
        acc[4] += d1 * r
        acc[5] += d2 * r
        w0 += a0 * r
        w1 += a1 * r
        w2 += a2 * r
    for k in range(6):
        out[k] = acc[k]


@njit(cache=True)
def _quaternion_rotation(y: np.ndarray, work: np.ndarray) -> bool:  # pragma: no cover
    """The pose of ``y[:7]`` into the block: ``R``, ``p``, the unit quaternion (``w >= 0``)."""
    norm2 = 0.0
    for k in range(7):
        if not math.isfinite(y[k]):
            return False
    for k in range(3, 7):
        norm2 += y[k] * y[k]
    norm = math.sqrt(norm2)
    if norm < 1e-12:
        return False
    x, yy, z, w = y[3] / norm, y[4] / norm, y[5] / norm, y[6] / norm
    R = work[R_AT : R_AT + 9]
    R[0] = 1.0 - 2.0 * (yy * yy + z * z)
    R[1] = 2.0 * (x * yy - z * w)
    R[2] = 2.0 * (x * z + yy * w)
    R[3] = 2.0 * (x * yy + z * w)
    R[4] = 1.0 - 2.0 * (x * x + z * z)
    R[5] = 2.0 * (yy * z - x * w)
    R[6] = 2.0 * (x * z - yy * w)
    R[7] = 2.0 * (yy * z + x * w)
    R[8] = 1.0 - 2.0 * (x * x + yy * yy)
    for k in range(3):
        work[P_AT + k] = y[k]
    sign = -1.0 if w < 0.0 else 1.0
    work[QUAT_AT], work[QUAT_AT + 1] = sign * x, sign * yy
    work[QUAT_AT + 2], work[QUAT_AT + 3] = sign * z, sign * w
    return True


@njit(cache=True)
def _joint_state_into(
    y: np.ndarray,
    seed: np.ndarray,
    chain: np.ndarray,
    frames: np.ndarray,
    grasps: np.ndarray,
    limits: np.ndarray,
    layout: np.ndarray,
    parameters: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    work: np.ndarray,
    axes_of: np.ndarray,
    origins_of: np.ndarray,
    rotations_of: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`spatial_joint_state` (its arguments and status), and each arm's kinematics.

    The extra outputs are :func:`chain_kinematics`'s of the IK's last iteration, at the
    returned ``q`` (the dynamics of :func:`spatial_mechanics` reuse them): for arm ``i``,
    ``axes_of[i]`` and ``origins_of[i]`` (7, 3) [1, m] and ``rotations_of[i]`` (7, 3, 3).
    """
    if not _quaternion_rotation(y, work):
        return BAD_POSE
    tol, max_step, singular = parameters[TOL], parameters[MAX_STEP], parameters[SINGULAR_COND]
    Ro = work[R_AT : R_AT + 9].reshape((3, 3))
    po = work[P_AT : P_AT + 3]
    n1 = layout[N1]
    sizes = (layout[N1], layout[N2])
    fixed_of = (layout[FIXED1], layout[FIXED2])
    tw = layout[TWIST_AT]
    V = y[tw : tw + 6]
    R_d = np.empty((3, 3))
    p_d = np.empty(3)
    R_f = np.empty((3, 3))
    p_f = np.empty(3)
    R_e = np.empty((3, 3))
    p_e = np.empty(3)
    J = np.empty((6, 7))
    A = np.empty((6, 6))
    lu = np.empty((6, 6))
    piv = np.empty(6, dtype=np.int64)
    err = np.empty(6)
    step = np.empty(6)
    free = np.empty(6, dtype=np.int64)
    k_self = 0
    for arm in range(2):
        start = 0 if arm == 0 else n1
        n = sizes[arm]
        fixed = fixed_of[arm]
        axes, origins, rotations = axes_of[arm], origins_of[arm], rotations_of[arm]
        nf = 0
        for j in range(n):
            if j != fixed:
                free[nf] = j
                nf += 1
        if nf != 6:
            return IK_NOT_FAST
        # the target: world_M_object object_M_grasp
        g = grasps[arm]
        for r in range(3):
            t = po[r]
            for c in range(3):
                t += Ro[r, c] * g[9 + c]
                R_d[r, c] = Ro[r, 0] * g[c] + Ro[r, 1] * g[3 + c] + Ro[r, 2] * g[6 + c]
            p_d[r] = t
        for j in range(n):  # the seed clipped to the limits (arm_ik), the held joint at s
            value = seed[start + j]
            if j == fixed:
                value = y[layout[S_AT] + k_self]
            q[start + j] = min(max(value, limits[0, start + j]), limits[1, start + j])
        converged = False
        for _ in range(FAST_ITERATIONS):
            chain_kinematics(q, start, n, chain, frames[arm], R_f, p_f, axes, origins, J,
                             rotations)  # fmt: skip
            # iMd = oMf^-1 oMd
            for r in range(3):
                t = 0.0
                for c in range(3):
                    t += R_f[c, r] * (p_d[c] - p_f[c])
                    R_e[r, c] = (R_f[0, r] * R_d[0, c] + R_f[1, r] * R_d[1, c]
                                 + R_f[2, r] * R_d[2, c])  # fmt: skip
                p_e[r] = t
            if not _log6(R_e, p_e, err):
                return IK_NOT_FAST
            error_norm = 0.0
            for k in range(6):
                error_norm += err[k] * err[k]
            error_norm = math.sqrt(error_norm)
            # the local Jacobian of the free joints: R_f^T rows
            for c in range(6):
                col = free[c]
                for r in range(3):
                    A[r, c] = R_f[0, r] * J[0, col] + R_f[1, r] * J[1, col] + R_f[2, r] * J[2, col]
                    A[3 + r, c] = (R_f[0, r] * J[3, col] + R_f[1, r] * J[4, col]
                                   + R_f[2, r] * J[5, col])  # fmt: skip
                for r in range(6):
                    lu[r, c] = A[r, c]
            if not _lu_factor(lu, 6, piv):
                return SINGULAR
            for k in range(6):
                step[k] = err[k]
            _lu_solve(lu, 6, piv, step)
            norm = 0.0
            for k in range(6):
                norm += step[k] * step[k]
            norm = math.sqrt(norm)
            if error_norm < tol and norm < tol:
                converged = True
                break
            if not norm <= max_step:
                return IK_NOT_FAST
            for c in range(6):
                j = start + free[c]
                value = q[j] + step[c]
                if value < limits[0, j] or value > limits[1, j]:
                    return IK_NOT_FAST
                q[j] = value
        if not converged:
            return IK_NOT_FAST
        # J at q: the block; the rates J_i[:, free] qd_free = (J_o V)_i - J_i[:, s] sd_i
        Jw = work[J_AT + arm * 42 : J_AT + (arm + 1) * 42].reshape((6, 7))
        for r in range(6):
            for c in range(7):
                Jw[r, c] = J[r, c] if c < n else 0.0
        rx = Ro[0, 0] * grasps[arm, 9] + Ro[0, 1] * grasps[arm, 10] + Ro[0, 2] * grasps[arm, 11]
        ry = Ro[1, 0] * grasps[arm, 9] + Ro[1, 1] * grasps[arm, 10] + Ro[1, 2] * grasps[arm, 11]
        rz = Ro[2, 0] * grasps[arm, 9] + Ro[2, 1] * grasps[arm, 10] + Ro[2, 2] * grasps[arm, 11]
        work[RHO_AT + 3 * arm], work[RHO_AT + 3 * arm + 1], work[RHO_AT + 3 * arm + 2] = rx, ry, rz
        c0, c1, c2 = _cross(V[3], V[4], V[5], rx, ry, rz)
        rhs = np.empty(6)
        rhs[0], rhs[1], rhs[2] = V[0] + c0, V[1] + c1, V[2] + c2
        rhs[3], rhs[4], rhs[5] = V[3], V[4], V[5]
        if fixed >= 0:
            sd = y[layout[SD_AT] + k_self]
            qd[start + fixed] = sd
            for r in range(6):
                rhs[r] -= J[r, fixed] * sd
            k_self += 1
        for c in range(6):
            for r in range(6):
                A[r, c] = J[r, free[c]]
        if 6.0 * _one_norm_condition(A, 6, lu, piv) > singular:
            return SINGULAR
        _lu_solve(lu, 6, piv, rhs)
        for c in range(6):
            qd[start + free[c]] = rhs[c]
        if fixed >= 0:  # the full S J (6 x 7) of a redundant arm: cond(J)^2 = cond(J J^T)
            for r in range(6):
                for c in range(6):
                    s = 0.0
                    for m in range(n):
                        s += J[r, m] * J[c, m]
                    A[r, c] = s
            if 6.0 * _one_norm_condition(A, 6, lu, piv) > singular * singular:
                return SINGULAR
        _classical_drift(qd, start, n, p_f, axes, origins,
                         work[JDQD_AT + 6 * arm : JDQD_AT + 6 * arm + 6])  # fmt: skip
    return OK


@njit(cache=True)
def spatial_joint_state(
    y: np.ndarray,
    seed: np.ndarray,
    chain: np.ndarray,
    frames: np.ndarray,
    grasps: np.ndarray,
    limits: np.ndarray,
    layout: np.ndarray,
    parameters: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    work: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """The joint angles and rates of a spatial plant state, warm-started (module docstring).

    Args:
        y: The plant state ``[p, quaternion, V, s, sd, I]``.
        seed: The IK's warm start (n,) [rad] (the last solution, or the arms' homes).
        chain: Joint placements and axes (n, 15) (:func:`chain_kinematics`).
        frames: The two end-effector frames' placements in their last joints (2, 12).
        grasps: ``object_M_grasp_i`` (2, 12): rotation row-major, translation [m].
        limits: Lower and upper joint limits (2, n) [rad].
        layout: Ints (:data:`N1` ...): arm sizes, self-motion joints, offsets in ``y``.
        parameters: Floats (:data:`TOL` ...).
        q: Out: joint angles (n,) [rad] that hold the object at the pose.
        qd: Out: joint rates (n,) [rad/s].
        work: Out: the joint-state block (:data:`JOINT_STATE_BLOCK`).

    Returns:
        :data:`OK`, or why the Python path must take this state (:data:`BAD_POSE`,
        :data:`IK_NOT_FAST`, :data:`SINGULAR`).
    """
    return _joint_state_into(y, seed, chain, frames, grasps, limits, layout, parameters, q, qd,
                             work, np.empty((2, 7, 3)), np.empty((2, 7, 3)),
                             np.empty((2, 7, 3, 3)))  # fmt: skip


@njit(cache=True)
def arm_inertia_and_bias(
    qd: np.ndarray,
    start: int,
    n: int,
    axes: np.ndarray,
    origins: np.ndarray,
    rotations: np.ndarray,
    inertias: np.ndarray,
    gravity: float,
    M: np.ndarray,
    nle: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """One arm's joint-space inertia and ``C qd + G`` (Pinocchio's ``crba``, ``nonLinearEffects``).

    Newton-Euler through the bodies' Jacobians (the chain's own dynamics, as Lagrange's
    equations give them): with body ``b``'s centre of mass ``x_b``, its Jacobian columns
    ``[a_i x (x_b - p_i); a_i]`` (``i <= b``), world inertia ``I_w = R_b I_c R_b^T`` and its
    accelerations at ``qdd = 0`` (``a_b``, ``alpha_b``; :func:`_classical_drift`'s sums)::

        M = sum_b m_b Jv_b^T Jv_b + Jw_b^T I_w Jw_b (+ the armature)
        C qd + G = sum_b Jv_b^T m_b (a_b - g) + Jw_b^T (I_w alpha_b + w_b x I_w w_b)

    Args:
        qd: Joint rates (n_total,) [rad/s].
        start: The arm's first joint in ``q``.
        n: Its joint count.
        axes: Joint axes (n, 3), world axes (:func:`chain_kinematics`).
        origins: Joint origins (n, 3) [m].
        rotations: Body rotations (n, 3, 3).
        inertias: Per joint of the cell (n_total, 14): mass [kg], centre of mass in the
            joint frame (3) [m], inertia about it in the joint frame row-major (9) [kg m^2],
            armature [kg m^2].
        gravity: ``g`` [m/s^2] along world ``-z``.
        M: Out: the arm's block (n, n) [kg m^2].
        nle: Out: its ``C qd + G`` (n,) [N m].
    """
    wprev = np.zeros((n, 3))  # w_{i-1}, the angular velocity before joint i
    vp = np.zeros((n, 3))  # the velocity of joint i's origin
    w0 = w1 = w2 = 0.0
    for i in range(n):
        wprev[i, 0], wprev[i, 1], wprev[i, 2] = w0, w1, w2
        r = qd[start + i]
        w0 += axes[i, 0] * r
        w1 += axes[i, 1] * r
        w2 += axes[i, 2] * r
        for l in range(i):
            c0, c1, c2 = _cross(axes[l, 0], axes[l, 1], axes[l, 2],
                                origins[i, 0] - origins[l, 0], origins[i, 1] - origins[l, 1],
                                origins[i, 2] - origins[l, 2])  # fmt: skip
            rl = qd[start + l]
            vp[i, 0] += c0 * rl
            vp[i, 1] += c1 * rl
            vp[i, 2] += c2 * rl
    for i in range(n):
        nle[i] = 0.0
        for k in range(n):
            M[i, k] = 0.0
        M[i, i] = inertias[start + i, 13]
    Jv = np.empty((n, 3))
    Iw = np.empty((3, 3))
    for b in range(n):
        row = inertias[start + b]
        m = row[0]
        Rb = rotations[b]
        x = np.empty(3)
        for r in range(3):
            x[r] = origins[b, r] + Rb[r, 0] * row[1] + Rb[r, 1] * row[2] + Rb[r, 2] * row[3]
        for r in range(3):
            for c in range(3):
                s = 0.0
                for a in range(3):
                    for d in range(3):
                        s += Rb[r, a] * row[4 + 3 * a + d] * Rb[c, d]
                Iw[r, c] = s
        vx0 = vx1 = vx2 = 0.0
        ob0 = ob1 = ob2 = 0.0
        for i in range(b + 1):
            c0, c1, c2 = _cross(axes[i, 0], axes[i, 1], axes[i, 2], x[0] - origins[i, 0],
                                x[1] - origins[i, 1], x[2] - origins[i, 2])  # fmt: skip
            Jv[i, 0], Jv[i, 1], Jv[i, 2] = c0, c1, c2
            r = qd[start + i]
            vx0 += c0 * r
            vx1 += c1 * r
            vx2 += c2 * r
            ob0 += axes[i, 0] * r
            ob1 += axes[i, 1] * r
            ob2 += axes[i, 2] * r
        ax0 = ax1 = ax2 = 0.0  # the centre of mass' acceleration at qdd = 0
        al0 = al1 = al2 = 0.0  # the body's angular acceleration at qdd = 0
        for i in range(b + 1):
            r = qd[start + i]
            a0, a1, a2 = axes[i, 0], axes[i, 1], axes[i, 2]
            d0, d1, d2 = _cross(wprev[i, 0], wprev[i, 1], wprev[i, 2], a0, a1, a2)
            e0, e1, e2 = _cross(d0, d1, d2, x[0] - origins[i, 0], x[1] - origins[i, 1],
                                x[2] - origins[i, 2])  # fmt: skip
            g0, g1, g2 = _cross(a0, a1, a2, vx0 - vp[i, 0], vx1 - vp[i, 1], vx2 - vp[i, 2])
            ax0 += (e0 + g0) * r
            ax1 += (e1 + g1) * r
            ax2 += (e2 + g2) * r
            al0 += d0 * r
            al1 += d1 * r
            al2 += d2 * r
        f0, f1, f2 = m * ax0, m * ax1, m * (ax2 + gravity)
        h0 = Iw[0, 0] * ob0 + Iw[0, 1] * ob1 + Iw[0, 2] * ob2
        h1 = Iw[1, 0] * ob0 + Iw[1, 1] * ob1 + Iw[1, 2] * ob2
        h2 = Iw[2, 0] * ob0 + Iw[2, 1] * ob1 + Iw[2, 2] * ob2
        k0, k1, k2 = _cross(ob0, ob1, ob2, h0, h1, h2)
        t0 = Iw[0, 0] * al0 + Iw[0, 1] * al1 + Iw[0, 2] * al2 + k0
        t1 = Iw[1, 0] * al0 + Iw[1, 1] * al1 + Iw[1, 2] * al2 + k1
        t2 = Iw[2, 0] * al0 + Iw[2, 1] * al1 + Iw[2, 2] * al2 + k2
        for i in range(b + 1):
            a0, a1, a2 = axes[i, 0], axes[i, 1], axes[i, 2]
            nle[i] += Jv[i, 0] * f0 + Jv[i, 1] * f1 + Jv[i, 2] * f2 + a0 * t0 + a1 * t1 + a2 * t2
            # I_w a_i
            u0 = Iw[0, 0] * a0 + Iw[0, 1] * a1 + Iw[0, 2] * a2
            u1 = Iw[1, 0] * a0 + Iw[1, 1] * a1 + Iw[1, 2] * a2
            u2 = Iw[2, 0] * a0 + Iw[2, 1] * a1 + Iw[2, 2] * a2
            for k in range(i + 1):
                value = m * (Jv[i, 0] * Jv[k, 0] + Jv[i, 1] * Jv[k, 1] + Jv[i, 2] * Jv[k, 2])
                value += axes[k, 0] * u0 + axes[k, 1] * u1 + axes[k, 2] * u2
                M[i, k] += value
                if k != i:
                    M[k, i] += value


@njit(cache=True)
def spatial_mechanics(
    y: np.ndarray,
    seed: np.ndarray,
    tau_net: np.ndarray,
    chain: np.ndarray,
    frames: np.ndarray,
    grasps: np.ndarray,
    limits: np.ndarray,
    inertias: np.ndarray,
    reflected: np.ndarray,
    layout: np.ndarray,
    parameters: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    work: np.ndarray,
    dynamics: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """The whole mechanics of a state in one call.

    :func:`spatial_joint_state`, the arms' ``M`` and ``C qd + G``
    (:func:`arm_inertia_and_bias`) and :func:`spatial_chain_dynamics`; the arguments are
    theirs.

    Returns:
        :data:`OK`, or the first kernel's status for the Python path.
    """
    axes_of, origins_of = np.empty((2, 7, 3)), np.empty((2, 7, 3))
    rotations_of = np.empty((2, 7, 3, 3))
    status = _joint_state_into(y, seed, chain, frames, grasps, limits, layout, parameters, q, qd,
                               work, axes_of, origins_of, rotations_of)  # fmt: skip
    if status != OK:
        return status
    n_total = q.shape[0]
    M = np.zeros((n_total, n_total))
    nle = np.empty(n_total)
    n1 = layout[N1]
    for arm in range(2):  # the arms' kinematics at q: the IK's last (chain_kinematics at q)
        start = 0 if arm == 0 else n1
        n = n1 if arm == 0 else layout[N2]
        arm_inertia_and_bias(qd, start, n, axes_of[arm], origins_of[arm], rotations_of[arm],
                             inertias, parameters[GRAVITY],
                             M[start : start + n, start : start + n],
                             nle[start : start + n])  # fmt: skip
    return spatial_chain_dynamics(M, nle, qd, tau_net, y, work, reflected, layout, parameters,
                                  dynamics)  # fmt: skip


@njit(cache=True)
def spatial_chain_dynamics(
    M: np.ndarray,
    nle: np.ndarray,
    qd: np.ndarray,
    tau_net: np.ndarray,
    y: np.ndarray,
    work: np.ndarray,
    reflected: np.ndarray,
    layout: np.ndarray,
    parameters: np.ndarray,
    out: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Closed-chain forward dynamics on six task axes (the equations of the spatial cell).

    With ``b = nle + B qd`` (``nle = C qd + G``), per arm ``x_i = Mbar_i^-1 (tau_i - b_i)``,
    ``Y_i = Mbar_i^-1 J_i^T``, ``Lambda_i = (J_i Y_i)^-1`` and the grasp acceleration
    ``a_i = J_i x_i + Jdot_i qd_i - Jdot_oi V``::

        (M_o + sum J_oi^T Lambda_i J_oi) Vdot = sum J_oi^T Lambda_i a_i - C_o V - G_o
        F_i = Lambda_i (a_i - J_oi Vdot),   qdd_i = x_i - Y_i F_i
        F_I = F - J_o (J_o^T J_o)^-1 J_o^T F

    (the reduced model's ``M_c Vdot + C_c V + h_N + G_c = J_o^T Jbar_e^T (tau - tau_d)``
    with ``C_c V + h_N`` collected).

    Args:
        M: Joint-space inertia from ``crba`` (n, n) (block diagonal).
        nle: ``C qd + G`` (n,) [N m] from ``nonLinearEffects``.
        qd: Joint rates (n,) [rad/s] (:func:`spatial_joint_state`).
        tau_net: ``tau - tau_d`` (n,) [N m].
        y: The plant state (for ``V``).
        work: The joint-state block of :func:`spatial_joint_state` at the same state.
        reflected: Rows: the motors' reflected inertia and damping (2, n).
        layout: As for :func:`spatial_joint_state`.
        parameters: As for :func:`spatial_joint_state`.
        out: Out: the dynamics block (:data:`VDOT_AT` ...).

    Returns:
        :data:`OK`, or :data:`NOT_DEFINITE` (a factor failed: the Python path decides).
    """
    n1, n2 = layout[N1], layout[N2]
    tw = layout[TWIST_AT]
    V = y[tw : tw + 6]
    R = work[R_AT : R_AT + 9].reshape((3, 3))
    mass, gravity = parameters[MASS], parameters[GRAVITY]
    Ib = parameters[INERTIA : INERTIA + 9].reshape((3, 3))
    Mc = np.zeros((6, 6))
    rhs = np.zeros(6)
    L = np.empty((7, 7))
    Y = np.empty((7, 6))
    x = np.empty(7)
    Lam = np.empty((2, 6, 6))
    acc = np.empty((2, 6))
    Ys = np.empty((2, 7, 6))
    xs = np.empty((2, 7))
    col = np.empty(7)
    G = np.empty((6, 6))
    JoL = np.empty((6, 6))
    for arm in range(2):
        start = 0 if arm == 0 else n1
        n = n1 if arm == 0 else n2
        J = work[J_AT + 42 * arm : J_AT + 42 * (arm + 1)].reshape((6, 7))
        for r in range(n):
            for c in range(n):
                L[r, c] = M[start + r, start + c]
            L[r, r] += reflected[0, start + r]
            x[r] = tau_net[start + r] - nle[start + r] - reflected[1, start + r] * qd[start + r]
        if not _cholesky(L, n):
            return NOT_DEFINITE
        _cholesky_solve(L, n, x)
        for c in range(6):
            for r in range(n):
                col[r] = J[c, r]
            _cholesky_solve(L, n, col)
            for r in range(n):
                Y[r, c] = col[r]
        # Lambda^-1 = J Y (symmetrised), then Lambda
        for r in range(6):
            for c in range(r, 6):
                s1 = 0.0
                s2 = 0.0
                for m in range(n):
                    s1 += J[r, m] * Y[m, c]
                    s2 += J[c, m] * Y[m, r]
                G[r, c] = G[c, r] = 0.5 * (s1 + s2)
        if not _cholesky(G, 6):
            return NOT_DEFINITE
        for c in range(6):
            for r in range(6):
                col[r] = 1.0 if r == c else 0.0
            _cholesky_solve(G, 6, col)
            for r in range(6):
                Lam[arm, r, c] = col[r]
        for r in range(6):
            for c in range(r + 1, 6):
                Lam[arm, r, c] = Lam[arm, c, r] = 0.5 * (Lam[arm, r, c] + Lam[arm, c, r])
        # a_i = J x + Jdot qd - Jdot_oi V, Jdot_oi V = (w x (w x rho), 0)
        rx, ry, rz = work[RHO_AT + 3 * arm], work[RHO_AT + 3 * arm + 1], work[RHO_AT + 3 * arm + 2]
        c0, c1, c2 = _cross(V[3], V[4], V[5], rx, ry, rz)
        d0, d1, d2 = _cross(V[3], V[4], V[5], c0, c1, c2)
        for r in range(6):
            s = work[JDQD_AT + 6 * arm + r]
            for m in range(n):
                s += J[r, m] * x[m]
            acc[arm, r] = s
        acc[arm, 0] -= d0
        acc[arm, 1] -= d1
        acc[arm, 2] -= d2
        # J_oi^T Lambda: J_oi^T = [[I, 0], [[rho]x, I]]  (-[rho]x^T = [rho]x)
        for c in range(6):
            l0, l1, l2 = Lam[arm, 0, c], Lam[arm, 1, c], Lam[arm, 2, c]
            e0, e1, e2 = _cross(rx, ry, rz, l0, l1, l2)
            JoL[0, c], JoL[1, c], JoL[2, c] = l0, l1, l2
            JoL[3, c] = e0 + Lam[arm, 3, c]
            JoL[4, c] = e1 + Lam[arm, 4, c]
            JoL[5, c] = e2 + Lam[arm, 5, c]
        # M_c += (J_oi^T Lambda) J_oi; J_oi = [[I, -[rho]x], [0, I]]
        for r in range(6):
            for c in range(3):
                Mc[r, c] += JoL[r, c]
            # columns 3..5: JoL[:, :3] (-[rho]x) + JoL[:, 3:]
            a0, a1, a2 = JoL[r, 0], JoL[r, 1], JoL[r, 2]
            b0, b1, b2 = _cross(rx, ry, rz, a0, a1, a2)  # a^T (-[rho]x) = (rho x a)^T
            Mc[r, 3] += b0 + JoL[r, 3]
            Mc[r, 4] += b1 + JoL[r, 4]
            Mc[r, 5] += b2 + JoL[r, 5]
            s = 0.0
            for c in range(6):
                s += JoL[r, c] * acc[arm, c]
            rhs[r] += s
        for r in range(n):
            for c in range(6):
                Ys[arm, r, c] = Y[r, c]
            xs[arm, r] = x[r]
    # the object: M_o = blkdiag(m I, R I_b R^T), C_o V = (0, w x I_w w), G_o = (0, 0, m g, 0...)
    Iw = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            s = 0.0
            for a in range(3):
                for b in range(3):
                    s += R[r, a] * Ib[a, b] * R[c, b]
            Iw[r, c] = s
    for r in range(3):
        Mc[r, r] += mass
        for c in range(3):
            Mc[3 + r, 3 + c] += Iw[r, c]
    h0 = Iw[0, 0] * V[3] + Iw[0, 1] * V[4] + Iw[0, 2] * V[5]
    h1 = Iw[1, 0] * V[3] + Iw[1, 1] * V[4] + Iw[1, 2] * V[5]
    h2 = Iw[2, 0] * V[3] + Iw[2, 1] * V[4] + Iw[2, 2] * V[5]
    g0, g1, g2 = _cross(V[3], V[4], V[5], h0, h1, h2)
    rhs[2] -= mass * gravity
    rhs[3] -= g0
    rhs[4] -= g1
    rhs[5] -= g2
    for r in range(6):
        for c in range(r + 1, 6):
            Mc[r, c] = Mc[c, r] = 0.5 * (Mc[r, c] + Mc[c, r])
    if not _cholesky(Mc, 6):
        return NOT_DEFINITE
    _cholesky_solve(Mc, 6, rhs)
    for k in range(6):
        out[VDOT_AT + k] = rhs[k]
    # F_i = Lambda_i (a_i - J_oi Vdot); qdd_i = x_i - Y_i F_i
    Fsum = np.zeros(6)  # J_o^T F
    for arm in range(2):
        start = 0 if arm == 0 else n1
        n = n1 if arm == 0 else n2
        rx, ry, rz = work[RHO_AT + 3 * arm], work[RHO_AT + 3 * arm + 1], work[RHO_AT + 3 * arm + 2]
        c0, c1, c2 = _cross(rhs[3], rhs[4], rhs[5], rx, ry, rz)  # wdot x rho
        e = np.empty(6)
        e[0] = acc[arm, 0] - rhs[0] - c0
        e[1] = acc[arm, 1] - rhs[1] - c1
        e[2] = acc[arm, 2] - rhs[2] - c2
        for k in range(3, 6):
            e[k] = acc[arm, k] - rhs[k]
        F = out[F_AT + 6 * arm : F_AT + 6 * arm + 6]
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += Lam[arm, r, c] * e[c]
            F[r] = s
        for r in range(n):
            s = xs[arm, r]
            for c in range(6):
                s -= Ys[arm, r, c] * F[c]
            out[QDD_AT + start + r] = s
        m0, m1, m2 = _cross(rx, ry, rz, F[0], F[1], F[2])
        Fsum[0] += F[0]
        Fsum[1] += F[1]
        Fsum[2] += F[2]
        Fsum[3] += F[3] + m0
        Fsum[4] += F[4] + m1
        Fsum[5] += F[5] + m2
    # F_I = F - J_o (J_o^T J_o)^-1 J_o^T F; J_o^T J_o = sum_i J_oi^T J_oi
    Gram = np.zeros((6, 6))
    for arm in range(2):
        rx, ry, rz = work[RHO_AT + 3 * arm], work[RHO_AT + 3 * arm + 1], work[RHO_AT + 3 * arm + 2]
        S = np.array([[0.0, -rz, ry], [rz, 0.0, -rx], [-ry, rx, 0.0]])
        # J_oi = [[I, -S], [0, I]]: J^T J = [[I, -S], [S, I + S^T S]]  (S^T = -S)
        for r in range(3):
            Gram[r, r] += 1.0
            Gram[3 + r, 3 + r] += 1.0
            for c in range(3):
                Gram[r, 3 + c] -= S[r, c]
                Gram[3 + r, c] += S[r, c]
                s = 0.0
                for m in range(3):
                    s += S[m, r] * S[m, c]
                Gram[3 + r, 3 + c] += s
    if not _cholesky(Gram, 6):
        return NOT_DEFINITE
    _cholesky_solve(Gram, 6, Fsum)
    for arm in range(2):
        rx, ry, rz = work[RHO_AT + 3 * arm], work[RHO_AT + 3 * arm + 1], work[RHO_AT + 3 * arm + 2]
        # J_oi z = (z_v + z_w x rho, z_w)
        c0, c1, c2 = _cross(Fsum[3], Fsum[4], Fsum[5], rx, ry, rz)
        base = F_AT + 6 * arm
        out[F_I_AT + 6 * arm + 0] = out[base + 0] - (Fsum[0] + c0)
        out[F_I_AT + 6 * arm + 1] = out[base + 1] - (Fsum[1] + c1)
        out[F_I_AT + 6 * arm + 2] = out[base + 2] - (Fsum[2] + c2)
        for k in range(3, 6):
            out[F_I_AT + 6 * arm + k] = out[base + k] - Fsum[k]
    return OK


@njit(cache=True)
def spatial_state_rate(
    y: np.ndarray,
    dynamics: np.ndarray,
    qd: np.ndarray,
    v: np.ndarray,
    motors: np.ndarray,
    self_motion: np.ndarray,
    layout: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``dy/dt = [v, 1/2 [w; 0] (x) quat, Vdot, sd, qdd[s], (v - R I - K_e qd) / L]``.

    Args:
        y: The plant state.
        dynamics: The dynamics block (:func:`spatial_chain_dynamics`).
        qd: Joint rates (n,) [rad/s].
        v: Applied voltages (n,) [V].
        motors: Rows ``R`` [ohm], ``L`` [H], ``K_e`` [V s/rad] (3, n).
        self_motion: Indices (r,) in ``q`` of the self-motion joints.
        layout: As for :func:`spatial_joint_state`.
        out: Out: ``dy/dt``.
    """
    tw = layout[TWIST_AT]
    norm = math.sqrt(y[3] * y[3] + y[4] * y[4] + y[5] * y[5] + y[6] * y[6])
    x0, x1, x2, s = y[3] / norm, y[4] / norm, y[5] / norm, y[6] / norm
    w0, w1, w2 = y[tw + 3], y[tw + 4], y[tw + 5]
    for k in range(3):
        out[k] = y[tw + k]
    c0, c1, c2 = _cross(w0, w1, w2, x0, x1, x2)
    out[3] = 0.5 * (s * w0 + c0)
    out[4] = 0.5 * (s * w1 + c1)
    out[5] = 0.5 * (s * w2 + c2)
    out[6] = -0.5 * (w0 * x0 + w1 * x1 + w2 * x2)
    for k in range(6):
        out[tw + k] = dynamics[VDOT_AT + k]
    r = self_motion.shape[0]
    s_at, sd_at, i_at = layout[S_AT], layout[SD_AT], layout[I_AT]
    for k in range(r):
        out[s_at + k] = y[sd_at + k]
        out[sd_at + k] = dynamics[QDD_AT + self_motion[k]]
    for k in range(qd.shape[0]):
        out[i_at + k] = (v[k] - motors[0, k] * y[i_at + k] - motors[2, k] * qd[k]) / motors[1, k]
