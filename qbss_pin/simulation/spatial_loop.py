"""A spatial plant + controller as one ODE: the engine's general path for spatial cells.

The sibling of :class:`~qbss_pin.simulation.loop._Loop` for a
:class:`~qbss_pin.plant.spatial_plant.SpatialPlant` (issue 27, step 5 of
docs/spatial-cells-design.md). It has the members that the continuous driver
(:mod:`~qbss_pin.simulation.continuous`) calls (``rhs``, ``jacobian``, ``record``,
``check_state``, ``check_reach``) and its own sampled-data driver (:func:`run_spatial_sampled`:
zero-order hold, RK4 plant, forward-Euler controller, as the planar one). Every evaluation
goes through the plant's and the controller's methods; the RK4 stages after the first through
the plant's fused compiled step
(:meth:`~qbss_pin.plant.spatial_plant.SpatialPlant.rk4_step`: its three stages and the
combination in one call) or its fused stages
(:meth:`~qbss_pin.plant.spatial_plant.SpatialPlant.rk4_stage`) where they apply, with the
same numbers.

State sizes come from the plant (``plant.n_states``, its slices), not from the planar
constant 12. What is recorded, per sample (the fields of
:class:`~qbss_pin.simulation.result.SimulationResult`, with ``k`` task axes and ``n`` joints):

- ``x_o`` (7,): the object pose as the plant holds it, ``[p (3) [m], quaternion (x, y, z, w)]``
  (normalised); ``x_d`` (7,) the desired pose the same way (NaN without a reference);
- ``xd_o``, ``xd_d`` (k,): twists ``[v; w]`` [m/s, rad/s], world axes; ``xdd_o``, ``xdd_d`` their
  rates;
- ``q``, ``qd``, ``currents``, ``voltages``, ``voltage_commands``, ``tau``, ``tau_d`` (n,);
  ``F``, ``F_I`` (2k,) [N, N m]; ``closure_residual`` [m | rad];
- the pose error ``[p - p_d; log3(R R_d^T)]`` (k,) [m, rad] as the signal ``pose_error``.

A quaternion (not a rotation vector) is recorded because it is the plant's state, has no
singularity and no branch jump, and the error maps (``SpatialCell.pose_error``) take it as it
is. The metadata say so: ``metadata["task_dimension"]`` and ``metadata["pose_layout"]``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qbss_pin.control.controller import Controller
from qbss_pin.control.internal_force import DigitalInternalWrenchLaw, spectral_radius
from qbss_pin.control.spatial_kernels import pose_error_into
from qbss_pin.errors import (
    DivergenceError,
    LoopClosureError,
    NonFiniteStateError,
    QbssPinError,
    SingularConfigurationError,
    SingularityError,
    UnreachablePoseError,
)
from qbss_pin.model.spatial_arm import pose_placement
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.plant.drives import MotorDrives
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.simulation.kernels.spatial import (
    closure_residual_of,
    condition_numbers_into,
    spatial_state_within,
)
from qbss_pin.simulation.kernels.stepping import all_finite, axpy, euler_state, rk4_combine
from qbss_pin.simulation.loop import controller_columns
from qbss_pin.simulation.options import SimulationOptions
from qbss_pin.simulation.progress import _Progress
from qbss_pin.simulation.result import SimulationResult
from qbss_pin.simulation.sampled import UNSTABLE_GROWTH_RATE
from qbss_pin.utils.overrides import uses_definitions_of
from qbss_pin.utils.plain_arrays import plain_float64

Array = NDArray[np.float64]

#: How a spatial result's ``x_o`` and ``x_d`` columns are laid out (stored in the metadata).
POSE_LAYOUT = "p_x p_y p_z [m], quaternion q_x q_y q_z q_w (unit, scalar last)"

_FIELDS = (
    "x_o",
    "xd_o",
    "xdd_o",
    "x_d",
    "xd_d",
    "xdd_d",
    "q",
    "qd",
    "currents",
    "voltages",
    "voltage_commands",
    "tau",
    "tau_d",
    "F",
    "F_I",
    "closure_residual",
)


def spatial_joint_limit_table(cell: Any) -> dict[str, list[Any]]:
    """Every joint's name and limits, arm-major (the format of ``joint_limit_table``)."""
    out: dict[str, list[Any]] = {
        "joints": [],
        "lower": [],
        "upper": [],
        "velocity": [],
        "effort": [],
    }
    for i, arm in enumerate(cell.arms, start=1):
        for k, name in enumerate(arm.joint_names):
            out["joints"].append([i, str(name)])
            for key, values in (
                ("lower", arm.lower),
                ("upper", arm.upper),
                ("velocity", arm.velocity_limit),
                ("effort", arm.effort_limit),
            ):
                value = float(values[k])
                out[key].append(value if math.isfinite(value) else None)
    return out


