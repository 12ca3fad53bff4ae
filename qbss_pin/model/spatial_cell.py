"""The spatial cooperative cell: two serial arms (6+ joints) rigidly holding one object in SE(3).

Conventions (DESIGN section 12; docs/spatial-cells-design.md derives every line). World z up,
gravity ``(0, 0, -g)``. Object pose ``(p, R)`` (``pin.SE3``); object twist ``V = [v; w]`` (6,)
[m/s, rad/s], the velocity of the object origin (its centre of mass) and the angular velocity,
both in world axes (``LOCAL_WORLD_ALIGNED``); ``Vdot`` its time derivative (classical
acceleration). ``q = [q_1; q_2]`` (n_1 + n_2,), arm-major. ``F = [F_1; F_2]`` (12,) the
wrenches ``(f, m)`` [N, N m] the end effectors apply ON the object at the grasp points, world
axes. With ``task_axes`` of size ``k < 6`` (the planar cell in a vertical plane: ``(0, 2, 4)``)
every twist, wrench and matrix is restricted to those axes.

Arms: ``Mbar qdd + (C + B) qd + G + tau_d = tau - J_e^T F`` with ``Mbar = M + J_r`` (motors'
reflected inertia), ``B`` the reflected damping, ``J_e = blkdiag(J_1, J_2)`` (2k x n) the
end-effector Jacobians. Object: ``M_o Vdot + C_o V + G_o = J_o^T F``
(:mod:`~qbss_pin.model.spatial_object`). Rigid grasps: ``J_e qd = J_o V``
(:mod:`~qbss_pin.model.grasp`).

Reduced (object-space) model, defined for any joint count (the arms' dynamically consistent
reduction, not a square Jacobian inverse). With ``Lambda_e = (J_e Mbar^-1 J_e^T)^-1`` (the arms'
operational-space inertia at the grasp points, block diagonal) and the dynamically consistent
inverse ``Jbar_e = Mbar^-1 J_e^T Lambda_e`` (n x 2k), eliminating ``qdd`` and ``F``::

    M_c Vdot + C_c V + h_N + G_c = J_o^T Jbar_e^T (tau - tau_d)
    M_c = M_o + J_o^T Lambda_e J_o
    C_c = C_o + J_o^T Lambda_e (J_e Mbar^-1 (C + B) Jbar_e J_o - Jdot_e Jbar_e J_o + Jdot_o)
    G_c = G_o + J_o^T Jbar_e^T G
    h_N = J_o^T Lambda_e (J_e Mbar^-1 (C + B) - Jdot_e) qd_N,   qd_N = qd - Jbar_e J_o V
    F   = Lambda_e (J_e Mbar^-1 (tau - tau_d - (C + B) qd - G) + Jdot_e qd - Jdot_o V - J_o Vdot)

``qd_N`` is the arms' self-motion (zero for 6-joint arms in a closed chain, where
``Jbar_e = J_e^-1`` and ``M_c = M_o + A^T Mbar A``, ``A = J_e^-1 J_o``: the planar cell's
formulas). With ``B = 0`` and 6-joint arms, ``Mdot_c - 2 C_c`` is skew-symmetric. A torque
``tau = J_e^T F_cmd`` gives the object the wrench ``J_o^T F_cmd`` exactly (``Jbar_e^T J_e^T =
I``), which is what the voltage map (17) relies on; torques in ``(I - Jbar_e J_e)^T`` (a
redundant arm's posture task) give none.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ModelError, ParameterError, SingularConfigurationError
from qbss_pin.model.grasp import (
    ALL_AXES,
    grasp_jacobian,
    grasp_jacobian_dot,
    grasp_matrix_pinv,
    internal_wrench_projector,
)
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.robot_loading import frame_id
from qbss_pin.model.spatial_arm import SpatialArm, se3_placement
from qbss_pin.model.spatial_ik import arm_ik
from qbss_pin.model.spatial_object import SpatialObject
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Arm Jacobians whose condition number exceeds this are singular for the reduction.
_SINGULAR_CONDITION = 1e10


class SpatialObjectSpaceDynamics(NamedTuple):
    """``M_c Vdot + C_c V + h_N + G_c = J_o^T Jbar_e^T (tau - tau_d)`` (k = number of task axes).

    Attributes:
        M_c: Object-space inertia (k x k) [kg, kg m, kg m^2].
        C_c: Coriolis, centrifugal and (with motors) damping matrix (k x k); ``C_c V`` is a
            wrench [N, N m].
        G_c: Gravity wrench (k,) [N, N m].
        h_N: Wrench of the arms' self-motion velocity (k,) [N, N m] (zero for 6-joint arms).
    """

    M_c: Array
    C_c: Array
    G_c: Array
    h_N: Array


class SpatialChainDynamics(NamedTuple):
    """Result of :meth:`SpatialCell.forward_dynamics`.

    Attributes:
        twist_dot: Object acceleration ``Vdot`` (k,) [m/s^2, rad/s^2], world axes.
        F: Grasp wrenches the end effectors apply on the object (2k,) [N, N m].
        qdd: Joint accelerations (n,) [rad/s^2].
    """

    twist_dot: Array
    F: Array
    qdd: Array


class _Terms(NamedTuple):
    """Arm-side quantities at one state (internal)."""

    J_e: Array  # (2k, n) restricted end-effector Jacobians, block diagonal
    Jdot_e: Array  # (2k, n) their time variation
    M_inv: Array  # (n, n) inverse of Mbar
    C_B: Array  # (n, n) Coriolis matrix plus reflected damping
    G: Array  # (n,) generalized gravity
    Lambda_e: Array  # (2k, 2k) operational-space inertia at the grasp points
    J_bar: Array  # (n, 2k) dynamically consistent inverse of J_e


@checked_arguments
class SpatialCell:
    """Two serial arms rigidly grasping one rigid object, in SE(3).

    It satisfies :class:`~qbss_pin.model.cell_protocol.CellModel`, the interface it shares
    with the planar :class:`~qbss_pin.model.cooperative_cell.CooperativeCell`.

    Args:
        arms: Arm 1 and arm 2 (:class:`~qbss_pin.model.spatial_arm.SpatialArm`), each with at
            least ``len(task_axes)`` joints.
        rigid_object: The carried object (:class:`~qbss_pin.model.spatial_object.SpatialObject`).
        grasps: ``object_M_grasp_i`` of each arm: the end-effector frame's placement in the
            object frame (``pin.SE3``, 4x4 matrix or position [m]).
        motors: One :class:`DCMotor` per joint (n, arm-major), one for all, or ``None`` (ideal
            torque sources).
        gravity: Magnitude of gravity along world ``-z`` [m/s^2].
        task_axes: The world-aligned twist axes the cell moves in (indices of
            ``(v_x, v_y, v_z, w_x, w_y, w_z)``); all six by default. Fewer axes describe arms
            whose motion stays in a subspace (the planar arms in a vertical plane: ``(0, 2, 4)``).
        self_motion_joints: Per arm, the joint (name or index in the arm) whose angle is the
            self-motion coordinate of an arm with one joint more than task axes (a Panda on
            six axes); ``None`` for an arm: its third joint (index 2, the Panda's
            ``panda_joint3``). ``None`` for arms without redundancy (and for arms with more
            than one redundant joint, which the model handles but the spatial plant refuses).

    Raises:
        ParameterError: Not two arms, a grasp or motor argument of the wrong kind, bad axes.
        ModelError: An arm has fewer joints than task axes, or (with ``k < 6``) moves out of
            the task axes.

    Examples:
        >>> import numpy as np, pinocchio as pin
        >>> from qbss_pin.model.spatial_arm import SpatialArm
        >>> from qbss_pin.model.spatial_cell import SpatialCell
        >>> from qbss_pin.model.spatial_object import SpatialObject
        >>> Rz = pin.utils.rotate("z", np.pi)
        >>> arms = (SpatialArm("ur5", np.array([0.0, -0.45, 0.0])),
        ...         SpatialArm("ur5", pin.SE3(Rz, np.array([0.0, 0.45, 0.0]))))
        >>> down = pin.utils.rotate("x", np.pi / 2)  # tool z toward the box, along -y / +y
        >>> grasps = (pin.SE3(down, np.array([0.0, -0.1, 0.0])),
        ...           pin.SE3(down.T, np.array([0.0, 0.1, 0.0])))
        >>> cell = SpatialCell(arms, SpatialObject.box(1.0, (0.1, 0.2, 0.1)), grasps)
        >>> cell.nq, cell.n_task, cell.grasp_matrix(pin.SE3.Identity()).shape
        (12, 6, (6, 12))
    """

    def __init__(
        self,
        arms: Sequence[SpatialArm],
        rigid_object: SpatialObject,
        grasps: Sequence[pin.SE3 | ArrayLike],
        motors: DCMotor | Sequence[DCMotor] | None = None,
        gravity: float = 9.81,
        task_axes: Sequence[int] = ALL_AXES,
        self_motion_joints: Sequence[str | int | None] | None = None,
    ) -> None:
        if not (isinstance(gravity, (int, float)) and math.isfinite(gravity) and gravity >= 0):
            raise ParameterError(
                f"gravity = {gravity!r} [m/s^2] is invalid: must be finite and >= 0"
            )
        arms = tuple(arms)
        if len(arms) != 2 or not all(isinstance(a, SpatialArm) for a in arms):
            raise ParameterError("a spatial cell needs exactly two SpatialArm")
        if not isinstance(rigid_object, SpatialObject):
            raise ParameterError(
                f"rigid_object must be a SpatialObject, got {type(rigid_object).__name__}"
            )
        grasps = tuple(grasps)
        if len(grasps) != 2:
            raise ParameterError(
                f"grasps must be two placements in the object frame, got {len(grasps)}"
            )
        axes = tuple(int(a) for a in task_axes)
        if len(axes) == 0 or len(set(axes)) != len(axes) or not all(0 <= a < 6 for a in axes):
            raise ParameterError(
                f"task_axes = {tuple(task_axes)!r}: expected distinct indices in 0..5 "
                "(v_x, v_y, v_z, w_x, w_y, w_z)"
            )
        self.task_axes = tuple(sorted(axes))
        self.n_task = len(self.task_axes)
        for i, arm in enumerate(arms, start=1):
            if arm.nq < self.n_task:
                raise ModelError(
                    f"arm {i} ({arm.robot_name}) has {arm.nq} joints; a cell on {self.n_task} "
                    f"task axes needs at least {self.n_task}"
                )
        self.arms: tuple[SpatialArm, SpatialArm] = (arms[0], arms[1])
        self.rigid_object = rigid_object
        self.grasps: tuple[pin.SE3, pin.SE3] = (se3_placement(grasps[0]), se3_placement(grasps[1]))
        self._grasp_offsets = (self.grasps[0].translation, self.grasps[1].translation)  # r_i [m]
        self._rate_columns: dict[bytes, list[list[int]]] = {}  # _joint_rates' columns
        self._grasp_jacobian_cache: tuple[bytes, Array] | None = None  # grasp_jacobian's last
        self.gravity = float(gravity)
        self.arm_sizes = (arms[0].nq, arms[1].nq)
        self.nq = arms[0].nq + arms[1].nq
        self.arm_slices = (slice(0, arms[0].nq), slice(arms[0].nq, self.nq))
        self.motors = _expand_motors(motors, self.nq)
        if self.motors is None:
            self.reflected_inertia: Array = np.zeros(self.nq)
            self.reflected_damping: Array = np.zeros(self.nq)
        else:
            self.reflected_inertia = np.array([m.reflected_inertia for m in self.motors])
            self.reflected_damping = np.array([m.reflected_damping for m in self.motors])
        self.model, self.ee_frame_ids = _append_arms(self.arms, self.gravity)
        self.data = self.model.createData()
        self.lower: Array = np.concatenate([a.lower for a in arms])
        self.upper: Array = np.concatenate([a.upper for a in arms])
        self._S = np.eye(6)[list(self.task_axes)]  # (k, 6) selection of the task axes
        #: Per arm, the index (in the arm) of its self-motion joint, or ``None`` (no redundancy).
        self.self_motion_joints: tuple[int | None, int | None] = _self_motion_joints(
            self.arms, self.n_task, self_motion_joints
        )
        if self.n_task < 6:
            self._check_subspace()

    # ------------------------------------------------------------------ poses
    def grasp_points(self, pose: pin.SE3 | ArrayLike) -> Array:
        """``rho_i = R r_i`` (2, 3) [m]: grasp points relative to the object origin, world axes."""
        return self._points(_as_se3(pose).rotation)

    def _points(self, R: Array) -> Array:
        """:meth:`grasp_points` at the object rotation ``R`` (3, 3)."""
        return np.array([R @ r for r in self._grasp_offsets])

    def grasp_placements(self, pose: pin.SE3 | ArrayLike) -> tuple[pin.SE3, pin.SE3]:
        """``world_M_grasp_i = world_M_object object_M_grasp_i``: the end effectors' targets."""
        oMo = _as_se3(pose)
        return (oMo * self.grasps[0], oMo * self.grasps[1])

    def end_effector_placements(self, q: ArrayLike) -> tuple[pin.SE3, pin.SE3]:
        """Forward kinematics: ``world_M_ee_i`` of both arms at ``q`` (n,) [rad]."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        f1, f2 = self.ee_frame_ids
        return (pin.SE3(self.data.oMf[f1]), pin.SE3(self.data.oMf[f2]))

    def object_pose(self, q: ArrayLike) -> pin.SE3:
        """Object pose through arm 1's encoders: ``world_M_ee_1 object_M_grasp_1^-1``."""
        return self.end_effector_placements(q)[0] * self.grasps[0].inverse()

    def closure_residual(self, q: ArrayLike, pose: pin.SE3 | ArrayLike) -> float:
        """Largest grasp error: ``max_i max(|dp_i| [m], |log3(dR_i)| [rad])``."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, self._q(q))  # then only the two frames' placements
        oMo = _as_se3(pose)
        worst = 0.0
        for fid, grasp in zip(self.ee_frame_ids, self.grasps, strict=True):
            error = pin.updateFramePlacement(model, data, fid).actInv(oMo * grasp)
            dp, dR = error.translation, pin.log3(error.rotation)
            # numpy.linalg.norm's arithmetic for a vector
            worst = max(worst, math.sqrt(dp.dot(dp)), math.sqrt(dR.dot(dR)))
        return worst

    def pose_error(self, pose: pin.SE3 | ArrayLike, pose_d: pin.SE3 | ArrayLike) -> Array:
        """Tracking error ``e = [p - p_d; log3(R R_d^T)]`` on the task axes (k,) [m, rad].

        The rotation error is the rotation vector that carries ``R_d`` onto ``R``, in world
        axes (``R_d log3(R_d^T R)``, DESIGN section 12); its rate is ``w - w_d`` at zero error.
        """
        oMo, oMd = _as_se3(pose), _as_se3(pose_d)
        e = np.concatenate([oMo.translation - oMd.translation,
                            pin.log3(oMo.rotation @ oMd.rotation.T)])  # fmt: skip
        return e if self.task_axes == ALL_AXES else e[list(self.task_axes)]

    def twist_error(self, twist: ArrayLike, twist_d: ArrayLike) -> Array:
        """The laws' error rate ``e_dot = [v - v_d; w - w_d]`` (k,) [m/s, rad/s].

        The twist difference, world axes: the rate of :meth:`pose_error` at zero error (the
        exact rate of the log map differs by ``Jlog3``, the identity there).
        """
        return self._twist(twist) - self._twist(twist_d)

    def ik(self, pose: pin.SE3 | ArrayLike, seed: ArrayLike | None = None) -> Array:
        """Closed-chain inverse kinematics: ``q`` (n,) [rad] that holds the object at ``pose``.

        Each arm is solved by damped least squares on its SE(3) frame error within its joint
        limits (:func:`~qbss_pin.model.spatial_ik.arm_ik`), from ``seed`` (n,) or the arms'
        :attr:`~qbss_pin.model.spatial_arm.SpatialArm.home` configurations: the branch is
        the one this iteration reaches from the seed (deterministic).

        Raises:
            UnreachablePoseError: An arm cannot reach its grasp (the error names the arm).
        """
        seeds = (self.arms[0].home, self.arms[1].home) if seed is None else self._split(seed)
        out = np.empty(self.nq)
        for i, (arm, target) in enumerate(zip(self.arms, self.grasp_placements(pose), strict=True)):
            out[self.arm_slices[i]] = arm_ik(
                arm.model, arm.data, arm.ee_frame_id, arm.base_placement.actInv(target),
                seeds[i], arm.lower, arm.upper, arm_label=i + 1,
            )  # fmt: skip
        return out

    def ik_at_self_motion(
        self, pose: pin.SE3 | ArrayLike, self_motion: ArrayLike, seed: ArrayLike | None = None
    ) -> Array:
        """Closed-chain IK with each redundant arm's self-motion joint held at a given angle.

        The other joints of each arm are solved (a square problem), from ``seed`` (n,) or the
        arms' homes, the held joints set to ``self_motion`` (r,) [rad] (one per redundant arm,
        arm order; ``r = 0`` without redundancy). This is how the spatial plant makes ``q`` a
        function of its state.

        Raises:
            UnreachablePoseError: An arm cannot reach its grasp with that joint held.
            ParameterError: ``self_motion`` has the wrong size.
        """
        seeds = (self.arms[0].home, self.arms[1].home) if seed is None else self._split(seed)
        held = np.asarray(self_motion, dtype=float).reshape(-1)
        r = sum(j is not None for j in self.self_motion_joints)
        if held.shape != (r,):
            raise ParameterError(
                f"self_motion must have {r} angle(s) [rad] (one per redundant arm), got "
                f"{held.shape}"
            )
        out = np.empty(self.nq)
        k = 0
        targets = self.grasp_placements(pose)
        for i, (arm, target) in enumerate(zip(self.arms, targets, strict=True)):
            start = np.array(seeds[i], dtype=float)
            fixed = self.self_motion_joints[i]
            if fixed is not None:
                start[fixed] = held[k]
                k += 1
            out[self.arm_slices[i]] = arm_ik(
                arm.model, arm.data, arm.ee_frame_id, arm.base_placement.actInv(target),
                start, arm.lower, arm.upper, arm_label=i + 1, fixed=fixed,
            )  # fmt: skip
        return out

    def self_motion_indices(self) -> Array:
        """Indices (r,) in ``q`` (n,) of the redundant arms' self-motion joints."""
        return np.array(
            [s.start + j for s, j in zip(self.arm_slices, self.self_motion_joints, strict=True)
             if j is not None],
            dtype=int,
        )  # fmt: skip

    def joint_rates_at_self_motion(
        self,
        q: ArrayLike,
        pose: pin.SE3 | ArrayLike,
        twist: ArrayLike,
        self_motion_rates: ArrayLike,
    ) -> Array:
        """``qd`` (n,) [rad/s]: ``J_e qd = J_o V``, the self-motion joints at the rates given.

        Per arm, ``J_i[:, free] qd_free = (J_o V)_i - J_i[:, s] sd_i``: a square solve.

        Raises:
            SingularConfigurationError: An arm's Jacobian without its self-motion column is
                singular (the held joint does not parametrise the self-motion there).
        """
        q = self._q(q)
        J_e = self.jacobian_ee_in_world(q)
        J_o_V = self.grasp_jacobian(pose) @ self._twist(twist)
        rates = np.asarray(self_motion_rates, dtype=float).reshape(-1)
        idx = self.self_motion_indices()
        if rates.shape != idx.shape:
            raise ParameterError(
                f"self_motion_rates must have {len(idx)} rate(s) [rad/s], got {rates.shape}"
            )
        return self._joint_rates(q, J_e, J_o_V, rates, idx)

    def _joint_rates(self, q: Array, J_e: Array, J_o_V: Array, rates: Array, idx: Array) -> Array:
        """:meth:`joint_rates_at_self_motion` from ``J_e`` and ``J_o V`` (internal)."""
        qd = np.zeros(self.nq)
        qd[idx] = rates
        target = J_o_V - J_e @ qd
        k = self.n_task
        columns = self._rate_columns.get(idx.tobytes())
        if columns is None:  # per arm, its joints besides the self-motion joint
            held = set(idx.tolist())
            columns = self._rate_columns[idx.tobytes()] = [
                [c for c in range(s.start, s.stop) if c not in held] for s in self.arm_slices
            ]
        for i, cols in enumerate(columns):
            block = J_e[i * k : (i + 1) * k][:, cols]
            if block.shape[0] != block.shape[1]:
                raise ModelError(
                    f"arm {i + 1}: {len(cols)} joints besides the self-motion joint on "
                    f"{k} task axes; the rates need a square problem"
                )
            cond = _condition_number(block)
            if not np.isfinite(cond) or cond > _SINGULAR_CONDITION:
                raise SingularConfigurationError(
                    f"arm {i + 1}: its Jacobian without the self-motion joint is singular at "
                    f"q = {np.round(q, 6)} (condition number {cond:.3g})",
                    arm=i + 1,
                    condition_number=cond,
                )
            qd[cols] = np.linalg.solve(block, target[i * k : (i + 1) * k])
        return qd

    # ------------------------------------------------------------------ kinematics
    def arm_jacobians(self, q: ArrayLike) -> tuple[Array, Array]:
        """End-effector Jacobians ``J_i`` (6 x n_i), ``LOCAL_WORLD_ALIGNED``, world axes."""
        pin.computeJointJacobians(self.model, self.data, self._q(q))
        return self._arm_jacobians()

    def jacobian_ee_in_world(self, q: ArrayLike) -> Array:
        """``J_e = blkdiag(J_1, J_2)`` on the task axes (2k x n)."""
        pin.computeJointJacobians(self.model, self.data, self._q(q))
        return self._block(self._arm_jacobians())

    def grasp_jacobian(self, pose: pin.SE3 | ArrayLike) -> Array:
        """``J_o`` (2k x k): object twist to the two end-effector twists (the planar ``J_o``)."""
        # J_o depends on the rotation only; the last one is kept (a controller asks for it,
        # through the grasp matrix's maps, twice per sample at one pose)
        R = _as_se3(pose).rotation
        key = R.tobytes()
        cached = self._grasp_jacobian_cache
        if cached is None or cached[0] != key:
            cached = (key, grasp_jacobian(self._points(R), self.task_axes))
            self._grasp_jacobian_cache = cached
        return cached[1].copy()

    def grasp_matrix(self, pose: pin.SE3 | ArrayLike) -> Array:
        """``G = J_o^T`` (k x 2k): the grasp wrenches to the object wrench at its origin."""
        return self.grasp_jacobian(pose).T

    def grasp_matrix_pinv(self, pose: pin.SE3 | ArrayLike) -> Array:
        """``G^+ = G^T (G G^T)^-1`` (2k x k): the load-sharing map of (17)."""
        return grasp_matrix_pinv(self.grasp_matrix(pose))

    def internal_wrench_projector(self, pose: pin.SE3 | ArrayLike) -> Array:
        """``I_2k - G^+ G`` (2k x 2k), rank k: a grasp wrench's internal part."""
        return internal_wrench_projector(self.grasp_matrix(pose))

    def internal_wrench(self, pose: pin.SE3 | ArrayLike, F: ArrayLike) -> Array:
        """``F_I = (I - G^+ G) F`` (2k,) [N, N m]."""
        return self.internal_wrench_projector(pose) @ np.asarray(F, dtype=float)

    def joint_velocities(self, q: ArrayLike, pose: pin.SE3 | ArrayLike, twist: ArrayLike) -> Array:
        """``qd = Jbar_e J_o V`` (n,) [rad/s]: the joint rates of the twist with no self-motion.

        For 6-joint arms the only joint rates that keep the grasps closed (``J_e^-1 J_o V``);
        for redundant arms the ones of least kinetic energy.
        """
        q = self._q(q)
        terms = self._terms(q, np.zeros(self.nq))
        return terms.J_bar @ self.grasp_jacobian(pose) @ self._twist(twist)

    def null_space_projector(self, q: ArrayLike) -> Array:
        """``blkdiag(I - pinv(J_1) J_1, I - pinv(J_2) J_2)`` (n x n) on the task axes.

        The kinematic projector of a posture task for redundant arms (docs/spatial-cells-design.md,
        section 5): computable from the encoders alone; zero for 6-joint arms on six axes.
        """
        J_e = self.jacobian_ee_in_world(q)
        out = np.zeros((self.nq, self.nq))
        k = self.n_task
        for i, s in enumerate(self.arm_slices):
            J = J_e[i * k : (i + 1) * k, s]
            out[s, s] = np.eye(J.shape[1]) - np.linalg.pinv(J) @ J
        return out

    def task_space_voltages(
        self, q: ArrayLike, pose: pin.SE3 | ArrayLike, u: ArrayLike, F_Ic: ArrayLike
    ) -> Array:
        """The voltage map (17): ``v = J_e^T F_Ic + J_e^T G^+ u`` (n,) [V].

        Kinematics only (what a controller computes from its encoders). ``u`` (k,) is the
        task-space input of (11) or (36), ``F_Ic`` (2k,) the internal-wrench command of (18).
        A redundant arm's posture term is added by the controller with
        :meth:`null_space_projector`.
        """
        J_e = self.jacobian_ee_in_world(q)
        u = np.asarray(u, dtype=float)
        F_Ic = np.asarray(F_Ic, dtype=float)
        if u.shape != (self.n_task,) or F_Ic.shape != (2 * self.n_task,):
            raise ParameterError(
                f"u must have shape ({self.n_task},) and F_Ic ({2 * self.n_task},), "
                f"got {u.shape} and {F_Ic.shape}"
            )
        return J_e.T @ (F_Ic + self.grasp_matrix_pinv(pose) @ u)

    def voltage_map(
        self, q: ArrayLike, pose: pin.SE3 | ArrayLike, u: ArrayLike, F_Ic: ArrayLike
    ) -> Array:
        """The voltage map (17) at the object pose, the member shared with the planar cell.

        The same as :meth:`task_space_voltages`: ``v = J_e^T F_Ic + J_e^T G^+ u`` (n,) [V].
        """
        return self.task_space_voltages(q, pose, u, F_Ic)

    def self_motion_basis(self, q: ArrayLike) -> Array:
        """An orthonormal basis (n x (n - 2k)) of ``null(J_e)``: the arms' self-motions."""
        J_e = self.jacobian_ee_in_world(q)
        _, s, Vt = np.linalg.svd(J_e)
        return Vt[int(np.sum(s > 1e-12 * s[0])) :].T

    # ------------------------------------------------------------------ dynamics
    def object_space_dynamics(
        self,
        pose: pin.SE3 | ArrayLike,
        twist: ArrayLike,
        q: ArrayLike,
        qd: ArrayLike | None = None,
    ) -> SpatialObjectSpaceDynamics:
        """The object-space model ``(M_c, C_c, G_c, h_N)`` at the state.

        Args:
            pose: Object pose (``pin.SE3`` or 4x4).
            twist: Object twist ``V`` (k,) [m/s, rad/s], world axes.
            q: Joint angles (n,) [rad] holding the object at ``pose``.
            qd: Joint rates (n,) [rad/s] with ``J_e qd = J_o V``; default ``Jbar_e J_o V``
                (no self-motion; the only choice for 6-joint arms).
        """
        oMo = _as_se3(pose)
        V = self._twist(twist)
        q = self._q(q)
        J_o = self.grasp_jacobian(oMo)
        if qd is None:
            qd = self._terms(q, np.zeros(self.nq)).J_bar @ J_o @ V
        qd = self._q(qd, "qd")
        t = self._terms(q, qd)
        return self._reduce(oMo, V, qd, t, J_o)

    def forward_dynamics(
        self,
        pose: pin.SE3 | ArrayLike,
        twist: ArrayLike,
        tau: ArrayLike,
        q: ArrayLike,
        qd: ArrayLike | None = None,
        tau_d: ArrayLike | None = None,
    ) -> SpatialChainDynamics:
        """Closed-chain forward dynamics under joint torques, through the object-space model.

        Args:
            pose: Object pose.
            twist: Object twist ``V`` (k,) [m/s, rad/s].
            tau: Actuator torques (n,) [N m] (with motors: ``K_m I / r``; the reflected rotor
                inertia and damping are included).
            q: Joint angles (n,) [rad] holding the object at ``pose``.
            qd: Joint rates (n,) [rad/s] consistent with ``V``; default ``Jbar_e J_o V``.
            tau_d: Joint disturbance torques (n,) [N m], entering as ``tau - tau_d``.

        Returns:
            Object acceleration (k,), grasp wrenches on the object (2k,), joint accelerations (n,).

        Raises:
            SingularConfigurationError: An arm's Jacobian is singular on the task axes.
        """
        oMo = _as_se3(pose)
        V = self._twist(twist)
        q = self._q(q)
        J_o = self.grasp_jacobian(oMo)
        if qd is None:
            qd = self._terms(q, np.zeros(self.nq)).J_bar @ J_o @ V
        qd = self._q(qd, "qd")
        tau_net = self._q(tau, "tau")
        if tau_d is not None:
            tau_net = tau_net - self._q(tau_d, "tau_d")
        t = self._terms(q, qd)
        M_c, C_c, G_c, h_N = self._reduce(oMo, V, qd, t, J_o)
        rhs = J_o.T @ (t.J_bar.T @ tau_net) - C_c @ V - h_N - G_c
        Vdot = np.linalg.solve(M_c, rhs)
        free = t.M_inv @ (tau_net - t.C_B @ qd - t.G)  # qdd without the grasp wrenches
        rhos = self.grasp_points(oMo)
        w = (self._S.T @ V)[3:]
        bias_o = grasp_jacobian_dot(rhos, w, self.task_axes) @ V
        F = t.Lambda_e @ (t.J_e @ free + t.Jdot_e @ qd - bias_o - J_o @ Vdot)
        qdd = free - t.M_inv @ (t.J_e.T @ F)
        return SpatialChainDynamics(Vdot, F, qdd)

    def _state_dynamics(
        self, oMo: pin.SE3, V: Array, q: Array, self_motion_rates: Array, tau_net: Array
    ) -> tuple[Array, Array, Array, Array, Array]:
        """``(qd, Vdot, F, qdd, F_I)`` at a plant state, each kinematic quantity made once.

        :meth:`joint_rates_at_self_motion`, :meth:`forward_dynamics` (with ``tau_d`` in
        ``tau_net``) and :meth:`internal_wrench` in a row, with the same expressions, sharing
        the arms' Jacobians (one ``computeJointJacobians``), ``J_o``, the grasp points and
        ``Jdot_o`` (the plant's hot path; internal). ``q`` (n,) [rad] holds the object at
        ``oMo``; ``V`` (k,) is the twist, ``tau_net`` (n,) the torques minus the disturbance.

        Raises:
            SingularConfigurationError: An arm's Jacobian (without its self-motion column)
                is singular.
        """
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        J_arms = self._arm_jacobians()
        rhos = self.grasp_points(oMo)
        J_o = grasp_jacobian(rhos, self.task_axes)
        idx = self.self_motion_indices()
        qd = self._joint_rates(q, self._block(J_arms), J_o @ V, self_motion_rates, idx)
        # an arm without a self-motion joint: _joint_rates checked its S J_i (_block's rows)
        checked = (self.self_motion_joints[0] is None, self.self_motion_joints[1] is None)
        t = self._terms(q, qd, J_arms, checked)
        w = (self._S.T @ V)[3:]
        Jdot_o = grasp_jacobian_dot(rhos, w, self.task_axes)
        M_c, C_c, G_c, h_N = self._reduce(oMo, V, qd, t, J_o, Jdot_o)
        rhs = J_o.T @ (t.J_bar.T @ tau_net) - C_c @ V - h_N - G_c
        Vdot = np.linalg.solve(M_c, rhs)
        free = t.M_inv @ (tau_net - t.C_B @ qd - t.G)  # qdd without the grasp wrenches
        bias_o = Jdot_o @ V
        F = t.Lambda_e @ (t.J_e @ free + t.Jdot_e @ qd - bias_o - J_o @ Vdot)
        qdd = free - t.M_inv @ (t.J_e.T @ F)
        F_I = internal_wrench_projector(J_o.T) @ F
        return qd, Vdot, F, qdd, F_I

    def torque_sensitivity(self, pose: pin.SE3 | ArrayLike, q: ArrayLike) -> tuple[Array, Array]:
        """Exact ``dVdot/dtau`` (k x n) and ``dF/dtau`` (2k x n) at ``(pose, q)``.

        The forward dynamics are affine in the joint torques, with these slopes (independent
        of the velocities): ``dVdot/dtau = M_c^-1 J_o^T Jbar_e^T`` and
        ``dF/dtau = Lambda_e (J_e Mbar^-1 - J_o dVdot/dtau)`` [1/(kg m), N/(N m), ...].
        """
        oMo = _as_se3(pose)
        q = self._q(q)
        t = self._terms(q, np.zeros(self.nq))
        J_o = self.grasp_jacobian(oMo)
        S = self._S
        M_c = S @ self.rigid_object.mass_matrix(oMo.rotation) @ S.T + J_o.T @ t.Lambda_e @ J_o
        dV = np.linalg.solve(0.5 * (M_c + M_c.T), J_o.T @ t.J_bar.T)
        dF = t.Lambda_e @ (t.J_e @ t.M_inv - J_o @ dV)
        return dV, dF

    def object_wrench_of_torques(
        self, q: ArrayLike, tau: ArrayLike, pose: pin.SE3 | ArrayLike
    ) -> Array:
        """``J_o^T Jbar_e^T tau`` (k,) [N, N m]: the object-space wrench of joint torques."""
        q = self._q(q)
        t = self._terms(q, np.zeros(self.nq))
        return self.grasp_jacobian(pose).T @ (t.J_bar.T @ self._q(tau, "tau"))

    def holding_torques(self, pose: pin.SE3 | ArrayLike, q: ArrayLike) -> Array:
        """``tau = G + J_e^T G^+ G_o`` (n,) [N m]: hold the object at rest, no internal wrench."""
        q = self._q(q)
        G = pin.computeGeneralizedGravity(self.model, self.data, q)
        G_o = self._S @ self.rigid_object.gravity_wrench(self.gravity)
        return G + self.jacobian_ee_in_world(q).T @ (self.grasp_matrix_pinv(pose) @ G_o)

    def mechanical_energy(
        self, q: ArrayLike, qd: ArrayLike, pose: pin.SE3 | ArrayLike, twist: ArrayLike
    ) -> float:
        """Kinetic plus gravitational energy of arms, rotors and object [J]."""
        q, qd = self._q(q), self._q(qd, "qd")
        oMo = _as_se3(pose)
        V = self._S.T @ self._twist(twist)
        M = pin.crba(self.model, self.data, q) + np.diag(self.reflected_inertia)
        arms = 0.5 * qd @ M @ qd + pin.computePotentialEnergy(self.model, self.data, q)
        M_o = self.rigid_object.mass_matrix(oMo.rotation)
        lift = self.rigid_object.mass * self.gravity * float(oMo.translation[2])
        return float(arms + 0.5 * V @ M_o @ V + lift)

    # ------------------------------------------------------------------ internals
    def _reduce(
        self, oMo: pin.SE3, V: Array, qd: Array, t: _Terms, J_o: Array,
        Jdot_o: Array | None = None,
    ) -> SpatialObjectSpaceDynamics:  # fmt: skip
        """``(M_c, C_c, G_c, h_N)`` from the arm terms (the module's equations)."""
        S = self._S
        R = oMo.rotation
        w = (S.T @ V)[3:]
        obj = self.rigid_object
        M_o = S @ obj.mass_matrix(R) @ S.T
        C_o = S @ obj.coriolis_matrix(R, w) @ S.T
        G_o = S @ obj.gravity_wrench(self.gravity)
        if Jdot_o is None:
            Jdot_o = grasp_jacobian_dot(self.grasp_points(oMo), w, self.task_axes)
        JoT_L = J_o.T @ t.Lambda_e
        D = t.J_e @ t.M_inv @ t.C_B - t.Jdot_e  # (2k, n)
        M_c = M_o + JoT_L @ J_o
        C_c = C_o + JoT_L @ (D @ (t.J_bar @ J_o) + Jdot_o)
        G_c = G_o + J_o.T @ (t.J_bar.T @ t.G)
        qd_N = qd - t.J_bar @ (J_o @ V)
        h_N = JoT_L @ (D @ qd_N)
        return SpatialObjectSpaceDynamics(0.5 * (M_c + M_c.T), C_c, G_c, h_N)

    def _terms(
        self, q: Array, qd: Array, J_arms: tuple[Array, Array] | None = None,
        checked: tuple[bool, bool] = (False, False),
    ) -> _Terms:  # fmt: skip
        """Jacobians and their rates, ``Mbar^-1``, ``C + B``, ``G``, ``Lambda_e``, ``Jbar_e``.

        ``J_arms``: the arms' Jacobians at ``q`` (:meth:`_arm_jacobians`) when the caller
        has them already; ``checked``: per arm, whether the caller has checked that arm's
        ``S J`` for a singularity already (the same matrix, the same test).
        """
        model, data = self.model, self.data
        if J_arms is None:
            pin.computeJointJacobians(model, data, q)
            J_arms = self._arm_jacobians()
        for i, J in enumerate(J_arms, start=1):
            if checked[i - 1]:
                continue
            Jr = self._S @ J
            cond = _condition_number(Jr)
            if not np.isfinite(cond) or cond > _SINGULAR_CONDITION:
                raise SingularConfigurationError(
                    f"arm {i}: the end-effector Jacobian on the task axes is singular at "
                    f"q = {np.round(q, 6)} (condition number {cond:.3g})",
                    arm=i,
                    condition_number=cond,
                )
        J_e = self._block(J_arms)
        pin.computeJointJacobiansTimeVariation(model, data, q, qd)
        Jdot_e = self._block(
            tuple(
                pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)[:, self.arm_slices[i]]
                for i, fid in enumerate(self.ee_frame_ids)
            )
        )
        M = pin.crba(model, data, q) + np.diag(self.reflected_inertia)
        M_inv = np.linalg.inv(0.5 * (M + M.T))
        C_B = pin.computeCoriolisMatrix(model, data, q, qd) + np.diag(self.reflected_damping)
        G = pin.computeGeneralizedGravity(model, data, q)
        Lambda_e = np.linalg.inv(J_e @ M_inv @ J_e.T)
        Lambda_e = 0.5 * (Lambda_e + Lambda_e.T)
        J_bar = M_inv @ J_e.T @ Lambda_e
        return _Terms(J_e, Jdot_e, M_inv, C_B, G, Lambda_e, J_bar)

    def _arm_jacobians(self) -> tuple[Array, Array]:
        """The two (6 x n_i) Jacobians from joint Jacobians already computed in data."""
        return tuple(
            pin.getFrameJacobian(self.model, self.data, fid, _LWA)[:, self.arm_slices[i]]
            for i, fid in enumerate(self.ee_frame_ids)
        )  # type: ignore[return-value]

    def _block(self, arm_blocks: Sequence[Array]) -> Array:
        """``blkdiag(S X_1, S X_2)`` (2k x n) of two (6 x n_i) arm blocks."""
        k = self.n_task
        out = np.zeros((2 * k, self.nq))
        for i, X in enumerate(arm_blocks):
            out[i * k : (i + 1) * k, self.arm_slices[i]] = self._S @ X
        return out

    def _q(self, values: ArrayLike, name: str = "q") -> Array:
        array = np.asarray(values, dtype=float)
        if array.shape != (self.nq,):
            raise ParameterError(
                f"{name} must have shape ({self.nq},) (arm-major), got {array.shape}"
            )
        return array

    def _twist(self, twist: ArrayLike) -> Array:
        V = np.asarray(twist, dtype=float)
        if V.shape != (self.n_task,):
            raise ParameterError(
                f"an object twist must have shape ({self.n_task},) on the axes {self.task_axes}, "
                f"got {V.shape}"
            )
        return V

    def _split(self, q: ArrayLike) -> tuple[Array, Array]:
        q = self._q(q, "seed")
        return (q[self.arm_slices[0]], q[self.arm_slices[1]])

    def _check_subspace(self) -> None:
        """Raise ModelError if an arm's motion at its home configuration leaves the task axes."""
        others = [a for a in range(6) if a not in self.task_axes]
        for i, (J, home) in enumerate(
            zip(self.arm_jacobians(np.concatenate([a.home for a in self.arms])),
                (a.home for a in self.arms), strict=True),
            start=1,
        ):  # fmt: skip
            leak = float(np.abs(J[others]).max()) if others else 0.0
            if leak > 1e-9:
                raise ModelError(
                    f"arm {i}: at q = {np.round(home, 4).tolist()} its end effector moves along "
                    "the "
                    f"axes {others} outside task_axes {self.task_axes} (|J| up to {leak:.3g}); "
                    "mount it so its motion stays in the task axes or use all six"
                )


