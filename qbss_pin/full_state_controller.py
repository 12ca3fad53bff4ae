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
from numpy.typing import ArrayLike

from .adaptive_controller import (
    INPUT_MATRIX,
    AdaptiveTaskSpaceController,
    Array,
    lyapunov_solution,
)
from .plant import Measurements


class FullStateController(AdaptiveTaskSpaceController):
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
        self.n_states = self.n_weights

    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """Voltages (6,) [V] and ``W_hat_dot`` (flattened 3 n_terms x 3)."""
        x_d, xd_d, xdd_d = self.reference(t)
        e = meas.x_o - x_d
        e_dot = meas.xd_o - xd_d
        Z, _ = self.regressor.evaluate(t, e, e_dot)
        W = z.reshape(-1, 3)
        sigma_hat = W.T @ Z  # (15)
        g = self.gains
        u = xdd_d - g.K_v * e_dot - g.K_p * e - sigma_hat  # (11)
        weighted = self.EB[:3].T @ e + self.EB[3:].T @ e_dot  # (E B)^T x
        W_dot = self.adaptation_gain[:, None] * (
            self.adaptation_sign * np.outer(Z, weighted) - self.kappa * W
        )  # (19)
        return self.voltages(meas, u), W_dot.reshape(-1)

    def signals(self, t: float, z: Array, meas: Measurements) -> dict[str, Array]:
        """``u``, ``sigma_hat`` and ``weight_norm`` at a recorded sample."""
        x_d, xd_d, xdd_d = self.reference(t)
        e, e_dot = meas.x_o - x_d, meas.xd_o - xd_d
        Z, _ = self.regressor.evaluate(t, e, e_dot)
        W = z.reshape(-1, 3)
        sigma_hat = W.T @ Z
        g = self.gains
        u = xdd_d - g.K_v * e_dot - g.K_p * e - sigma_hat
        return {"u": u, "sigma_hat": sigma_hat, "weight_norm": np.array([np.linalg.norm(W)])}

    def state_jacobian(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """``dv/dz`` (6 x n) and ``d(z_dot)/dz`` (n x n): the law is linear in ``W_hat``."""
        x_d, xd_d, _ = self.reference(t)
        Z, _ = self.regressor.evaluate(t, meas.x_o - x_d, meas.xd_o - xd_d)
        Mv = self.voltage_input_map(meas)  # dv/du
        dv_dz = -(Mv[:, None, :] * Z[None, :, None]).reshape(6, -1)  # du_j/dW_ij = -Z_i
        dzdot_dz = np.diag(np.repeat(-self.kappa * self.adaptation_gain, 3))
        return dv_dz, dzdot_dz
