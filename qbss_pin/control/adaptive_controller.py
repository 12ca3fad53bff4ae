"""What the paper's adaptive task-space controllers share.

Every controller computes a task-space input ``u`` (the paper's (11) or (36)), maps it to the
six motor voltages with the internal-force loop (17)-(18)::

    v = J_e^T(q) F_Ic + J_e^T(q) pinv(J_o^T(x_o)) u,     F_Ic = K_I (F_Id - F_I) + F_Id,

and approximates the lumped uncertainty ``sigma`` of (9)-(10) by ``sigma_hat = W_hat^T Z`` (15)
with the regressor of :mod:`qbss_pin.approximation.regressor`. It reads only :class:`Measurements`
(encoder
kinematics, wrist forces and, for full-state control, the object twist); it never calls the
plant's dynamics.

The adaptation gain is ``Gamma_sigma^-1``: the paper gives the learning matrix
``Gamma_sigma = 1e-5 I_33``, i.e. an adaptation gain of 1e5. ``adaptation_sign = -1`` flips the
sign of every adaptation law; it exists to show that the sign derived in docs/ is the one that
works (a test runs both).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.compiled_law import CompiledLaw, reference_writer, regressor_writer
from qbss_pin.control.controller import Controller
from qbss_pin.control.gains import ControlGains
from qbss_pin.control.internal_force import (
    DigitalInternalForceLaw,
    internal_force_demand,
    internal_force_sample_bound,
)
from qbss_pin.control.kernels import (
    force_block,
    weight_state_law,
    weight_state_loop_law,
    weight_state_workspace,
)
from qbss_pin.control.trajectories import Trajectory
from qbss_pin.errors import ParameterError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.plant.measurements import Measurements
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.overrides import uses_definitions_of

Array = NDArray[np.float64]


@checked_arguments
class AdaptiveTaskSpaceController(Controller):
    """Base of the three q-BSS adaptive controllers (``full``, ``observer``, ``full-filtered``).

    Args:
        cell: The cell's kinematics (Jacobians, grasp matrix); its dynamics are never used.
        trajectory: Desired object trajectory.
        regressor: The regressor ``Z_sigma``.
        gains: The gains of (38)-(41) and ``K_I``.
        adaptation_gain: ``Gamma_sigma^-1``: a scalar or one value per regressor entry (>= 0;
            0 switches adaptation off).
        kappa: Sigma-modification ``kappa >= 0`` (0 as in the paper's Result 1).
        F_Id: Desired internal force (6,) [N, N, N m]; zero by default.
        adaptation_sign: +1 (the derived law) or -1 (flipped, for experiments).
        internal_force_law: ``None`` for the paper's (18) with ``gains.k_internal``, or a
            :class:`~qbss_pin.control.internal_force.DigitalInternalForceLaw` for sampled
            data (its 12 integrator states follow the controller's own).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell, trajectory = qp.build_cell(scenario), qp.build_trajectory(scenario)
        >>> regressor = qp.build_regressor(scenario)  # 33 entries
        >>> classes = (qp.FullStateController, qp.ObserverController, qp.FilteredErrorController)
        >>> controllers = [
        ...     cls(cell, trajectory, regressor, gains=qp.ControlGains(), adaptation_gain=3000.0)
        ...     for cls in classes
        ... ]
        >>> [(c.name, c.n_states) for c in controllers]  # W_hat (33 x 3) adapted by each
        [('full', 99), ('observer', 105), ('full-filtered', 99)]
        >>> all(isinstance(c, qp.AdaptiveTaskSpaceController) for c in controllers)
        True
        >>> controllers[0].gains = qp.ControlGains(k_v=12.0)  # gains may change between runs
        >>> controllers[0].gains.K_v  # [1/s]
        17.0
    """

    def __init__(
        self,
        cell: CooperativeCell,
        trajectory: Trajectory,
        regressor: Regressor,
        gains: ControlGains | None = None,
        adaptation_gain: float | ArrayLike = 1e5,
        kappa: float = 0.0,
        F_Id: ArrayLike | None = None,
        adaptation_sign: int = 1,
        internal_force_law: DigitalInternalForceLaw | None = None,
    ) -> None:
        self.cell = cell
        self.internal_force_law = internal_force_law
        self._force_states = 0 if internal_force_law is None else internal_force_law.n_states
        self._grasp_offsets = np.ascontiguousarray(np.ravel(cell.grasp_offsets), dtype=float)
        self.trajectory = trajectory
        self.regressor = regressor
        self._gains = gains or ControlGains()
        gain = np.broadcast_to(np.asarray(adaptation_gain, dtype=float), (regressor.size,))
        if not np.all(np.isfinite(gain)) or np.any(gain < 0):
            raise ParameterError(
                f"adaptation_gain = {adaptation_gain!r}: must be finite and >= 0 "
                f"(a scalar or {regressor.size} values)"
            )
        if not (math.isfinite(kappa) and kappa >= 0):
            raise ParameterError(f"kappa = {kappa!r}: must be finite and >= 0")
        if adaptation_sign not in (1, -1):
            raise ParameterError(f"adaptation_sign = {adaptation_sign!r}: use +1 or -1")
        self.adaptation_gain = gain.copy()
        self._kappa = float(kappa)
        self.F_Id = internal_force_demand(cell, trajectory, F_Id)
        self._adaptation_sign = adaptation_sign
        self.n_weights = regressor.size * 3
        self._unit_u = np.eye(3)
        self._reference_t: float | None = None
        self._reference_value: tuple[Array, Array, Array] = trajectory.evaluate(0.0)
        self._zeros3 = np.zeros(3)
        self._zeros6 = np.zeros(6)
        #: The cell's voltage map (17), looked up once (the hot path calls it every time).
        self._voltage_map = cell.task_space_voltages_from_jacobians
        self._refresh_law_parameters()

    # ------------------------------------------------------------------ parameters
    # Properties, so that the compiled laws' parameter vector follows any change.
    @property
    def gains(self) -> ControlGains:
        """The gains of (38)-(41) and ``K_I``."""
        return self._gains

    @gains.setter
    def gains(self, value: ControlGains) -> None:
        self._gains = value
        self._refresh_law_parameters()

    @property
    def kappa(self) -> float:
        """Sigma-modification ``kappa >= 0``."""
        return self._kappa

    @kappa.setter
    def kappa(self, value: float) -> None:
        self._kappa = float(value)
        self._refresh_law_parameters()

    @property
    def adaptation_sign(self) -> int:
        """+1 (the derived adaptation law) or -1 (flipped)."""
        return self._adaptation_sign

    @adaptation_sign.setter
    def adaptation_sign(self, value: int) -> None:
        self._adaptation_sign = value
        self._refresh_law_parameters()

    #: 1.0 when the task input feeds back the measured position error ``K_p e``; the observer
    #: sets 0.0 for the printed ``K_p e_hat`` of (36) (read by the compiled observer law).
    _measured_position_error: float = 1.0

    def _refresh_law_parameters(self) -> None:
        """``(K_v, K_p, adaptation_sign, kappa, k_internal, mu, L_v, L_p, measured_e)``."""
        g = self._gains
        self._law_parameters = np.array(
            [g.K_v, g.K_p, self._adaptation_sign, self._kappa, g.k_internal, g.mu, g.L_v, g.L_p,
             self._measured_position_error],
            dtype=float,
        )  # fmt: skip

    # ------------------------------------------------------------------ shared pieces
    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """Desired pose, twist and acceleration at ``t``.

        The last value is reused while ``t`` repeats: treat the arrays as read-only.
        """
        if t != self._reference_t:
            self._reference_t, self._reference_value = t, self.trajectory.evaluate(t)
        return self._reference_value

    def _regressor_values(
        self, t: float, x_o: Array, x_d: Array, rate: Array, rate_d: Array
    ) -> Array:
        """``Z_sigma`` at ``t`` (the errors are formed only for the error input)."""
        if self.regressor.basis_input == "error":
            return self.regressor.evaluate(t, x_o - x_d, rate - rate_d)[0]
        return self.regressor.evaluate(t, self._zeros3, self._zeros3)[0]

    def _digital_force(self, meas: Measurements, z: Array, F_Ic: Array, dz: Array) -> None:
        """With a digital internal-force law: its ``F_Ic`` and integrator rates, in place."""
        law = self.internal_force_law
        if law is not None:
            n = self._force_states
            law.command(
                meas.F_I, self.F_Id, z[len(z) - n :], F_Ic, dz[len(dz) - n :],
                meas.x_o[2], self._grasp_offsets,
            )  # fmt: skip

    def _force_law_compiles(self) -> bool:
        """Whether the internal-force law runs in the compiled law (not with anti-windup)."""
        law = self.internal_force_law
        if law is None:
            return True
        return (
            type(law) is DigitalInternalForceLaw
            and law.voltage_limit is None
            and uses_definitions_of(self, AdaptiveTaskSpaceController, ("_digital_force",))
        )

    def _hold_if_saturated(self, v: Array, dz: Array) -> None:
        """Anti-windup of a digital internal-force law (its integrators hold at the limit)."""
        law = self.internal_force_law
        if law is not None:
            law.hold_if_saturated(v, dz[len(dz) - self._force_states :])

    def voltages(self, meas: Measurements, u: Array) -> Array:
        """(17)-(18): ``v = J_e^T F_Ic + J_e^T pinv(J_o^T) u`` [V]."""
        F_Ic = self.gains.k_internal * (self.F_Id - meas.F_I) + self.F_Id  # (18)
        return self.cell.task_space_voltages_from_jacobians(meas.J, meas.x_o[2], u, F_Ic)

    def voltage_input_map(self, meas: Measurements) -> Array:
        """``dv/du = J_e^T pinv(J_o^T)`` (6x3) at the measured configuration."""
        cell, phi = self.cell, meas.x_o[2]
        return np.column_stack(
            [
                cell.task_space_voltages_from_jacobians(meas.J, phi, self._unit_u[k], self._zeros6)
                for k in range(3)
            ]
        )

    def sampled_data_warnings(self, rate: float) -> list[str]:
        """A plain warning when ``K_I`` makes the sampled internal-force loop unstable at ``rate``.

        With a zero-order hold and rigid grasps the internal force follows, per sample,
        ``f+ = (a - (1 - a) G) f`` with ``a = exp(-R T / L)`` and ``G = K_I K_m / (r R)``
        (the motor's electrical lag, :func:`internal_force_sample_bound`): stable if and only
        if ``(1 - a) G < 1 + a``.
        """
        motors = self.cell.motors
        law = self.internal_force_law
        if motors is not None and law is not None:
            radius = law.nominal_spectral_radius(motors[0], rate, law.delay)
            if radius < 1.0:
                return []
            return [
                f"the digital internal-force law (k_p = {law.k_p:.4g}, k_i = {law.k_i:.4g}, "
                f"k_ii = {law.k_ii:.4g}) is unstable at {rate:g} Hz with {law.delay} samples "
                f"of delay: its nominal one-sample map has spectral radius {radius:.4g} >= 1; "
                f"design it for this rate (DigitalInternalForceLaw.design)"
            ]
        if motors is None or self.gains.k_internal == 0:
            return []
        a, limit = internal_force_sample_bound(motors[0], rate)
        if self.gains.k_internal < limit:
            return []
        loop_gain = (1.0 - a) * self.gains.k_internal * motors[0].joint_torque_per_ampere
        loop_gain /= motors[0].resistance
        return [
            f"K_I = {self.gains.k_internal:g} is too large for sampled-data control at "
            f"{rate:g} Hz: the internal force follows f+ = (a - (1 - a) G) f per sample with "
            f"(1 - a) G = {loop_gain:.3g} >= 1 + a = {1.0 + a:.3g} (a = exp(-R T/L), "
            f"G = K_I K_m/(r R)); lower K_I below {limit:.3g} or raise the rate"
        ]


class WeightStateController(AdaptiveTaskSpaceController):
    """An adaptive controller whose state is the weights ``W_hat`` alone.

    ``full`` and ``full-filtered``. Both run control (11) = (36) with the measured error rate,
    the approximation (15), the internal-force command (18) and the adaptation

        ``W_hat_dot = Gamma^-1 (Z r^T - kappa W_hat)``,   ``r = C [e; e_dot]``,

    and differ only in the weighting ``C`` (3x6) of the error: ``(E B)^T`` for (19), ``[mu I, I]``
    for (68) with ``R = e``. A subclass sets ``_weighting``; the law is one compiled call
    (:func:`weight_state_law`), and the voltages (17), the recorded signals and the state
    Jacobian (the law is linear in ``W_hat``) follow from it here.
    """

    #: ``C`` (3x6, C-contiguous) of the adaptation signal ``r = C [e; e_dot]``.
    _weighting: Array

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.n_states = self.n_weights + self._force_states

    def _law(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array, Array, Array]:
        """``(u, sigma_hat, F_Ic, W_hat_dot)`` at ``t``, one compiled call."""
        x_d, xd_d, xdd_d = self.reference(t)
        Z = self._regressor_values(t, meas.x_o, x_d, meas.xd_o, xd_d)
        u, sigma_hat, F_Ic = np.empty(3), np.empty(3), np.empty(6)
        dz = np.empty(self.n_states)
        weight_state_law(
            meas.x_o, meas.xd_o, x_d, xd_d, xdd_d, Z, z, self._weighting, self.adaptation_gain,
            self._law_parameters, meas.F_I, self.F_Id, u, sigma_hat, F_Ic, dz,
        )  # fmt: skip
        self._digital_force(meas, z, F_Ic, dz)
        return u, sigma_hat, F_Ic, dz

    def _loop_law(self) -> CompiledLaw | None:
        """:meth:`evaluate` as one compiled right-hand side (:mod:`qbss_pin.control.kernels`).

        For the time and phase inputs (the regressor then depends on time only); the
        parameters as they are when the run starts (workspace:
        :func:`~qbss_pin.control.kernels.weight_state_workspace`).
        """
        names = ("evaluate", "_law", "reference", "_regressor_values")
        if (
            self.regressor.basis_input == "error"
            or not self._force_law_compiles()
            or not uses_definitions_of(self, WeightStateController, names)
        ):
            return None
        ws = weight_state_workspace(
            self._weighting,
            self.adaptation_gain,
            self._law_parameters,
            self.F_Id,
            force_block(self.internal_force_law, self._grasp_offsets),
        )
        outputs, Z, Z_dot = ws.outputs, ws.Z, ws.Z_dot  # this law does not read Z_dot
        write_reference = reference_writer(self, ws.reference)
        write_regressor = regressor_writer(self.regressor)

        def at_time(t: float) -> None:
            write_reference(t)
            write_regressor(t, Z, Z_dot)

        n_weights = self.n_weights

        def signals(t: float, Y: Array) -> dict[str, Array]:
            return self._signals(Y[12 : 12 + n_weights], outputs[0:3], outputs[3:6])

        recorded = uses_definitions_of(
            self, WeightStateController, ("evaluate_recorded", "signals", "_signals")
        )
        return CompiledLaw(
            weight_state_loop_law, ws.array, at_time, signals if recorded else None, ws.reference
        )

    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """Voltages (6,) [V] and ``W_hat_dot`` (flattened 3 n_terms x 3)."""
        u, _, F_Ic, dz = self._law(t, z, meas)
        v = self._voltage_map(meas.J, meas.x_o[2], u, F_Ic)  # (17)
        self._hold_if_saturated(v, dz)
        return v, dz

    def signals(self, t: float, z: Array, meas: Measurements) -> dict[str, Array]:
        """``u``, ``sigma_hat`` and ``weight_norm`` at a recorded sample."""
        return self.evaluate_recorded(t, z, meas)[2]

    def evaluate_recorded(
        self, t: float, z: Array, meas: Measurements
    ) -> tuple[Array, Array, dict[str, Array]]:
        """:meth:`evaluate` and :meth:`signals` from one evaluation of the law."""
        u, sigma_hat, F_Ic, dz = self._law(t, z, meas)
        v = self._voltage_map(meas.J, meas.x_o[2], u, F_Ic)  # (17)
        self._hold_if_saturated(v, dz)
        return v, dz, self._signals(z[: self.n_weights], u, sigma_hat)

    @staticmethod
    def _signals(z: Array, u: Array, sigma_hat: Array) -> dict[str, Array]:
        """The recorded signals, given the weights ``z``, the law's ``u`` and ``sigma_hat``."""
        weight_norm = math.sqrt(float(z @ z))  # ||W_hat||_F, as np.linalg.norm computes it
        return {"u": u, "sigma_hat": sigma_hat, "weight_norm": np.array([weight_norm])}

    def state_jacobian(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """``dv/dz`` (6 x n) and ``d(z_dot)/dz`` (n x n): the law is linear in ``W_hat``.

        ``None`` with a digital internal-force law (the engine differences the controller).
        """
        if self.internal_force_law is not None:
            return None
        x_d, xd_d, _ = self.reference(t)
        Z = self._regressor_values(t, meas.x_o, x_d, meas.xd_o, xd_d)
        Mv = self.voltage_input_map(meas)  # dv/du
        dv_dz = -(Mv[:, None, :] * Z[None, :, None]).reshape(6, -1)  # du_j/dW_ij = -Z_i
        dzdot_dz = np.diag(np.repeat(-self.kappa * self.adaptation_gain, 3))
        return dv_dz, dzdot_dz


def lyapunov_solution(gains: ControlGains, Q: ArrayLike | float = 1.0) -> Array:
    """``E`` (6x6) solving ``A^T E + E A + Q = 0`` (22) for ``A = [[0, I], [-K_p, -K_v]]`` (13).

    Args:
        gains: Provide ``K_p`` and ``K_v``.
        Q: Symmetric positive definite 6x6, or a scalar ``c`` for ``c I_6``.
    """
    Q_matrix = np.asarray(Q, dtype=float)
    if Q_matrix.ndim == 0:
        Q_matrix = float(Q_matrix) * np.eye(6)
    if Q_matrix.shape != (6, 6) or not np.allclose(Q_matrix, Q_matrix.T):
        raise ParameterError("Q must be a symmetric 6x6 matrix or a positive scalar")
    if np.min(np.linalg.eigvalsh(Q_matrix)) <= 0:
        raise ParameterError("Q must be positive definite")
    return _lyapunov(gains.K_p, gains.K_v, Q_matrix.tobytes()).copy()


@functools.lru_cache(maxsize=64)  # a study builds its controllers again for every run
def _lyapunov(K_p: float, K_v: float, Q_bytes: bytes) -> Array:
    """:func:`lyapunov_solution` for gains ``K_p``, ``K_v`` and the 6x6 ``Q`` (its bytes)."""
    from scipy.linalg import solve_continuous_lyapunov

    A = _system_matrix(K_p, K_v)
    Q = np.frombuffer(Q_bytes).reshape(6, 6)
    # SciPy solves A X + X A^H = Q; with A -> A^T and Q -> -Q this is (22).
    return solve_continuous_lyapunov(A.T, -Q)


def system_matrix(gains: ControlGains) -> Array:
    """``A = [[0, I_3], [-K_p I_3, -K_v I_3]]`` of (13)."""
    return _system_matrix(gains.K_p, gains.K_v)


def _system_matrix(K_p: float, K_v: float) -> Array:
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3:, :3] = -K_p * np.eye(3)
    A[3:, 3:] = -K_v * np.eye(3)
    return A


INPUT_MATRIX = np.vstack([np.zeros((3, 3)), np.eye(3)])  # B of (13)
