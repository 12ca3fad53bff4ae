"""The spatial controllers' compiled kernels: SE(3) error maps, the path, the six-axis laws.

The control layer's kernels for spatial cells (:mod:`qbss_pin.control.kernels` holds the
planar ones; the pattern is the same, docs/architecture.md, "The compiled fast path"). The
shipped spatial laws (:mod:`~qbss_pin.control.spatial_adaptive_controller`) call them from
``evaluate``; each reproduces, with the same equations in the same order, what the
controller's NumPy formulation (its general path, taken by a subclass that overrides a part)
computes, to roundoff:

- :func:`spatial_lemniscate_into`: the path of
  :class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate` (the lemniscate (85) in
  a tilted plane, the two turns) and the quaternion of its rotation (Eigen's conversion,
  what ``pin.Quaternion(R)`` gives);
- :func:`spatial_errors_into`: the pose error ``e = [p - p_d; log3(R R_d^T)]`` (the
  rotations from the normalised quaternions, as ``pose_placement``; ``log3`` as Pinocchio
  computes it, :func:`log3_into`) and the rate the law feeds back: ``e_dot = V - V_d``, or
  the observer's ``e_hat_dot = rho + L_v (e - e_hat)`` (37);
- :func:`spatial_weight_state_law` (``full``, ``full-filtered``: (11), (15), (19) or (68))
  and :func:`spatial_observer_law` (``observer``: (36), (37), (68)-(69)), each followed by
  the internal wrench ((18) with ``K_I`` per axis, or the 6-D digital law of
  :class:`~qbss_pin.control.internal_force.DigitalInternalWrenchLaw`) and the voltage map
  (17) with the posture term of redundant arms (:func:`_wrench_and_voltages`);
- :func:`pose_error_into`: the pose error alone (what the engine records as ``pose_error``).

The law kernels take the controller's per-axis gain vectors (6,) as they are (``K_v``,
``K_p``, ``c_e``, ``c_ed``, ``mu``, ``L_p``, ``K_I``, in the task axes' order ``(v_x, v_y,
v_z, w_x, w_y, w_z)``), so a change of a controller's attribute is followed at the next call,
and besides them:

- ``scalars`` (5,): ``kappa``, the digital law (1) or (18) (0), the anti-windup voltage
  limit [V] (-1: none), the posture gain ``K_N`` [V/rad] and damping ``D_N`` [V s/rad];
- ``K_digital`` (6, 3): the digital law's ``(k_p, k_i, k_ii)`` per internal coordinate;
- ``offsets`` (2, 3): the grasps' positions ``r_i`` in the object frame [m].

Units: poses [m, rad], twists [m/s, rad/s], wrenches [N, N m], voltages [V].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from qbss_pin.control.kernels import figure_eight_into
from qbss_pin.model.spatial_kernels import _cholesky, _cholesky_solve

Array = NDArray[np.float64]

#: Entries of the law kernels' ``scalars``.
N_SCALARS = 5
#: Entries of a law kernel's ``signals`` output: ``u`` (6), ``sigma_hat`` (6), ``F_Ic`` (12).
N_SIGNALS = 24

_EPS = 2.220446049250313e-16  # float64 machine epsilon
_LOG3_PRECISION = _EPS ** (1.0 / 3.0)  # Pinocchio's TaylorSeriesExpansion precision<2>


@njit(cache=True)
def quaternion_rotation_into(pose: Array, R: Array) -> None:  # pragma: no cover - compiled
    """``R`` (3, 3) of the pose ``[p, quaternion (x, y, z, w)]`` (7,), normalised first.

    What ``pose_placement(pose).rotation`` gives (Eigen's ``toRotationMatrix``).
    """
    norm = math.sqrt(pose[3] * pose[3] + pose[4] * pose[4] + pose[5] * pose[5]
                     + pose[6] * pose[6])  # fmt: skip
    x, y, z, w = pose[3] / norm, pose[4] / norm, pose[5] / norm, pose[6] / norm
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - (tyy + tzz), txy - twz, txz + twy
    R[1, 0], R[1, 1], R[1, 2] = txy + twz, 1.0 - (txx + tzz), tyz - twx
    R[2, 0], R[2, 1], R[2, 2] = txz - twy, tyz + twx, 1.0 - (txx + tyy)


@njit(cache=True)
def rotation_quaternion_into(R: Array, quat: Array) -> None:  # pragma: no cover - compiled
    """The unit quaternion ``(x, y, z, w)`` of a rotation ``R`` (3, 3): ``pin.Quaternion(R)``.

    Eigen's conversion (the trace branch, else the largest diagonal entry's), sign included.
    """
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0.0:
        t = math.sqrt(t + 1.0)
        quat[3] = 0.5 * t
        t = 0.5 / t
        quat[0] = (R[2, 1] - R[1, 2]) * t
        quat[1] = (R[0, 2] - R[2, 0]) * t
        quat[2] = (R[1, 0] - R[0, 1]) * t
        return
    i = 0
    if R[1, 1] > R[0, 0]:
        i = 1
    if R[2, 2] > R[i, i]:
        i = 2
    j = (i + 1) % 3
    k = (j + 1) % 3
    t = math.sqrt(R[i, i] - R[j, j] - R[k, k] + 1.0)
    quat[i] = 0.5 * t
    t = 0.5 / t
    quat[3] = (R[k, j] - R[j, k]) * t
    quat[j] = (R[j, i] + R[i, j]) * t
    quat[k] = (R[k, i] + R[i, k]) * t


@njit(cache=True)
def _theta_axis(val: float, R: Array, i0: int, axis: Array) -> float:  # pragma: no cover
    """Pinocchio's ``compute_theta_axis``: the angle and the axis of ``R`` near a half turn."""
    i1 = (i0 + 1) % 3
    i2 = (i0 + 2) % 3
    s = math.sqrt(val + _EPS + _EPS * _EPS) * (1.0 if R[i2, i1] >= R[i1, i2] else -1.0)
    axis[i0] = s / 2.0
    axis[i1] = 1.0 / (2.0 * s) * (R[i1, i0] + R[i0, i1])
    axis[i2] = 1.0 / (2.0 * s) * (R[i2, i0] + R[i0, i2])
    w = 1.0 / (2.0 * s) * (R[i2, i1] - R[i1, i2])
    axis_norm = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    for k in range(3):
        axis[k] /= axis_norm
    return 2.0 * math.atan2(axis_norm, w)