def check_task_dimensions(plant: Any, controller: Controller) -> None:
    """Refuse, before the run, a controller written for another kind of cell than the plant's.

    A planar plant takes controllers with 3 in ``task_dimensions`` (the default, ``(3,)``:
    ``x, y, phi`` and :class:`~qbss_pin.plant.measurements.Measurements`); a spatial plant
    takes controllers with 6 in it (they read
    :class:`~qbss_pin.plant.measurements.SpatialMeasurements`).

    Raises:
        ParameterError: The controller's ``task_dimensions`` do not include the plant's.
    """
    from qbss_pin.errors import ParameterError

    spatial = isinstance(plant, SpatialPlant)
    needed = 6 if spatial else 3
    dims = tuple(getattr(controller, "task_dimensions", (3,)))
    if needed in dims:
        return
    if spatial:
        advice = (
            "a spatial plant reads SpatialMeasurements (pose as [p, quaternion], twist, "
            "wrenches (12,), one voltage per joint): use SpatialFullStateController, "
            "SpatialFilteredErrorController or SpatialObserverController, or write the "
            "controller for it and set task_dimensions = (6,)"
        )
    else:
        advice = "a planar plant takes a controller with task_dimensions including 3"
    raise ParameterError(
        f"controller {controller.name!r} ({type(controller).__name__}) is written for task "
        f"dimensions {dims} and cannot drive this {'spatial' if spatial else 'planar'} plant "
        f"({type(plant).__name__}, task dimension {needed}): {advice}"
    )


def check_internal_force_law_mode(controller: Controller, options: SimulationOptions) -> None:
    """Refuse a sampled-data internal-force law in continuous time, before the run.

    The digital law's gains are placed on the one-sample model at its design rate, and its
    integrators advance once per sample: it has no continuous-time meaning (the scenarios
    refuse ``gains.internal_force_law = "digital"`` outside sampled mode for the same reason).

    Raises:
        ParameterError: A :class:`~qbss_pin.control.internal_force.DigitalInternalWrenchLaw`
            on a continuous run.
    """
    law = getattr(controller, "internal_force_law", None)
    if options.mode != "sampled" and isinstance(law, DigitalInternalWrenchLaw):
        from qbss_pin.errors import ParameterError

        raise ParameterError(
            f"controller {controller.name!r} has the sampled-data internal-force law "
            f"(DigitalInternalWrenchLaw, designed for {law.rate} Hz): it runs in sampled mode "
            f"only (SimulationOptions(mode='sampled', rate=...)); in continuous time use the "
            f"paper's (18) (internal_force_law=None, K_I in the gains)"
        )


def spatial_sampled_data_warnings(
    plant: SpatialPlant, controller: Controller, Y0: Array, options: SimulationOptions
) -> list[str]:
    """Plain-language warnings, before a sampled run, when its internal-wrench loop is unstable.

    The controller's own (:meth:`~qbss_pin.control.controller.Controller.sampled_data_warnings`),
    then, for a controller that gives its internal-wrench loop's one-sample map
    (``internal_wrench_sample_map``, the shipped spatial controllers), that map's verdict at
    the run's rate and delay, linearised at the initial pose and joint angles: the closed form
    of :func:`~qbss_pin.control.internal_force.internal_wrench_sample_matrix` (motor lag, the
    cell's exact torque-to-wrench sensitivity, the law, the queued voltages). The planar loop
    differences the whole one-sample map instead; through the spatial plant's iterative IK that
    is noise-limited (docs/spatial-cells-design.md, section 11), and the internal-wrench loop
    is the one that sampling destabilises. Reported as the planar one: a growth rate
    ``rate ln(radius)`` above ``UNSTABLE_GROWTH_RATE`` (1 1/s).
    """
    assert options.rate is not None
    messages = list(controller.sampled_data_warnings(options.rate))
    sample_map = getattr(controller, "internal_wrench_sample_map", None)
    if sample_map is None or getattr(plant.cell, "motors", None) is None:
        return messages
    pose, q, _ = plant.joint_state(np.asarray(Y0[: plant.n_states], dtype=float))
    delay = options.delay_samples
    radius = spectral_radius(sample_map(options.rate, delay, pose, q))
    growth = math.log(radius) * options.rate  # [1/s]
    if growth > UNSTABLE_GROWTH_RATE:
        where = f"{options.rate:g} Hz" + (f" with {delay} sample(s) of delay" if delay else "")
        messages.append(
            f"the sampled-data loop at {where} is unstable with these gains: the internal-"
            f"wrench loop's one-sample map at the initial pose has spectral radius "
            f"{radius:.4g} > 1, i.e. errors grow by a factor e every {1e3 / growth:.3g} ms "
            f"(the internal-force gain K_I is too large for this rate; lower it, raise the "
            f"rate, or use the digital law DigitalInternalWrenchLaw.design)"
        )
    return messages


