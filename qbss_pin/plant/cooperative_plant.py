"""The electrically driven closed chain: cooperative cell + six DC motors.

State ``y = [x_o (3), xd_o (3), I (6)]``: object pose [m, m, rad], object twist
[m/s, m/s, rad/s] and armature currents [A]. The joint angles are not states: the closed-form
inverse kinematics of the cell gives them from ``x_o`` on the fixed elbow branch, so the loop
closes to rounding at every evaluation. Equations (DESIGN section 2):

    joints:  Mbar qdd + C qd + B qd + G + tau_d = K_t I - J_e^T F,   K_t = K_m / r
    object:  M_o xdd_o + G_o = J_o^T F
    motors:  L dI/dt = v - R I - K_e qd,                             K_e = K_b / r

with ``Mbar`` and ``B`` including the rotors' reflected inertia and damping. The inputs are the
six voltages ``v`` [V] (optionally saturated; with motor current limits, applied by
current-limiting drives, :meth:`CooperativePlant.drive_voltages`) and the disturbance
``tau_d(t)``. A controller
sees :class:`Measurements`: what encoders, wrist force sensors and (for full-state control) a
velocity sensor give, optionally with noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.model.cooperative_cell import CooperativeCell, _raise_singular
from qbss_pin.model.kernels import (
    VelocityBuffers,
    closed_chain_ik_into,
    closed_chain_velocity_bias_block,
    closed_chain_velocity_block,
    internal_force,
    velocity_buffers,
)
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.drives import MotorDrives
from qbss_pin.plant.kernels import (
    MECHANICS_BLOCK,
    current_sensitivity,
    paper_disturbance_into,
    plant_mechanics_block,
    plant_state_rate_block,
)
from qbss_pin.plant.measurements import Measurements, SensorNoise
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]

#: Slices of the plant state vector.
POSE, TWIST, CURRENT = slice(0, 3), slice(3, 6), slice(6, 12)
N_STATES = 12


class MechanicalState(NamedTuple):
    """Everything the mechanics give at one state (no voltage needed).

    Attributes:
        q: Joint angles (6,) [rad]; qd: joint rates (6,) [rad/s].
        xdd_o: Object acceleration (3,) [m/s^2, m/s^2, rad/s^2].
        F: Grasp wrenches the end effectors apply on the object (6,) [N, N, N m].
        tau: Motor torques at the joints ``K_t I`` (6,) [N m].
        tau_d: Disturbance torques (6,) [N m].
        rho: Grasp points relative to the object origin (2, 2) [m].
        J: Planar end-effector Jacobian blocks (2, 3, 3).
    """

    q: Array
    qd: Array
    xdd_o: Array
    F: Array
    tau: Array
    tau_d: Array
    rho: Array
    J: Array


class _MechanicsBuffers(NamedTuple):
    """Output arrays of one evaluation of the mechanics (internal).

    ``tau``, ``xdd``, ``F`` and ``F_I`` are views of ``block`` (one kernel argument).
    """

    q: Array  # (6,) joint angles
    cos_beta: Array  # (2,) cosines of the elbow angles
    velocity: VelocityBuffers  # J, J_inv, A, qd, rho
    block: Array  # (MECHANICS_BLOCK,) = tau, xdd, F, F_I
    tau: Array  # (6,) motor torques
    xdd: Array  # (3,) object acceleration
    F: Array  # (6,) grasp wrenches
    F_I: Array  # (6,) internal force


def _mechanics_buffers() -> _MechanicsBuffers:
    """Fresh :class:`_MechanicsBuffers`."""
    block = np.empty(MECHANICS_BLOCK)
    return _MechanicsBuffers(
        np.zeros(6), np.empty(2), velocity_buffers(), block, block[0:6], block[6:9],
        block[9:15], block[15:21],
    )  # fmt: skip


@checked_arguments
class CooperativePlant(MotorDrives):
    """Cooperative cell driven by six DC motors through their voltages.

    Args:
        cell: The cell; it must have motors (``cell.motors`` not ``None``).
        disturbance: ``t -> tau_d`` (6,) [N m]; none by default.
        voltage_limit: Symmetric saturation of every motor voltage [V], or ``None``.
        sensor_noise: Sensor noise, or ``None`` for exact measurements.

    Raises:
        ParameterError: The cell has no motors, or the voltage limit is not positive.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> cell = qp.build_cell(qp.load_scenario("paper"))
        >>> plant = qp.CooperativePlant(cell, qp.PaperDisturbance(0.5), voltage_limit=24.0)
        >>> y = plant.initial_state([0.0, 1.65, 0.0])  # x_o [m, m, rad], at rest, holding currents
        >>> y.shape
        (12,)
        >>> plant.saturate(np.array([30.0, -30.0, 5.0, 0.0, 0.0, 0.0])).tolist()  # [V]
        [24.0, -24.0, 5.0, 0.0, 0.0, 0.0]
        >>> dy, mech = plant.derivatives(0.0, y, plant.resistance * y[6:])  # v = R I [V]
        >>> bool(np.allclose(dy[6:], 0.0))  # at rest, v = R I holds the currents: dI/dt = 0 [A/s]
        True
    """

    def __init__(
        self,
        cell: CooperativeCell,
        disturbance: Callable[[float], Array] | None = None,
        voltage_limit: float | None = None,
        sensor_noise: SensorNoise | None = None,
    ) -> None:
        if cell.motors is None:
            raise ParameterError(
                "CooperativePlant needs a cell with motors: build it with motors=DCMotor() "
                "(or a list of six)"
            )
        self._init_drives(cell.motors, 6, disturbance, voltage_limit)
        self.cell = cell
        self.sensor_noise = sensor_noise if sensor_noise is not None else SensorNoise()
        # hot-path handles (mechanics, state_derivative)
        self._ik_table = cell._ik_table
        self._chain_terms = cell._chain_terms
        self._constants = cell._constants
        # scratch of state_derivative (never escapes it) and of _loop_readings
        self._scratch_sampled = _mechanics_buffers()
        self._scratch = _mechanics_buffers()
        self._noise_table: Array | None = None
        self._force_bias = self.sensor_noise.force_bias_vector  # [N, N, N m]
        self._noise_rng = np.random.default_rng(self.sensor_noise.seed)

    n_states = N_STATES

    def holding_voltages(self, y: Array) -> Array:
        """Voltages (6,) [V] that keep the currents of state ``y`` constant: ``R I + K_e qd``.

        With them ``dI/dt = 0`` at ``y``; at rest (:meth:`initial_state`) they are ``R I``,
        the voltages of the holding currents. Within the voltage limit. The sampled-data loop
        applies them until the first delayed voltages arrive (``delay_samples``).

        Raises:
            UnreachablePoseError: The object pose of ``y`` is out of an arm's reach.
        """
        qd = self.mechanics(0.0, y).qd
        return np.array(self.saturate(self.resistance * y[CURRENT] + self.back_emf * qd))

    # ------------------------------------------------------------------ initial state
    def holding_currents(self, x_o: ArrayLike) -> Array:
        """Currents (6,) [A] that hold the object at rest at ``x_o`` with zero internal force."""
        return self.cell.holding_torques(x_o) / self.torque_per_ampere

    def initial_state(
        self, x_o: ArrayLike, xd_o: ArrayLike | None = None, currents: ArrayLike | None = None
    ) -> Array:
        """Plant state ``[x_o, xd_o, I]`` (12,).

        Args:
            x_o: Object pose [m, m, rad] (must be reachable by both arms).
            xd_o: Object twist [m/s, m/s, rad/s]; at rest if omitted.
            currents: Armature currents [A]; the holding currents of ``x_o`` (zero internal
                force) if omitted (DESIGN section 4).
        """
        x = np.asarray(x_o, dtype=float)
        self.cell.ik(x)  # raises UnreachablePoseError with the arm and the shortfall
        y = np.zeros(N_STATES)
        y[POSE] = x
        if xd_o is not None:
            y[TWIST] = np.asarray(xd_o, dtype=float)
        y[CURRENT] = self.holding_currents(x) if currents is None else np.asarray(currents, float)
        return y

    # ------------------------------------------------------------------ dynamics
    def mechanics(self, t: float, y: Array) -> MechanicalState:
        """Closed-chain mechanics at state ``y``: accelerations, grasp wrenches, joint states.

        Raises:
            UnreachablePoseError: The object pose left an arm's workspace.
            SingularConfigurationError: An arm Jacobian is singular.
        """
        return self._mechanics(t, y, _mechanics_buffers())

    def _mechanics(self, t: float, y: Array, buffers: _MechanicsBuffers) -> MechanicalState:
        """:meth:`mechanics` writing into ``buffers`` (fresh ones, or a caller's scratch).

        Also leaves the true internal force ``F_I`` in ``buffers.F_I``.
        """
        M, h, bias1, bias2 = self._chain_inputs(y, buffers)
        tau_d = self.disturbance_at(t)
        velocity = buffers.velocity
        q = buffers.q
        plant_mechanics_block(
            velocity.block, M, h, bias1, bias2, y, tau_d, self._constants, self._motor_table,
            buffers.block,
        )  # fmt: skip
        return MechanicalState(
            q, velocity.qd, buffers.xdd, buffers.F, buffers.tau, tau_d, velocity.rho, velocity.J
        )

    def _chain_inputs(
        self, y: Array, buffers: _MechanicsBuffers
    ) -> tuple[Array, Array, Array, Array]:
        """IK and the Pinocchio terms at ``y``: ``(M, h, bias1, bias2)`` (internal).

        The joint angles go to ``buffers.q``, the velocity-level terms to
        ``buffers.velocity`` (:meth:`CooperativeCell._chain_terms`).

        Raises:
            UnreachablePoseError: The object pose left an arm's workspace.
            SingularConfigurationError: An arm Jacobian is singular.
        """
        q = buffers.q
        if not closed_chain_ik_into(y, self._ik_table, q, buffers.cos_beta):  # reads y[:3]
            self.cell.ik(y[POSE])  # raises UnreachablePoseError naming the arm and the shortfall
        return self._chain_terms(q, y, buffers.velocity)

    def _loop_readings(self, t: float, y: Array) -> tuple[MechanicalState, Measurements]:
        """Mechanics and measurements in the plant's scratch buffers (the ODE hot path).

        The arrays are overwritten by the next call: for a caller that uses them before it
        evaluates the plant again and keeps none of them (the engine's right-hand side).
        """
        buffers = self._scratch
        mech = self._mechanics(t, y, buffers)
        return mech, self._measure(t, y, mech, buffers.F_I)

    def state_derivative(self, t: float, y: Array, v: Array) -> Array:
        """``dy/dt`` (12,) for held voltages ``v`` [V]: the fused hot path of sampled data.

        Same equations as :meth:`derivatives`, without building :class:`MechanicalState`.
        """
        scratch = self._scratch_sampled
        q = scratch.q
        if not closed_chain_ik_into(y, self._ik_table, q, scratch.cos_beta):  # reads y[:3]
            self.cell.ik(y[POSE])  # raises UnreachablePoseError naming the arm and the shortfall
        velocity = scratch.velocity
        M, h, bias1, bias2 = self.cell._chain_terms(q, y, velocity)
        if self._current_band is not None:  # the drives limit the currents
            v = self.drive_voltages(v, velocity.qd)
        out = np.empty(N_STATES)
        plant_state_rate_block(
            velocity.block, M, h, bias1, bias2, y, v, self.disturbance_at(t), self._constants,
            self._motor_table, out,
        )  # fmt: skip
        return out

    def current_sensitivity(self, y: Array) -> tuple[Array, Array]:
        """Exact ``dxdd_o/dI`` (3x6) and ``dF_I/dI`` (6x6) at state ``y``.

        The currents enter the mechanics only through the motor torque ``K_t I``, linearly
        (see :func:`~qbss_pin.plant.kernels.current_sensitivity`).

        Returns:
            ``(dxdd_dI, dFI_dI)`` [m/(s^2 A), rad/(s^2 A)] and [N/A, N m/A].

        Raises:
            UnreachablePoseError: The object pose left an arm's workspace.
            SingularConfigurationError: An arm Jacobian is singular.
        """
        x = y[POSE]
        q = np.zeros(6)
        if not closed_chain_ik_into(x, self._ik_table, q, np.empty(2)):
            self.cell.ik(x)  # raises UnreachablePoseError naming the arm and the shortfall
        _, J_inv, A, _, rho, M, _, _, _ = self.cell.chain_terms(q, float(x[2]), y[TWIST])
        out = current_sensitivity(J_inv, A, M, rho, self._constants, self._motor_table)
        return out[:3], out[3:]

    def current_derivative(self, y: Array, qd: Array, v: Array) -> Array:
        """``dI/dt = (v - R I - K_e qd) / L`` (6,) [A/s] for applied voltages ``v`` [V]."""
        return (v - self.resistance * y[CURRENT] - self.back_emf * qd) / self.inductance

    def derivatives(self, t: float, y: Array, v: Array) -> tuple[Array, MechanicalState]:
        """State derivative ``dy/dt`` (12,) for voltages ``v`` within the voltage limit [V].

        With current limits the drives apply :meth:`drive_voltages` of ``v``.
        """
        mech = self.mechanics(t, y)
        v = self.drive_voltages(v, mech.qd)
        current_rate = (
            v - self.resistance * y[CURRENT] - self.back_emf * mech.qd
        ) / self.inductance
        return np.concatenate((y[TWIST], mech.xdd_o, current_rate)), mech

    # ------------------------------------------------------------------ sensors
    def measure(self, t: float, y: Array, mech: MechanicalState) -> Measurements:
        """Sensor readings at state ``y`` (the mechanics ``mech`` of the same state)."""
        return self._measure(t, y, mech, internal_force(mech.rho, mech.F))

    def _measure(self, t: float, y: Array, mech: MechanicalState, F_I: Array) -> Measurements:
        """:meth:`measure` given the true internal force ``F_I`` of ``mech``."""
        noise = self.sensor_noise
        if not noise.enabled:
            return Measurements(t, y[POSE], y[TWIST], mech.q, mech.qd, F_I, y[CURRENT], mech.J)
        q, xd_o, F_I_read = mech.q, y[TWIST], F_I
        if noise.random:
            n = self._noise_sample(t)
            q, xd_o, F_I_read = q + n[:6], xd_o + n[6:9], F_I + n[9:15]
        if noise.encoder_counts_per_rev > 0:  # the nearest count of each encoder
            q = noise.quantise(q)
        if noise.biased:
            F_I_read = F_I_read + self._force_bias
        if noise.joint_angle_std > 0 or noise.encoder_counts_per_rev > 0:
            x_o = self.cell.object_pose(q)  # the forward kinematics of the encoder readings
            J = self.cell.planar_jacobians(q)
        else:
            x_o, J = y[POSE], mech.J
        return Measurements(t, x_o, xd_o, q, mech.qd, F_I_read, y[CURRENT], J)

    def _noise_sample(self, t: float) -> Array:
        """The noise vector (15,) held on the sample interval containing ``t``."""
        noise = self.sensor_noise
        k = max(0, math.floor(t * noise.rate))
        table = self._noise_table
        if table is None or k >= len(table):
            size = max(1024, 2 * (k + 1))
            old = 0 if table is None else len(table)
            scale = np.concatenate(
                [
                    np.full(6, noise.joint_angle_std),
                    np.full(3, noise.twist_std),
                    np.full(6, noise.force_std),
                ]
            )
            fresh = self._noise_rng.normal(size=(size - old, 15)) * scale
            table = fresh if table is None else np.vstack([table, fresh])
            self._noise_table = table
        return table[k]

    # ------------------------------------------------------------------ energy bookkeeping
    def power_terms(self, t: float, y: Array, v: Array) -> dict[str, float]:
        """Instantaneous power flows [W] at state ``y`` under applied voltages ``v`` [V].

        Returns:
            ``electrical_in = v . I``, ``resistive = I^T R I``, ``magnetic_rate =
            I^T L dI/dt``, ``electromechanical = K_e qd . I`` (what the back-EMF takes out,
            equal to ``tau . qd`` when ``K_b = K_m``), ``mechanical_in = tau . qd``,
            ``damping = qd^T B qd`` and ``disturbance = tau_d . qd``. The balance
            ``mechanical_in = dE/dt + damping + disturbance``, with ``E`` from
            :meth:`CooperativeCell.mechanical_energy`, is checked by the tests.
        """
        dy, mech = self.derivatives(t, y, v)
        v = self.drive_voltages(v, mech.qd)  # what the drives apply
        current = y[CURRENT]
        return {
            "electrical_in": float(v @ current),
            "resistive": float(current @ (self.resistance * current)),
            "magnetic_rate": float(current @ (self.inductance * dy[CURRENT])),
            "electromechanical": float((self.back_emf * mech.qd) @ current),
            "mechanical_in": float(mech.tau @ mech.qd),
            "damping": float(mech.qd @ (self.cell.reflected_damping * mech.qd)),
            "disturbance": float(mech.tau_d @ mech.qd),
        }


# ---------------------------------------------------------------------- lean hot-path handles
def lean_chain_terms(
    cell: CooperativeCell, velocity: VelocityBuffers
) -> Callable[[Array, Array], tuple[Array, Array, Array, Array]]:
    """``terms(q, state)``: ``cell._chain_terms(q, state, velocity)`` with its handles bound.

    The same Pinocchio calls and the same compiled kernels, in the same order (bitwise the
    same terms): for a cell whose arms' joints are all revolute about z
    (``cell.planar_z_chain``, every planar cell shipped) six calls, the end effectors' drifts
    in the velocity block's compiled call; otherwise nine, the drifts from Pinocchio. The
    model, data, frame ids, grasp offsets and buffers are looked up once instead of at every
    call. A cell whose class changes ``_chain_terms`` gets its own
    method. ``cell.grasp_offsets`` is read now: the engine's hot paths assume a cell does not
    change during a run.
    """
    if type(cell)._chain_terms is not CooperativeCell._chain_terms:
        chain_terms = cell._chain_terms
        return lambda q, state: chain_terms(q, state, velocity)
    model, data = cell.model, cell.data
    f1, f2 = cell.ee_frame_ids
    offsets, zeros = cell.grasp_offsets, cell._zeros6
    block, qd, J = velocity.block, velocity.qd, velocity.J
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    joint_jacobians, frame_jacobian = pin.computeJointJacobians, pin.getFrameJacobian
    forward_kinematics = pin.forwardKinematics
    classical_acceleration = pin.getFrameClassicalAcceleration
    crba, nonlinear_effects = pin.crba, pin.nonLinearEffects
    velocity_block = closed_chain_velocity_block
    if cell.planar_z_chain:  # the drifts in the velocity block's compiled call
        bias = np.empty((2, 6))
        bias1, bias2 = bias[0], bias[1]
        velocity_bias_block = closed_chain_velocity_bias_block

        def planar_terms(q: Array, state: Array) -> tuple[Array, Array, Array, Array]:
            joint_jacobians(model, data, q)
            J1, J2 = frame_jacobian(model, data, f1, lwa), frame_jacobian(model, data, f2, lwa)
            singular = velocity_bias_block(J1, J2, state, offsets, block, bias)
            if singular:
                _raise_singular(J, singular, q)
            return crba(model, data, q), nonlinear_effects(model, data, q, qd), bias1, bias2

        return planar_terms

    def terms(q: Array, state: Array) -> tuple[Array, Array, Array, Array]:
        joint_jacobians(model, data, q)
        J1, J2 = frame_jacobian(model, data, f1, lwa), frame_jacobian(model, data, f2, lwa)
        singular = velocity_block(J1, J2, state, offsets, block)
        if singular:
            _raise_singular(J, singular, q)
        forward_kinematics(model, data, q, qd, zeros)
        bias1 = classical_acceleration(model, data, f1, lwa).vector
        bias2 = classical_acceleration(model, data, f2, lwa).vector
        return crba(model, data, q), nonlinear_effects(model, data, q, qd), bias1, bias2

    return terms


def disturbance_writer(disturbance: object) -> Callable[[float, Array], None] | None:
    """``write(t, out)``: the disturbance's ``write_into``, straight to its kernel when it can.

    For :class:`~qbss_pin.plant.disturbance.PaperDisturbance` on the paper's cell (its own
    ``write_into``), the compiled (84) with its scale bound: what ``write_into`` calls, without
    its Python frame. Otherwise the disturbance's ``write_into``, or None when it has none.
    """
    scale = paper_disturbance_scale(disturbance)
    if scale is not None:
        return lambda t, out: paper_disturbance_into(float(t), scale, out)
    return getattr(disturbance, "write_into", None)


def paper_disturbance_scale(disturbance: object) -> float | None:
    """The scale of a :class:`~qbss_pin.plant.disturbance.PaperDisturbance` on the paper's cell.

    For such a disturbance (its own ``write_into``), ``write_into(t, out)`` is
    ``paper_disturbance_into(t, scale, out)``; None for any other disturbance.
    """
    if (
        type(disturbance) is PaperDisturbance
        and "write_into" not in vars(disturbance)
        and disturbance._is_paper_cell()
    ):
        return float(disturbance.scale)  # type: ignore[arg-type]
    return None