def _as_se3(pose: pin.SE3 | ArrayLike) -> pin.SE3:
    """``pose`` itself when it is a ``pin.SE3`` (read, not kept), else :func:`se3_placement`'s."""
    return pose if isinstance(pose, pin.SE3) else se3_placement(pose)


def _condition_number(a: Array) -> float:
    """``numpy.linalg.cond(a)`` (2-norm): the singular values' ratio, ``inf`` when singular."""
    singular = np.linalg.svd(a, compute_uv=False)
    smallest = float(singular[-1])
    return float(singular[0]) / smallest if smallest > 0.0 else math.inf


def _expand_motors(
    motors: DCMotor | Sequence[DCMotor] | None, n: int
) -> tuple[DCMotor, ...] | None:
    if motors is None:
        return None
    if isinstance(motors, DCMotor):
        return (motors,) * n
    motors = tuple(motors)
    if len(motors) != n or not all(isinstance(m, DCMotor) for m in motors):
        raise ParameterError(
            f"motors must be one DCMotor, {n} DCMotor (arm-major) or None; got {len(motors)} items"
        )
    return motors


def _self_motion_joints(
    arms: Sequence[SpatialArm], n_task: int, given: Sequence[str | int | None] | None
) -> tuple[int | None, int | None]:
    """Per arm, the index of its self-motion joint (``None`` without redundancy)."""
    given = (None, None) if given is None else tuple(given)
    if len(given) != 2:
        raise ParameterError(
            f"self_motion_joints must give two entries (arm 1, arm 2), got {len(given)}"
        )
    out: list[int | None] = []
    for i, (arm, joint) in enumerate(zip(arms, given, strict=True), start=1):
        extra = arm.nq - n_task
        if extra <= 0:
            out.append(None)
            continue
        if extra > 1:  # the model handles it; a plant needs one coordinate per arm
            if joint is not None:
                raise ModelError(
                    f"arm {i} ({arm.robot_name}) has {arm.nq} joints on {n_task} task axes: a "
                    "self-motion of more than one dimension has no single self-motion joint "
                    "(lock joints with SpatialArm(locked=...))"
                )
            out.append(None)
            continue
        if joint is None:
            index = 2
        elif isinstance(joint, str):
            if joint not in arm.joint_names:
                raise ModelError(
                    f"arm {i}: self-motion joint {joint!r} is not on the chain; joints: "
                    f"{', '.join(arm.joint_names)}"
                )
            index = arm.joint_names.index(joint)
        elif isinstance(joint, (int, np.integer)) and not isinstance(joint, bool):
            index = int(joint)
            if not 0 <= index < arm.nq:
                raise ParameterError(
                    f"arm {i}: self-motion joint index {joint} out of range 0..{arm.nq - 1}"
                )
        else:
            raise ParameterError(
                f"arm {i}: self-motion joint {joint!r} must be a joint name, an index or None"
            )
        out.append(index)
    return (out[0], out[1])


def _prefixed(model: pin.Model, prefix: str) -> pin.Model:
    """Copy of ``model`` with joint and frame names prefixed (appendModel needs unique names)."""
    model = model.copy()
    for k in range(1, model.njoints):
        model.names[k] = prefix + model.names[k]
    for k in range(1, len(model.frames)):
        frame = model.frames[k]
        frame.name = prefix + frame.name
        model.frames[k] = frame
    return model


def _append_arms(arms: Sequence[SpatialArm], gravity: float) -> tuple[pin.Model, tuple[int, int]]:
    """One model with both arms at their base placements, gravity ``(0, 0, -g)``; EE frame ids."""
    combined = pin.Model()
    ids = []
    for i, arm in enumerate(arms, start=1):
        combined = pin.appendModel(
            combined, _prefixed(arm.model, f"arm{i}_"), 0, arm.base_placement
        )
        ids.append(frame_id(combined, f"arm{i}_{arm.ee_frame}"))
    combined.gravity.linear = np.array([0.0, 0.0, -gravity])
    return combined, (ids[0], ids[1])