class _SpatialLoop:
    """Spatial plant + controller as one ODE, with recording and failure checks (internal)."""

    def __init__(self, plant: SpatialPlant, controller: Controller, options: SimulationOptions):
        check_internal_force_law_mode(controller, options)
        self.plant = plant
        self.controller = controller
        self.options = options
        self.ny = plant.n_states
        self.nz = controller.n_states
        self.n = self.ny + self.nz
        self.n_joints = plant.cell.nq
        self.last_failure: tuple[float, QbssPinError] | None = None
        self.last_nonfinite: tuple[float, str] | None = None
        self.smallest_step = math.inf
        self.n_rhs = 0
        self.n_jac = 0
        k, n = plant.n_task, plant.cell.nq
        widths = {"t": 1, "x_o": 7, "xd_o": k, "xdd_o": k, "x_d": 7, "xd_d": k, "xdd_d": k,
                  "F": 2 * k, "F_I": 2 * k, "closure_residual": 1}  # fmt: skip
        #: Each recorded row, flat: the fields of ``_FIELDS`` after ``t``, at ``_columns``.
        self._table: list[Array] = []
        self._columns: dict[str, slice] = {}
        start = 0
        for name in ("t", *_FIELDS):
            width = widths.get(name, n)
            self._columns[name] = slice(start, start + width)
            start += width
        self._states: list[Array] = []
        self._signals: dict[str, list[Array]] = {}
        #: The state's parts, named for the non-finite message (they cover the whole state).
        self._state_parts = (
            ("object pose", slice(0, 7)),
            ("object twist", plant.TWIST),
            ("self-motion joints", slice(plant.SELF_MOTION.start, plant.CURRENT.start)),
            ("currents", plant.CURRENT),
            ("controller state", slice(self.ny, self.n)),
        )
        self._twist_axes = np.ascontiguousarray(plant.cell._S.T)  # (6, k): the twist on all axes
        limits = options.limits
        self._bounds = np.array(
            [
                limits.max_object_speed,
                limits.max_angular_rate,
                limits.max_current,
                limits.max_controller_state,
            ]
        )
        self._error_axes = list(plant.cell.task_axes)
        cell = plant.cell
        #: The closure residual from the end effectors' placements, compiled, unless the
        #: cell's own maps are overridden.
        self._compiled_closure = isinstance(cell, SpatialCell) and all(
            getattr(type(cell), name) is getattr(SpatialCell, name)
            for name in ("closure_residual", "end_effector_placements", "grasp_placements")
        )
        self._grasp_rotations = np.array([g.rotation for g in cell.grasps], dtype=float)
        self._grasp_positions = np.array([g.translation for g in cell.grasps], dtype=float)
        #: ``plant.saturate``; the drives' own symmetric limit as ``minimum(maximum(v, -V), V)``
        #: (what ``np.clip`` computes, NaN included, without its Python overhead).
        self._saturate = plant.saturate
        limit = getattr(plant, "voltage_limit", None)
        if limit is not None and getattr(type(plant), "saturate", None) is MotorDrives.saturate:
            low, high = -float(limit), float(limit)
            self._saturate = lambda v: np.minimum(np.maximum(v, low), high)

    # ------------------------------------------------------------------ one evaluation
    def evaluate(self, t: float, y: Array, z: Array):
        """Mechanics, measurements, commanded and applied voltages and ``dz/dt`` at (t, y, z)."""
        mech = self.plant.mechanics(t, y)
        meas = self.plant.measure(t, y, mech)
        v_cmd, dz = self.controller.evaluate(t, z, meas)
        v_cmd = self._checked_voltages(v_cmd)
        return mech, meas, v_cmd, self._saturate(v_cmd), np.asarray(dz, dtype=float)

    def _checked_voltages(self, v_cmd: Array) -> Array:
        """The controller's voltages as an array of this plant's joints (n,) [V]."""
        v_cmd = np.asarray(v_cmd, dtype=float)
        if v_cmd.shape != (self.n_joints,):
            from qbss_pin.errors import ParameterError

            raise ParameterError(
                f"controller {self.controller.name!r} returned voltages of shape "
                f"{v_cmd.shape}; this plant has {self.n_joints} joints"
            )
        return v_cmd

    def _plant_rate(self, y: Array, mech, v: Array) -> Array:
        plant = self.plant
        return np.concatenate(
            [
                plant.pose_rate(y),
                mech.twist_dot,
                y[plant.SELF_MOTION_RATE],
                mech.qdd[plant.self_motion_indices],
                plant.current_derivative(y, mech.qd, v),
            ]
        )

    def rhs(self, t: float, Y: Array) -> Array:
        """ODE right-hand side; NaN where the plant cannot be evaluated."""
        self.n_rhs += 1
        y, z = Y[: self.ny], Y[self.ny :]
        try:
            mech, _, _, v, dz = self.evaluate(t, y, z)
        except (UnreachablePoseError, SingularConfigurationError) as exc:
            self.last_failure = (t, exc)
            return np.full(self.n, np.nan)
        v = self.plant.drive_voltages(v, mech.qd)
        out = np.concatenate([self._plant_rate(y, mech, v), np.broadcast_to(dz, (self.nz,))])
        if not np.all(np.isfinite(out)):
            self.last_nonfinite = (t, _nonfinite_quantity(v, dz, mech.twist_dot))
        return out

    def jacobian(self, t: float, Y: Array) -> Array:
        """Jacobian of :meth:`rhs` for the implicit solvers, structured as the planar one.

        The plant's columns by forward differences of the whole right-hand side; the
        controller's columns through the controller only (its analytic
        ``state_jacobian`` when it has one): the plant depends on ``z`` only through the
        voltages, and ``dI/dt = (v - R I - K_e qd) / L`` is linear in ``v`` (zero where a
        voltage is at its limit).
        """
        self.n_jac += 1
        ny, nz = self.ny, self.nz
        f0 = self.rhs(t, Y)
        J = np.zeros((self.n, self.n))
        eps = math.sqrt(np.finfo(float).eps)
        for k in range(ny):
            h = eps * max(abs(Y[k]), 1e-3)
            Yk = Y.copy()
            Yk[k] += h
            J[:, k] = (self.rhs(t, Yk) - f0) / h
        if not nz:
            return J
        y, z = Y[:ny], Y[ny:]
        plant = self.plant
        try:
            mech = plant.mechanics(t, y)
        except (UnreachablePoseError, SingularConfigurationError):
            J[:, ny:] = np.nan
            return J
        meas = plant.measure(t, y, mech)
        v0, dz0 = self.controller.evaluate(t, z, meas)
        v0 = np.asarray(v0, dtype=float)
        limit = plant.voltage_limit
        active = np.ones(self.n_joints) if limit is None else (np.abs(v0) < limit).astype(float)
        if plant.current_limits is not None:  # a drive at its current limit ignores v
            applied = plant.saturate(v0)
            active = active * (plant.drive_voltages(applied, mech.qd) == applied)
        gain = active / plant.inductance
        controller_columns(self.controller, t, z, meas, v0, dz0, gain, J, plant.CURRENT, eps)
        return J

    # ------------------------------------------------------------------ recording
    def record(self, t: float, Y: Array, held: Array | None = None) -> None:
        """Evaluate and store every recorded quantity at (t, Y); check the bounds."""
        self.check_state(t, Y)
        y, z = Y[: self.ny], Y[self.ny :]
        try:
            mech, meas, v_cmd, v, _, signals = self.sample(t, y, z, recorded=True)
        except (UnreachablePoseError, SingularConfigurationError) as exc:
            raise _failure(t, exc) from exc
        self.store(t, y, z, mech, meas, v_cmd, signals, held, v)

    def sample(self, t: float, y: Array, z: Array, recorded: bool = False):
        """:meth:`evaluate` at (t, y, z), with the controller's signals when ``recorded``.

        Returns ``(mech, meas, v_cmd, v, dz, signals)``: the controller evaluated once
        (``evaluate_recorded`` at a recorded sample, so its voltages and signals come out of
        one computation; ``signals`` is ``None`` otherwise).
        """
        if not recorded:
            return (*self.evaluate(t, y, z), None)
        mech = self.plant.mechanics(t, y)
        meas = self.plant.measure(t, y, mech)
        v_cmd, dz, signals = self.controller.evaluate_recorded(t, z, meas)
        v_cmd = self._checked_voltages(v_cmd)
        return mech, meas, v_cmd, self._saturate(v_cmd), np.asarray(dz, dtype=float), signals

    def store(
        self,
        t: float,
        y: Array,
        z: Array,
        mech: Any,
        meas: Any,
        v_cmd: Array,
        signals: dict[str, Array],
        held: Array | None = None,
        v_limited: Array | None = None,
    ) -> None:
        """Check the closure and the arms' conditioning at (t, y) and store one recorded row.

        From the evaluation of that sample (:meth:`sample` with ``recorded=True``): what
        :meth:`record` stores, without evaluating the plant and the controller again
        (``v_limited``: ``plant.saturate(v_cmd)`` when the caller has it).
        """
        plant = self.plant
        if held is not None:
            v = held
        else:
            v = self._saturate(v_cmd) if v_limited is None else v_limited
        v = plant.drive_voltages(v, mech.qd)
        closure = self._closure_residual(mech.q, mech.pose)
        bound = self.options.limits.max_closure_residual
        if not closure <= bound:
            raise LoopClosureError(
                f"loop-closure residual {closure:.3g} exceeds {bound:.3g} at t = {t:.6g} s",
                t,
                "closure residual",
            )
        self._check_condition(t, meas.J)
        k = plant.n_task
        reference = self.controller.reference(t)
        if reference is None:
            x_d, xd_d, xdd_d = np.full(7, np.nan), np.full(k, np.nan), np.full(k, np.nan)
            error = np.full(k, np.nan)
        else:
            x_d, xd_d, xdd_d = reference
            if not all(type(r) is np.ndarray for r in reference):
                x_d, xd_d, xdd_d = (np.asarray(r, dtype=float) for r in reference)
            error = np.empty(6)  # cell.pose_error(mech.pose, pose_placement(x_d)), compiled
            if x_d.shape != (7,) or not pose_error_into(y[:7], x_d, error):
                pose_placement(x_d)  # not a pose: its ParameterError
                from qbss_pin.errors import ParameterError

                raise ParameterError(f"the reference pose {x_d.tolist()} is not a pose")
            if k < 6:
                error = error[self._error_axes]
        pose = y[:7].copy()
        quat = pose[3:7]
        quat /= math.sqrt(quat @ quat)  # np.linalg.norm's value
        self._table.append(
            np.concatenate(
                (
                    (t,),
                    pose,
                    y[plant.TWIST],
                    mech.twist_dot,
                    x_d,
                    xd_d,
                    xdd_d,
                    mech.q,
                    mech.qd,
                    y[plant.CURRENT],
                    v,
                    v_cmd,
                    mech.tau,
                    mech.tau_d,
                    mech.F,
                    mech.F_I,
                    (closure,),
                ),
                dtype=float,
            )
        )  # one row, in the order of ("t", *_FIELDS)
        self._states.append(np.array(z, dtype=float))
        signals = {**signals, "pose_error": error}
        for name, value in signals.items():
            self._signals.setdefault(name, []).append(np.array(value, dtype=float))

    def _closure_residual(self, q: Array, pose: pin.SE3) -> float:
        """``SpatialCell.closure_residual(q, pose)`` [m | rad], the grasp errors compiled.

        Pinocchio's forward kinematics, then
        :func:`~qbss_pin.simulation.kernels.spatial.closure_residual_of`.
        """
        cell = self.plant.cell
        if not self._compiled_closure:
            return float(cell.closure_residual(q, pose))
        pin.framesForwardKinematics(cell.model, cell.data, cell._q(q))
        f1, f2 = cell.ee_frame_ids
        M1, M2 = cell.data.oMf[f1], cell.data.oMf[f2]
        # Pinocchio's arrays as they are (its rotations are column-major: the kernel takes them)
        return closure_residual_of(pose.rotation, pose.translation, self._grasp_rotations,
                                   self._grasp_positions, M1.rotation, M1.translation,
                                   M2.rotation, M2.translation)  # fmt: skip

    def _check_condition(self, t: float, jacobians: tuple[Array, Array]) -> None:
        """Raise SingularityError if an arm's Jacobian's condition number is beyond the limit."""
        bound = self.options.limits.max_condition_number
        cond = np.empty(2)
        J1, J2 = jacobians
        if not (plain_float64(J1) and plain_float64(J2)):
            J1, J2 = np.ascontiguousarray(J1, dtype=float), np.ascontiguousarray(J2, dtype=float)
        condition_numbers_into(J1, J2, cond)  # numpy.linalg.cond of each, compiled
        if not (cond[0] <= bound and cond[1] <= bound):  # NaN fails too
            arm = int(np.argmax(cond)) + 1
            raise SingularityError(
                f"arm {arm} is near a singular configuration at t = {t:.6g} s: Jacobian "
                f"condition number {np.max(cond):.3g} exceeds {bound:.3g}",
                t,
                f"arm {arm} Jacobian",
            )

    def condition_numbers(self, Y: Array) -> Array:
        """The arms' Jacobian condition numbers (2,) at state ``Y`` (inf where the IK fails)."""
        try:
            _, q, _ = self.plant.joint_state(Y[: self.ny])
        except (UnreachablePoseError, SingularConfigurationError):
            return np.array([np.inf, np.inf])
        return np.array([np.linalg.cond(J) for J in self.plant.cell.arm_jacobians(q)])

    def check_reach(self, t: float, Y: Array) -> None:
        """Raise if the accepted state is out of an arm's reach or singular (the IK)."""
        try:
            self.plant.joint_state(Y[: self.ny])
        except (UnreachablePoseError, SingularConfigurationError) as exc:
            raise _failure(t, exc) from exc

    def check_state(self, t: float, Y: Array) -> None:
        """Raise if the state is non-finite or outside the divergence limits.

        Called at every sample: one compiled pass (:func:`~qbss_pin.simulation.kernels.
        spatial.spatial_state_within`); a state it does not pass is checked here, with the
        parts named and each value computed as the message gives it.
        """
        plant, limits = self.plant, self.options.limits
        bounds = self._bounds
        if spatial_state_within(Y, self._twist_axes, plant.TWIST.start, plant.CURRENT.start,
                                plant.CURRENT.stop, self.ny, bounds):  # fmt: skip
            return
        if not np.isfinite(Y).all():
            for name, sl in self._state_parts:
                if not np.all(np.isfinite(Y[sl])):
                    raise NonFiniteStateError(
                        f"the {name} became non-finite at t = {t:.6g} s", t, name
                    )
        twist = self._twist_axes @ Y[plant.TWIST]
        linear, angular = twist[:3], twist[3:]
        currents, states = Y[plant.CURRENT], Y[self.ny :]
        checks = (
            (math.sqrt(linear @ linear), limits.max_object_speed, "object speed", "m/s"),
            (math.sqrt(angular @ angular), limits.max_angular_rate, "object angular rate",
             "rad/s"),
            (_largest_magnitude(currents), limits.max_current, "currents", "A"),
            (_largest_magnitude(states), limits.max_controller_state, "controller state", ""),
        )  # fmt: skip
        for value, bound, name, unit in checks:
            if value > bound:
                raise DivergenceError(
                    f"diverged at t = {t:.6g} s: {name} reached {value:.4g} {unit}, beyond the "
                    f"limit {bound:.4g} {unit}".replace("  ", " "),
                    t,
                    name,
                )

    def result(self, metadata: dict[str, Any]) -> SimulationResult:
        """Assemble the recorded samples into a :class:`SimulationResult`."""
        plant = self.plant
        k, n = plant.n_task, plant.cell.nq
        shapes = {
            "t": (),
            "x_o": (7,),
            "xd_o": (k,),
            "xdd_o": (k,),
            "x_d": (7,),
            "xd_d": (k,),
            "xdd_d": (k,),
            "F": (2 * k,),
            "F_I": (2 * k,),
            "closure_residual": (),
        }
        m = len(self._table)
        width = sum(sl.stop - sl.start for sl in self._columns.values())
        table = np.array(self._table, dtype=float).reshape(m, width)
        arrays = {}
        for name, columns in self._columns.items():
            shape = shapes.get(name, (n,))
            arrays[name] = np.ascontiguousarray(table[:, columns]).reshape((m, *shape))
        if len(arrays["t"]):
            arrays["q"] = np.unwrap(arrays["q"], axis=0)
        states = np.array(self._states, dtype=float).reshape(len(self._states), self.nz)
        signals = {name: np.array(values) for name, values in self._signals.items()}
        t = arrays.pop("t")
        return SimulationResult(
            t=t, **arrays, controller_states=states, signals=signals, metadata=metadata
        )