@njit(cache=True)
def log3_into(R: Array, out: Array) -> None:  # pragma: no cover - compiled
    """The rotation vector ``log3(R)`` (3,) [rad] of a rotation ``R`` (3, 3), as Pinocchio's.

    Pinocchio 3's ``log3``: ``R`` re-orthonormalised, ``theta`` from the trace (its series
    near 0 and pi), ``theta / sin(theta) unskew(R)`` (a series below the precision) and,
    within the precision of a half turn, the axis of the largest diagonal entry.
    """
    Rn = np.empty((3, 3))
    n0 = math.sqrt(R[0, 0] * R[0, 0] + R[1, 0] * R[1, 0] + R[2, 0] * R[2, 0])
    n1 = math.sqrt(R[0, 1] * R[0, 1] + R[1, 1] * R[1, 1] + R[2, 1] * R[2, 1])
    for r in range(3):
        Rn[r, 0] = R[r, 0] / n0
        Rn[r, 1] = R[r, 1] / n1
    # column 2 = column 0 x column 1, then column 0 = column 1 x column 2
    Rn[0, 2] = Rn[1, 0] * Rn[2, 1] - Rn[2, 0] * Rn[1, 1]
    Rn[1, 2] = Rn[2, 0] * Rn[0, 1] - Rn[0, 0] * Rn[2, 1]
    Rn[2, 2] = Rn[0, 0] * Rn[1, 1] - Rn[1, 0] * Rn[0, 1]
    c0 = Rn[1, 1] * Rn[2, 2] - Rn[2, 1] * Rn[1, 2]
    c1 = Rn[2, 1] * Rn[0, 2] - Rn[0, 1] * Rn[2, 2]
    c2 = Rn[0, 1] * Rn[1, 2] - Rn[1, 1] * Rn[0, 2]
    Rn[0, 0], Rn[1, 0], Rn[2, 0] = c0, c1, c2
    tr = Rn[0, 0] + Rn[1, 1] + Rn[2, 2]
    cos_value = (tr - 1.0) / 2.0
    prec = _LOG3_PRECISION
    if cos_value < -1.0 + prec:  # within the precision of a half turn
        val = np.empty(3)
        for k in range(3):
            val[k] = 2.0 * Rn[k, k] - tr + 1.0
        if val[0] >= val[1]:
            i0 = 0 if val[0] >= val[2] else 2
        else:
            i0 = 1 if val[1] >= val[2] else 2
        axis = np.empty(3)
        theta = _theta_axis(val[i0], Rn, i0, axis)
        for k in range(3):
            out[k] = theta * axis[k]
        return
    acos_expansion = math.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
    if tr <= 3.0 - prec:
        if tr >= -1.0 + prec:
            theta = math.acos(cos_value)
        else:
            theta = math.pi - acos_expansion
    else:
        theta = acos_expansion
    a0 = 0.5 * (Rn[2, 1] - Rn[1, 2])
    a1 = 0.5 * (Rn[0, 2] - Rn[2, 0])
    a2 = 0.5 * (Rn[1, 0] - Rn[0, 1])
    if theta >= prec:
        scale = theta / math.sin(theta)
    else:
        n2 = a0 * a0 + a1 * a1 + a2 * a2
        scale = 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0
    out[0], out[1], out[2] = scale * a0, scale * a1, scale * a2


