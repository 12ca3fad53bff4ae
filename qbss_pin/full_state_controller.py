"""The paper's Section 3 controller: full-state feedback with adaptation law (19).

Control (11): ``u = xdd_d - K_v e_dot - K_p e - sigma_hat``, ``e = x_o - x_d`` (the object twist
is measured). Adaptation (19) with sigma-modification::

    W_hat_dot = Gamma^-1 (Z x^T E B - kappa W_hat),   x = [e; e_dot],

where ``E`` solves ``A^T E + E A + Q = 0`` (22) for the error dynamics (13). With the paper's
gains and ``Q = I``, ``x^T E B = 0.0025 e + 0.025125 e_dot`` per axis. Sign: from (16),
``x_dot = A x + B (W_tilde^T Z + eps)`` with ``W_tilde = W - W_hat``; the Lyapunov function
(20) gives ``V_dot = -x^T Q x + 2 tr(W_tilde^T (Z x^T E B - Gamma W_hat_dot))`` (for
``kappa = 0``), which (19) makes negative semi-definite.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from .adaptive_controller import INPUT_MATRIX, Array, WeightStateController, lyapunov_solution
from .plant import Measurements


class FullStateController(WeightStateController):
    """``full``: control (11), adaptation (19), internal-force control (17)-(18).

    Args:
        *args: As :class:`AdaptiveTaskSpaceController`.
        Q: The ``Q`` of (22): a scalar ``c`` for ``c I_6`` or a 6x6 SPD matrix (default I).
        **kwargs: As :class:`AdaptiveTaskSpaceController`.

    Attributes:
        E: The Lyapunov solution of (22) (6x6).
        EB: ``E B`` (6x3), so that the adaptation weights the error by ``(E B)^T x``.
    """

    name = "full"

    def __init__(self, *args, Q: ArrayLike | float = 1.0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.E = lyapunov_solution(self.gains, Q)
        self.EB = self.E @ INPUT_MATRIX

    def _law(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array, Array, Array]:
        """``(u, sigma_hat, F_Ic, W_hat_dot)`` of (11), (15), (18), (19), one compiled call."""
        x_d, xd_d, xdd_d = self.reference(t)
        Z = self._regressor_values(t, meas.x_o, x_d, meas.xd_o, xd_d)
        u, sigma_hat, F_Ic = np.empty(3), np.empty(3), np.empty(6)
        dz = np.empty(self.n_states)
        _full_state_law(
            meas.x_o, meas.xd_o, x_d, xd_d, xdd_d, Z, z, self.EB, self.adaptation_gain,
            self._law_parameters, meas.F_I, self.F_Id, u, sigma_hat, F_Ic, dz,
        )  # fmt: skip
        return u, sigma_hat, F_Ic, dz


@njit(cache=True)
def _full_state_law(
    x_o: Array,
    xd_o: Array,
    x_d: Array,
    xd_d: Array,
    xdd_d: Array,
    Z: Array,
    z: Array,
    EB: Array,
    gain: Array,
    params: Array,
    F_I: Array,
    F_Id: Array,
    u: Array,
    sigma_hat: Array,
    F_Ic: Array,
    W_dot: Array,
) -> None:  # pragma: no cover - compiled
    """Control (11), approximation (15), internal-force command (18) and adaptation (19).

    Args:
        x_o: Measured object pose (3,) [m, m, rad]; ``xd_o`` its twist [m/s, m/s, rad/s].
        xd_o: See ``x_o``.
        x_d: Desired pose (3,); ``xd_d``, ``xdd_d`` its twist and acceleration.
        xd_d: See ``x_d``.
        xdd_d: See ``x_d``.
        Z: Regressor (n,), ``n = 3 n_terms``.
        z: Weights ``W_hat`` (n x 3, row-major, flattened).
        EB: ``E B`` (6x3) of (22).
        gain: Adaptation gains ``Gamma^-1`` (n,).
        params: ``(K_v, K_p, adaptation_sign, kappa, k_internal, ...)``.
        F_I: Measured internal force (6,) [N, N, N m]; ``F_Id`` the desired one.
        F_Id: See ``F_I``.
        u: Output (3,): task-space input of (11).
        sigma_hat: Output (3,): ``W_hat^T Z`` (15).
        F_Ic: Output (6,): ``K_I (F_Id - F_I) + F_Id`` (18).
        W_dot: Output (3 n,): ``W_hat_dot`` (19), flattened like ``z``.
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
        u[j] = xdd_d[j] - K_v * e_dot[j] - K_p * e[j] - s  # (11)
    weighted = np.empty(3)  # (E B)^T x, x = [e; e_dot]
    for j in range(3):
        weighted[j] = (
            EB[0, j] * e[0] + EB[1, j] * e[1] + EB[2, j] * e[2]
            + (EB[3, j] * e_dot[0] + EB[4, j] * e_dot[1] + EB[5, j] * e_dot[2])
        )  # fmt: skip
    for i in range(n):  # (19)
        for j in range(3):
            W_dot[3 * i + j] = gain[i] * (sign * (Z[i] * weighted[j]) - kappa * z[3 * i + j])
    for k in range(6):  # (18)
        F_Ic[k] = k_internal * (F_Id[k] - F_I[k]) + F_Id[k]
