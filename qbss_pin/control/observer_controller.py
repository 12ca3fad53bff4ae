"""The paper's Section 4 controller: model-free velocity observer and adaptation (68)-(69).

Observer (37): ``e_hat_dot = rho + L_v (e - e_hat)``, ``rho_dot = L_p (e - e_hat)``; the position
error ``e = x_o - x_d`` is measured (encoders), its rate is not.

Control (36): ``u = xdd_d - K_v e_hat_dot - K_p e - sigma_hat``. The paper prints ``K_v e_hat``
where the velocity estimate is meant, and ``K_p e_hat`` where we use the measured ``e`` (DESIGN
section 6: the two differ by < 1 % on the default cell).

Adaptation (68)-(69), velocity-free: with ``R = e + x_tilde``, ``x_tilde = e - e_hat``, the law
``W_hat_dot = Gamma^-1 Z (R_dot + mu R)^T - kappa Gamma^-1 W_hat`` needs ``R_dot``, i.e. the
unmeasured velocity. Writing ``W_hat = Gamma^-1 Z R^T + W_2`` moves the derivative onto the
regressor::

    W_2_dot = Gamma^-1 (mu Z R^T - Z_dot R^T) - kappa Gamma^-1 W_hat,

which only needs ``Z_dot`` (known: the basis input is time, or the measured error with the
observer's rate). Sign: the error dynamics give ``sigma - sigma_hat = W_tilde^T Z`` with
``W_tilde = W - W_hat``; the derivation in docs/controllers.md gives the + sign here, and the
tests show that the flipped sign tracks worse than no adaptation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from qbss_pin.control.adaptive_controller import AdaptiveTaskSpaceController, Array
from qbss_pin.plant.cooperative_plant import Measurements
from qbss_pin.simulation.kernels.loop import (
    LoopLaw,
    loop_assembly,
    loop_mechanics,
    reference_writer,
    regressor_writer,
    uses_definitions_of,
)


class ObserverController(AdaptiveTaskSpaceController):
    """``observer``: (36), (37), (68)-(69), internal-force control (17)-(18).

    State ``z = [e_hat (3), rho (3), W_2 (3 n_terms x 3, row-major)]``.
    """

    name = "observer"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.n_states = 6 + self.n_weights

    def initial_state(self, meas: Measurements) -> Array:
        """``e_hat(0) = e(0)`` (measured), ``rho(0) = 0``, ``W_hat(0) = 0``."""
        x_d, _, _ = self.reference(meas.t)
        e = meas.x_o - x_d
        Z, _ = self.regressor.evaluate(meas.t, e, np.zeros(3))
        R = e  # x_tilde(0) = 0
        W2 = -self.adaptation_sign * self.adaptation_gain[:, None] * np.outer(Z, R)
        return np.concatenate([e, np.zeros(3), W2.reshape(-1)])

    def _terms(self, t: float, z: Array, meas: Measurements):
        x_d, _, xdd_d = self.reference(t)
        g = self.gains
        e = meas.x_o - x_d
        e_hat, rho = z[:3], z[3:6]
        x_tilde = e - e_hat  # (45)
        e_hat_dot = rho + g.L_v * x_tilde  # (37)
        R = e + x_tilde  # (69)
        Z, Z_dot = self.regressor.evaluate(t, e, e_hat_dot)
        gain = self.adaptation_gain
        W2 = z[6:].reshape(-1, 3)
        # W_hat = Gamma^-1 Z R^T + W_2, so sigma_hat = W_hat^T Z = (Z^T Gamma^-1 Z) R + W_2^T Z
        sigma_hat = self.adaptation_sign * float(gain @ (Z * Z)) * R + W2.T @ Z
        W = W2 if self.kappa == 0.0 else self.adaptation_sign * np.outer(gain * Z, R) + W2
        u = xdd_d - g.K_v * e_hat_dot - g.K_p * e - sigma_hat  # (36)
        return e, x_tilde, e_hat_dot, R, Z, Z_dot, W, sigma_hat, u

    def _law(self, t: float, z: Array, meas: Measurements) -> tuple[Array, ...]:
        """``(u, sigma_hat, e_hat_dot, F_Ic, dz)`` of (36)-(37), (68)-(69), (18), compiled."""
        x_d, _, xdd_d = self.reference(t)
        if self.regressor.basis_input == "error":
            e = meas.x_o - x_d
            e_hat_dot = z[3:6] + self.gains.L_v * (e - z[:3])  # (37)
            Z, Z_dot = self.regressor.evaluate(t, e, e_hat_dot)
        else:
            Z, Z_dot = self.regressor.evaluate(t, self._zeros3, self._zeros3)
        u, sigma_hat, e_hat_dot, F_Ic = np.empty(3), np.empty(3), np.empty(3), np.empty(6)
        dz = np.empty(self.n_states)
        _observer_law(
            meas.x_o, x_d, xdd_d, Z, Z_dot, z, self.adaptation_gain, self._law_parameters, meas.F_I,
            self.F_Id, u, sigma_hat, e_hat_dot, F_Ic, dz,
        )  # fmt: skip
        return u, sigma_hat, e_hat_dot, F_Ic, dz

    def _loop_law(self) -> LoopLaw | None:
        """:meth:`evaluate` as one compiled right-hand side (:mod:`qbss_pin.simulation.kernels.loop`).

        For the time and phase inputs (the regressor then depends on time only). Workspace:
        reference (9), ``Z`` (n), ``Z_dot`` (n), ``Gamma^-1`` (n), the law parameters (8),
        ``F_Id`` (6), then the outputs ``u``, ``sigma_hat``, ``e_hat_dot`` (3 each) and
        ``F_Ic`` (6) of the last call; the parameters as they are when the run starts.
        """
        if self.regressor.basis_input == "error" or not uses_definitions_of(
            self, ObserverController, ("evaluate", "_law", "reference")
        ):
            return None
        n = self.regressor.size
        workspace = np.concatenate(
            [np.zeros(9 + 2 * n), self.adaptation_gain, self._law_parameters, self.F_Id,
             np.zeros(15)]
        )  # fmt: skip
        outputs = workspace[-15:]
        write_reference, reference = reference_writer(self, workspace)
        write_regressor = regressor_writer(self.regressor)
        Z, Z_dot = workspace[9 : 9 + n], workspace[9 + n : 9 + 2 * n]

        def at_time(t: float) -> None:
            write_reference(t)
            write_regressor(t, Z, Z_dot)

        def signals(t: float, Y: Array) -> dict[str, Array]:
            return self._signals(t, Y[12:], Y[0:3], outputs[0:3], outputs[3:6], outputs[6:9])

        recorded = uses_definitions_of(
            self, ObserverController, ("evaluate_recorded", "signals", "_signals")
        )
        return LoopLaw(
            _observer_loop_rate, workspace, at_time, signals if recorded else None, reference
        )

    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """Voltages (6,) [V] and ``[e_hat_dot, rho_dot, W_2_dot]``."""
        u, _, _, F_Ic, dz = self._law(t, z, meas)
        return self._voltage_map(meas.J, meas.x_o[2], u, F_Ic), dz  # (17)

    def signals(self, t: float, z: Array, meas: Measurements) -> dict[str, Array]:
        """``u``, ``sigma_hat``, ``weight_norm`` and ``velocity_estimate`` (``e_hat_dot``)."""
        return self.evaluate_recorded(t, z, meas)[2]

    def evaluate_recorded(
        self, t: float, z: Array, meas: Measurements
    ) -> tuple[Array, Array, dict[str, Array]]:
        """:meth:`evaluate` and :meth:`signals` from one evaluation of the law."""
        u, sigma_hat, e_hat_dot, F_Ic, dz = self._law(t, z, meas)
        v = self._voltage_map(meas.J, meas.x_o[2], u, F_Ic)  # (17)
        return v, dz, self._signals(t, z, meas.x_o, u, sigma_hat, e_hat_dot)

    def _signals(
        self, t: float, z: Array, x_o: Array, u: Array, sigma_hat: Array, e_hat_dot: Array
    ) -> dict[str, Array]:
        """The recorded signals at ``t``, given the measured pose and the law's outputs."""
        e = x_o - self.reference(t)[0]
        R = e + (e - z[:3])  # (69) with x_tilde = e - e_hat (45), as in _terms
        Z, _ = self.regressor.evaluate(t, e, e_hat_dot)
        # ||W_hat||_F with W_hat = s Gamma Z R^T + W_2, without forming W_hat
        weight_norm = _weight_norm(float(self.adaptation_sign), self.adaptation_gain, Z, R, z[6:])
        return {
            "u": u,
            "sigma_hat": sigma_hat,
            "weight_norm": np.array([weight_norm]),
            "velocity_estimate": e_hat_dot,
        }

    def state_jacobian(self, t: float, z: Array, meas: Measurements):
        """Analytic ``dv/dz`` and ``d(z_dot)/dz`` for time or phase inputs (else ``None``).

        With the error input, ``Z_dot`` depends on the observer state and the engine falls
        back to finite differences.
        """
        if self.regressor.basis_input == "error":
            return None
        _, _, _, _, Z, Z_dot, _, _, _ = self._terms(t, z, meas)
        g = self.gains
        n, nw = self.n_states, self.n_weights
        s = self.adaptation_sign
        gain = self.adaptation_gain
        c = s * float(np.sum(gain * Z * Z))
        I3 = np.eye(3)
        # du/dz: u = xdd_d - K_v e_hat_dot - K_p e - sigma_hat
        du = np.zeros((3, n))
        du[:, :3] = (g.K_v * g.L_v + c) * I3  # d/d e_hat (via e_hat_dot and W_hat)
        du[:, 3:6] = -g.K_v * I3  # d/d rho
        du[:, 6:] = -(Z[None, :, None] * I3[:, None, :]).reshape(3, nw)  # d sigma_hat_j / dW2_ij
        dv = self.voltage_input_map(meas) @ du
        J = np.zeros((n, n))
        J[:3, :3] = -g.L_v * I3
        J[:3, 3:6] = I3
        J[3:6, :3] = -g.L_p * I3
        # W2_dot_ij = g_i (s (mu Z_i - Zdot_i) R_j - kappa W_ij),  dR/de_hat = -I,
        # dW_ij/de_hat_k = -s g_i Z_i delta_jk,  dW_ij/dW2_ij = 1
        row = gain * (-s * (g.mu * Z - Z_dot) + self.kappa * s * gain * Z)  # per i
        block = (row[:, None, None] * I3[None, :, :]).reshape(nw, 3)
        J[6:, :3] = block
        J[6:, 6:] = np.diag(np.repeat(-self.kappa * gain, 3))
        return dv, J