@njit(cache=True)
def spatial_lemniscate_into(
    t: float, phase: float, center: Array, in_plane: Array, angles: Array, R0: Array,
    pose: Array, twist: Array, twist_dot: Array, R: Array,
) -> None:  # fmt: skip  # pragma: no cover - compiled
    """The path of ``SpatialLemniscate`` at ``t`` [s], into the outputs.

    Args:
        t: Time [s].
        phase: The ``4`` of ``cos(t + 4)`` [rad].
        center: ``c`` (3,) [m].
        in_plane: ``P[:, :2] * (a_x, a_y)`` (3, 2) [m].
        angles: ``(alpha_1, alpha_2)`` [rad].
        R0: ``R_0`` (3, 3).
        pose: Output (7,): ``[p_d [m], quaternion (x, y, z, w) of R_d]``.
        twist: Output (6,): ``[v_d [m/s], w_d [rad/s]]``, world axes.
        twist_dot: Output (6,): ``[a_d [m/s^2], wdot_d [rad/s^2]]``.
        R: Output: ``R_d = R_0 Rx(theta_1) Ry(theta_2)`` (3, 3).
    """
    rows = np.empty((3, 3))
    figure_eight_into(t, phase, False, 0.0, 0.0, 1.0, 1.0, rows)
    for r in range(3):  # the plane's axes times the amplitudes, times (X, Y) and their rates
        pose[r] = center[r] + (in_plane[r, 0] * rows[0, 0] + in_plane[r, 1] * rows[0, 1])
        twist[r] = in_plane[r, 0] * rows[1, 0] + in_plane[r, 1] * rows[1, 1]
        twist_dot[r] = in_plane[r, 0] * rows[2, 0] + in_plane[r, 1] * rows[2, 1]
    a1, a2 = angles[0], angles[1]
    th1, th1d, th1dd = a1 * math.sin(t), a1 * math.cos(t), -a1 * math.sin(t)
    th2 = a2 * math.sin(2.0 * t)
    th2d, th2dd = 2.0 * a2 * math.cos(2.0 * t), -4.0 * a2 * math.sin(2.0 * t)
    c1, s1 = math.cos(th1), math.sin(th1)
    c2, s2 = math.cos(th2), math.sin(th2)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, c1, -s1], [0.0, s1, c1]])
    Ry = np.array([[c2, 0.0, s2], [0.0, 1.0, 0.0], [-s2, 0.0, c2]])
    R0Rx = np.zeros((3, 3))
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for m in range(3):
                acc += R0[r, m] * Rx[m, c]
            R0Rx[r, c] = acc
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for m in range(3):
                acc += R0Rx[r, m] * Ry[m, c]
            R[r, c] = acc
    # ey1 = Rx e_y = (0, c1, s1); e_x x ey1 = (0, -s1, c1)
    w_body = np.array([th1d, th2d * c1, th2d * s1])
    wdot_body = np.array([th1dd, th2dd * c1 + th1d * th2d * -s1, th2dd * s1 + th1d * th2d * c1])
    for r in range(3):
        twist[3 + r] = R0[r, 0] * w_body[0] + R0[r, 1] * w_body[1] + R0[r, 2] * w_body[2]
        twist_dot[3 + r] = (R0[r, 0] * wdot_body[0] + R0[r, 1] * wdot_body[1]
                            + R0[r, 2] * wdot_body[2])  # fmt: skip
    rotation_quaternion_into(R, pose[3:])