def run_spatial_sampled(
    loop: _SpatialLoop, Y0: Array, options: SimulationOptions, progress: _Progress
) -> None:
    """The sampled-data loop on a spatial plant: ZOH voltages, RK4 plant, Euler controller.

    As :func:`~qbss_pin.simulation.sampled._run_sampled` (the same periods, substeps, output
    decimation and computation delay), through the plant's and the controller's methods.
    Each sample evaluates the plant's mechanics once for the measurements, the controller
    and the first RK4 stage of its first substep (the plant's ``derivatives`` at the same
    state, the same expressions), and at a recorded sample the controller once for the
    voltages and the recorded signals (``evaluate_recorded``); the recorded quantities (the
    closure residual, the condition numbers, the reference and the pose error) are computed
    at recorded samples only. The other three stages and the step's combination are one
    compiled call where the plant has one (:func:`_step_of`), else one call per stage
    (:func:`_stage_of`). The results are those of evaluating each part on its own,
    bit for bit: the IK, warm-started from its own solution at the same state, returns it.
    """
    assert options.rate is not None
    plant, ny = loop.plant, loop.ny
    period = 1.0 / options.rate
    substeps = max(1, math.ceil(period / options.substep - 1e-9))
    h = period / substeps
    n_samples = math.floor(options.t_final * options.rate + 1e-9)
    every = max(1, round(options.rate / options.output_rate))
    delay = options.delay_samples
    queue = [plant.holding_voltages(Y0[:ny])] * delay
    stage, first_rate = _stage_of(plant), _first_rate_of(loop)
    rest = _step_of(plant)
    Y = Y0
    for step in range(n_samples + 1):
        t = step * period
        held = queue[0] if queue else None
        recorded = step % every == 0 or step == n_samples
        loop.check_state(t, Y)
        y, z = Y[:ny], Y[ny:]
        if recorded:  # the evaluation of this sample, recorded first (failing "at t")
            try:
                mech, meas, v_cmd, v, dz, signals = loop.sample(t, y, z, recorded=True)
            except (UnreachablePoseError, SingularConfigurationError) as exc:
                raise _failure(t, exc) from exc
            loop.store(t, y, z, mech, meas, v_cmd, signals, held, v)
            if step == n_samples:
                break
        try:
            if not recorded:
                mech, _, _, v, dz = loop.evaluate(t, y, z)
            if not all_finite(v, dz):
                quantity = (
                    "voltages (controller output)"
                    if not np.all(np.isfinite(v))
                    else "controller state derivative"
                )
                raise NonFiniteStateError(
                    f"the {quantity} became non-finite at t = {t:.6g} s", t, quantity
                )
            v_plant = v if held is None else held
            s = t
            for substep in range(substeps):  # RK4 of the plant under held voltages
                if substep == 0:  # the plant's derivatives at (t, y): from this sample's mechanics
                    k1 = first_rate(y, v_plant, mech)
                    y2 = None
                else:
                    k1, y2 = stage(s, y, v_plant, 0.5 * h, y)
                y_next = None if rest is None else rest(s, y, k1, v_plant, h)  # one call
                if y_next is None:  # the stages one by one
                    if y2 is None:
                        y2 = axpy(0.5 * h, k1, y)  # y + 0.5 h k1, bitwise
                    k2, y3 = stage(s + 0.5 * h, y2, v_plant, 0.5 * h, y)
                    k3, y4 = stage(s + 0.5 * h, y3, v_plant, h, y)
                    k4, _ = stage(s + h, y4, v_plant, h, y)
                    y_next = rk4_combine(y, h, k1, k2, k3, k4)  # y + h/6 (k1 + 2 k2 + 2 k3 + k4)
                y = y_next
                s += h
            loop.n_rhs += 4 * substeps
        except (UnreachablePoseError, SingularConfigurationError) as exc:
            raise _failure(t, exc, t + period) from exc
        Y = euler_state(y, z, period, dz)  # [y, z + period dz], bitwise
        if queue:
            queue = [*queue[1:], np.array(v, dtype=float)]
        progress.update(t + period)