@njit(cache=True)
def _weight_norm(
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
def _observer_law(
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
        params: ``(K_v, K_p, adaptation_sign, kappa, k_internal, mu, L_v, L_p)``.
        F_I: Measured internal force (6,) [N, N, N m]; ``F_Id`` the desired one.
        F_Id: See ``F_I``.
        u: Output (3,): task-space input (36).
        sigma_hat: Output (3,): ``W_hat^T Z`` with ``W_hat = Gamma^-1 Z R^T + W_2``.
        e_hat_dot: Output (3,): the velocity estimate of (37).
        F_Ic: Output (6,): ``K_I (F_Id - F_I) + F_Id`` (18).
        dz: Output (6 + 3 n,): ``[e_hat_dot, rho_dot, W_2_dot]``.
    """
    K_v, K_p, sign, kappa, k_internal = params[0], params[1], params[2], params[3], params[4]
    mu, L_v, L_p = params[5], params[6], params[7]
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
        u[j] = xdd_d[j] - K_v * e_hat_dot[j] - K_p * e[j] - sigma_hat[j]  # (36)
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
def _observer_loop_rate(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    Y: Array,
    plant_ws: Array,
    law: Array,
    out: Array,
) -> float:  # pragma: no cover - compiled
    """Plant + ``observer`` ``dY/dt`` in one call (a ``LoopLaw`` ``rate``)."""
    n = (Y.shape[0] - 18) // 3
    xdd, F_I = loop_mechanics(velocity, M, h, bias1, bias2, Y, plant_ws)
    g = 9 + 2 * n  # start of the gains (n), then parameters (8), F_Id (6), the outputs (15)
    o = g + n + 14
    u, sigma_hat, e_hat_dot = law[o : o + 3], law[o + 3 : o + 6], law[o + 6 : o + 9]
    F_Ic = law[o + 9 : o + 15]
    _observer_law(
        Y[0:3], law[0:3], law[6:9], law[9 : 9 + n], law[9 + n : g], Y[12:], law[g : g + n],
        law[g + n : g + n + 8], F_I, law[g + n + 8 : g + n + 14], u, sigma_hat, e_hat_dot,
        F_Ic, out[12:],
    )  # fmt: skip
    return loop_assembly(velocity, Y, plant_ws, u, F_Ic, xdd, out)