@njit(cache=True)
def spatial_errors_into(
    pose: Array, pose_d: Array, twist: Array, V_d: Array, z: Array, L_v: Array,
    observer: bool, R: Array, e: Array, rate: Array,
) -> bool:  # fmt: skip  # pragma: no cover - compiled
    """The pose error ``e`` (6,) [m, rad] and the rate a law feeds back (6,), into the outputs.

    ``e = [p - p_d; log3(R R_d^T)]`` (``R``, ``R_d`` from the normalised quaternions; ``R``
    is written to ``R`` (3, 3) for the grasp maps). ``rate``: ``V - V_d`` (the measured
    error rate), or with ``observer`` the estimate ``rho + L_v (e - e_hat)`` (37) from the
    observer's states ``z = [e_hat (6), rho (6), ...]``.

    Returns:
        Whether ``pose_d`` is a pose (:func:`pose_error_into`); nothing is written to ``e``
        and ``rate`` otherwise.
    """
    quaternion_rotation_into(pose, R)
    if not pose_error_into(pose, pose_d, e):
        return False
    if observer:
        for k in range(6):
            rate[k] = z[6 + k] + L_v[k] * (e[k] - z[k])
    else:
        for k in range(6):
            rate[k] = twist[k] - V_d[k]
    return True


@njit(cache=True)
def _right_pseudo_inverse(G: Array) -> Array:  # pragma: no cover - compiled
    """``G^+ = G^T (G G^T)^-1`` (12, 6) of the grasp matrix ``G`` (6, 12), full row rank.

    ``G G^T`` by its Cholesky factor (it is symmetric positive definite: ``G`` holds an
    identity block per grasp); NaN where it is not (a non-finite ``G``).
    """
    A = np.empty((6, 6))
    for r in range(6):
        for c in range(r + 1):
            s = 0.0
            for k in range(12):
                s += G[r, k] * G[c, k]
            A[r, c] = A[c, r] = s
    G_pinv = np.empty((12, 6))
    if not _cholesky(A, 6):
        G_pinv[:] = np.nan
        return G_pinv
    inverse = np.empty((6, 6))
    col = np.empty(6)
    for c in range(6):
        for r in range(6):
            col[r] = 1.0 if r == c else 0.0
        _cholesky_solve(A, 6, col)
        for r in range(6):
            inverse[r, c] = col[r]
    for k in range(12):
        for b in range(6):
            s = 0.0
            for r in range(6):
                s += G[r, k] * inverse[r, b]
            G_pinv[k, b] = s
    return G_pinv


