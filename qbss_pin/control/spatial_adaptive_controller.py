"""The paper's adaptive controllers on the six task axes of a spatial cell (general path).

The siblings of ``full``, ``full-filtered`` and ``observer``
(:mod:`~qbss_pin.control.full_state_controller`, :mod:`~qbss_pin.control.filtered_controller`,
:mod:`~qbss_pin.control.observer_controller`) for :class:`~qbss_pin.model.spatial_cell.SpatialCell`
(docs/spatial-cells-design.md, sections 5 and 8): the same laws per axis, with the cell's error
maps, on six axes::

    e = [p - p_d; log3(R R_d^T)],   e_dot = V - V_d                        (cell error maps)
    u = Vdot_d - K_v e_dot - K_p e - sigma_hat,   sigma_hat = W_hat^T Z    (11)/(36), (15)
    W_hat_dot = Gamma^-1 (Z r^T - kappa W_hat)                              (19) or (68)
    F_Ic = K_I (F_Id - F_I) + F_Id                                          (18), F_I (12,)
         (or, sampled, the digital law DigitalInternalWrenchLaw: PI + double integral)
    v = J_e^T F_Ic + J_e^T G^+ u + blkdiag(N_1, N_2)^T v_0                  (17) + posture

with ``r_j = (E B)_j^T [e_j; e_dot_j]`` for ``full`` (19) and ``r = e_dot + mu e`` for
``full-filtered`` (68); ``observer`` replaces ``e_dot`` by the estimate of the observer (37) on
every axis and adapts velocity-free by (68)-(69). ``Z`` stacks one basis per axis (12 bases of
``n_terms``: the regressor evaluated on the translation and on the rotation errors),
``W_hat`` is ``(2 regressor.size) x 6``. The error system is decoupled per axis, so ``E B`` of
(22) is the planar one per axis, for the translation gains on the linear axes and the
rotation gains on the angular ones. The posture term of a redundant arm,
``v_0,i = -K_N (q_i - q_home,i) - D_N qd_i`` through the kinematic projector
``N_i = I - pinv(J_i) J_i`` (computed from the encoders), keeps its elbow from drifting.

They read :class:`~qbss_pin.plant.measurements.SpatialMeasurements` only and declare
``task_dimensions = (6,)``. The engine runs them on a
:class:`~qbss_pin.plant.spatial_plant.SpatialPlant` through the general path
(:mod:`qbss_pin.simulation.spatial_loop`). Their ``evaluate`` is compiled: the errors, the
law, the internal wrench and the voltage map in two Numba calls
(:mod:`~qbss_pin.control.spatial_kernels`), the same equations as the NumPy formulation of
``law`` (the general path, which a subclass that overrides one of the pieces takes; equal
to roundoff, tested).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.adaptive_controller import INPUT_MATRIX, lyapunov_solution
from qbss_pin.control.compiled_law import regressor_writer
from qbss_pin.control.controller import Controller
from qbss_pin.control.gains import ControlGains
from qbss_pin.control.internal_force import (
    DigitalInternalForceLaw,
    DigitalInternalWrenchLaw,
    internal_wrench_sample_matrix,
    spectral_radius,
)
from qbss_pin.control.spatial_kernels import (
    N_SIGNALS,
    spatial_errors_into,
    spatial_observer_law,
    spatial_weight_state_law,
)
from qbss_pin.control.spatial_trajectories import SpatialTrajectory
from qbss_pin.errors import ParameterError
from qbss_pin.model.spatial_arm import pose_placement
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.plant.measurements import SpatialMeasurements
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.overrides import uses_definitions_of
from qbss_pin.utils.plain_arrays import plain_float64

Array = NDArray[np.float64]

#: What the compiled laws reproduce of a controller (:mod:`~qbss_pin.control.spatial_kernels`):
#: a subclass that overrides one of these methods runs through them (the general path).
_COMPILED_METHODS = (
    "evaluate",
    "evaluate_recorded",
    "law",
    "_general_law",
    "signals",
    "reference",
    "errors",
    "regressor_values",
    "internal_wrench_command",
    "_internal_wrench",
    "_with_force_rates",
    "voltages",
    "posture_voltages",
)
#: ... and of the cell and of the digital law.
_CELL_METHODS = (
    "pose_error",
    "twist_error",
    "grasp_points",
    "grasp_jacobian",
    "grasp_matrix",
    "grasp_matrix_pinv",
    "internal_wrench_projector",
)
_LAW_METHODS = ("command", "hold_if_saturated")
_NO_DIGITAL_GAINS = np.zeros((6, 3))


@checked_arguments
class SpatialAdaptiveController(Controller):
    """What the spatial ``full``, ``full-filtered`` and ``observer`` share (a base class).

    Args:
        cell: The spatial cell's kinematics (its dynamics are never used).
        trajectory: Desired path: ``evaluate(t) -> (pose (7,), V_d (k,), Vdot_d (k,))``
            (:class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate`).
        regressor: The regressor of one basis per axis, evaluated on the translation and the
            rotation errors (``Z`` has ``2 regressor.size`` entries on six axes).
        gains: The gains of (38)-(41) and ``K_I`` of the linear axes [1/s, 1/s^2].
        rotation_gains: Those of the angular axes; default ``gains``.
        adaptation_gain: ``Gamma_sigma^-1``: a scalar, one value per entry of one
            regressor (tiled), or one per entry of ``Z`` (>= 0).
        kappa: Sigma-modification ``kappa >= 0``.
        F_Id: Desired internal wrench (2k,) [N, N m] (internal: ``G F_Id = 0``); zero
            by default.
        Q: The ``Q`` of (22) (a scalar ``c`` for ``c I``).
        posture_gain: ``K_N`` [V/rad] of the redundant arms' posture term (>= 0).
        posture_damping: ``D_N`` [V s/rad] (>= 0).
        internal_force_law: ``None`` for the paper's (18) with ``K_I`` (``k_internal`` of
            ``gains`` and ``rotation_gains``), or a sampled-data law: a
            :class:`~qbss_pin.control.internal_force.DigitalInternalWrenchLaw`, or the planar
            :class:`~qbss_pin.control.internal_force.DigitalInternalForceLaw` (its gains on
            both blocks, ``DigitalInternalWrenchLaw.from_planar``).
            Its 12 integrator states follow the controller's own; the engine refuses it in
            continuous time, as the scenarios do for the planar law.

    Raises:
        ParameterError: A gain or the desired internal wrench is out of range, or an
            ``internal_force_law`` of another kind.
    """

    #: Task dimensions this controller supports (a planar controller has ``(3,)``).
    task_dimensions = (6,)

    def __init__(
        self,
        cell: SpatialCell,
        trajectory: SpatialTrajectory,
        regressor: Regressor,
        gains: ControlGains | None = None,
        rotation_gains: ControlGains | None = None,
        adaptation_gain: float | ArrayLike = 1e5,
        kappa: float = 0.0,
        F_Id: ArrayLike | None = None,
        Q: float | ArrayLike = 1.0,
        posture_gain: float = 0.0,
        posture_damping: float = 0.0,
        internal_force_law: DigitalInternalWrenchLaw | DigitalInternalForceLaw | None = None,
    ) -> None:
        if not isinstance(cell, SpatialCell):
            raise ParameterError(
                f"{type(self).__name__} needs a SpatialCell, got {type(cell).__name__}"
            )
        k = cell.n_task
        if k != 6:
            raise ParameterError(
                f"{type(self).__name__} runs on six task axes; the cell has {k} ({cell.task_axes})"
            )
        self.cell = cell
        self.trajectory = trajectory
        self.regressor = regressor
        self.gains = gains or ControlGains()
        self.rotation_gains = rotation_gains or self.gains
        n_z = 2 * regressor.size
        gain = np.asarray(adaptation_gain, dtype=float)
        if gain.ndim == 1 and gain.shape == (regressor.size,):
            gain = np.tile(gain, 2)
        try:
            gain = np.broadcast_to(gain, (n_z,)).copy()
        except ValueError:
            raise ParameterError(
                f"adaptation_gain must be a scalar, {regressor.size} or {n_z} values"
            ) from None
        if not np.all(np.isfinite(gain)) or np.any(gain < 0):
            raise ParameterError(f"adaptation_gain = {adaptation_gain!r}: must be finite, >= 0")
        for label, value in (("kappa", kappa), ("posture_gain", posture_gain),
                             ("posture_damping", posture_damping)):  # fmt: skip
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"{label} = {value!r}: must be finite and >= 0")
        self.adaptation_gain = gain
        self.kappa = float(kappa)
        self.posture_gain = float(posture_gain)
        self.posture_damping = float(posture_damping)
        self.Q = Q
        self.n_z = n_z
        self.n_weights = n_z * k
        if isinstance(internal_force_law, DigitalInternalForceLaw):
            internal_force_law = DigitalInternalWrenchLaw.from_planar(internal_force_law)
        elif internal_force_law is not None and not isinstance(
            internal_force_law, DigitalInternalWrenchLaw
        ):
            raise ParameterError(
                f"internal_force_law must be None (the paper's (18)), a DigitalInternalWrenchLaw "
                f"or a DigitalInternalForceLaw, got {type(internal_force_law).__name__}"
            )
        #: ``None`` (the paper's (18)) or the sampled-data law (its states end ``z``).
        self.internal_force_law: DigitalInternalWrenchLaw | None = internal_force_law
        self._force_states = 0 if internal_force_law is None else internal_force_law.n_states
        self.n_states = self.n_weights + self._force_states
        blocks = (self.gains, self.rotation_gains)
        self.K_v = np.repeat([g.K_v for g in blocks], 3)
        self.K_p = np.repeat([g.K_p for g in blocks], 3)
        EB = [lyapunov_solution(g, Q) @ INPUT_MATRIX for g in blocks]
        #: ``r_j = c_e,j e_j + c_ed,j e_dot_j`` per axis: the first column of ``E B`` (19).
        self.error_weights = np.repeat([eb[0, 0] for eb in EB], 3)
        self.rate_weights = np.repeat([eb[3, 0] for eb in EB], 3)
        self.mu = np.repeat([g.mu for g in blocks], 3)
        self.L_v = np.repeat([g.L_v for g in blocks], 3)
        self.L_p = np.repeat([g.L_p for g in blocks], 3)
        self.k_internal = np.repeat([g.k_internal for g in blocks], 3)
        if F_Id is None:
            self.F_Id = np.zeros(2 * k)
        else:
            self.F_Id = np.asarray(F_Id, dtype=float)
            if self.F_Id.shape != (2 * k,):
                raise ParameterError(f"F_Id must have shape ({2 * k},), got {self.F_Id.shape}")
            pose0 = pose_placement(trajectory.evaluate(0.0)[0])
            external = cell.grasp_matrix(pose0) @ self.F_Id
            if np.abs(external).max() > 1e-9 * max(1.0, np.abs(self.F_Id).max()):
                raise ParameterError(
                    f"F_Id must be internal (G F_Id = 0 at the desired pose of t = 0); its "
                    f"object wrench is {np.round(external, 6).tolist()} [N, N m]"
                )
        self._home = np.concatenate([a.home for a in cell.arms])
        #: The grasps' positions ``r_i`` in the object frame (2, 3) [m] (the compiled law's).
        self._grasp_offsets = np.array([g.translation for g in cell.grasps], dtype=float)
        self._compiled_verdict: tuple[tuple[type, type], bool] | None = None
        self._reference_cache: tuple[float, object, tuple[Array, Array, Array]] | None = None
        #: ``(regressor, basis, (input, time scale), write(t, Z, Z_dot))``: the compiled
        #: path's regressor of time or phase (``write`` None for any other).
        self._regressor_writer: tuple[object, object, tuple[object, object], object] | None = None
        #: ``(values, array)`` of the law kernels' scalars (:meth:`_kernel_constants`).
        self._scalars: tuple[tuple[float, ...], Array] | None = None

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """Desired pose (7,), twist (6,) and its rate (6,) at ``t`` [s].

        The last value is reused while ``t`` (and the trajectory) repeat: treat the arrays
        as read-only.
        """
        cached = self._reference_cache
        if cached is not None and cached[0] == t and cached[1] is self.trajectory:
            return cached[2]
        value = self.trajectory.evaluate(t)
        self._reference_cache = (t, self.trajectory, value)
        return value

    def regressor_values(self, t: float, e: Array, e_dot: Array) -> Array:
        """``Z`` (2 regressor.size,): the regressor on the translation, then the rotation axes."""
        first = self.regressor.evaluate(t, e[:3], e_dot[:3])[0]
        second = self.regressor.evaluate(t, e[3:], e_dot[3:])[0]
        return np.concatenate([first, second])

    def internal_wrench_command(self, meas: SpatialMeasurements) -> Array:
        """``F_Ic = K_I (F_Id - F_I) + F_Id`` (12,) [N, N m] (18), ``K_I`` per block."""
        return np.tile(self.k_internal, 2) * (self.F_Id - meas.F_I) + self.F_Id

    def _internal_wrench(self, meas: SpatialMeasurements, z: Array) -> tuple[Array, Array]:
        """``F_Ic`` (12,) and the digital law's integrator rates (empty for (18))."""
        law = self.internal_force_law
        if law is None:
            return self.internal_wrench_command(meas), np.zeros(0)
        placement = pose_placement(meas.pose)
        cell = self.cell
        return law.command(
            meas.F_I,
            self.F_Id,
            z[len(z) - self._force_states :],
            cell.internal_wrench_projector(placement),
            cell.grasp_points(placement),
        )

    def _with_force_rates(self, rates: Array, v: Array, dx: Array) -> Array:
        """The state rate ``[rates, dx]``, with the digital law's anti-windup applied."""
        if self.internal_force_law is None:
            return rates
        self.internal_force_law.hold_if_saturated(v, dx)
        return np.concatenate([rates, dx])

    def internal_wrench_sample_map(
        self,
        rate: float,
        delay: int | None = None,
        pose: object | None = None,
        q: ArrayLike | None = None,
    ) -> Array:
        """The linearised one-sample map of this controller's internal-wrench loop.

        :func:`~qbss_pin.control.internal_force.internal_wrench_sample_matrix` with this
        controller's law (the digital one, or (18) with ``K_I`` per block) at ``rate`` [Hz].

        Args:
            rate: Controller rate [Hz].
            delay: Samples of computation delay (default: the digital law's design delay,
                0 for (18)).
            pose: Where to linearise (default: the desired pose at ``t = 0``).
            q: Joint angles there [rad] (default: the cell's IK).
        """
        law = self.internal_force_law
        if delay is None:
            delay = 0 if law is None else law.delay
        if pose is None:
            pose = pose_placement(self.trajectory.evaluate(0.0)[0])
        k_internal = (self.gains.k_internal, self.rotation_gains.k_internal)
        return internal_wrench_sample_matrix(self.cell, pose, rate, delay, law, k_internal, q)

    def sampled_data_warnings(self, rate: float) -> list[str]:
        """A plain warning when the internal-wrench loop is unstable sampled at ``rate`` [Hz].

        From the closed-form one-sample map of :meth:`internal_wrench_sample_map` at the
        desired pose of ``t = 0`` (the delay of the digital law's design, none for (18)):
        spectral radius >= 1 is a mode that grows from sample to sample.
        """
        if self.cell.motors is None:
            return []
        law = self.internal_force_law
        if law is None and self.gains.k_internal == 0 and self.rotation_gains.k_internal == 0:
            return []
        radius = spectral_radius(self.internal_wrench_sample_map(rate))
        if radius < 1.0:
            return []
        if law is None:
            return [
                f"K_I = {self.gains.k_internal:g} (moments: {self.rotation_gains.k_internal:g}) "
                f"is too large for sampled-data control at {rate:g} Hz: the internal-wrench "
                f"loop's one-sample map (motor lag a = exp(-R T/L), the cell's sensitivity) has "
                f"spectral radius {radius:.4g} >= 1; lower K_I or use the digital law "
                f"(DigitalInternalWrenchLaw.design)"
            ]
        return [
            f"the digital internal-wrench law (forces {law.force_gains}, moments "
            f"{law.moment_gains}) is unstable at {rate:g} Hz with {law.delay} samples of delay: "
            f"its one-sample map has spectral radius {radius:.4g} >= 1; design it for this "
            f"rate (DigitalInternalWrenchLaw.design)"
        ]

    def voltages(self, meas: SpatialMeasurements, u: Array, F_Ic: Array) -> Array:
        """(17) with the measured Jacobians, plus the posture term: ``v`` (n,) [V]."""
        cell = self.cell
        J1, J2 = meas.J
        k = cell.n_task
        s1, s2 = cell.arm_slices
        load = F_Ic + cell.grasp_matrix_pinv(pose_placement(meas.pose)) @ u
        v = np.empty(cell.nq)
        v[s1] = J1.T @ load[:k]  # (17)
        v[s2] = J2.T @ load[k:]
        if self.posture_gain > 0 or self.posture_damping > 0:
            v += self.posture_voltages(meas)
        return v

    def errors(self, t: float, meas: SpatialMeasurements) -> tuple[Array, Array, Array]:
        """``(e (6,), e_dot (6,), Vdot_d (6,))`` from the cell's error maps at ``t``."""
        pose_d, V_d, Vdot_d = self.reference(t)
        e = self.cell.pose_error(pose_placement(meas.pose), pose_placement(pose_d))
        return e, self.cell.twist_error(meas.twist, V_d), Vdot_d

    def law(self, t: float, z: Array, meas: SpatialMeasurements) -> dict[str, Array]:
        """Every signal of the law at ``t``, by name (see the subclasses)."""
        raise NotImplementedError

    def posture_voltages(self, meas: SpatialMeasurements) -> Array:
        """``blkdiag(N_1, N_2)^T v_0`` (n,) [V]: the redundant arms' posture task.

        ``v_0,i = -K_N (q_i - q_home,i) - D_N qd_i``, ``N_i = I - pinv(J_i) J_i`` (zero for an
        arm without redundancy).
        """
        out = np.zeros(self.cell.nq)
        v0 = -self.posture_gain * (meas.q - self._home) - self.posture_damping * meas.qd
        for J, s in zip(meas.J, self.cell.arm_slices, strict=True):
            if J.shape[1] > J.shape[0]:
                N = np.eye(J.shape[1]) - np.linalg.pinv(J) @ J
                out[s] = N.T @ v0[s]
        return out

    # ------------------------------------------------------------------ the compiled path
    #: The class whose methods the compiled law reproduces (each shipped law sets its own).
    _compiled_owner: type | None = None

    def evaluate_recorded(
        self, t: float, z: Array, meas: SpatialMeasurements
    ) -> tuple[Array, Array, dict[str, Array]]:
        """``(v, dz, {u, sigma_hat, F_Ic})`` from one evaluation of the law.

        The shipped laws' compiled law gives all three at once; otherwise the general path
        (:meth:`Controller.evaluate_recorded`, through :meth:`evaluate` and :meth:`signals`).
        """
        if not self._runs_compiled():
            return super().evaluate_recorded(t, z, meas)
        v, dz, signals, _, _ = self._compiled_law(t, z, meas)
        return v, dz, {"u": signals[:6], "sigma_hat": signals[6:12], "F_Ic": signals[12:]}

    def _runs_compiled(self) -> bool:
        """Whether :meth:`evaluate` takes the compiled law: no override of what it reproduces.

        The controller's methods (``_COMPILED_METHODS``), the cell's error and grasp maps
        and the digital law's must be the shipped ones; otherwise the general path runs
        through them.
        """
        law = self.internal_force_law
        key = (type(self.cell), type(law))
        verdict = self._compiled_verdict
        if verdict is not None and verdict[0] == key:
            return verdict[1]
        owner = self._compiled_owner
        compiled = (
            owner is not None
            and uses_definitions_of(self, owner, _COMPILED_METHODS + self._owner_methods)
            and uses_definitions_of(self.cell, SpatialCell, _CELL_METHODS)
            and (law is None or uses_definitions_of(law, DigitalInternalWrenchLaw, _LAW_METHODS))
        )
        self._compiled_verdict = (key, compiled)
        return compiled

    #: Methods of the subclass the compiled law also reproduces.
    _owner_methods: tuple[str, ...] = ()

    def _compiled_errors(
        self, t: float, z: Array, meas: SpatialMeasurements, observer: bool
    ) -> tuple[Array, Array, Array, Array, tuple[Array, Array], tuple[Array, Array]]:
        """``(Vdot_d, R, e, rate, (Z, Z_dot) translation, (Z, Z_dot) rotation)`` at ``t``.

        :func:`~qbss_pin.control.spatial_kernels.spatial_errors_into` (``rate``: ``e_dot``,
        or the observer's ``e_hat_dot``), then the regressor on both halves.

        Raises:
            ParameterError: ``z`` or a measurement is not of its shape.
        """
        pose_d, V_d, Vdot_d = self.reference(t)
        if not (type(pose_d) is np.ndarray and type(V_d) is np.ndarray
                and type(Vdot_d) is np.ndarray):  # fmt: skip  # a user's path
            pose_d, V_d, Vdot_d = (np.asarray(r, dtype=float) for r in (pose_d, V_d, Vdot_d))
        shapes = (z.shape, meas.pose.shape, meas.twist.shape, meas.F_I.shape, pose_d.shape,
                  V_d.shape, Vdot_d.shape)  # fmt: skip
        expected = ((self.n_states,), (7,), (6,), (12,), (7,), (6,), (6,))
        if shapes != expected:
            raise ParameterError(
                f"{type(self).__name__}: z, the measured pose, twist and internal wrench, and "
                f"the reference pose, twist and rate have shapes {shapes}; expected {expected}"
            )
        R, e, rate = np.empty((3, 3)), np.empty(6), np.empty(6)
        if not spatial_errors_into(meas.pose, pose_d, meas.twist, V_d, z, self.L_v, observer, R,
                                   e, rate):  # fmt: skip
            pose_placement(pose_d)  # the reference is not a pose: its ParameterError
            raise ParameterError(f"the reference pose {pose_d.tolist()} is not a pose")
        regressor = self.regressor
        write = self._time_regressor_writer(regressor)
        if write is not None:  # one compiled call; time and phase give both halves the same
            Z, Z_dot = np.empty(regressor.size), np.empty(regressor.size)
            write(t, Z, Z_dot)
            first = second = (Z, Z_dot)
        else:
            first = regressor.evaluate(t, e[:3], rate[:3])
            second = regressor.evaluate(t, e[3:], rate[3:])
        if first[0].shape[0] + second[0].shape[0] != self.n_z:
            raise ParameterError(
                f"the regressor gives {first[0].shape[0]} + {second[0].shape[0]} entries; "
                f"this controller's Z has {self.n_z}"
            )
        return Vdot_d, R, e, rate, first, second

    def _time_regressor_writer(self, regressor: object):
        """``write(t, Z, Z_dot)`` of a shipped regressor of time or phase, else ``None``.

        :func:`~qbss_pin.control.compiled_law.regressor_writer` (the planar compiled laws'):
        the numbers of ``Regressor.evaluate`` without its Python layers, for a
        :class:`~qbss_pin.approximation.regressor.Regressor` whose evaluation is its own;
        the error input and any other regressor take ``evaluate``.
        """
        basis = getattr(regressor, "basis", None)
        settings = (getattr(regressor, "basis_input", None), getattr(regressor, "time_scale", None))
        cached = self._regressor_writer
        if (
            cached is not None
            and cached[0] is regressor
            and cached[1] is basis
            and cached[2] == settings
        ):
            return cached[3]
        write = None
        if (
            isinstance(regressor, Regressor)
            and regressor.basis_input != "error"
            and uses_definitions_of(regressor, Regressor, ("evaluate", "inputs"))
        ):
            write = regressor_writer(regressor)
        self._regressor_writer = (regressor, basis, settings, write)
        return write

    def _kernel_constants(self, meas: SpatialMeasurements) -> tuple[Array, Array, Array, Array]:
        """``(scalars (5,), K_digital (6, 3), J_1, J_2)`` of the law kernels (module docstring)."""
        law = self.internal_force_law
        if law is None:
            K, limit = _NO_DIGITAL_GAINS, -1.0
        else:
            K = law._K
            limit = -1.0 if law.voltage_limit is None else float(law.voltage_limit)
        values = (self.kappa, 0.0 if law is None else 1.0, limit, self.posture_gain,
                  self.posture_damping)  # fmt: skip
        cached = self._scalars
        if cached is None or cached[0] != values:  # read-only in the kernels: kept while equal
            cached = self._scalars = (values, np.array(values, dtype=float))
        scalars = cached[1]
        J1, J2 = meas.J
        if not (plain_float64(J1) and plain_float64(J2)):
            J1, J2 = np.ascontiguousarray(J1, dtype=float), np.ascontiguousarray(J2, dtype=float)
        n1, n2 = self.cell.arm_sizes
        if J1.shape != (6, n1) or J2.shape != (6, n2):
            raise ParameterError(
                f"the measured Jacobians have shapes {J1.shape}, {J2.shape}; the arms need "
                f"(6, {n1}) and (6, {n2})"
            )
        return scalars, K, J1, J2

    def signals(self, t: float, z: Array, meas: SpatialMeasurements) -> dict[str, Array]:
        """``u``, ``sigma_hat`` (6,) and ``F_Ic`` (12,) to record."""
        signals = self.law(t, z, meas)
        return {"u": signals["u"], "sigma_hat": signals["sigma_hat"], "F_Ic": signals["F_Ic"]}


class SpatialWeightStateController(SpatialAdaptiveController):
    """``full`` and ``full-filtered`` on six axes: the state is ``W_hat`` alone.

    They differ in the adaptation signal ``r = c_e e + c_ed e_dot`` per axis: the first
    column of ``E B`` (19) for ``full``, ``mu e + e_dot`` (68) for ``full-filtered``.
    """

    def _weights(self) -> tuple[Array, Array]:
        """``(c_e, c_ed)`` (6,) each."""
        raise NotImplementedError

    def law(self, t: float, z: Array, meas: SpatialMeasurements) -> dict[str, Array]:
        """Every signal of the law at ``t``, by name.

        ``e``, ``e_dot`` (6,) [m, rad, m/s, rad/s], ``u``, ``sigma_hat`` (6,), ``F_Ic`` (12,)
        [N, N m], ``W_dot`` (flattened like ``z``) and the voltages ``v`` (n,) [V].
        """
        if not self._runs_compiled():
            return self._general_law(t, z, meas)
        v, dz, signals, e, e_dot = self._compiled_law(t, z, meas)
        return {"e": e, "e_dot": e_dot, "u": signals[:6], "sigma_hat": signals[6:12],
                "F_Ic": signals[12:], "W_dot": dz, "v": v}  # fmt: skip

    def _general_law(self, t: float, z: Array, meas: SpatialMeasurements) -> dict[str, Array]:
        """:meth:`law` through the controller's methods, with NumPy (the general path)."""
        e, e_dot, Vdot_d = self.errors(t, meas)
        Z = self.regressor_values(t, e, e_dot)
        W = z[: self.n_weights].reshape(self.n_z, self.cell.n_task)
        sigma_hat = W.T @ Z  # (15)
        u = Vdot_d - self.K_v * e_dot - self.K_p * e - sigma_hat  # (11) = (36), e_dot measured
        c_e, c_ed = self._weights()
        r = c_e * e + c_ed * e_dot
        W_dot = self.adaptation_gain[:, None] * (np.outer(Z, r) - self.kappa * W)  # (19), (68)
        F_Ic, dx = self._internal_wrench(meas, z)  # (18) or the digital law
        v = self.voltages(meas, u, F_Ic)
        dz = self._with_force_rates(W_dot.reshape(-1), v, dx)
        return {"e": e, "e_dot": e_dot, "u": u, "sigma_hat": sigma_hat, "F_Ic": F_Ic,
                "W_dot": dz, "v": v}  # fmt: skip

    def _compiled_law(
        self, t: float, z: Array, meas: SpatialMeasurements
    ) -> tuple[Array, Array, Array, Array, Array]:
        """``(v, dz, [u, sigma_hat, F_Ic] (24,), e, e_dot)``: errors, regressor, law."""
        Vdot_d, R, e, e_dot, first, second = self._compiled_errors(t, z, meas, False)
        scalars, K, J1, J2 = self._kernel_constants(meas)
        c_e, c_ed = self._weights()
        v, dz, signals = np.empty(self.cell.nq), np.empty(self.n_states), np.empty(N_SIGNALS)
        spatial_weight_state_law(
            e, e_dot, Vdot_d, first[0], second[0], z, R, meas.F_I, J1, J2, meas.q, meas.qd,
            self.K_v, self.K_p, np.asarray(c_e, dtype=float), np.asarray(c_ed, dtype=float),
            self.k_internal, self.adaptation_gain, scalars, self.F_Id, K, self._grasp_offsets,
            self._home, v, dz, signals,
        )  # fmt: skip
        return v, dz, signals, e, e_dot

    def evaluate(self, t: float, z: Array, meas: SpatialMeasurements) -> tuple[Array, Array]:
        """``(v (n,) [V], [W_hat_dot, digital law's integrator rates])`` at ``t``."""
        if self._runs_compiled():
            v, dz, *_ = self._compiled_law(t, z, meas)
            return v, dz
        signals = self.law(t, z, meas)
        return signals["v"], signals["W_dot"]


SpatialWeightStateController._compiled_owner = SpatialWeightStateController


class SpatialFullStateController(SpatialWeightStateController):
    """``full`` on a spatial cell: control (11), adaptation (19), internal wrench (17)-(18).

    See :class:`SpatialAdaptiveController` for the arguments.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> from qbss_pin.control.spatial_adaptive_controller import SpatialFullStateController
        >>> from qbss_pin.control.spatial_trajectories import ConstantPlacement
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> from qbss_pin.plant.spatial_plant import SpatialPlant
        >>> described = load_spatial_cell_description("ur5-pair-spatial")
        >>> cell = described.build()
        >>> plant = SpatialPlant(cell)
        >>> path = ConstantPlacement(described.nominal_pose)
        >>> regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)  # 11 terms
        >>> full = SpatialFullStateController(cell, path, regressor, adaptation_gain=0.0)
        >>> full.n_states, full.task_dimensions  # W_hat (66 x 6)
        (396, (6,))
        >>> y = plant.initial_state(described.nominal_pose)
        >>> meas = plant.measure(0.0, y, plant.mechanics(0.0, y))
        >>> v, dz = full.evaluate(0.0, full.initial_state(meas), meas)
        >>> v.shape, bool(np.allclose(dz, 0.0))  # [V]; no adaptation
        ((12,), True)
    """

    name = "full"

    def _weights(self) -> tuple[Array, Array]:
        return self.error_weights, self.rate_weights


class SpatialFilteredErrorController(SpatialWeightStateController):
    """``full-filtered`` on a spatial cell: (36) and (68) with the twist measured (``R = e``).

    See :class:`SpatialAdaptiveController` for the arguments.

    Examples:
        >>> import qbss_pin as qp
        >>> from qbss_pin.control.spatial_adaptive_controller import (
        ...     SpatialFilteredErrorController)
        >>> from qbss_pin.control.spatial_trajectories import ConstantPlacement
        >>> described = qp.load_spatial_cell_description("ur5-pair-spatial")
        >>> cell = described.build()
        >>> regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)  # 11 terms
        >>> law = SpatialFilteredErrorController(
        ...     cell, ConstantPlacement(described.nominal_pose), regressor,
        ...     rotation_gains=qp.ControlGains(k_v=20.0, l_v=60.0), adaptation_gain=1e3)
        >>> law.n_states  # W_hat (66 x 6): one basis per axis on translation and rotation
        396
        >>> law.K_v.tolist()  # k_v + gamma per block [1/s]: translation, then rotation
        [20.0, 20.0, 20.0, 25.0, 25.0, 25.0]
    """

    name = "full-filtered"

    def _weights(self) -> tuple[Array, Array]:
        return self.mu, np.ones(self.cell.n_task)


class SpatialObserverController(SpatialAdaptiveController):
    """``observer`` on a spatial cell: (36), the observer (37), (68)-(69), (17)-(18).

    State ``z = [e_hat (6), rho (6), W_2 ((2 regressor.size) x 6, row-major)]`` (then the
    digital internal-wrench law's 12 integrators, if any); the twist is not read.
    Per axis (the planar law's, :mod:`~qbss_pin.control.observer_controller`)::

        x_tilde = e - e_hat,  e_hat_dot = rho + L_v x_tilde,  rho_dot = L_p x_tilde   (37)
        R = e + x_tilde,      W_hat = Gamma^-1 Z R^T + W_2                             (69)
        W_2_dot = Gamma^-1 (mu Z - Z_dot) R^T - kappa Gamma^-1 W_hat                   (68)
        u = Vdot_d - K_v e_hat_dot - K_p e_hat - sigma_hat                             (36)

    See :class:`SpatialAdaptiveController` for the arguments.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> from qbss_pin.control.spatial_adaptive_controller import SpatialObserverController
        >>> from qbss_pin.control.spatial_trajectories import ConstantPlacement
        >>> described = qp.load_spatial_cell_description("ur5-pair-spatial")
        >>> cell = described.build()
        >>> plant = qp.SpatialPlant(cell)
        >>> regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)  # 11 terms
        >>> law = SpatialObserverController(
        ...     cell, ConstantPlacement(described.nominal_pose), regressor)
        >>> y = plant.initial_state(described.nominal_pose)
        >>> meas = plant.measure(0.0, y, plant.mechanics(0.0, y))
        >>> z0 = law.initial_state(meas)  # [e_hat (6), rho (6), W_2 (66 x 6)]
        >>> z0.shape, bool(np.allclose(z0[:6], 0.0))  # at the desired pose: e_hat(0) = e = 0
        ((408,), True)
    """

    name = "observer"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.n_states = 12 + self.n_weights + self._force_states

    def _regressor_and_rate(self, t: float, e: Array, e_dot: Array) -> tuple[Array, Array]:
        first = self.regressor.evaluate(t, e[:3], e_dot[:3])
        second = self.regressor.evaluate(t, e[3:], e_dot[3:])
        return np.concatenate([first[0], second[0]]), np.concatenate([first[1], second[1]])

    def initial_state(self, meas: SpatialMeasurements) -> Array:
        """``e_hat(0) = e(0)`` (measured), ``rho(0) = 0``, ``W_hat(0) = 0``."""
        e, _, _ = self.errors(meas.t, meas)
        Z, _ = self._regressor_and_rate(meas.t, e, np.zeros(6))
        W2 = -self.adaptation_gain[:, None] * np.outer(Z, e)  # x_tilde(0) = 0: R = e
        return np.concatenate([e, np.zeros(6), W2.reshape(-1), np.zeros(self._force_states)])

    def law(self, t: float, z: Array, meas: SpatialMeasurements) -> dict[str, Array]:
        """Every signal of the law at ``t``, by name.

        ``e``, ``e_hat_dot`` (the velocity estimate), ``u``, ``sigma_hat`` (6,), ``F_Ic``
        (12,), ``dz`` (the state rate) and the voltages ``v`` (n,) [V].
        """
        if not self._runs_compiled():
            return self._general_law(t, z, meas)
        v, dz, signals, e, e_hat_dot = self._compiled_law(t, z, meas)
        return {"e": e, "e_hat_dot": e_hat_dot, "u": signals[:6], "sigma_hat": signals[6:12],
                "F_Ic": signals[12:], "dz": dz, "v": v}  # fmt: skip

    def _general_law(self, t: float, z: Array, meas: SpatialMeasurements) -> dict[str, Array]:
        """:meth:`law` through the controller's methods, with NumPy (the general path)."""
        pose_d, _, Vdot_d = self.reference(t)
        e = self.cell.pose_error(pose_placement(meas.pose), pose_placement(pose_d))
        e_hat, rho = z[:6], z[6:12]
        x_tilde = e - e_hat  # (45)
        e_hat_dot = rho + self.L_v * x_tilde  # (37)
        R = e + x_tilde  # (69)
        Z, Z_dot = self._regressor_and_rate(t, e, e_hat_dot)
        gain = self.adaptation_gain
        W2 = z[12 : 12 + self.n_weights].reshape(self.n_z, 6)
        W = np.outer(gain * Z, R) + W2
        sigma_hat = W.T @ Z
        u = Vdot_d - self.K_v * e_hat_dot - self.K_p * e_hat - sigma_hat  # (36) as printed
        # (68) with W_hat = Gamma^-1 Z R^T + W_2: mu per axis, on the columns
        W2_dot = np.outer(gain * Z, self.mu * R) - np.outer(gain * Z_dot, R)
        W2_dot -= self.kappa * gain[:, None] * W
        F_Ic, dx = self._internal_wrench(meas, z)  # (18) or the digital law
        v = self.voltages(meas, u, F_Ic)
        dz = self._with_force_rates(
            np.concatenate([e_hat_dot, self.L_p * x_tilde, W2_dot.reshape(-1)]), v, dx
        )
        return {"e": e, "e_hat_dot": e_hat_dot, "u": u, "sigma_hat": sigma_hat,
                "F_Ic": F_Ic, "dz": dz, "v": v}  # fmt: skip

    def _compiled_law(
        self, t: float, z: Array, meas: SpatialMeasurements
    ) -> tuple[Array, Array, Array, Array, Array]:
        """``(v, dz, [u, sigma_hat, F_Ic] (24,), e, e_hat_dot)``: errors, regressor, law."""
        Vdot_d, R, e, e_hat_dot, first, second = self._compiled_errors(t, z, meas, True)
        scalars, K, J1, J2 = self._kernel_constants(meas)
        v, dz, signals = np.empty(self.cell.nq), np.empty(self.n_states), np.empty(N_SIGNALS)
        spatial_observer_law(
            e, e_hat_dot, Vdot_d, first[0], second[0], first[1], second[1], z, R, meas.F_I,
            J1, J2, meas.q, meas.qd, self.K_v, self.K_p, self.mu, self.L_p, self.k_internal,
            self.adaptation_gain, scalars, self.F_Id, K, self._grasp_offsets, self._home, v,
            dz, signals,
        )  # fmt: skip
        return v, dz, signals, e, e_hat_dot

    def evaluate(self, t: float, z: Array, meas: SpatialMeasurements) -> tuple[Array, Array]:
        """``(v (n,) [V], [e_hat_dot, rho_dot, W_2_dot])`` from the measurements."""
        if self._runs_compiled():
            v, dz, *_ = self._compiled_law(t, z, meas)
            return v, dz
        signals = self.law(t, z, meas)
        return signals["v"], signals["dz"]


SpatialObserverController._compiled_owner = SpatialObserverController
SpatialObserverController._owner_methods = ("_regressor_and_rate",)
