"""The control layer's compiled kernels and the layout of their workspaces.

Everything of the control layer that Numba compiles lives here: the laws of the shipped
controllers (``full``/``full-filtered``: :func:`weight_state_law`; ``observer``:
:func:`observer_law`; the task-space PID: :func:`pid_law`), each also in the loop form the
engine runs (``*_loop_law(Y, F_I, workspace, dz) -> (u, F_Ic)``, see
:class:`~qbss_pin.control.compiled_law.CompiledLaw`), and the shipped paths (85)
(:func:`figure_eight_into`; along a whole time grid, :func:`figure_eight_rows`). A
controller, trajectory or approximator written by a user never touches this module: the
engine runs it through its own methods.

Workspace layouts (one flat ``float64`` array per law, built by the ``*_workspace``
functions below, which are the only code that knows the offsets besides the kernels):

- weight-state law, ``n`` regressor terms: reference ``x_d, xd_d, xdd_d`` (9), ``Z`` (n),
  the weighting ``C`` (3x6, 18), ``Gamma^-1`` (n), the parameters
  ``(K_v, K_p, sign, kappa, K_I, mu, L_v, L_p, measured_e)`` (:data:`N_PARAMETERS`),
  ``F_Id`` (6), then the outputs of the last call ``u`` (3), ``sigma_hat`` (3), ``F_Ic`` (6),
  then the internal-force block (:data:`FORCE_BLOCK`);
- observer law: reference (9), ``Z`` (n), ``Z_dot`` (n), ``Gamma^-1`` (n), the parameters (9),
  ``F_Id`` (6), then the outputs ``u``, ``sigma_hat``, ``e_hat_dot`` (3 each), ``F_Ic`` (6),
  then the internal-force block;
- the internal-force block, last: ``(n_force, k_p, k_i, k_ii, r_1 (2), r_2 (2))`` (the grasp
  offsets in the object frame [m], for the internal-force projector): ``n_force = 0`` for the
  paper's (18) (the law computes ``F_Ic`` with ``K_I``), 12 for the digital law of
  :class:`~qbss_pin.control.internal_force.DigitalInternalForceLaw`, whose integrators follow
  the controller's states in ``Y`` (:func:`digital_internal_force`);
- PID law: reference (9), ``k_p, k_d, k_i`` (3 each), ``F_Id`` (6), ``K_I`` (1).

Units: poses [m, m, rad], twists [m/s, m/s, rad/s], accelerations [m/s^2, m/s^2, rad/s^2],
wrenches [N, N, N m].
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from qbss_pin.approximation.kernels import basis_at, stack_three

Array = NDArray[np.float64]

#: Length of the adaptive laws' parameter vector ``(K_v, K_p, sign, kappa, K_I, mu, L_v, L_p,
#: measured_e)``; ``measured_e`` is 1.0 when the observer's (36) feeds back the measured
#: ``K_p e`` (a variant) and 0.0 for the printed ``K_p e_hat``.
N_PARAMETERS = 9
#: Length of the internal-force block at the end of an adaptive law's workspace.
FORCE_BLOCK = 8


class LawWorkspace(NamedTuple):
    """A law's workspace and the views of it that the Python side writes or reads.

    Attributes:
        array: The whole workspace, the array the law kernel receives.
        reference: (3, 3) view: rows ``x_d``, ``xd_d``, ``xdd_d``, written at each new time.
        Z: (n,) view of the regressor, written at each new time (empty for the PID).
        Z_dot: (n,) regressor rate (a view for the observer, scratch otherwise).
        outputs: View of the law's outputs of the last call (see the module docstring).
    """

    array: Array
    reference: Array
    Z: Array
    Z_dot: Array
    outputs: Array


def _views(
    array: Array, n: int, z_dot: Array | None, n_outputs: int, tail: int = 0
) -> LawWorkspace:
    Z = array[9 : 9 + n]
    Z_dot = np.empty(n) if z_dot is None else z_dot
    outputs = array[len(array) - tail - n_outputs : len(array) - tail]
    return LawWorkspace(array, array[0:9].reshape(3, 3), Z, Z_dot, outputs)


def force_block(law: object | None, grasp_offsets: Array) -> Array:
    """The internal-force block of a law (``None``: (18)) and the grasp offsets (2, 2) [m]."""
    block = np.zeros(FORCE_BLOCK)
    block[4:] = np.ravel(grasp_offsets)
    if law is not None:
        block[:4] = law.n_states, law.k_p, law.k_i, law.k_ii  # type: ignore[attr-defined]
    return block


def weight_state_workspace(
    C: Array, gain: Array, params: Array, F_Id: Array, force: Array | None = None
) -> LawWorkspace:
    """The workspace of :func:`weight_state_loop_law` (``n = len(gain)`` regressor terms).

    Args:
        C: Weighting (3, 6) of the adaptation signal ``r = C [e; e_dot]``.
        gain: Adaptation gains ``Gamma^-1`` (n,).
        params: ``(K_v, K_p, sign, kappa, K_I, mu, L_v, L_p, measured_e)`` (9,).
        F_Id: Desired internal force (6,) [N, N, N m].
        force: The internal-force block (:func:`force_block`; ``None``: the paper's (18)).
    """
    n = len(gain)
    force = np.zeros(FORCE_BLOCK) if force is None else force
    array = np.concatenate([np.zeros(9 + n), np.ravel(C), gain, params, F_Id, np.zeros(12), force])
    return _views(array, n, None, 12, FORCE_BLOCK)


def observer_workspace(
    gain: Array, params: Array, F_Id: Array, force: Array | None = None
) -> LawWorkspace:
    """The workspace of :func:`observer_loop_law` (``n = len(gain)`` regressor terms).

    Args:
        gain: Adaptation gains ``Gamma^-1`` (n,).
        params: ``(K_v, K_p, sign, kappa, K_I, mu, L_v, L_p, measured_e)`` (9,).
        F_Id: Desired internal force (6,) [N, N, N m].
        force: The internal-force block (:func:`force_block`; ``None``: the paper's (18)).
    """
    n = len(gain)
    force = np.zeros(FORCE_BLOCK) if force is None else force
    array = np.concatenate([np.zeros(9 + 2 * n), gain, params, F_Id, np.zeros(15), force])
    return _views(array, n, array[9 + n : 9 + 2 * n], 15, FORCE_BLOCK)


def pid_workspace(kp: Array, kd: Array, ki: Array, F_Id: Array, k_internal: float) -> LawWorkspace:
    """The workspace of :func:`pid_loop_law`.

    Args:
        kp: Proportional gains (3,) (units as in :class:`~qbss_pin.control.pd_controller.
            TaskSpacePID`).
        kd: Derivative gains (3,).
        ki: Integral gains (3,).
        F_Id: Desired internal force (6,) [N, N, N m].
        k_internal: Internal-force gain ``K_I``.
    """
    array = np.concatenate([np.zeros(9), kp, kd, ki, F_Id, [k_internal]])
    return _views(array, 0, None, 0)


@njit(cache=True)
def weight_state_law(
    x_o: Array,
    xd_o: Array,
    x_d: Array,
    xd_d: Array,
    xdd_d: Array,
    Z: Array,
    z: Array,
    C: Array,
    gain: Array,
    params: Array,
    F_I: Array,
    F_Id: Array,
    u: Array,
    sigma_hat: Array,
    F_Ic: Array,
    W_dot: Array,
) -> None:  # pragma: no cover - compiled
    """Control (11)/(36), approximation (15), internal-force command (18) and adaptation.

    Args:
        x_o: Measured object pose (3,) [m, m, rad]; ``xd_o`` its twist [m/s, m/s, rad/s].
        xd_o: See ``x_o``.
        x_d: Desired pose (3,); ``xd_d``, ``xdd_d`` its twist and acceleration.
        xd_d: See ``x_d``.
        xdd_d: See ``x_d``.
        Z: Regressor (n,), ``n = 3 n_terms``.
        z: Weights ``W_hat`` (n x 3, row-major, flattened).
        C: Weighting (3x6) of the adaptation signal ``r = C [e; e_dot]``.
        gain: Adaptation gains ``Gamma^-1`` (n,).
        params: ``(K_v, K_p, adaptation_sign, kappa, k_internal, ...)``.
        F_I: Measured internal force (6,) [N, N, N m]; ``F_Id`` the desired one.
        F_Id: See ``F_I``.
        u: Output (3,): ``xdd_d - K_v e_dot - K_p e - sigma_hat``.
        sigma_hat: Output (3,): ``W_hat^T Z`` (15).
        F_Ic: Output (6,): ``K_I (F_Id - F_I) + F_Id`` (18).
        W_dot: Output (3 n,): ``Gamma^-1 (sign Z r^T - kappa W_hat)``, flattened like ``z``.
    """
    K_v, K_p, sign, kappa, k_internal = params[0], params[1], params[2], params[3], params[4]
    n = Z.shape[0]
    e = np.empty(3)
    e_dot = np.empty(3)
    for j in range(3):
        e[j] = x_o[j] - x_d[j]
        e_dot[j] = xd_o[j] - xd_d[j]
    for j in range(3):
        s = 0.0
        for i in range(n):
            s += z[3 * i + j] * Z[i]
        sigma_hat[j] = s  # (15)
        u[j] = xdd_d[j] - K_v * e_dot[j] - K_p * e[j] - s  # (11), (36) with the measured e_dot
    r = np.empty(3)
    for j in range(3):
        r[j] = (
            C[j, 0] * e[0] + C[j, 1] * e[1] + C[j, 2] * e[2]
            + (C[j, 3] * e_dot[0] + C[j, 4] * e_dot[1] + C[j, 5] * e_dot[2])
        )  # fmt: skip
    for i in range(n):  # (19) or (68)
        for j in range(3):
            W_dot[3 * i + j] = gain[i] * (sign * (Z[i] * r[j]) - kappa * z[3 * i + j])
    for k in range(6):  # (18)
        F_Ic[k] = k_internal * (F_Id[k] - F_I[k]) + F_Id[k]


@njit(cache=True)
def weight_state_loop_law(
    Y: Array, F_I: Array, law: Array, dz: Array
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """The ``full``/``full-filtered`` law on the loop state ``Y`` and the workspace ``law``.

    Writes ``W_hat_dot`` into ``dz`` and returns the views ``(u, F_Ic)`` of ``law`` that the
    voltage map (17) reads (layout: :func:`weight_state_workspace`).
    """
    f = law.shape[0] - 8  # the internal-force block
    n_force = int(law[f])
    n = (Y.shape[0] - 12 - n_force) // 3
    c = 9 + n  # start of C, then gain (n), parameters (9), F_Id (6), the outputs (12)
    o = c + 33 + n
    u, sigma_hat, F_Ic = law[o : o + 3], law[o + 3 : o + 6], law[o + 6 : o + 12]
    F_Id = law[c + 27 + n : c + 33 + n]
    weight_state_law(
        Y[0:3], Y[3:6], law[0:3], law[3:6], law[6:9], law[9:c], Y[12:],
        law[c : c + 18].reshape(3, 6), law[c + 18 : c + 18 + n], law[c + 18 + n : c + 27 + n],
        F_I, F_Id, u, sigma_hat, F_Ic, dz,
    )  # fmt: skip
    if n_force:
        m = 12 + 3 * n
        digital_internal_force(
            F_I, F_Id, Y[m:], law[f + 1 : f + 4], Y[2], law[f + 4 : f + 8], F_Ic, dz[3 * n :]
        )
    return u, F_Ic


@njit(cache=True)
def internal_force_projector_into(
    phi: float, offsets: Array, P: Array
) -> None:  # pragma: no cover - compiled
    """``P = I_6 - J_o (J_o^T J_o)^-1 J_o^T`` at orientation ``phi`` [rad], into ``P`` (6, 6).

    ``offsets`` (4,): the grasp points ``r_1, r_2`` in the object frame [m];
    ``rho_i = R(phi) r_i`` and ``J_oi = [[1, 0, -rho_iy], [0, 1, rho_ix], [0, 0, 1]]``.
    """
    c, s = math.cos(phi), math.sin(phi)
    # J_o's third column (rows x, y of each arm): -rho_iy, rho_ix; the rest is [I; I]
    J = np.zeros((6, 3))
    for i in range(2):
        rx, ry = offsets[2 * i], offsets[2 * i + 1]
        J[3 * i, 0] = 1.0
        J[3 * i + 1, 1] = 1.0
        J[3 * i + 2, 2] = 1.0
        J[3 * i, 2] = -(s * rx + c * ry)
        J[3 * i + 1, 2] = c * rx - s * ry
    # A = J_o^T J_o = [[2, 0, p], [0, 2, q], [p, q, r]], inverted by its cofactors
    p = J[0, 2] + J[3, 2]
    q = J[1, 2] + J[4, 2]
    r = 2.0 + J[0, 2] * J[0, 2] + J[1, 2] * J[1, 2] + J[3, 2] * J[3, 2] + J[4, 2] * J[4, 2]
    det = 2.0 * (2.0 * r - q * q) - p * (2.0 * p)
    inv = np.empty((3, 3))
    inv[0, 0] = (2.0 * r - q * q) / det
    inv[0, 1] = inv[1, 0] = (p * q) / det
    inv[0, 2] = inv[2, 0] = -(2.0 * p) / det
    inv[1, 1] = (2.0 * r - p * p) / det
    inv[1, 2] = inv[2, 1] = -(2.0 * q) / det
    inv[2, 2] = 4.0 / det
    X = np.empty((6, 3))  # J A^-1
    for a in range(6):
        for k in range(3):
            X[a, k] = J[a, 0] * inv[0, k] + J[a, 1] * inv[1, k] + J[a, 2] * inv[2, k]
    for a in range(6):
        for b in range(6):
            h = X[a, 0] * J[b, 0] + X[a, 1] * J[b, 1] + X[a, 2] * J[b, 2]
            P[a, b] = (1.0 if a == b else 0.0) - h


@njit(cache=True)
def digital_internal_force(
    F_I: Array,
    F_Id: Array,
    x: Array,
    gains: Array,
    phi: float,
    offsets: Array,
    F_Ic: Array,
    dx: Array,
) -> None:  # pragma: no cover - compiled
    """The digital internal-force law's command and integrator rates, in place.

    ``e = P (F_Id - F_I)`` (the internal part: the measured force's external components are
    sensor noise and bias, which no internal force can cancel, and which integrators would
    accumulate into a push on the object), then per component ``F_Ic = F_Id + k_p e + x_1``,
    ``x_1_dot = k_i e + x_2``, ``x_2_dot = k_ii e``. Both the general path
    (:meth:`~qbss_pin.control.internal_force.DigitalInternalForceLaw.command`) and the
    compiled laws call this kernel.

    Args:
        F_I: Measured internal force (6,) [N, N, N m].
        F_Id: Desired internal force (6,) [N, N, N m].
        x: ``[x_1 (6), x_2 (6)]``.
        gains: ``(k_p, k_i [1/s], k_ii [1/s^2])``.
        phi: Measured object orientation [rad] (for the projector ``P``).
        offsets: Grasp points ``r_1, r_2`` (4,) in the object frame [m].
        F_Ic: Output (6,) [N, N, N m].
        dx: Output (12,): ``[x_1_dot, x_2_dot]``.
    """
    k_p, k_i, k_ii = gains[0], gains[1], gains[2]
    P = np.empty((6, 6))
    internal_force_projector_into(phi, offsets, P)
    for k in range(6):
        e = 0.0
        for j in range(6):
            e += P[k, j] * (F_Id[j] - F_I[j])
        F_Ic[k] = F_Id[k] + k_p * e + x[k]
        dx[k] = k_i * e + x[6 + k]
        dx[6 + k] = k_ii * e


@njit(cache=True)
def frobenius_norm(
    sign: float, gain: Array, Z: Array, R: Array, W2: Array
) -> float:  # pragma: no cover - compiled
    """Frobenius norm of ``W_hat = sign (gain * Z) R^T + W_2`` (``W_2`` flattened row-major)."""
    total = 0.0
    for i in range(Z.shape[0]):
        a = sign * (gain[i] * Z[i])
        for j in range(3):
            w = a * R[j] + W2[3 * i + j]
            total += w * w
    return math.sqrt(total)


@njit(cache=True)
def observer_law(
    x_o: Array,
    x_d: Array,
    xdd_d: Array,
    Z: Array,
    Z_dot: Array,
    z: Array,
    gain: Array,
    params: Array,
    F_I: Array,
    F_Id: Array,
    u: Array,
    sigma_hat: Array,
    e_hat_dot: Array,
    F_Ic: Array,
    dz: Array,
) -> None:  # pragma: no cover - compiled
    """Observer (37), control (36), adaptation (68)-(69) and internal-force command (18).

    The same formulas as :meth:`ObserverController._terms` (the readable reference).

    Args:
        x_o: Measured object pose (3,) [m, m, rad] (the twist is not read).
        x_d: Desired pose (3,); ``xdd_d`` its acceleration.
        xdd_d: See ``x_d``.
        Z: Regressor (n,), ``n = 3 n_terms``; ``Z_dot`` its time derivative [1/s].
        Z_dot: See ``Z``.
        z: ``[e_hat (3), rho (3), W_2 (n x 3, row-major)]``.
        gain: Adaptation gains ``Gamma^-1`` (n,).
        params: ``(K_v, K_p, adaptation_sign, kappa, k_internal, mu, L_v, L_p, measured_e)``.
        F_I: Measured internal force (6,) [N, N, N m]; ``F_Id`` the desired one.
        F_Id: See ``F_I``.
        u: Output (3,): task-space input (36), ``xdd_d - K_v e_hat_dot - K_p e_hat -
            sigma_hat`` as printed (``K_p e`` when ``measured_e`` is 1).
        sigma_hat: Output (3,): ``W_hat^T Z`` with ``W_hat = Gamma^-1 Z R^T + W_2``.
        e_hat_dot: Output (3,): the velocity estimate of (37).
        F_Ic: Output (6,): ``K_I (F_Id - F_I) + F_Id`` (18).
        dz: Output (6 + 3 n,): ``[e_hat_dot, rho_dot, W_2_dot]``.
    """
    K_v, K_p, sign, kappa, k_internal = params[0], params[1], params[2], params[3], params[4]
    mu, L_v, L_p, measured_e = params[5], params[6], params[7], params[8]
    n = Z.shape[0]
    e = np.empty(3)
    x_tilde = np.empty(3)
    R = np.empty(3)
    for j in range(3):
        e[j] = x_o[j] - x_d[j]
        x_tilde[j] = e[j] - z[j]  # (45)
        e_hat_dot[j] = z[3 + j] + L_v * x_tilde[j]  # (37)
        R[j] = e[j] + x_tilde[j]  # (69)
    zgz = 0.0  # Z^T Gamma^-1 Z
    for i in range(n):
        zgz += gain[i] * (Z[i] * Z[i])
    for j in range(3):
        s = 0.0
        for i in range(n):
            s += z[6 + 3 * i + j] * Z[i]
        # W_hat = Gamma^-1 Z R^T + W_2, so sigma_hat = (Z^T Gamma^-1 Z) R + W_2^T Z
        sigma_hat[j] = sign * zgz * R[j] + s
        position = e[j] if measured_e != 0.0 else z[j]  # K_p e_hat as printed in (36)
        u[j] = xdd_d[j] - K_v * e_hat_dot[j] - K_p * position - sigma_hat[j]  # (36)
        dz[j] = e_hat_dot[j]
        dz[3 + j] = L_p * x_tilde[j]  # (37)
    for i in range(n):  # (68) rearranged
        a = gain[i] * (mu * Z[i] - Z_dot[i])
        for j in range(3):
            w2_dot = sign * (a * R[j])
            if kappa != 0.0:
                W = sign * ((gain[i] * Z[i]) * R[j]) + z[6 + 3 * i + j]
                w2_dot -= kappa * gain[i] * W
            dz[6 + 3 * i + j] = w2_dot
    for k in range(6):  # (18)
        F_Ic[k] = k_internal * (F_Id[k] - F_I[k]) + F_Id[k]


@njit(cache=True)
def observer_loop_law(
    Y: Array, F_I: Array, law: Array, dz: Array
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """The ``observer`` law on the loop state ``Y`` and the workspace ``law``.

    Writes ``[e_hat_dot, rho_dot, W_2_dot]`` into ``dz`` and returns the views ``(u, F_Ic)``
    of ``law`` (layout: :func:`observer_workspace`).
    """
    f = law.shape[0] - 8  # the internal-force block
    n_force = int(law[f])
    n = (Y.shape[0] - 18 - n_force) // 3
    g = 9 + 2 * n  # start of the gains (n), then parameters (9), F_Id (6), the outputs (15)
    o = g + n + 15
    u, sigma_hat, e_hat_dot = law[o : o + 3], law[o + 3 : o + 6], law[o + 6 : o + 9]
    F_Ic = law[o + 9 : o + 15]
    F_Id = law[g + n + 9 : g + n + 15]
    observer_law(
        Y[0:3], law[0:3], law[6:9], law[9 : 9 + n], law[9 + n : g], Y[12:], law[g : g + n],
        law[g + n : g + n + 9], F_I, F_Id, u, sigma_hat, e_hat_dot, F_Ic, dz,
    )  # fmt: skip
    if n_force:
        m = 18 + 3 * n
        digital_internal_force(
            F_I, F_Id, Y[m:], law[f + 1 : f + 4], Y[2], law[f + 4 : f + 8], F_Ic, dz[6 + 3 * n :]
        )
    return u, F_Ic


@njit(cache=True)
def pid_law(
    x_o: Array,
    xd_o: Array,
    x_d: Array,
    xd_d: Array,
    xdd_d: Array,
    z: Array,
    kp: Array,
    kd: Array,
    ki: Array,
    F_I: Array,
    F_Id: Array,
    k_internal: float,
    u: Array,
    error: Array,
    F_Ic: Array,
) -> None:  # pragma: no cover - compiled
    """The PID law and the internal-force command (18), in one compiled call.

    Args:
        x_o: Measured object pose (3,) [m, m, rad]; ``xd_o`` its twist.
        xd_o: See ``x_o``.
        x_d: Desired pose (3,); ``xd_d``, ``xdd_d`` its twist and acceleration.
        xd_d: See ``x_d``.
        xdd_d: See ``x_d``.
        z: Integral of the pose error (3,).
        kp: Proportional gains (3,).
        kd: Derivative gains (3,).
        ki: Integral gains (3,).
        F_I: Measured internal force (6,) [N, N, N m]; ``F_Id`` the desired one.
        F_Id: See ``F_I``.
        k_internal: ``K_I``.
        u: Output (3,): ``xdd_d + K_p (x_d - x_o) + K_d (xd_d - xd_o) + K_i z``.
        error: Output (3,): ``x_d - x_o`` (the integrator's derivative).
        F_Ic: Output (6,): ``K_I (F_Id - F_I) + F_Id`` (18).
    """
    for j in range(3):
        error[j] = x_d[j] - x_o[j]
        u[j] = xdd_d[j] + kp[j] * error[j] + kd[j] * (xd_d[j] - xd_o[j]) + ki[j] * z[j]
    for k in range(6):
        F_Ic[k] = k_internal * (F_Id[k] - F_I[k]) + F_Id[k]


@njit(cache=True)
def pid_loop_law(
    Y: Array, F_I: Array, law: Array, dz: Array
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """The task-space PID law on the loop state ``Y`` and the workspace ``law``.

    Writes the integrators' rate into ``dz`` and returns ``(u, F_Ic)`` (layout:
    :func:`pid_workspace`).
    """
    u, F_Ic = np.empty(3), np.empty(6)
    pid_law(
        Y[0:3], Y[3:6], law[0:3], law[3:6], law[6:9], Y[12:15], law[9:12], law[12:15],
        law[15:18], F_I, law[18:24], law[24], u, dz, F_Ic,
    )  # fmt: skip
    return u, F_Ic


@njit(cache=True)
def quotient(
    n: float, dn: float, ddn: float, d: float, dd: float, ddd: float
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Value, first and second derivative of ``n / d`` from those of ``n`` and ``d``."""
    f = n / d
    df = (dn - f * dd) / d
    ddf = (ddn - 2.0 * df * dd - f * ddd) / d
    return f, df, ddf


@njit(cache=True)
def figure_eight_into(
    t: float, phase: float, printed: bool, cx: float, cy: float, ax: float, ay: float,
    out: Array,
) -> None:  # fmt: skip  # pragma: no cover - compiled
    """The path (85) and its exact derivatives, as rows of ``out`` (3, 3).

    ``x = cx + ax cos(t + phase) / (1 + sin^2 t)``, ``y = cy + ay sin t cos t / E``,
    ``phi = 0``, with ``E = 1 + sin^2 t`` (:class:`Lemniscate`) or, ``printed``,
    ``E = 1 + sin(t + phase) sin t`` (:class:`PaperPrintedPath`).

    Rows: pose, twist and acceleration.
    """
    s, c = math.sin(t), math.cos(t)
    cp, sp = math.cos(t + phase), math.sin(t + phase)
    x, dx, ddx = quotient(cp, -sp, -cp, 1.0 + s * s, 2.0 * s * c, 2.0 * (c * c - s * s))
    if printed:  # 1 + sin(t + phase) sin t and its derivatives
        e, de, dde = 1.0 + sp * s, cp * s + sp * c, 2.0 * (cp * c - sp * s)
    else:  # 1 + sin^2 t
        e, de, dde = 1.0 + s * s, 2.0 * s * c, 2.0 * (c * c - s * s)
    s2, c2 = math.sin(2.0 * t), math.cos(2.0 * t)  # sin t cos t = sin(2t) / 2
    y, dy, ddy = quotient(0.5 * s2, c2, -2.0 * s2, e, de, dde)
    out[0, 0], out[0, 1], out[0, 2] = cx + ax * x, cy + ay * y, 0.0
    out[1, 0], out[1, 1], out[1, 2] = ax * dx, ay * dy, 0.0
    out[2, 0], out[2, 1], out[2, 2] = ax * ddx, ay * ddy, 0.0


@njit(cache=True)
def figure_eight_rows(
    times: Array, phase: float, printed: bool, cx: float, cy: float, ax: float, ay: float,
    out: Array,
) -> None:  # fmt: skip  # pragma: no cover - compiled
    """:func:`figure_eight_into` at each of ``times`` (n,) [s], into ``out[k]`` (n, 3, 3)."""
    for k in range(times.shape[0]):
        figure_eight_into(times[k], phase, printed, cx, cy, ax, ay, out[k])


@njit(cache=True)
def qbss_regressor_into(
    s: float, s_dot: float, q_pow: Array, one_minus_q_pow: Array, coefficients: Array,
    values: Array, derivs: Array, Z: Array, Z_dot: Array,
) -> None:  # fmt: skip  # pragma: no cover - compiled
    """The regressor of a q-BSS basis at one input ``s`` on every axis, into ``Z``, ``Z_dot``.

    ``basis_at`` (the basis (7) and its derivatives at ``s``, into ``values``, ``derivs``)
    then ``stack_three`` (``Z = [xi; xi; xi]``, ``Z_dot = [dxi; dxi; dxi] s_dot``): what
    ``Regressor.write_into`` computes for a :class:`~qbss_pin.approximation.qbss.QBSSBasis`
    with the time or phase input, in one call.
    """
    basis_at(s, q_pow, one_minus_q_pow, coefficients, values, derivs)
    stack_three(values, derivs, s_dot, Z, Z_dot)


@njit(cache=True)
def qbss_time_regressor_into(
    t: float, time_scale: float, q_pow: Array, one_minus_q_pow: Array, coefficients: Array,
    values: Array, derivs: Array, Z: Array, Z_dot: Array,
) -> bool:  # fmt: skip  # pragma: no cover - compiled
    """:func:`qbss_regressor_into` at the time input ``s = t / T_f``, ``ds/dt = 1 / T_f``.

    Only while ``0 <= t / T_f <= 1`` (the regressor's ``_time_input`` there, computed the
    same way); otherwise nothing is written and the caller takes ``_time_input``, which
    holds the input at the ends and warns past ``T_f``.

    Returns:
        Whether ``Z`` and ``Z_dot`` were written.
    """
    ratio = t / time_scale
    if not (0.0 <= ratio <= 1.0):
        return False
    qbss_regressor_into(ratio, 1.0 / time_scale, q_pow, one_minus_q_pow, coefficients, values,
                        derivs, Z, Z_dot)  # fmt: skip
    return True


@njit(cache=True)
def observer_weight_norm(
    sign: float, gain: Array, Z: Array, x_o: Array, x_d: Array, z: Array
) -> float:  # pragma: no cover - compiled
    """The observer's recorded ``||W_hat||_F``: :func:`frobenius_norm` at ``R = e + (e - e_hat)``.

    ``e = x_o - x_d``, ``R = e + (e - z[:3])`` ((69) with ``x_tilde = e - e_hat`` (45)),
    ``W_2 = z[6:]``: what ``ObserverController._signals`` computes with NumPy, in one call.
    """
    R = np.empty(3)
    for j in range(3):
        e = x_o[j] - x_d[j]
        R[j] = e + (e - z[j])
    return frobenius_norm(sign, gain, Z, R, z[6:])