@njit(cache=True)
def _wrench_and_voltages(
    z: Array, R: Array, F_I: Array, J1: Array, J2: Array, q: Array, qd: Array, u: Array,
    k_internal: Array, scalars: Array, F_Id: Array, K_digital: Array, offsets: Array,
    home: Array, F_Ic: Array, v: Array, dx: Array,
) -> None:  # fmt: skip  # pragma: no cover - compiled
    """``F_Ic`` (12,), the digital law's rates ``dx`` (12,, if any) and the voltages ``v`` (n,).

    The grasp matrix ``G = J_o^T`` (6, 12) at the grasp points ``rho_i = R r_i``, ``G^+ =
    G^T (G G^T)^-1``; ``F_Ic`` by (18) or the digital law (``y_e`` the first grasp's part
    of ``(I - G^+ G)(F_Id - F_I)``, ``F_Ic = F_Id + U(rho) (K_p y_e + x_1)``,
    ``dx = [K_i y_e + x_2, K_ii y_e]``, the integrators ``x`` the last 12 states of ``z``);
    then (17): ``v_i = J_i^T (F_Ic + G^+ u)_i``, plus ``(I - pinv(J_i) J_i)^T v_0,i`` for a
    redundant arm (``v_0 = -K_N (q - q_home) - D_N qd``); anti-windup: ``dx = 0`` while a
    ``|v|`` is at the limit.
    """
    rho = np.empty((2, 3))
    for i in range(2):
        for r in range(3):
            rho[i, r] = R[r, 0] * offsets[i, 0] + R[r, 1] * offsets[i, 1] + R[r, 2] * offsets[i, 2]
    G = np.zeros((6, 12))
    for i in range(2):  # block i of G: [[I, 0], [[rho_i]x, I]]
        for a in range(6):
            G[a, 6 * i + a] = 1.0
        x0, x1, x2 = rho[i, 0], rho[i, 1], rho[i, 2]
        G[3, 6 * i + 1], G[3, 6 * i + 2] = -x2, x1
        G[4, 6 * i + 0], G[4, 6 * i + 2] = x2, -x0
        G[5, 6 * i + 0], G[5, 6 * i + 1] = -x1, x0
    G_pinv = _right_pseudo_inverse(G)  # (12, 6)
    digital = scalars[1] > 0.0
    if digital:
        x = z[z.shape[0] - 12 :]
        d = F_Id - F_I
        g = G @ d
        y_e = np.empty(6)
        for a in range(6):  # the first grasp's part of (I - G^+ G) d
            acc = 0.0
            for b in range(6):
                acc += G_pinv[a, b] * g[b]
            y_e[a] = d[a] - acc
        c = np.empty(6)
        for a in range(6):
            c[a] = K_digital[a, 0] * y_e[a] + x[a]
            dx[a] = K_digital[a, 1] * y_e[a] + x[6 + a]
            dx[6 + a] = K_digital[a, 2] * y_e[a]
        # U c: the first grasp's wrench c, the second's -c_f and -c_m - (rho_1 - rho_2) x c_f
        d0, d1, d2 = rho[0, 0] - rho[1, 0], rho[0, 1] - rho[1, 1], rho[0, 2] - rho[1, 2]
        cross = np.array([d1 * c[2] - d2 * c[1], d2 * c[0] - d0 * c[2], d0 * c[1] - d1 * c[0]])
        for a in range(6):
            F_Ic[a] = F_Id[a] + c[a]
        for a in range(3):
            F_Ic[6 + a] = F_Id[6 + a] - c[a]
            F_Ic[9 + a] = F_Id[9 + a] + (-cross[a] - c[3 + a])
    else:
        for a in range(12):  # (18)
            F_Ic[a] = k_internal[a % 6] * (F_Id[a] - F_I[a]) + F_Id[a]
    n1 = J1.shape[1]
    for i, J in enumerate((J1, J2)):
        start = 0 if i == 0 else n1
        for col in range(J.shape[1]):
            acc = 0.0
            for a in range(6):
                load = 0.0
                for b in range(6):
                    load += G_pinv[6 * i + a, b] * u[b]
                acc += J[a, col] * (F_Ic[6 * i + a] + load)
            v[start + col] = acc
    gain_N, damping_N = scalars[3], scalars[4]
    if gain_N > 0.0 or damping_N > 0.0:
        for i, J in enumerate((J1, J2)):
            m = J.shape[1]
            if m <= J.shape[0]:
                continue
            start = 0 if i == 0 else n1
            v0 = np.empty(m)
            for col in range(m):
                j = start + col
                v0[col] = -gain_N * (q[j] - home[j]) - damping_N * qd[j]
            N = np.eye(m) - np.linalg.pinv(np.ascontiguousarray(J)) @ J
            for col in range(m):
                acc = 0.0
                for r in range(m):
                    acc += N[r, col] * v0[r]
                v[start + col] += acc
    limit = scalars[2]
    if digital and limit > 0.0:
        largest = 0.0
        for j in range(v.shape[0]):
            largest = max(largest, abs(v[j]))
        if largest >= limit:
            dx[:] = 0.0


