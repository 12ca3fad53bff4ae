"""The internal-force loop (17)-(18): the desired internal force, its sampling, a digital law.

The paper closes the internal-force loop with a proportional law (18),
``F_Ic = K_I (F_Id - F_I) + F_Id``, mapped to the voltages by (17). This module holds what every
controller that uses the loop shares: the check that ``F_Id`` is internal
(:func:`internal_force_demand`), the exact stability bound of (18) under a zero-order hold
(:func:`internal_force_sample_bound`), and the sampled-data law that replaces (18) at a
robot's rate (:class:`DigitalInternalForceLaw`, designed on the one-sample model of
:func:`one_sample_internal_force_matrix`; docs/digital-control.md).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.control.kernels import digital_internal_force
from qbss_pin.control.trajectories import Trajectory
from qbss_pin.errors import ParameterError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.motor import DCMotor
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]


def internal_force_demand(
    cell: CooperativeCell, trajectory: Trajectory, F_Id: ArrayLike | None
) -> Array:
    """``F_Id`` (6,) [N, N, N m] checked and projected onto the internal subspace of (17)-(18).

    (17)-(18) assume that the desired internal force lies in the null space of ``J_o^T``: a
    component that ``J_o^T`` does not annihilate would push the object, and ``F_I``, always
    internal, could never reach it. ``F_Id`` is constant in world axes, so it is checked at
    the desired pose at ``t = 0``: a relative external part above 1e-9 is refused (the message
    gives it), and the rounding-level rest is projected away with
    ``I - pinv(J_o^T) J_o^T``. (For a path that turns the object, a constant world-axes
    ``F_Id`` stays internal only where the grasp points keep their directions.)

    Raises:
        ParameterError: Wrong shape, non-finite entries, or an external component.
    """
    value = np.zeros(6) if F_Id is None else np.asarray(F_Id, dtype=float)
    if value.shape != (6,) or not np.all(np.isfinite(value)):
        raise ParameterError(f"F_Id must have 6 finite components, got {value!r}")
    if not np.any(value):
        return value
    x_d = np.asarray(trajectory.evaluate(0.0)[0], dtype=float)
    P = cell.internal_force_projector(x_d)
    internal = P @ value
    external = value - internal
    if np.linalg.norm(external) > 1e-9 * np.linalg.norm(value):
        raise ParameterError(
            f"F_Id = {value.tolist()} [N, N, N m] is not an internal force at the desired "
            f"pose x_d(0) = {x_d.tolist()}: J_o^T F_Id = "
            f"{(cell.grasp_matrix(x_d).T @ value).tolist()} would push the object (its "
            f"internal part is {internal.tolist()}); give F_Id with J_o^T F_Id = 0, e.g. "
            f"equal and opposite forces along the line between the grasp points"
        )
    return internal


@checked_arguments
def internal_force_sample_bound(motor: DCMotor, rate: float) -> tuple[float, float]:
    """``(a, K_I limit)`` of the paper's law (18) sampled at ``rate`` [Hz] with a zero-order hold.

    The one-sample model of the motor electrics and the rigid grasp: a held voltage step
    reaches the current with ``a = exp(-R T / L)`` per period ``T = 1 / rate``, and the
    internal force is algebraic in the torques, so (18) gives ``f+ = (a - (1 - a) G) f`` with
    ``G = K_I K_m / (r R)``; stable if and only if ``(1 - a) G < 1 + a``, i.e.
    ``K_I < (1 + a) / (1 - a) r R / K_m``.

    Args:
        motor: A :class:`~qbss_pin.model.motor.DCMotor` (``resistance`` [ohm],
            ``inductance`` [H], ``joint_torque_per_ampere`` ``K_m / r`` [N m/A]).
        rate: Controller rate [Hz], > 0.

    Returns:
        ``a`` (dimensionless) and the largest stable ``K_I`` (dimensionless).

    Examples:
        >>> import qbss_pin as qp
        >>> a, limit = qp.internal_force_sample_bound(qp.DCMotor(), 1000.0)  # 1 kHz
        >>> round(a, 3), round(limit, 3)
        (0.717, 0.373)
    """
    if not (math.isfinite(rate) and rate > 0):
        raise ParameterError(f"rate = {rate!r} [Hz]: must be finite and > 0")
    a = math.exp(-motor.resistance / (rate * motor.inductance))
    b = motor.joint_torque_per_ampere / motor.resistance
    return a, (1.0 + a) / ((1.0 - a) * b)


_DEFAULT_OFFSETS = np.array([-0.25, 0.0, 0.25, 0.0])

#: Values of ``gains.internal_force_law``: the paper's proportional law (18), or the
#: sampled-data law of :class:`DigitalInternalForceLaw`.
INTERNAL_FORCE_LAWS = ("paper", "digital")


def one_sample_internal_force_matrix(
    a: float, k_p: float, k_i: float, k_ii: float, period: float, delay: int = 0
) -> Array:
    """The nominal one-sample map of one internal-force channel under the digital law.

    The model (docs/digital-control.md): with a zero-order hold the current follows a held
    voltage step with ``a = exp(-R T / L)`` per period, and with rigid grasps the internal
    force is algebraic in the torques, so, in units where the steady gain from the command to
    the force is 1 (gains already multiplied by ``b = K_m / (r R)``),

        f+ = a f + (1 - a) c_(k - d),
        c = k_p e + x_1,   x_1+ = x_1 + T (k_i e + x_2),   x_2+ = x_2 + T k_ii e,   e = -f,

    with ``d`` samples of computation delay (the commands in flight are states).

    Args:
        a: ``exp(-R T / L)`` (dimensionless, in (0, 1)).
        k_p: Proportional gain times ``b`` (dimensionless).
        k_i: Integral gain times ``b`` [1/s].
        k_ii: Double-integral gain times ``b`` [1/s^2].
        period: ``T`` [s].
        delay: ``d`` >= 0 samples.

    Returns:
        The (3 + d) x (3 + d) matrix of ``[f, x_1, x_2, c_(k-1), ..., c_(k-d)]``.
    """
    n = 3 + delay
    M = np.zeros((n, n))
    # the command c_k = -k_p f + x_1 as a row over the state
    command = np.zeros(n)
    command[0], command[1] = -k_p, 1.0
    if delay == 0:
        M[0] = (1.0 - a) * command
        M[0, 0] += a
    else:
        M[0, 0] = a
        M[0, 2 + delay] = 1.0 - a  # the oldest command in flight
        M[3] = command  # the newest
        for j in range(1, delay):
            M[3 + j, 2 + j] = 1.0
    M[1, 0], M[1, 1], M[1, 2] = -period * k_i, 1.0, period
    M[2, 0], M[2, 2] = -period * k_ii, 1.0
    return M


@checked_arguments
class DigitalInternalForceLaw:
    """A sampled-data internal-force law: PI plus double integral on the one-sample model.

    Replaces (18) when the controller runs sampled (docs/digital-control.md). Per component
    of the internal force, with ``e = F_Id - F_I``::

        F_Ic = F_Id + k_p e + x_1,      x_1_dot = k_i e + x_2,      x_2_dot = k_ii e,

    the integrators advanced once per sample by the engine (forward Euler). Where it departs
    from (18): (18) is proportional, ``F_Ic = K_I (F_Id - F_I) + F_Id``; sampled, its loop
    gain must stay below ``(1 + a) / (1 - a)`` and leaves tens of newtons of error at 1 kHz.
    The double integrator rejects the slowly varying internal force that the motion and the
    disturbance induce (the error falls like the square of its frequency). The error is
    projected onto the internal subspace first, ``e = P (F_Id - F_I)``: the external
    components of a measured internal force are sensor noise and bias, which the integrators
    would otherwise accumulate into a push on the object. Anti-windup:
    while a commanded voltage is at the limit, the integrators hold (conditional
    integration).

    Args:
        k_p: Proportional gain (dimensionless, as ``K_I``).
        k_i: Integral gain [1/s].
        k_ii: Double-integral gain [1/s^2].
        voltage_limit: The plant's voltage limit [V] for anti-windup (``None``: none).

    Examples:
        >>> import qbss_pin as qp
        >>> law = qp.DigitalInternalForceLaw.design(qp.DCMotor(), rate=1000.0, delay=1)
        >>> law.n_states  # x_1 and x_2 for each of the six components
        12
        >>> round(law.nominal_spectral_radius(qp.DCMotor(), 1000.0, 1), 2)  # (2 + a) / 4
        0.68
    """

    n_states = 12

    def __init__(
        self, k_p: float, k_i: float, k_ii: float, voltage_limit: float | None = None
    ) -> None:
        for name, value in (("k_p", k_p), ("k_i", k_i), ("k_ii", k_ii)):
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
            ):
                raise ParameterError(
                    f"internal-force gain {name} = {value!r}: must be finite and >= 0"
                )
        if voltage_limit is not None and not (math.isfinite(voltage_limit) and voltage_limit > 0):
            raise ParameterError(
                f"voltage_limit = {voltage_limit!r} [V]: must be finite and > 0, or None"
            )
        self.k_p, self.k_i, self.k_ii = float(k_p), float(k_i), float(k_ii)
        self.voltage_limit = voltage_limit
        #: The rate [Hz] and delay [samples] the gains were designed for (:meth:`design`).
        self.rate: float | None = None
        self.delay = 0

    @staticmethod
    def channel(motor: object, rate: float) -> tuple[float, float, float]:
        """``(a, b, T)``: ``exp(-R T/L)``, ``K_m/(r R)`` [N m/V] and ``1/rate`` [s]."""
        period = 1.0 / rate
        a = math.exp(-motor.resistance * period / motor.inductance)  # type: ignore[attr-defined]
        b = motor.joint_torque_per_ampere / motor.resistance  # type: ignore[attr-defined]
        return a, b, period

    @classmethod
    def design(
        cls,
        motor: object,
        rate: float,
        delay: int = 0,
        pole: float | None = None,
        voltage_limit: float | None = None,
    ) -> DigitalInternalForceLaw:
        """Gains that put the nominal one-sample loop's poles at one radius ``pole``.

        The characteristic polynomial of :func:`one_sample_internal_force_matrix` is affine
        in the three gains. With ``d <= 1`` samples of delay its free coefficients are
        three, so the poles can be placed exactly; with ``d = 1`` the trace of the map is
        ``2 + a`` whatever the gains, so equal poles must sit at ``(2 + a) / 4``, the
        default for ``d = 0`` and ``1``. With ``d >= 2`` the gains minimise the spectral
        radius (Nelder-Mead from the ``d = 1`` design).

        Args:
            motor: The joints' :class:`~qbss_pin.model.motor.DCMotor` (the first of a cell).
            rate: Controller rate [Hz].
            delay: Samples of computation delay.
            pole: Closed-loop pole radius per sample in (0, 1) (``d = 0`` only; ``None``:
                ``(2 + a) / 4``).
            voltage_limit: For anti-windup [V].
        """
        if not (isinstance(delay, int) and delay >= 0):
            raise ParameterError(f"delay = {delay!r}: must be an integer >= 0 (samples)")
        a, b, T = cls.channel(motor, rate)
        p = (2.0 + a) / 4.0 if pole is None else float(pole)
        if not 0.0 < p < 1.0:
            raise ParameterError(f"pole = {pole!r}: must lie in (0, 1)")
        if delay >= 1 and pole is not None:
            raise ParameterError(
                "pole: with a computation delay the pole radius is set by the delay "
                "((2 + a) / 4 for one sample); leave it out"
            )
        n = 3 + min(delay, 1)

        def coefficients(g: Array) -> Array:
            M = one_sample_internal_force_matrix(a, g[0], g[1], g[2], T, min(delay, 1))
            return np.poly(M)[1:].real

        c0 = coefficients(np.zeros(3))
        A = np.column_stack([coefficients(np.eye(3)[k]) - c0 for k in range(3)])
        target = np.poly(np.full(n, p))[1:]
        if delay == 0:
            g = np.linalg.solve(A, target - c0)
        else:  # the first coefficient (minus the trace) does not depend on the gains
            g = np.linalg.solve(A[1:], (target - c0)[1:])
        if delay >= 2:
            from scipy.optimize import minimize

            def radius(x: Array) -> float:
                M = one_sample_internal_force_matrix(a, x[0], x[1], x[2], T, delay)
                return float(np.max(np.abs(np.linalg.eigvals(M))))

            g = minimize(radius, g, method="Nelder-Mead", options={"xatol": 1e-9}).x
        if np.any(g < 0):
            raise ParameterError(
                f"no stable digital internal-force design with positive gains at {rate:g} Hz "
                f"and {delay} samples of delay (gains {g.tolist()}); raise the rate"
            )
        law = cls(g[0] / b, g[1] / b, g[2] / b, voltage_limit)
        law.rate, law.delay = float(rate), delay
        return law

    def nominal_spectral_radius(self, motor: object, rate: float, delay: int = 0) -> float:
        """Spectral radius of the nominal one-sample map at ``rate`` [Hz] with ``delay``."""
        a, b, T = self.channel(motor, rate)
        M = one_sample_internal_force_matrix(a, b * self.k_p, b * self.k_i, b * self.k_ii, T, delay)
        return float(np.max(np.abs(np.linalg.eigvals(M))))

    def initial_state(self) -> Array:
        """``[x_1 (6), x_2 (6)] = 0``: the run starts at the holding currents, ``F_I = 0``."""
        return np.zeros(self.n_states)

    def command(
        self,
        F_I: Array,
        F_Id: Array,
        x: Array,
        F_Ic: Array,
        dx: Array,
        phi: float = 0.0,
        grasp_offsets: Array | None = None,
    ) -> None:
        """``F_Ic`` (6,) [N, N, N m] and the integrators' rate ``dx`` (12,), in place.

        Args:
            F_I: Measured internal force (6,) [N, N, N m].
            F_Id: Desired internal force (6,) [N, N, N m] (internal).
            x: The integrators ``[x_1 (6), x_2 (6)]``.
            F_Ic: Output: the internal-force command of (17) [N, N, N m].
            dx: Output: ``[x_1_dot, x_2_dot]``.
            phi: Measured object orientation [rad].
            grasp_offsets: Grasp points ``r_1, r_2`` (2, 2) in the object frame [m]; the
                error is projected onto the internal subspace at ``phi``
                (:func:`~qbss_pin.control.kernels.digital_internal_force`). Default: the
                default cell's ``(-0.25, 0)``, ``(0.25, 0)``.
        """
        offsets = _DEFAULT_OFFSETS if grasp_offsets is None else np.ravel(grasp_offsets)
        gains = np.array([self.k_p, self.k_i, self.k_ii])
        digital_internal_force(F_I, F_Id, x, gains, float(phi), offsets, F_Ic, dx)

    def hold_if_saturated(self, v: Array, dx: Array) -> None:
        """Anti-windup: zero ``dx`` while a commanded voltage ``v`` [V] is at the limit."""
        if self.voltage_limit is not None and float(np.max(np.abs(v))) >= self.voltage_limit:
            dx[:] = 0.0
