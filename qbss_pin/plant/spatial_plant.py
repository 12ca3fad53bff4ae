"""The electrically driven spatial closed chain: a spatial cell + a DC motor on every joint.

The sibling of :class:`~qbss_pin.plant.cooperative_plant.CooperativePlant` for
:class:`~qbss_pin.model.spatial_cell.SpatialCell` (docs/spatial-cells-design.md, section 8).
It shares the motors' circuits, drives and disturbance (:class:`~qbss_pin.plant.drives.
MotorDrives`). With ``k`` task axes, ``n`` joints and ``r`` redundant arms, the state is::

    y = [p (3), quaternion (4), V (k), s (r), sd (r), I (n)]

the object position [m], its orientation as a unit quaternion ``(x, y, z, w)``, its twist
``V`` [m/s, rad/s] (world axes, DESIGN section 12), the redundant arms' self-motion joint
angles ``s`` [rad] and rates ``sd`` [rad/s] (one per arm with one joint more than task axes:
:attr:`~qbss_pin.model.spatial_cell.SpatialCell.self_motion_joints`), and the armature
currents ``I`` [A]. The joint angles are not states: the closed-chain IK with the self-motion
joints held at ``s`` gives them (a square problem per arm, warm-started from the last
solution), so the grasps close to the IK's tolerance at every evaluation; the joint rates solve
``J_e qd = J_o V`` with the self-motion joints at ``sd``. Equations::

    joints:  Mbar qdd + (C + B) qd + G + tau_d = K_t I - J_e^T F,    K_t = K_m / r
    object:  M_o Vdot + C_o V + G_o = J_o^T F
    motors:  L dI/dt = v - R I - K_e qd,                              K_e = K_b / r
    pose:    pdot = v,   quaternion rate = 1/2 [w; 0] (x) quaternion   (w in world axes)

solved by :meth:`SpatialCell.forward_dynamics` (checked against ``pinocchio.constraintDynamics``
by the tests). The quaternion is normalised at every evaluation. A controller sees
:class:`~qbss_pin.plant.measurements.SpatialMeasurements`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.model import spatial_kernels as sk
from qbss_pin.model.grasp import cross3
from qbss_pin.model.spatial_arm import placement_pose, pose_placement, se3_placement
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.model.spatial_fast_path import SpatialFastPath, spatial_fast_path
from qbss_pin.plant.disturbance import NoDisturbance, PaperDisturbance
from qbss_pin.plant.drives import MotorDrives
from qbss_pin.plant.measurements import SensorNoise, SpatialMeasurements
from qbss_pin.plant.spatial_stage import spatial_mechanics_at, spatial_rk4_stage, spatial_rk4_step
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.plain_arrays import plain_float64

Array = NDArray[np.float64]
#: The pose of the kernels' ``[p, unit quaternion]`` (Eigen's rotation of the quaternion).
_XYZQUAT_TO_SE3 = pin.XYZQUATToSE3


class SpatialMechanicalState(NamedTuple):
    """Everything the mechanics give at one state of a spatial plant (no voltage needed).

    Attributes:
        pose: The object pose (``pin.SE3``, its rotation from the normalised quaternion).
        q: Joint angles (n,) [rad]; qd: joint rates (n,) [rad/s].
        twist_dot: Object acceleration ``Vdot`` (k,) [m/s^2, rad/s^2], world axes.
        qdd: Joint accelerations (n,) [rad/s^2].
        F: Grasp wrenches the end effectors apply on the object (2k,) [N, N m].
        F_I: Their internal part ``(I - G^+ G) F`` (2k,) [N, N m].
        tau: Motor torques at the joints ``K_t I`` (n,) [N m].
        tau_d: Disturbance torques (n,) [N m].
    """

    pose: pin.SE3
    q: Array
    qd: Array
    twist_dot: Array
    qdd: Array
    F: Array
    F_I: Array
    tau: Array
    tau_d: Array


@checked_arguments
class SpatialPlant(MotorDrives):
    """A spatial cell driven by a DC motor on every joint through their voltages.

    Args:
        cell: The spatial cell; it must have motors (``cell.motors`` not ``None``).
        disturbance: ``t -> tau_d`` (n,) [N m] (for example
            ``PaperDisturbance(arm_joints=cell.arm_sizes)``, (84) on every joint); none by
            default.
        voltage_limit: Symmetric saturation of every motor voltage [V], or ``None``.
        sensor_noise: Sensor noise, or ``None`` for exact measurements. ``force_bias`` must
            be one number (it applies to all 2k wrench components).

    Attributes:
        n_states: ``3 + 4 + k + 2 r + n``.
        POSE, QUATERNION, TWIST, SELF_MOTION, SELF_MOTION_RATE, CURRENT: Slices of the state.

    Raises:
        ParameterError: The cell has no motors, the voltage limit is not positive, or the
            noise has a per-component force bias.

    Examples:
        >>> import numpy as np
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> from qbss_pin.plant.disturbance import PaperDisturbance
        >>> from qbss_pin.plant.spatial_plant import SpatialPlant
        >>> described = load_spatial_cell_description("panda-pair-spatial")
        >>> cell = described.build()
        >>> plant = SpatialPlant(cell, PaperDisturbance(0.0, arm_joints=cell.arm_sizes))
        >>> y = plant.initial_state(described.nominal_pose)  # at rest, holding currents
        >>> plant.n_states, y.shape  # 7 pose + 6 twist + 2 + 2 self-motion + 14 currents
        (31, (31,))
        >>> dy, mech = plant.derivatives(0.0, y, plant.holding_voltages(y))
        >>> bool(np.abs(dy).max() < 1e-9)  # held at rest [m/s, 1/s, m/s^2, rad/s^2, A/s]
        True
    """

    def __init__(
        self,
        cell: SpatialCell,
        disturbance: Callable[[float], Array] | None = None,
        voltage_limit: float | None = None,
        sensor_noise: SensorNoise | None = None,
    ) -> None:
        if not isinstance(cell, SpatialCell):
            raise ParameterError(
                f"SpatialPlant needs a SpatialCell, got {type(cell).__name__} (a planar cell "
                "takes CooperativePlant)"
            )
        if cell.motors is None:
            raise ParameterError(
                "SpatialPlant needs a cell with motors: build it with motors=DCMotor() "
                f"(or a list of {cell.nq})"
            )
        if disturbance is None:
            disturbance = NoDisturbance(cell.nq)
        for i, n_i in enumerate(cell.arm_sizes, start=1):
            if n_i - cell.n_task > 1:
                raise ParameterError(
                    f"arm {i} has {n_i} joints on {cell.n_task} task axes: the spatial plant "
                    "takes arms with at most one redundant joint (lock the others with "
                    "SpatialArm(locked=...))"
                )
        self._init_drives(cell.motors, cell.nq, disturbance, voltage_limit)
        probe = np.asarray(self.disturbance_at(0.0))
        if probe.shape != (cell.nq,):
            raise ParameterError(
                f"the disturbance gives shape {probe.shape}; the spatial cell has {cell.nq} "
                f"joints: use PaperDisturbance(scale, arm_joints={cell.arm_sizes}) or a "
                f"t -> ({cell.nq},) function"
            )
        self.cell = cell
        self.sensor_noise = sensor_noise if sensor_noise is not None else SensorNoise()
        if isinstance(self.sensor_noise.force_bias, tuple):
            raise ParameterError(
                "SensorNoise.force_bias: a spatial plant takes one number for all "
                f"{2 * cell.n_task} wrench components, not "
                f"{len(self.sensor_noise.force_bias)}"
            )
        k, n = cell.n_task, cell.nq
        self.self_motion_indices = cell.self_motion_indices()
        r = len(self.self_motion_indices)
        self.n_task, self.n_self_motion = k, r
        self.POSE = slice(0, 3)
        self.QUATERNION = slice(3, 7)
        self.TWIST = slice(7, 7 + k)
        self.SELF_MOTION = slice(7 + k, 7 + k + r)
        self.SELF_MOTION_RATE = slice(7 + k + r, 7 + k + 2 * r)
        self.CURRENT = slice(7 + k + 2 * r, 7 + k + 2 * r + n)
        self.n_states = 7 + k + 2 * r + n
        self._q_last: Array | None = None  # the IK's warm start
        self._noise_table: Array | None = None
        self._noise_rng = np.random.default_rng(self.sensor_noise.seed)
        # the compiled evaluation (model/spatial_fast_path.py) where the cell qualifies and
        # a subclass keeps the methods it reproduces; the Python path otherwise and for any
        # state the kernels leave to it (_reference_mechanics: the same results)
        cls = type(self)
        self._fast: SpatialFastPath | None = (
            spatial_fast_path(cell, self.TWIST.start)
            if all(getattr(cls, name) is getattr(SpatialPlant, name) for name in ("pose",
                   "mechanics", "disturbance_at"))
            else None
        )  # fmt: skip
        self._fast_rate = all(
            getattr(cls, name) is getattr(SpatialPlant, name)
            for name in ("pose_rate", "current_derivative", "mechanics", "drive_voltages")
        )
        self._fast_motors = np.array([self.resistance, self.inductance, self.back_emf])
        self._fast_mech: SpatialMechanicalState | None = None  # the last fast evaluation
        self._fast_t = math.nan
        self._fast_y = np.zeros(self.n_states)  # ... and its state
        self._noise_seen: SensorNoise | None = None
        self._noise_enabled = True
        #: The fused RK4 stage (:meth:`rk4_stage`) where a subclass keeps the methods it
        #: reproduces (its disturbance tables are set up for each disturbance it sees).
        self._fast_stage = (
            self._fast is not None
            and self._fast_rate
            and all(getattr(cls, name) is getattr(SpatialPlant, name) for name in (
                "derivatives", "state_derivative", "_fast_mechanics", "_reference_mechanics"))
        )  # fmt: skip
        self._stage_source: object = None
        self._stage_pattern = False
        self._stage_arm_joints = np.array(cell.arm_sizes, dtype=np.int64)
        self._stage_scales = np.zeros(cell.nq)
        self._stage_tau_d = np.zeros(cell.nq)
        self._stage_tau_net = np.zeros(cell.nq)

    # ------------------------------------------------------------------ state
    def pose(self, y: Array) -> pin.SE3:
        """The object pose of state ``y`` (its quaternion normalised)."""
        return pose_placement(y[:7])

    def holding_currents(self, pose: pin.SE3 | ArrayLike, q: ArrayLike) -> Array:
        """Currents (n,) [A] that hold the object at rest at ``pose`` with no internal wrench."""
        return self.cell.holding_torques(pose, q) / self.torque_per_ampere

    def initial_state(
        self,
        pose: pin.SE3 | ArrayLike,
        twist: ArrayLike | None = None,
        self_motion: ArrayLike | None = None,
        self_motion_rates: ArrayLike | None = None,
        currents: ArrayLike | None = None,
    ) -> Array:
        """Plant state ``[p, quaternion, V, s, sd, I]``.

        Args:
            pose: Object pose (``pin.SE3``, 4x4 matrix, or ``[p, quaternion]`` (7,)).
            twist: Object twist (k,) [m/s, rad/s]; at rest if omitted.
            self_motion: Self-motion joint angles (r,) [rad]; default: the IK's from the
                arms' homes (the branch of the cell file).
            self_motion_rates: Their rates (r,) [rad/s]; zero if omitted.
            currents: Armature currents (n,) [A]; the holding currents (zero internal wrench)
                if omitted (DESIGN section 4).

        Raises:
            UnreachablePoseError: The pose is out of an arm's reach.
        """
        oMo = self._placement(pose)
        cell = self.cell
        if self_motion is None:
            q = cell.ik(oMo)
            s = q[self.self_motion_indices]
        else:
            s = np.asarray(self_motion, dtype=float).reshape(-1)
            q = cell.ik_at_self_motion(oMo, s)
        y = np.zeros(self.n_states)
        y[:7] = placement_pose(oMo)
        if twist is not None:
            y[self.TWIST] = cell._twist(twist)
        y[self.SELF_MOTION] = s
        if self_motion_rates is not None:
            y[self.SELF_MOTION_RATE] = np.asarray(self_motion_rates, dtype=float).reshape(-1)
        y[self.CURRENT] = (
            self.holding_currents(oMo, q) if currents is None else np.asarray(currents, dtype=float)
        )
        self._q_last = q
        self._fast_mech = None
        return y

    # ------------------------------------------------------------------ dynamics
    def joint_state(self, y: Array) -> tuple[pin.SE3, Array, Array]:
        """``(pose, q (n,), qd (n,))`` of state ``y`` [rad, rad/s] (the IK, warm-started).

        Raises:
            UnreachablePoseError: The pose left an arm's workspace.
            SingularConfigurationError: An arm's Jacobian without its self-motion column is
                singular.
        """
        fast = self._fast
        self._fast_mech = None  # the kernels' buffers are about to change
        if fast is not None and self._fast_input(y) and fast.joint_state(y, self._q_last) == sk.OK:
            q = fast.q.copy()
            self._q_last = q
            w = fast.work
            oMo = _XYZQUAT_TO_SE3(w[sk.P_AT : sk.QUAT_AT + 4])
            return oMo, q, fast.qd.copy()
        oMo = self.pose(y)
        cell = self.cell
        q = cell.ik_at_self_motion(oMo, y[self.SELF_MOTION], seed=self._q_last)
        self._q_last = q
        qd = cell.joint_rates_at_self_motion(q, oMo, y[self.TWIST], y[self.SELF_MOTION_RATE])
        return oMo, q, qd

    def _fast_input(self, y: object) -> bool:
        """Whether ``y`` is a state the kernels take as it is: float64, contiguous, (n_states,)."""
        return plain_float64(y, (self.n_states,))

    def mechanics(self, t: float, y: Array) -> SpatialMechanicalState:
        """Closed-chain mechanics at state ``y``: accelerations, grasp wrenches, joint states.

        Compiled (:mod:`~qbss_pin.model.spatial_fast_path`) for cells on six task axes; the
        same results as the Python formulation (:meth:`_reference_mechanics`) to rounding.

        Raises:
            UnreachablePoseError: The object pose left an arm's workspace.
            SingularConfigurationError: An arm Jacobian is singular.
        """
        if self._fast is not None:
            mech = self._fast_mechanics(t, y)
            if mech is not None:
                return mech
        return self._reference_mechanics(t, y)

    def _fast_mechanics(self, t: float, y: Array) -> SpatialMechanicalState | None:
        """:meth:`mechanics` through the kernels, or ``None`` for the Python path."""
        fast = self._fast
        assert fast is not None
        last = self._fast_mech
        if (
            last is not None
            and t == self._fast_t
            and self._q_last is last.q
            and self._fast_input(y)
            and bool((y == self._fast_y).all())
        ):  # the state just evaluated, from its own solution: the same numbers (the IK
            # returns its warm start unchanged), so the same result (the sampled loop's
            # controller evaluation and first RK4 stage)
            return last
        self._fast_mech = None  # the kernels' buffers are about to change
        if not self._fast_input(y):
            return None
        if (
            self._compiled_pattern()
        ):  # (84) compiled: the disturbance, torques and mechanics at once
            n, seed = self.cell.nq, self._q_last
            tau, tau_d, tau_net = np.empty(n), np.empty(n), np.empty(n)
            status = spatial_mechanics_at(
                float(t), y, True, self._stage_arm_joints, self._stage_scales, tau_d,
                self.torque_per_ampere, fast.homes if seed is None else seed, fast.chain,
                fast.frames, fast.grasps, fast.limits, fast.inertias, fast.reflected,
                fast.layout, fast.parameters, fast.q, fast.qd, fast.work, fast.dynamics, tau,
                tau_net,
            )  # fmt: skip
            tau_d.setflags(write=False)  # as disturbance_at's
        else:
            tau = self.torque_per_ampere * y[self.CURRENT]
            tau_d = self.disturbance_at(t)
            tau_net = tau - self.cell._q(tau_d, "tau_d")
            status = fast.mechanics(y, self._q_last, tau_net)
        if status != sk.OK:
            return None
        q = fast.q.copy()
        self._q_last = q
        w, d = fast.work, fast.dynamics
        pose = _XYZQUAT_TO_SE3(w[sk.P_AT : sk.QUAT_AT + 4])
        mech = SpatialMechanicalState(
            pose, q, fast.qd.copy(), d[sk.VDOT_AT : sk.F_AT].copy(), d[sk.QDD_AT :].copy(),
            d[sk.F_AT : sk.F_I_AT].copy(), d[sk.F_I_AT : sk.QDD_AT].copy(), tau, tau_d,
        )  # fmt: skip
        self._fast_mech, self._fast_t = mech, t
        self._fast_y[:] = y
        return mech

    def _reference_mechanics(self, t: float, y: Array) -> SpatialMechanicalState:
        """:meth:`mechanics` in Python (:meth:`SpatialCell._state_dynamics`): the reference."""
        oMo = self.pose(y)
        cell = self.cell
        q = cell.ik_at_self_motion(oMo, y[self.SELF_MOTION], seed=self._q_last)
        self._q_last = q
        tau = self.torque_per_ampere * y[self.CURRENT]
        tau_d = self.disturbance_at(t)
        # joint_rates_at_self_motion, forward_dynamics and internal_wrench in one pass
        V = cell._twist(y[self.TWIST])
        rates = np.asarray(y[self.SELF_MOTION_RATE], dtype=float)
        tau_net = tau - cell._q(tau_d, "tau_d")
        qd, twist_dot, F, qdd, F_I = cell._state_dynamics(oMo, V, q, rates, tau_net)
        return SpatialMechanicalState(oMo, q, qd, twist_dot, qdd, F, F_I, tau, tau_d)

    def current_derivative(self, y: Array, qd: Array, v: Array) -> Array:
        """``dI/dt = (v - R I - K_e qd) / L`` (n,) [A/s] for applied voltages ``v`` [V]."""
        return (v - self.resistance * y[self.CURRENT] - self.back_emf * qd) / self.inductance

    def pose_rate(self, y: Array) -> Array:
        """``[pdot (3), quaternion rate (4)]``: ``pdot = v``, ``1/2 [w; 0] (x) quat`` (world w)."""
        full = self.cell._S.T @ y[self.TWIST]  # (6,) on all axes
        v, w = full[:3], full[3:]
        quat = y[3:7] / np.linalg.norm(y[3:7])
        vec, scalar = quat[:3], quat[3]
        return np.concatenate([v, 0.5 * (scalar * w + cross3(w, vec)), [-0.5 * w @ vec]])

    def derivatives(self, t: float, y: Array, v: Array) -> tuple[Array, SpatialMechanicalState]:
        """State derivative ``dy/dt`` for voltages ``v`` (n,) within the voltage limit [V].

        With current limits the drives apply :meth:`drive_voltages` of ``v``.
        """
        mech = self.mechanics(t, y)
        return self.rate_from(y, v, mech), mech

    def rate_from(self, y: Array, v: Array, mech: SpatialMechanicalState) -> Array:
        """``dy/dt`` at ``y`` for voltages ``v`` [V] from ``mech``, the mechanics of ``y``.

        What :meth:`derivatives` gives after its :meth:`mechanics` (the compiled rates when
        ``mech`` is the kernels' last evaluation, else the Python ones): the sampled loop's
        first RK4 stage, from the mechanics its controller evaluation took.
        """
        v = self.drive_voltages(v, mech.qd)
        fast = self._fast
        if self._fast_rate and mech is self._fast_mech and fast is not None:
            v = np.asarray(v, dtype=float)
            if v.shape == (self.cell.nq,):
                dy = np.empty(self.n_states)
                sk.spatial_state_rate(y, fast.dynamics, fast.qd, v, self._fast_motors,
                                      self.self_motion_indices, fast.layout, dy)  # fmt: skip
                return dy
        return np.concatenate(
            [
                self.pose_rate(y),
                mech.twist_dot,
                y[self.SELF_MOTION_RATE],
                mech.qdd[self.self_motion_indices],
                self.current_derivative(y, mech.qd, v),
            ]
        )

    def rk4_stage(
        self, t: float, y: Array, v: Array, c: float, y0: Array
    ) -> tuple[Array, Array] | None:
        """One RK4 stage in one compiled call: ``dy/dt`` at ``(t, y)`` and ``y0 + c dy/dt``.

        What ``state_derivative(t, y, v)`` and ``y0 + c * dy`` give, bit for bit
        (:func:`~qbss_pin.plant.spatial_stage.spatial_rk4_stage`: the disturbance (84) at
        ``t``, the mechanics, the pose, quaternion and current rates, the next stage state),
        without the Python between the kernels. ``None`` where it does not apply: no fast
        path or a subclass's own methods, drives with current limits, arguments that are not
        contiguous float64 arrays of the plant's sizes, or a state the kernels leave to the
        Python path (the caller then takes :meth:`state_derivative`, which answers or raises).

        Args:
            t: The stage time [s].
            y: The stage state (n_states,).
            v: Applied voltages (n,) within the voltage limit [V], held over the step.
            c: The step to the next stage's state [s] (``h/2`` or ``h``).
            y0: The step's initial state (n_states,).

        Returns:
            ``(dy/dt, y0 + c dy/dt)``, or ``None`` for the Python stage.
        """
        fast = self._fast
        if not self._fast_stage or fast is None or self._current_band is not None:
            return None
        if not (self._fast_input(y) and self._fast_input(y0) and plain_float64(v, fast.q.shape)):
            return None
        if not self._compiled_pattern():
            tau_d = self.disturbance_at(t)
            if tau_d.shape != self._stage_tau_d.shape:
                return None
            self._stage_tau_d[:] = tau_d
        seed = self._q_last
        self._fast_mech = None  # the kernels' buffers are about to change
        dy = np.empty(self.n_states)
        y_next = np.empty(self.n_states)
        status = spatial_rk4_stage(
            float(t), y, v, float(c), y0, self._stage_pattern, self._stage_arm_joints,
            self._stage_scales, self._stage_tau_d, self.torque_per_ampere,
            fast.homes if seed is None else seed, fast.chain, fast.frames, fast.grasps,
            fast.limits, fast.inertias, fast.reflected, fast.layout, fast.parameters,
            self._fast_motors, self.self_motion_indices, fast.q, fast.qd, fast.work,
            fast.dynamics, self._stage_tau_net, dy, y_next,
        )  # fmt: skip
        if status != sk.OK:
            return None
        self._q_last = fast.q.copy()
        return dy, y_next

    def rk4_step(self, t: float, y: Array, k1: Array, v: Array, h: float) -> Array | None:
        """The rest of one RK4 step in one compiled call: ``y(t + h)`` from ``y`` and its ``k1``.

        What three :meth:`rk4_stage` calls and the loop's ``rk4_combine`` give, bit for bit
        (:func:`~qbss_pin.plant.spatial_stage.spatial_rk4_step`). ``None`` where it does not
        apply (where :meth:`rk4_stage` would not, or a disturbance other than the compiled
        (84)) or a stage the kernels leave to the Python path: the caller then takes the
        stages one by one, from the same warm start.

        Args:
            t: The step's start time [s].
            y: The state at ``t`` (n_states,).
            k1: ``dy/dt`` at ``(t, y)`` under ``v``.
            v: Applied voltages (n,) within the voltage limit [V], held over the step.
            h: The step [s].

        Returns:
            The state at ``t + h``, or ``None``.
        """
        fast = self._fast
        if not self._fast_stage or fast is None or self._current_band is not None:
            return None
        if not (self._fast_input(y) and self._fast_input(k1) and plain_float64(v, fast.q.shape)):
            return None
        if not self._compiled_pattern():
            return None
        seed = self._q_last
        self._fast_mech = None  # the kernels' buffers are about to change
        y_next = np.empty(self.n_states)
        status = spatial_rk4_step(
            float(t), y, k1, v, float(h), self._stage_arm_joints, self._stage_scales,
            self._stage_tau_d, self.torque_per_ampere, fast.homes if seed is None else seed,
            fast.chain, fast.frames, fast.grasps, fast.limits, fast.inertias, fast.reflected,
            fast.layout, fast.parameters, self._fast_motors, self.self_motion_indices, fast.q,
            fast.qd, fast.work, fast.dynamics, self._stage_tau_net, y_next,
        )  # fmt: skip
        if status != sk.OK:
            return None
        self._q_last = fast.q.copy()
        return y_next

    def _compiled_pattern(self) -> bool:
        """Whether the disturbance is the compiled (84) (its scales in ``_stage_scales``).

        Decided again whenever ``self.disturbance`` is another object
        (:meth:`_stage_disturbance`).
        """
        source = self.disturbance
        if source is not self._stage_source:
            self._stage_disturbance(source)
        return self._stage_pattern

    def _stage_disturbance(self, source: object) -> None:
        """How :meth:`rk4_stage` gets the disturbance of ``source``: compiled (84) or asked."""
        self._stage_source = source
        self._stage_pattern = False
        if type(source) is PaperDisturbance and not source._is_paper_cell():
            if tuple(source.arm_joints) == tuple(self.cell.arm_sizes):
                self._stage_scales[:] = np.asarray(source.scale, dtype=float)
                self._stage_pattern = True

    def state_derivative(self, t: float, y: Array, v: Array) -> Array:
        """``dy/dt`` for held voltages ``v`` [V] (the sampled-data interface)."""
        return self.derivatives(t, y, v)[0]

    def holding_voltages(self, y: Array) -> Array:
        """Voltages (n,) [V] that keep the currents of ``y`` constant: ``R I + K_e qd``."""
        _, _, qd = self.joint_state(y)
        return np.array(self.saturate(self.resistance * y[self.CURRENT] + self.back_emf * qd))

    def current_sensitivity(self, y: Array) -> tuple[Array, Array]:
        """Exact ``dVdot/dI`` (k x n) and ``dF_I/dI`` (2k x n) at state ``y``.

        The currents enter the mechanics only through ``tau = K_t I``, linearly:
        ``dVdot/dI = M_c^-1 J_o^T Jbar_e^T K_t`` (:meth:`SpatialCell.torque_sensitivity`).
        """
        oMo, q, _ = self.joint_state(y)
        dV, dF = self.cell.torque_sensitivity(oMo, q)
        K_t = self.torque_per_ampere
        return dV * K_t, self.cell.internal_wrench_projector(oMo) @ dF * K_t

    # ------------------------------------------------------------------ sensors
    def measure(self, t: float, y: Array, mech: SpatialMechanicalState) -> SpatialMeasurements:
        """Sensor readings at state ``y`` (the mechanics ``mech`` of the same state).

        Encoders ``q``, ``qd``; wrist F/T sensors: the grasp wrenches ``F`` and their internal
        part ``F_I``; the object pose from the forward kinematics of the encoders (through
        arm 1) and, for full-state control, the twist; the arms' Jacobians (k x n_i) at the
        measured angles.
        """
        cell = self.cell
        noise = self.sensor_noise
        if noise is not self._noise_seen:  # SensorNoise is frozen: its answer once
            self._noise_seen, self._noise_enabled = noise, noise.enabled
        fast = self._fast
        if not self._noise_enabled and fast is not None and mech.q.shape == (cell.nq,):
            if mech is self._fast_mech:  # its quaternion, normalised, w >= 0, and Jacobians
                pose7 = fast.work[sk.P_AT : sk.QUAT_AT + 4].copy()
                jacobians = fast.last_jacobians()
            else:
                pose7 = placement_pose(mech.pose)
                jacobians = fast.arm_jacobians(mech.q)
            return SpatialMeasurements(
                t, pose7, np.array(y[self.TWIST]), mech.q, mech.qd, mech.F, mech.F_I,
                y[self.CURRENT], jacobians,
            )  # fmt: skip
        q, twist, F, F_I = mech.q, y[self.TWIST], mech.F, mech.F_I
        pose = mech.pose
        if self._noise_enabled:
            if noise.random:
                sample = self._noise_sample(t)
                n, k = cell.nq, cell.n_task
                q = q + sample[:n]
                twist = twist + sample[n : n + k]
                F = F + sample[n + k :]
            if noise.encoder_counts_per_rev > 0:
                q = noise.quantise(q)
            if noise.biased:
                F = F + float(noise.force_bias)  # type: ignore[arg-type]
            F_I = cell.internal_wrench(pose, F)
            if noise.joint_angle_std > 0 or noise.encoder_counts_per_rev > 0:
                pose = cell.object_pose(q)  # the forward kinematics of the encoder readings
        J_e = cell.jacobian_ee_in_world(q)
        k = cell.n_task
        s1, s2 = cell.arm_slices
        J = (J_e[:k, s1].copy(), J_e[k:, s2].copy())
        return SpatialMeasurements(
            t, placement_pose(pose), np.array(twist), q, mech.qd, F, F_I, y[self.CURRENT], J
        )

    def _noise_sample(self, t: float) -> Array:
        """The noise vector (n + k + 2k,) held on the sample interval containing ``t``."""
        noise = self.sensor_noise
        n, k = self.cell.nq, self.cell.n_task
        index = max(0, math.floor(t * noise.rate))
        table = self._noise_table
        if table is None or index >= len(table):
            size = max(1024, 2 * (index + 1))
            old = 0 if table is None else len(table)
            scale = np.concatenate(
                [
                    np.full(n, noise.joint_angle_std),
                    np.full(k, noise.twist_std),
                    np.full(2 * k, noise.force_std),
                ]
            )
            fresh = self._noise_rng.normal(size=(size - old, n + 3 * k)) * scale
            table = fresh if table is None else np.vstack([table, fresh])
            self._noise_table = table
        return table[index]

    # ------------------------------------------------------------------ energy bookkeeping
    def mechanical_energy(self, y: Array) -> float:
        """Kinetic plus gravitational energy of arms, rotors and object at ``y`` [J]."""
        oMo, q, qd = self.joint_state(y)
        return self.cell.mechanical_energy(q, qd, oMo, y[self.TWIST])

    def power_terms(self, t: float, y: Array, v: Array) -> dict[str, float]:
        """Instantaneous power flows [W] at state ``y`` under applied voltages ``v`` [V].

        The same keys as :meth:`CooperativePlant.power_terms`: ``electrical_in``,
        ``resistive``, ``magnetic_rate``, ``electromechanical``, ``mechanical_in = tau . qd``,
        ``damping = qd^T B qd`` and ``disturbance = tau_d . qd``; the balance
        ``mechanical_in = dE/dt + damping + disturbance`` holds (tested).
        """
        dy, mech = self.derivatives(t, y, v)
        v = self.drive_voltages(v, mech.qd)
        current = y[self.CURRENT]
        return {
            "electrical_in": float(v @ current),
            "resistive": float(current @ (self.resistance * current)),
            "magnetic_rate": float(current @ (self.inductance * dy[self.CURRENT])),
            "electromechanical": float((self.back_emf * mech.qd) @ current),
            "mechanical_in": float(mech.tau @ mech.qd),
            "damping": float(mech.qd @ (self.cell.reflected_damping * mech.qd)),
            "disturbance": float(mech.tau_d @ mech.qd),
        }

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _placement(pose: pin.SE3 | ArrayLike) -> pin.SE3:
        if isinstance(pose, pin.SE3):
            return pin.SE3(pose)
        array = np.asarray(pose, dtype=float)
        return pose_placement(array) if array.shape == (7,) else se3_placement(array)