@njit(cache=True)
def spatial_weight_state_law(
    e: Array, e_dot: Array, Vdot_d: Array, Z1: Array, Z2: Array, z: Array, R: Array,
    F_I: Array, J1: Array, J2: Array, q: Array, qd: Array, K_v: Array, K_p: Array,
    c_e: Array, c_ed: Array, k_internal: Array, gain: Array, scalars: Array, F_Id: Array,
    K_digital: Array, offsets: Array, home: Array, v: Array, dz: Array, signals: Array,
) -> None:  # fmt: skip  # pragma: no cover - compiled
    """``full`` / ``full-filtered`` on six axes: ``v`` (n,), ``dz``, ``signals`` (24,), in place.

    ``W_hat = z[:6 n_z]`` ((2 n_terms) x 6, row-major), ``Z = [Z1; Z2]``::

        sigma_hat = W_hat^T Z                                     (15)
        u = Vdot_d - K_v e_dot - K_p e - sigma_hat                (11)
        W_hat_dot = Gamma^-1 (Z r^T - kappa W_hat),  r = c_e e + c_ed e_dot   (19) / (68)

    then :func:`_wrench_and_voltages`. ``signals = [u, sigma_hat, F_Ic]``.
    """
    n_half = Z1.shape[0]
    n_z = 2 * n_half
    kappa = scalars[0]
    u, sigma_hat, F_Ic = signals[0:6], signals[6:12], signals[12:24]
    r = np.empty(6)
    for j in range(6):
        acc = 0.0
        for i in range(n_z):
            Zi = Z1[i] if i < n_half else Z2[i - n_half]
            acc += z[6 * i + j] * Zi
        sigma_hat[j] = acc
        u[j] = Vdot_d[j] - K_v[j] * e_dot[j] - K_p[j] * e[j] - acc
        r[j] = c_e[j] * e[j] + c_ed[j] * e_dot[j]
    for i in range(n_z):
        Zi = Z1[i] if i < n_half else Z2[i - n_half]
        g = gain[i]
        for j in range(6):
            dz[6 * i + j] = g * (Zi * r[j] - kappa * z[6 * i + j])
    n_w = 6 * n_z
    _wrench_and_voltages(z, R, F_I, J1, J2, q, qd, u, k_internal, scalars, F_Id, K_digital,
                         offsets, home, F_Ic, v, dz[n_w:])  # fmt: skip