def _stage_of(plant: SpatialPlant):
    """``(t, y, v, c, y0) -> (dy/dt, y0 + c dy/dt)``: one RK4 stage of ``plant`` (held ``v``).

    The plant's fused compiled stage
    (:meth:`~qbss_pin.plant.spatial_plant.SpatialPlant.rk4_stage`) where it applies, else
    ``state_derivative`` and :func:`~qbss_pin.simulation.kernels.stepping.axpy`: the same
    numbers, bit for bit.
    """
    f = plant.state_derivative
    fused = getattr(plant, "rk4_stage", None)

    def stage(t: float, y: Array, v: Array, c: float, y0: Array) -> tuple[Array, Array]:
        if fused is not None:
            out = fused(t, y, v, c, y0)
            if out is not None:
                return out
        dy = f(t, y, v)
        return dy, axpy(c, dy, y0)

    return stage


def _step_of(plant: SpatialPlant):
    """``(t, y, k1, v, h) -> y(t + h) | None``: the plant's fused rest of an RK4 step, or None.

    :meth:`~qbss_pin.plant.spatial_plant.SpatialPlant.rk4_step` (the three stages of
    :func:`_stage_of` and ``rk4_combine`` in one compiled call, the same numbers) unless a
    subclass has its own ``rk4_stage`` or ``rk4_step``; ``None`` from it: the stages one by one.
    """
    if uses_definitions_of(plant, SpatialPlant, ("rk4_stage", "rk4_step")):
        return plant.rk4_step
    return None


