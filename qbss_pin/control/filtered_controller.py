"""``full-filtered``: the paper's Section 4 controller with the velocity measured.

The like-for-like reference for the observer-based controller: control (36) with the
measured error rate in place of the observer's estimate, and the adaptation (68)-(69) with
``x_tilde = 0`` (so ``R = e``)::

    u = xdd_d - K_v e_dot - K_p e - sigma_hat,
    W_hat_dot = Gamma^-1 (Z (e_dot + mu e)^T - kappa W_hat).

It isolates what the observer costs: law (19) weights the error by ``x^T E B`` (about
``0.0025 e + 0.025 e_dot`` per axis for the paper's gains), law (68) by ``e_dot + mu e``, so
the paper's own pair (``full`` vs ``observer``) differs in more than the observer.
"""

from __future__ import annotations

import numpy as np

from qbss_pin.control.adaptive_controller import WeightStateController


class FilteredErrorController(WeightStateController):
    """``full-filtered``: (36) and (68) with measured velocity (see the module docstring).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell, trajectory = qp.build_cell(scenario), qp.build_trajectory(scenario)
        >>> filtered = qp.FilteredErrorController(
        ...     cell, trajectory, qp.build_regressor(scenario), adaptation_gain=3000.0)
        >>> filtered.name, filtered.n_states  # W_hat (33 x 3), weighted by e_dot + mu e
        ('full-filtered', 99)
        >>> result = qp.simulate_scenario(scenario, filtered, horizon=0.05)
        >>> result.completed, "velocity_estimate" in result.signals  # velocity measured
        (True, False)
    """

    name = "full-filtered"

    def _refresh_law_parameters(self) -> None:
        """The law parameters and the weighting ``[mu I, I]``: ``r = e_dot + mu e`` (68)."""
        super()._refresh_law_parameters()
        eye = np.eye(3)
        self._weighting = np.hstack([self._gains.mu * eye, eye])
