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


def place_internal_force_poles(
    a: float, period: float, delay: int = 0, pole: float | None = None
) -> Array:
    """Normalised gains ``(b k_p, b k_i, b k_ii)`` placing the one-sample loop's poles.

    The design of :meth:`DigitalInternalForceLaw.design`, shared with the 6-D law
    (:meth:`DigitalInternalWrenchLaw.design`): the gains of
    :func:`one_sample_internal_force_matrix` (already multiplied by the channel's steady
    gain ``b``) that put its poles at one radius, ``(2 + a) / 4`` by default.

    Args:
        a: ``exp(-R T / L)`` (dimensionless, in (0, 1)).
        period: ``T`` [s].
        delay: Samples of computation delay ``d >= 0``.
        pole: Pole radius in (0, 1) (``d = 0`` only; ``None``: ``(2 + a) / 4``).

    Returns:
        ``(b k_p, b k_i [1/s], b k_ii [1/s^2])`` (3,).

    Raises:
        ParameterError: ``delay`` or ``pole`` out of range, or no design with positive gains.
    """
    T = period
    if not (isinstance(delay, int) and delay >= 0):
        raise ParameterError(f"delay = {delay!r}: must be an integer >= 0 (samples)")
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
            f"no stable digital internal-force design with positive gains at {1.0 / T:g} Hz "
            f"and {delay} samples of delay (gains {g.tolist()}); raise the rate"
        )
    return g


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
        a, b, T = cls.channel(motor, rate)
        g = place_internal_force_poles(a, T, delay, pole)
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


# ---------------------------------------------------------------------- the 6-D law
def internal_wrench_coordinates(grasp_points: ArrayLike) -> Array:
    """``U`` (12 x 6): the internal wrench whose first grasp's part is ``y = (f_1, m_1)``.

    An element of ``null(G)`` is fixed by its first grasp's wrench
    (docs/spatial-cells-design.md, section 4): ``f_2 = -f_1``,
    ``m_2 = -m_1 - (rho_1 - rho_2) x f_1``. So ``U y`` is internal for every ``y`` (6,)
    [N, N m] and ``U E w = w`` for every internal ``w``, ``E`` the first six rows.

    Args:
        grasp_points: ``rho_1, rho_2`` (2, 3) [m] relative to the object origin, world axes
            (:meth:`~qbss_pin.model.spatial_cell.SpatialCell.grasp_points`).
    """
    rho = np.asarray(grasp_points, dtype=float).reshape(2, 3)
    d = rho[0] - rho[1]
    cross = np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    U = np.zeros((12, 6))
    U[:6] = np.eye(6)
    U[6:9, :3] = -np.eye(3)
    U[9:12, :3] = -cross
    U[9:12, 3:] = -np.eye(3)
    return U


def _block_gains(gains: object, label: str) -> tuple[float, float, float]:
    """``(k_p, k_i, k_ii)`` checked: three finite numbers >= 0."""
    try:
        values = tuple(gains)  # type: ignore[arg-type]
    except TypeError:
        values = ()
    if len(values) != 3:
        raise ParameterError(f"{label} must be three gains (k_p, k_i [1/s], k_ii [1/s^2])")
    for name, value in zip(("k_p", "k_i", "k_ii"), values, strict=True):
        if isinstance(value, bool) or not (
            isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value >= 0
        ):
            raise ParameterError(f"{label} {name} = {value!r}: must be finite and >= 0")
    return float(values[0]), float(values[1]), float(values[2])


def _motor_channels(cell: object, rate: float) -> tuple[Array, Array, float]:
    """``(a_j, b_j, T)`` per joint: ``exp(-R T/L)``, ``K_m/(r R)`` [N m/V] and ``1/rate``."""
    motors = getattr(cell, "motors", None)
    if motors is None:
        raise ParameterError(
            "the digital internal-wrench law is designed from the cell's motors, and this cell "
            "has none; give the gains (DigitalInternalWrenchLaw(force_gains, moment_gains))"
        )
    if not (math.isfinite(rate) and rate > 0):
        raise ParameterError(f"rate = {rate!r} [Hz]: must be finite and > 0")
    channels = [DigitalInternalForceLaw.channel(m, rate) for m in motors]
    return (
        np.array([c[0] for c in channels]),
        np.array([c[1] for c in channels]),
        1.0 / rate,
    )