def _first_rate_of(loop: _SpatialLoop):
    """``(y, v, mech) -> dy/dt``: the plant's derivatives at ``y`` from its mechanics ``mech``.

    :meth:`~qbss_pin.plant.spatial_plant.SpatialPlant.rate_from` (compiled when ``mech`` is
    the kernels' evaluation; the numbers of ``derivatives``) unless a subclass has its own
    ``derivatives``; then the loop's ``_plant_rate`` of the drives' voltages, as before.
    """
    plant = loop.plant
    if type(plant).derivatives is SpatialPlant.derivatives:
        return plant.rate_from
    drive_voltages, plant_rate = plant.drive_voltages, loop._plant_rate
    return lambda y, v, mech: plant_rate(y, mech, drive_voltages(v, mech.qd))


def _failure(
    t: float, exc: UnreachablePoseError | SingularConfigurationError, t_end: float | None = None
) -> LoopClosureError | SingularityError:
    where = f"at t = {t:.6g} s" if t_end is None else f"between t = {t:.6g} s and {t_end:.6g} s"
    if isinstance(exc, UnreachablePoseError):
        return LoopClosureError(f"loop closure lost {where}: {exc}", t, f"arm {exc.arm} reach")
    return SingularityError(
        f"arm {exc.arm} reached a singular configuration {where}: {exc}",
        t,
        f"arm {exc.arm} Jacobian",
    )


def _largest_magnitude(values: Array) -> float:
    """``max |values|`` (0 for none): what ``np.max(np.abs(values), initial=0.0)`` gives."""
    if not len(values):
        return 0.0
    return float(max(values.max(), -values.min(), 0.0))


def _nonfinite_quantity(v: Array, dz: Array, twist_dot: Array) -> str:
    if not np.all(np.isfinite(v)):
        return "voltages (controller output)"
    if not np.all(np.isfinite(dz)):
        return "controller state derivative"
    if not np.all(np.isfinite(twist_dot)):
        return "object acceleration"
    return "state derivative"
