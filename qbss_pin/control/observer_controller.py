"""The paper's Section 4 controller: model-free velocity observer and adaptation (68)-(69).

Observer (37): ``e_hat_dot = rho + L_v (e - e_hat)``, ``rho_dot = L_p (e - e_hat)``; the position
error ``e = x_o - x_d`` is measured (encoders), its rate is not.

Control (36): ``u = xdd_d - K_v e_hat_dot - K_p e_hat - sigma_hat``. The paper prints ``K_v e_hat``
where the velocity estimate is meant (``K_v`` multiplies a velocity in (42)); ``K_p e_hat`` is
kept as printed: it is what makes the error dynamics (46) ``e_ddot = -K_v s_1 + K_v s_2 +
W_tilde^T Z + eps`` hold, with ``s_1 = e_dot + mu e``, ``s_2 = x_tilde_dot + mu x_tilde``, and so
what the Section 4 proof covers. ``position_error="measured"`` feeds back the measured ``K_p e``
instead (a variant: the error dynamics gain ``-K_p x_tilde``, which the proof does not cover;
docs/fidelity.md).

Adaptation (68)-(69), velocity-free: with ``R = e + x_tilde``, ``x_tilde = e - e_hat``, the law
``W_hat_dot = Gamma^-1 Z (R_dot + mu R)^T - kappa Gamma^-1 W_hat`` needs ``R_dot``, i.e. the
unmeasured velocity. Writing ``W_hat = Gamma^-1 Z R^T + W_2`` moves the derivative onto the
regressor::

    W_2_dot = Gamma^-1 (mu Z R^T - Z_dot R^T) - kappa Gamma^-1 W_hat,

which only needs ``Z_dot``. It is exact for the time input, whose ``Z_dot`` is known. With the
phase input ``Z`` jumps at every wrap of the phase, and so ``W_hat`` jumps by
``Gamma^-1 (Z+ - Z-) R^T`` there (``sigma_hat`` is discontinuous there for every law). With the
error input ``Z_dot = (dZ/de) e_dot`` is formed with the observer's ``e_hat_dot``, which leaves
a residual ``Gamma^-1 (dZ/de) x_tilde_dot R^T`` in ``W_hat_dot``: the velocity-free form is
then an approximation of (68).

Sign: the error dynamics give ``sigma - sigma_hat = W_tilde^T Z`` with ``W_tilde = W - W_hat``;
the derivation in docs/controllers.md gives the + sign here, and the tests show that the
flipped sign tracks worse than no adaptation.
"""

from __future__ import annotations

import numpy as np

from qbss_pin.control.adaptive_controller import AdaptiveTaskSpaceController, Array
from qbss_pin.control.compiled_law import CompiledLaw, reference_writer, regressor_writer
from qbss_pin.control.kernels import (
    force_block,
    frobenius_norm,
    observer_law,
    observer_loop_law,
    observer_weight_norm,
    observer_workspace,
)
from qbss_pin.errors import ParameterError
from qbss_pin.plant.measurements import Measurements
from qbss_pin.utils.overrides import uses_definitions_of