def internal_wrench_sensitivity(cell: object, pose: object, q: ArrayLike | None = None) -> Array:
    """``S`` (6 x 6): the steady response of ``y = (f_1, m_1)`` of ``F_I`` to a command ``c``.

    The command ``F_Ic = U c`` (:func:`internal_wrench_coordinates`) goes through (17),
    ``v = J_e^T F_Ic``, to steady torques ``tau = diag(b_j) v`` (``b_j = K_m / (r R)`` of
    joint ``j``) and through the closed chain to the grasp wrenches, ``dF/dtau`` of
    :meth:`~qbss_pin.model.spatial_cell.SpatialCell.torque_sensitivity`; ``S = E P dF/dtau
    diag(b) J_e^T U``. With one motor on every joint ``S = b I_6`` exactly: ``dF/dtau J_e^T =
    I - Lambda_e J_o M_c^-1 J_o^T`` and ``J_o^T U = 0``, so the lever arms of the moments
    cancel between (17) and the wrist sensors (a test checks it on the shipped cells).

    Args:
        cell: A :class:`~qbss_pin.model.spatial_cell.SpatialCell` with motors.
        pose: Object pose (``pin.SE3`` or 4x4).
        q: Joint angles (n,) [rad] closing the chain at ``pose`` (default: ``cell.ik(pose)``).

    Examples:
        >>> import numpy as np
        >>> from qbss_pin.control.internal_force import internal_wrench_sensitivity
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> described = load_spatial_cell_description("ur5-pair-spatial")
        >>> S = internal_wrench_sensitivity(described.build(), described.nominal_pose)
        >>> bool(np.allclose(S, 16.25 * np.eye(6)))  # b = K_m / (r R) [N m/V]
        True
    """
    _, b, _ = _motor_channels(cell, 1.0)
    q = cell.ik(pose) if q is None else np.asarray(q, dtype=float)  # type: ignore[attr-defined]
    _, dF = cell.torque_sensitivity(pose, q)  # type: ignore[attr-defined]
    J_e = cell.jacobian_ee_in_world(q)  # type: ignore[attr-defined]
    P = cell.internal_wrench_projector(pose)  # type: ignore[attr-defined]
    U = internal_wrench_coordinates(cell.grasp_points(pose))  # type: ignore[attr-defined]
    return (P @ dF @ (b[:, None] * J_e.T) @ U)[:6]


