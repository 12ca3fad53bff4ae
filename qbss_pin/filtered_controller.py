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
from numba import njit

from .adaptive_controller import Array, WeightStateController
from .plant import Measurements


class FilteredErrorController(WeightStateController):
    """``full-filtered``: (36) and (68) with measured velocity (see the module docstring)."""

    name = "full-filtered"

    def _law(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array, Array, Array]:
        """``(u, sigma_hat, F_Ic, W_hat_dot)`` (see the module docstring), one compiled call."""
        x_d, xd_d, xdd_d = self.reference(t)
        Z = self._regressor_values(t, meas.x_o, x_d, meas.xd_o, xd_d)
        u, sigma_hat, F_Ic = np.empty(3), np.empty(3), np.empty(6)
        dz = np.empty(self.n_states)
        _filtered_error_law(
            meas.x_o, meas.xd_o, x_d, xd_d, xdd_d, Z, z, self.adaptation_gain, self._law_parameters,
            meas.F_I, self.F_Id, u, sigma_hat, F_Ic, dz,
        )  # fmt: skip
        return u, sigma_hat, F_Ic, dz


@njit(cache=True)
def _filtered_error_law(
    x_o: Array,
    xd_o: Array,
    x_d: Array,
    xd_d: Array,
    xdd_d: Array,
    Z: Array,
    z: Array,
    gain: Array,
    params: Array,
    F_I: Array,
    F_Id: Array,
    u: Array,
    sigma_hat: Array,
    F_Ic: Array,
    W_dot: Array,
) -> None:  # pragma: no cover - compiled
    """Control (36) with measured ``e_dot``, adaptation (68) with ``R = e``, and (18).

    Args:
        x_o: Measured object pose (3,) [m, m, rad]; ``xd_o`` its twist [m/s, m/s, rad/s].
        xd_o: See ``x_o``.
        x_d: Desired pose (3,); ``xd_d``, ``xdd_d`` its twist and acceleration.
        xd_d: See ``x_d``.
        xdd_d: See ``x_d``.
        Z: Regressor (n,), ``n = 3 n_terms``.
        z: Weights ``W_hat`` (n x 3, row-major, flattened).
        gain: Adaptation gains ``Gamma^-1`` (n,).
        params: ``(K_v, K_p, adaptation_sign, kappa, k_internal, mu, ...)``.
        F_I: Measured internal force (6,) [N, N, N m]; ``F_Id`` the desired one.
        F_Id: See ``F_I``.
        u: Output (3,): task-space input.
        sigma_hat: Output (3,): ``W_hat^T Z`` (15).
        F_Ic: Output (6,): ``K_I (F_Id - F_I) + F_Id`` (18).
        W_dot: Output (3 n,): ``Gamma^-1 (Z (e_dot + mu e)^T - kappa W_hat)``, flattened.
    """
    K_v, K_p, sign, kappa, k_internal = params[0], params[1], params[2], params[3], params[4]
    mu = params[5]
    n = Z.shape[0]
    e = np.empty(3)
    e_dot = np.empty(3)
    filtered = np.empty(3)  # R_dot + mu R with R = e
    for j in range(3):
        e[j] = x_o[j] - x_d[j]
        e_dot[j] = xd_o[j] - xd_d[j]
        filtered[j] = e_dot[j] + mu * e[j]
    for j in range(3):
        s = 0.0
        for i in range(n):
            s += z[3 * i + j] * Z[i]
        sigma_hat[j] = s  # (15)
        u[j] = xdd_d[j] - K_v * e_dot[j] - K_p * e[j] - s  # (36) with the measured e_dot
    for i in range(n):  # (68) with R = e
        for j in range(3):
            W_dot[3 * i + j] = gain[i] * (sign * (Z[i] * filtered[j]) - kappa * z[3 * i + j])
    for k in range(6):  # (18)
        F_Ic[k] = k_internal * (F_Id[k] - F_I[k]) + F_Id[k]