class ObserverController(AdaptiveTaskSpaceController):
    """``observer``: (36), (37), (68)-(69), internal-force control (17)-(18).

    State ``z = [e_hat (3), rho (3), W_2 (3 n_terms x 3, row-major)]``.

    Args:
        *args (Any): As :class:`AdaptiveTaskSpaceController`.
        position_error: ``"estimate"`` (default): (36) as printed, ``K_p e_hat``, the law the
            paper's proof covers; ``"measured"``: ``K_p e`` with the encoders' error, a variant
            that the proof does not cover (see the module docstring).
        **kwargs (Any): As :class:`AdaptiveTaskSpaceController`.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell, trajectory = qp.build_cell(scenario), qp.build_trajectory(scenario)
        >>> observer = qp.ObserverController(
        ...     cell, trajectory, qp.build_regressor(scenario),
        ...     gains=qp.ControlGains(l_v=60.0), adaptation_gain=3000.0)
        >>> observer.n_states  # e_hat (3), rho (3), W_2 (33 x 3)
        105
        >>> result = qp.simulate_scenario(scenario, observer, horizon=0.05)
        >>> result.completed, sorted(result.signals)
        (True, ['sigma_hat', 'u', 'velocity_estimate', 'weight_norm'])
    """

    name = "observer"

    #: The choices of ``position_error``.
    POSITION_ERRORS = ("estimate", "measured")

    def __init__(self, *args, position_error: str = "estimate", **kwargs) -> None:
        if position_error not in self.POSITION_ERRORS:
            raise ParameterError(
                f"position_error = {position_error!r}: use 'estimate' (K_p e_hat, (36) as "
                f"printed) or 'measured' (K_p e, a variant the proof does not cover)"
            )
        self._measured_position_error = 1.0 if position_error == "measured" else 0.0
        super().__init__(*args, **kwargs)
        self.n_states = 6 + self.n_weights + self._force_states

    @property
    def position_error(self) -> str:
        """``"estimate"`` (``K_p e_hat`` in (36), as printed) or ``"measured"`` (``K_p e``)."""
        return "measured" if self._measured_position_error else "estimate"

    def initial_state(self, meas: Measurements) -> Array:
        """``e_hat(0) = e(0)`` (measured), ``rho(0) = 0``, ``W_hat(0) = 0``."""
        x_d, _, _ = self.reference(meas.t)
        e = meas.x_o - x_d
        Z, _ = self.regressor.evaluate(meas.t, e, np.zeros(3))
        R = e  # x_tilde(0) = 0
        W2 = -self.adaptation_sign * self.adaptation_gain[:, None] * np.outer(Z, R)
        force = np.zeros(self._force_states)  # a digital internal-force law's integrators
        return np.concatenate([e, np.zeros(3), W2.reshape(-1), force])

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
        W2 = z[6 : 6 + self.n_weights].reshape(-1, 3)
        # W_hat = Gamma^-1 Z R^T + W_2, so sigma_hat = W_hat^T Z = (Z^T Gamma^-1 Z) R + W_2^T Z
        sigma_hat = self.adaptation_sign * float(gain @ (Z * Z)) * R + W2.T @ Z
        W = W2 if self.kappa == 0.0 else self.adaptation_sign * np.outer(gain * Z, R) + W2
        position = e if self._measured_position_error else e_hat
        u = xdd_d - g.K_v * e_hat_dot - g.K_p * position - sigma_hat  # (36)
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
        observer_law(
            meas.x_o, x_d, xdd_d, Z, Z_dot, z, self.adaptation_gain, self._law_parameters, meas.F_I,
            self.F_Id, u, sigma_hat, e_hat_dot, F_Ic, dz,
        )  # fmt: skip
        self._digital_force(meas, z, F_Ic, dz)
        return u, sigma_hat, e_hat_dot, F_Ic, dz

    def _loop_law(self) -> CompiledLaw | None:
        """:meth:`evaluate` as one compiled right-hand side (:mod:`qbss_pin.control.kernels`).

        For the time and phase inputs (the regressor then depends on time only); the
        parameters as they are when the run starts (workspace:
        :func:`~qbss_pin.control.kernels.observer_workspace`).
        """
        if (
            self.regressor.basis_input == "error"
            or not self._force_law_compiles()
            or not uses_definitions_of(self, ObserverController, ("evaluate", "_law", "reference"))
        ):
            return None
        ws = observer_workspace(
            self.adaptation_gain,
            self._law_parameters,
            self.F_Id,
            force_block(self.internal_force_law, self._grasp_offsets),
        )
        outputs, Z, Z_dot = ws.outputs, ws.Z, ws.Z_dot
        write_reference = reference_writer(self, ws.reference)
        write_regressor = regressor_writer(self.regressor)

        def at_time(t: float) -> None:
            write_reference(t)
            write_regressor(t, Z, Z_dot)

        x_d = ws.reference[0]

        def signals(t: float, Y: Array) -> dict[str, Array]:
            # _signals with x_d and Z at t as at_time wrote them (not evaluated again)
            norm = observer_weight_norm(float(self.adaptation_sign), self.adaptation_gain, Z,
                                        Y[0:3], x_d, Y[12:])  # fmt: skip
            return {"u": outputs[0:3], "sigma_hat": outputs[3:6], "weight_norm": np.array([norm]),
                    "velocity_estimate": outputs[6:9]}  # fmt: skip

        recorded = uses_definitions_of(
            self, ObserverController, ("evaluate_recorded", "signals", "_signals")
        )
        return CompiledLaw(
            observer_loop_law, ws.array, at_time, signals if recorded else None, ws.reference
        )

    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """Voltages (6,) [V] and ``[e_hat_dot, rho_dot, W_2_dot]``."""
        u, _, _, F_Ic, dz = self._law(t, z, meas)
        v = self._voltage_map(meas.J, meas.x_o[2], u, F_Ic)  # (17)
        self._hold_if_saturated(v, dz)
        return v, dz

    def signals(self, t: float, z: Array, meas: Measurements) -> dict[str, Array]:
        """``u``, ``sigma_hat``, ``weight_norm`` and ``velocity_estimate`` (``e_hat_dot``)."""
        return self.evaluate_recorded(t, z, meas)[2]

    def evaluate_recorded(
        self, t: float, z: Array, meas: Measurements
    ) -> tuple[Array, Array, dict[str, Array]]:
        """:meth:`evaluate` and :meth:`signals` from one evaluation of the law."""
        u, sigma_hat, e_hat_dot, F_Ic, dz = self._law(t, z, meas)
        v = self._voltage_map(meas.J, meas.x_o[2], u, F_Ic)  # (17)
        self._hold_if_saturated(v, dz)
        return v, dz, self._signals(t, z, meas.x_o, u, sigma_hat, e_hat_dot)

    def _signals(
        self, t: float, z: Array, x_o: Array, u: Array, sigma_hat: Array, e_hat_dot: Array
    ) -> dict[str, Array]:
        """The recorded signals at ``t``, given the measured pose and the law's outputs."""
        e = x_o - self.reference(t)[0]
        R = e + (e - z[:3])  # (69) with x_tilde = e - e_hat (45), as in _terms
        Z, _ = self.regressor.evaluate(t, e, e_hat_dot)
        # ||W_hat||_F with W_hat = s Gamma Z R^T + W_2, without forming W_hat
        weight_norm = frobenius_norm(float(self.adaptation_sign), self.adaptation_gain, Z, R, z[6:])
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
        if self.regressor.basis_input == "error" or self.internal_force_law is not None:
            return None
        _, _, _, _, Z, Z_dot, _, _, _ = self._terms(t, z, meas)
        g = self.gains
        n, nw = self.n_states, self.n_weights
        s = self.adaptation_sign
        gain = self.adaptation_gain
        c = s * float(np.sum(gain * Z * Z))
        I3 = np.eye(3)
        # du/dz: u = xdd_d - K_v e_hat_dot - K_p e_hat - sigma_hat (or K_p e, measured)
        du = np.zeros((3, n))
        K_p_hat = 0.0 if self._measured_position_error else g.K_p
        du[:, :3] = (g.K_v * g.L_v + c - K_p_hat) * I3  # d/d e_hat (e_hat_dot, e_hat, W_hat)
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