@njit(cache=True)
def spatial_observer_law(
    e: Array, e_hat_dot: Array, Vdot_d: Array, Z1: Array, Z2: Array, Zd1: Array,
    Zd2: Array, z: Array, R: Array, F_I: Array, J1: Array, J2: Array, q: Array,
    qd: Array, K_v: Array, K_p: Array, mu: Array, L_p: Array, k_internal: Array, gain: Array,
    scalars: Array, F_Id: Array, K_digital: Array, offsets: Array, home: Array, v: Array,
    dz: Array, signals: Array,
) -> None:  # fmt: skip  # pragma: no cover - compiled
    """``observer`` on six axes: ``v`` (n,), ``dz``, ``signals`` (24,), in place.

    ``z = [e_hat (6), rho (6), W_2 ((2 n_terms) x 6, row-major), ...]``, ``e_hat_dot`` from
    :func:`spatial_errors_into`, ``Z = [Z1; Z2]``, ``Z_dot = [Zd1; Zd2]``::

        x_tilde = e - e_hat,  R = e + x_tilde,  W_hat = Gamma^-1 Z R^T + W_2     (45), (69)
        u = Vdot_d - K_v e_hat_dot - K_p e_hat - W_hat^T Z                        (36)
        W_2_dot = Gamma^-1 (Z (mu R)^T - Z_dot R^T) - kappa Gamma^-1 W_hat         (68)
        dz = [e_hat_dot, L_p x_tilde, W_2_dot, ...]                                (37)

    then :func:`_wrench_and_voltages`. ``signals = [u, sigma_hat, F_Ic]``.
    """
    n_half = Z1.shape[0]
    n_z = 2 * n_half
    kappa = scalars[0]
    u, sigma_hat, F_Ic = signals[0:6], signals[6:12], signals[12:24]
    x_tilde = np.empty(6)
    Rs = np.empty(6)
    for j in range(6):
        x_tilde[j] = e[j] - z[j]
        Rs[j] = e[j] + x_tilde[j]
        dz[j] = e_hat_dot[j]
        dz[6 + j] = L_p[j] * x_tilde[j]
    muR = mu * Rs
    for j in range(6):
        sigma_hat[j] = 0.0
    for i in range(n_z):
        Zi = Z1[i] if i < n_half else Z2[i - n_half]
        Zdi = Zd1[i] if i < n_half else Zd2[i - n_half]
        gZ, gZd = gain[i] * Zi, gain[i] * Zdi
        kg = kappa * gain[i]
        for j in range(6):
            W = gZ * Rs[j] + z[12 + 6 * i + j]
            sigma_hat[j] += W * Zi
            dz[12 + 6 * i + j] = gZ * muR[j] - gZd * Rs[j] - kg * W
    for j in range(6):
        u[j] = Vdot_d[j] - K_v[j] * e_hat_dot[j] - K_p[j] * z[j] - sigma_hat[j]
    n_w = 6 * n_z
    _wrench_and_voltages(z, R, F_I, J1, J2, q, qd, u, k_internal, scalars, F_Id, K_digital,
                         offsets, home, F_Ic, v, dz[12 + n_w :])  # fmt: skip


@njit(cache=True)
def pose_error_into(pose: Array, pose_d: Array, e: Array) -> bool:  # pragma: no cover
    """``e = [p - p_d; log3(R R_d^T)]`` (6,) [m, rad] of two poses ``[p, quaternion]`` (7,).

    What ``SpatialCell.pose_error(pose_placement(pose), pose_placement(pose_d))`` gives on
    all six axes (the error of :func:`spatial_errors_into`).

    Returns:
        Whether ``pose_d`` is a pose ``pose_placement`` takes (finite, a quaternion of norm
        at least 1e-12); ``e`` is not written otherwise.
    """
    squared = 0.0
    for k in range(7):
        if not np.isfinite(pose_d[k]):
            return False
        if k >= 3:
            squared += pose_d[k] * pose_d[k]
    if not math.sqrt(squared) >= 1e-12:
        return False
    R = np.empty((3, 3))
    R_d = np.empty((3, 3))
    quaternion_rotation_into(pose, R)
    quaternion_rotation_into(pose_d, R_d)
    relative = np.empty((3, 3))  # R R_d^T
    for r in range(3):
        for c in range(3):
            relative[r, c] = R[r, 0] * R_d[c, 0] + R[r, 1] * R_d[c, 1] + R[r, 2] * R_d[c, 2]
    for k in range(3):
        e[k] = pose[k] - pose_d[k]
    log3_into(relative, e[3:])
    return True
