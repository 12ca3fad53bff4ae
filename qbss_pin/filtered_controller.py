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

from .adaptive_controller import AdaptiveTaskSpaceController, Array
from .plant import Measurements


class FilteredErrorController(AdaptiveTaskSpaceController):
    """``full-filtered``: (36) and (68) with measured velocity (see the module docstring)."""

    name = "full-filtered"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.n_states = self.n_weights

    def _terms(self, t: float, z: Array, meas: Measurements):
        x_d, xd_d, xdd_d = self.reference(t)
        e = meas.x_o - x_d
        e_dot = meas.xd_o - xd_d
        Z, _ = self.regressor.evaluate(t, e, e_dot)
        W = z.reshape(-1, 3)
        sigma_hat = W.T @ Z
        g = self.gains
        u = xdd_d - g.K_v * e_dot - g.K_p * e - sigma_hat
        return e, e_dot, Z, W, sigma_hat, u

    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """Voltages (6,) [V] and ``W_hat_dot`` (flattened)."""
        e, e_dot, Z, W, _, u = self._terms(t, z, meas)
        filtered = e_dot + self.gains.mu * e  # R_dot + mu R with R = e
        W_dot = self.adaptation_gain[:, None] * (
            self.adaptation_sign * np.outer(Z, filtered) - self.kappa * W
        )
        return self.voltages(meas, u), W_dot.reshape(-1)

    def signals(self, t: float, z: Array, meas: Measurements) -> dict[str, Array]:
        """``u``, ``sigma_hat`` and ``weight_norm``."""
        _, _, _, W, sigma_hat, u = self._terms(t, z, meas)
        return {"u": u, "sigma_hat": sigma_hat, "weight_norm": np.array([np.linalg.norm(W)])}

    def state_jacobian(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """``dv/dz`` and ``d(z_dot)/dz``: linear in ``W_hat`` as for ``full``."""
        _, _, Z, _, _, _ = self._terms(t, z, meas)
        Mv = self.voltage_input_map(meas)
        dv_dz = -(Mv[:, None, :] * Z[None, :, None]).reshape(6, -1)
        dzdot_dz = np.diag(np.repeat(-self.kappa * self.adaptation_gain, 3))
        return dv_dz, dzdot_dz