@checked_arguments
class DigitalInternalWrenchLaw:
    """The sampled-data internal-force law of :class:`DigitalInternalForceLaw` in 6-D.

    For a spatial cell (docs/digital-control.md, "In six dimensions"): the internal part of the
    12-D wrench error, ``e = P(pose) (F_Id - F_I)``, in the coordinates of its first grasp,
    ``y_e = E e = (f_1 error [N], m_1 error [N m])`` (an internal wrench is fixed by them,
    :func:`internal_wrench_coordinates`), and per coordinate the planar law's PI plus double
    integral, with one gain triple for the three force and one for the three moment
    coordinates::

        c = K_p y_e + x_1,    x_1_dot = K_i y_e + x_2,    x_2_dot = K_ii y_e,
        F_Ic = F_Id + U(pose) c                                   (then (17): v = J_e^T F_Ic)

    ``U c`` is internal at every pose, so the integrators never push the object, and the
    integrators are the six internal coordinates, not twelve wrench components. The gains are
    placed on the planar one-sample model (:func:`place_internal_force_poles`, the same code)
    with each block's steady gain from the cell (:func:`internal_wrench_sensitivity`); with
    one motor on every joint that gain is ``b = K_m / (r R)`` for forces and moments alike,
    and the two blocks get the planar law's gains. Anti-windup: the integrators hold while a
    commanded voltage is at the limit.

    Args:
        force_gains: ``(k_p, k_i [1/s], k_ii [1/s^2])`` of the force coordinates
            (``k_p`` dimensionless, as ``K_I``).
        moment_gains: The same for the moment coordinates (default: ``force_gains``).
        voltage_limit: The plant's voltage limit [V] for anti-windup (``None``: none).

    Examples:
        >>> import qbss_pin as qp
        >>> from qbss_pin.control.internal_force import DigitalInternalWrenchLaw
        >>> planar = qp.DigitalInternalForceLaw.design(qp.DCMotor(), rate=1000.0, delay=1)
        >>> law = DigitalInternalWrenchLaw.from_planar(planar)  # the same gains, both blocks
        >>> law.n_states, law.force_gains == law.moment_gains  # x_1, x_2 on (f_1, m_1)
        (12, True)
    """

    n_states = 12

    def __init__(
        self,
        force_gains: tuple[float, float, float],
        moment_gains: tuple[float, float, float] | None = None,
        voltage_limit: float | None = None,
    ) -> None:
        self.force_gains = _block_gains(force_gains, "force_gains")
        self.moment_gains = (
            self.force_gains if moment_gains is None else _block_gains(moment_gains, "moment_gains")
        )
        if voltage_limit is not None and not (math.isfinite(voltage_limit) and voltage_limit > 0):
            raise ParameterError(
                f"voltage_limit = {voltage_limit!r} [V]: must be finite and > 0, or None"
            )
        self.voltage_limit = voltage_limit
        #: The rate [Hz] and delay [samples] the gains were designed for (:meth:`design`).
        self.rate: float | None = None
        self.delay = 0
        gains = np.array([self.force_gains, self.moment_gains])  # (2, 3)
        self._K = np.repeat(gains, 3, axis=0)  # (6, 3): k_p, k_i, k_ii per coordinate

    @classmethod
    def from_planar(cls, law: DigitalInternalForceLaw) -> DigitalInternalWrenchLaw:
        """The planar law's gains on both blocks (its rate, delay and voltage limit)."""
        gains = (law.k_p, law.k_i, law.k_ii)
        out = cls(gains, gains, law.voltage_limit)
        out.rate, out.delay = law.rate, law.delay
        return out

    @classmethod
    def design(
        cls,
        cell: object,
        rate: float,
        delay: int = 0,
        pose: object | None = None,
        q: ArrayLike | None = None,
        pole: float | None = None,
        voltage_limit: float | None = None,
    ) -> DigitalInternalWrenchLaw:
        """Gains per block placing the nominal one-sample loop's poles (the planar design).

        Each block's channel is the planar one, ``f+ = a f + (1 - a) s c_(k-d)``: ``a =
        exp(-R T / L)`` (the largest over the joints, the slowest electrics, if the motors
        differ; the exact map of :func:`internal_wrench_sample_matrix` then checks the
        design), ``s`` the block's mean diagonal of :func:`internal_wrench_sensitivity` at
        ``pose``. The normalised gains of :func:`place_internal_force_poles` divided by ``s``.

        Args:
            cell: A :class:`~qbss_pin.model.spatial_cell.SpatialCell` with motors.
            rate: Controller rate [Hz].
            delay: Samples of computation delay.
            pose: Where the sensitivity is taken (``pin.SE3`` or 4x4), e.g. the path's pose
                at ``t = 0``. ``None``: only with one motor on every joint, where the
                sensitivity is ``b I_6`` at every pose.
            q: Joint angles at ``pose`` [rad] (default: ``cell.ik(pose)``).
            pole: Pole radius (no delay only; default ``(2 + a) / 4``).
            voltage_limit: For anti-windup [V].

        Raises:
            ParameterError: No pose with different motors, a cell without motors, or no
                stable design.
        """
        a_j, b_j, T = _motor_channels(cell, rate)
        a = float(np.max(a_j))
        g = place_internal_force_poles(a, T, delay, pole)
        if pose is None:
            if np.ptp(b_j) > 1e-12 * np.max(np.abs(b_j)):
                raise ParameterError(
                    "DigitalInternalWrenchLaw.design: the cell's joints have different motors, "
                    "so the sensitivity depends on the pose; give the pose at which to take it "
                    "(e.g. the path's pose at t = 0)"
                )
            s_f = s_m = float(b_j[0])  # one motor: S = b I_6 at every pose
        else:
            S = internal_wrench_sensitivity(cell, pose, q)
            s_f, s_m = float(np.trace(S[:3, :3])) / 3.0, float(np.trace(S[3:, 3:])) / 3.0
        if not (s_f > 0 and s_m > 0):
            raise ParameterError(
                f"the internal-wrench sensitivity at this pose has a non-positive block "
                f"(forces {s_f:.4g}, moments {s_m:.4g}): no design"
            )
        law = cls(tuple(g / s_f), tuple(g / s_m), voltage_limit)
        law.rate, law.delay = float(rate), delay
        return law

    def initial_state(self) -> Array:
        """``[x_1 (6), x_2 (6)] = 0``: the run starts at the holding currents, ``F_I = 0``."""
        return np.zeros(self.n_states)

    def command(
        self,
        F_I: Array,
        F_Id: Array,
        x: Array,
        P: Array,
        grasp_points: Array,
    ) -> tuple[Array, Array]:
        """``(F_Ic (12,) [N, N m], dx (12,))``: the command of (17) and the integrators' rate.

        Args:
            F_I: Measured internal wrench (12,) [N, N m].
            F_Id: Desired internal wrench (12,) (internal).
            x: The integrators ``[x_1 (6), x_2 (6)]``.
            P: ``I - G^+ G`` (12 x 12) at the measured pose.
            grasp_points: ``rho_1, rho_2`` (2, 3) [m] at the measured pose.
        """
        y_e = (P @ (F_Id - F_I))[:6]
        K = self._K
        c = K[:, 0] * y_e + x[:6]
        F_Ic = F_Id + internal_wrench_coordinates(grasp_points) @ c
        dx = np.concatenate([K[:, 1] * y_e + x[6:], K[:, 2] * y_e])
        return F_Ic, dx

    def hold_if_saturated(self, v: Array, dx: Array) -> None:
        """Anti-windup: zero ``dx`` while a commanded voltage ``v`` [V] is at the limit."""
        if self.voltage_limit is not None and float(np.max(np.abs(v))) >= self.voltage_limit:
            dx[:] = 0.0


