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

from qbss_pin.control.adaptive_controller import (
    INPUT_MATRIX,
    WeightStateController,
    lyapunov_solution,
)


class FullStateController(WeightStateController):
    """``full``: control (11), adaptation (19), internal-force control (17)-(18).

    Args:
        *args (Any): As :class:`AdaptiveTaskSpaceController`.
        Q: The ``Q`` of (22): a scalar ``c`` for ``c I_6`` or a 6x6 SPD matrix (default I).
        **kwargs (Any): As :class:`AdaptiveTaskSpaceController`.

    Attributes:
        Q: The ``Q`` of (22), as given.
        E: The Lyapunov solution of (22) (6x6) for the current gains (recomputed when
            ``gains`` is set).
        EB: ``E B`` (6x3), so that the adaptation weights the error by ``(E B)^T x``.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell, trajectory = qp.build_cell(scenario), qp.build_trajectory(scenario)
        >>> full = qp.FullStateController(
        ...     cell, trajectory, qp.build_regressor(scenario), adaptation_gain=1e5, Q=1.0)
        >>> full.EB[[0, 3], 0].round(6).tolist()  # x^T E B = 0.0025 e + 0.025125 e_dot per axis
        [0.0025, 0.025125]
        >>> qp.simulate_scenario(scenario, full, horizon=0.05).completed
        True
    """

    name = "full"

    def __init__(self, *args, Q: ArrayLike | float = 1.0, **kwargs) -> None:
        self.Q = Q
        super().__init__(*args, **kwargs)

    def _refresh_law_parameters(self) -> None:
        """The law parameters and ``E`` (22) of the current gains: ``r = (E B)^T x`` (19)."""
        super()._refresh_law_parameters()
        self.E = lyapunov_solution(self._gains, self.Q)
        self.EB = self.E @ INPUT_MATRIX
        self._weighting = np.ascontiguousarray(self.EB.T)