def internal_wrench_sample_matrix(
    cell: object,
    pose: object,
    rate: float,
    delay: int = 0,
    law: DigitalInternalWrenchLaw | None = None,
    k_internal: ArrayLike = 0.0,
    q: ArrayLike | None = None,
) -> Array:
    """The linearised one-sample map of a spatial cell's internal-wrench loop (closed form).

    The planar channel's model (:func:`one_sample_internal_force_matrix`) per joint, with the
    cell's sensitivity at ``pose``: under a held voltage the torque of joint ``j`` follows
    ``tau_j+ = a_j tau_j + (1 - a_j) b_j v_j`` (``a_j = exp(-R_j T / L_j)``,
    ``b_j = K_m / (r R)``, the back-EMF left out: an internal wrench does not move the
    joints), the grasp wrenches are algebraic in the torques, ``F = dF/dtau tau``
    (:meth:`~qbss_pin.model.spatial_cell.SpatialCell.torque_sensitivity`, exact, with the
    object's inertia), and the law maps ``F_I = P F`` back to voltages by (17),
    ``v = J_e^T F_Ic``. The paper's (18): ``F_Ic = -K_I F_I`` (``K_I`` per block of each
    arm's wrench: force rows, moment rows); the digital law: :class:`DigitalInternalWrenchLaw`
    with its integrators as states. With ``d`` samples of delay the queued voltages are
    states too. The task loop is left out (its input ``u`` enters as a disturbance:
    :func:`internal_wrench_sensitivity` shows that ``F_Ic`` does not move the object).

    Args:
        cell: A :class:`~qbss_pin.model.spatial_cell.SpatialCell` with motors.
        pose: Object pose (``pin.SE3`` or 4x4).
        rate: Controller rate [Hz].
        delay: Samples of computation delay ``d >= 0``.
        law: The digital law, or ``None`` for (18).
        k_internal: ``K_I`` of (18): one value, or ``(force, moment)`` (ignored with ``law``).
        q: Joint angles at ``pose`` [rad] (default: ``cell.ik(pose)``).

    Returns:
        The square map of ``[tau (n), x (12, digital law only), queued v (n d)]``.

    Examples:
        >>> from qbss_pin.control.internal_force import (
        ...     DigitalInternalWrenchLaw, internal_wrench_sample_matrix, spectral_radius)
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> described = load_spatial_cell_description("ur5-pair-spatial")
        >>> cell, pose = described.build(), described.nominal_pose
        >>> paper = internal_wrench_sample_matrix(cell, pose, 1000.0, 1, k_internal=100.0)
        >>> round(spectral_radius(paper), 1)  # (18) with K_I = 100 at 1 kHz: unstable
        21.5
        >>> law = DigitalInternalWrenchLaw.design(cell, 1000.0, 1)
        >>> digital = internal_wrench_sample_matrix(cell, pose, 1000.0, 1, law)
        >>> round(spectral_radius(digital), 3)  # the motors' lag a = exp(-R T/L) dominates
        0.717
    """
    if not (isinstance(delay, int) and delay >= 0):
        raise ParameterError(f"delay = {delay!r}: must be an integer >= 0 (samples)")
    a, b, T = _motor_channels(cell, rate)
    q = cell.ik(pose) if q is None else np.asarray(q, dtype=float)  # type: ignore[attr-defined]
    _, dF = cell.torque_sensitivity(pose, q)  # type: ignore[attr-defined]
    J_e = cell.jacobian_ee_in_world(q)  # type: ignore[attr-defined]
    P = cell.internal_wrench_projector(pose)  # type: ignore[attr-defined]
    n = len(a)
    F_of_tau = P @ dF  # F_I (12 x n)
    nx = 0 if law is None else law.n_states
    m = n + nx + n * delay
    # v_k as a row block over the state: (n x m)
    V = np.zeros((n, m))
    X = np.zeros((nx, m))  # x_(k+1) over the state
    if law is None:
        k = np.asarray(k_internal, dtype=float).ravel()
        if k.size not in (1, 2) or not np.all(np.isfinite(k)):
            raise ParameterError(f"k_internal = {k_internal!r}: one K_I, or (force, moment)")
        k = np.broadcast_to(k, (2,))
        K = np.tile(np.repeat(k, 3), 2)  # force rows, moment rows of each arm
        V[:, :n] = J_e.T @ (-K[:, None] * F_of_tau)
    else:
        U = internal_wrench_coordinates(cell.grasp_points(pose))  # type: ignore[attr-defined]
        Y = -F_of_tau[:6]  # y_e = E P (0 - F_I) over tau (6 x n)
        Kp, Ki, Kii = law._K[:, 0], law._K[:, 1], law._K[:, 2]
        c = np.zeros((6, m))
        c[:, :n] = Kp[:, None] * Y
        c[:, n : n + 6] = np.eye(6)
        V = J_e.T @ U @ c
        X[:6, n : n + 6] = np.eye(6)
        X[:6, n + 6 : n + 12] = T * np.eye(6)
        X[:6, :n] = T * Ki[:, None] * Y
        X[6:, n + 6 : n + 12] = np.eye(6)
        X[6:, :n] = T * Kii[:, None] * Y
    M = np.zeros((m, m))
    M[:n, :n] = np.diag(a)
    gain = ((1.0 - a) * b)[:, None]
    if delay == 0:
        M[:n] += gain * V
    else:
        q0 = n + nx  # the oldest queued voltages are applied
        M[:n, q0 : q0 + n] = np.diag((1.0 - a) * b)
        for j in range(delay - 1):  # the queue shifts
            M[q0 + j * n : q0 + (j + 1) * n, q0 + (j + 1) * n : q0 + (j + 2) * n] = np.eye(n)
        M[m - n :] = V  # the newest: computed now
    if nx:
        M[n : n + nx] = X
    return M


def spectral_radius(M: ArrayLike) -> float:
    """Largest modulus of the eigenvalues of a square matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(M, dtype=float)))))
