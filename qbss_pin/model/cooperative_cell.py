"""The cooperative cell: two planar 3R arms rigidly grasping one object.

Conventions (DESIGN section 2). Object pose ``x_o = (x, y, phi)`` [m, m, rad], object twist
``xd_o = (xdot, ydot, omega)``, both world-aligned at the object's centre of mass. Grasp
point ``i`` sits at ``r_i`` in the object frame, ``rho_i = R(phi) r_i``, and the end effector
``i`` is welded to it with orientation ``phi + psi_i``. ``F = [F_1; F_2]`` (6,) are the planar
wrenches ``(f_x, f_y, m_z)`` [N, N, N m] that the end effectors apply ON the object at the
grasp points, world-aligned.

Equations implemented here, with ``q = [q_1; q_2]`` (6,) arm-major:

- grasp matrix ``J_oi = [[1, 0, -rho_iy], [0, 1, rho_ix], [0, 0, 1]]``, ``J_o = [J_o1; J_o2]``;
- rigid grasp ``J_e qd = J_o xd_o``, so ``qd = A xd_o`` with ``A = J_e^-1 J_o`` (6x3);
- arms ``Mbar qdd + C qd + B qd + G + tau_d = tau - J_e^T F`` with ``Mbar = M + J_r``, the
  motors' reflected inertia ``J_r = diag(J_m / r^2)`` and damping ``B = diag(B_m / r^2)``;
- object ``M_o xdd_o + G_o = J_o^T F``;
- eliminating ``qdd = A xdd_o + J_e^-1 (Jdot_o xd_o - Jdot_e qd)`` and ``F`` gives the object-
  space model (the torque-level form of the paper's (8))::

      M_c xdd_o + C_c xd_o + G_c = A^T (tau - tau_d)
      M_c = M_o + A^T Mbar A
      C_c = A^T (C + B) A + A^T Mbar Adot,   Adot = J_e^-1 (Jdot_o - Jdot_e A)
      G_c = G_o + A^T G

- internal force ``F_I = (I_6 - pinv(J_o^T) J_o^T) F``, ``pinv(J_o^T) = J_o (J_o^T J_o)^-1``.

All arm quantities (frame Jacobians and their time variation, ``crba``, ``rnea``, the
Coriolis matrix, gravity) come from one Pinocchio model holding both arms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ParameterError, SingularConfigurationError
from qbss_pin.model import planar
from qbss_pin.model.kernels import (
    VelocityBuffers,
    arm_condition_numbers_rows,
    closed_chain_acceleration,
    closed_chain_ik,
    closed_chain_ik_rows,
    closed_chain_velocity_bias_block,
    closed_chain_velocity_block,
    closure_errors,
    frame_condition_numbers,
    is_planar_z_chain,
    object_space_terms,
    task_space_voltages_from_jacobians,
    velocity_buffers,
)
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.planar_arm import PlanarArm, Pose2
from qbss_pin.model.resources import urdf_path
from qbss_pin.model.rigid_object import RigidObject
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
# the Pinocchio functions of the ODE hot path (_chain_terms), looked up once
_joint_jacobians = pin.computeJointJacobians
_frame_jacobian = pin.getFrameJacobian
_forward_kinematics = pin.forwardKinematics
_classical_acceleration = pin.getFrameClassicalAcceleration
_crba = pin.crba
_nonlinear_effects = pin.nonLinearEffects
_ROWS = planar.PLANAR_ROWS


class ObjectSpaceDynamics(NamedTuple):
    """The object-space model ``M_c xdd_o + C_c xd_o + G_c = A^T (tau - tau_d)``.

    Attributes:
        M_c: Inertia (3x3) [kg, kg m, kg m^2].
        C_c: Coriolis, centrifugal and (with motors) damping matrix (3x3), so that
            ``C_c @ xd_o`` is a wrench [N, N, N m].
        G_c: Gravity wrench (3,) [N, N, N m].

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> cell = qp.CooperativeCell.default()
        >>> x_o = np.array([0.0, 1.65, 0.0])
        >>> M_c, C_c, G_c = cell.object_space_dynamics(x_o, np.zeros(3))
        >>> np.diag(M_c).round(3).tolist(), G_c.round(2).tolist()  # [kg, kg, kg m^2], [N, N, N m]
        ([17.404, 10.348, 10.905], [0.0, 67.55, -0.0])
    """

    M_c: Array
    C_c: Array
    G_c: Array


class ChainDynamics(NamedTuple):
    """Result of :meth:`CooperativeCell.closed_chain_dynamics`.

    Attributes:
        xdd_o: Object acceleration (3,) [m/s^2, m/s^2, rad/s^2].
        F: Grasp wrenches the end effectors apply on the object (6,) [N, N, N m].
        qd: Joint rates (6,) [rad/s].
        rho: Grasp points relative to the object origin, world-aligned (2, 2) [m].
        J: Planar end-effector Jacobian blocks ``J_1, J_2`` (2, 3, 3).
    """

    xdd_o: Array
    F: Array
    qd: Array
    rho: Array
    J: Array


class _Kinematics(NamedTuple):
    """Velocity-level quantities of the closed chain at one state (internal)."""

    J_arm: Array  # (2, 3, 3) planar end-effector Jacobians J_1, J_2
    J_inv: Array  # (2, 3, 3) their inverses
    A: Array  # (2, 3, 3) blocks of J_e^-1 J_o
    qd: Array  # (6,) joint rates [rad/s]
    rho: Array  # (2, 2) grasp points relative to the object origin, world-aligned [m]


@checked_arguments
class CooperativeCell:
    """Two planar 3R arms holding one rigid object with rigid grasps.

    It satisfies :class:`~qbss_pin.model.cell_protocol.CellModel` (``n_task = 3``), the
    interface it shares with the spatial cell.

    The constructor reads two planar URDFs; :meth:`from_arms` takes arms already built,
    such as the planar sub-chains of spatial robots
    (:class:`~qbss_pin.model.subchain_arm.SubchainArm`; a cell file with ``mount`` keys).

    Args:
        arm_urdfs: URDF paths of arm 1 (left) and arm 2 (right).
        base_poses: Planar poses ``(x, y, yaw)`` of each arm's URDF root [m, m, rad].
        rigid_object: The carried object.
        grasp_offsets: Grasp point of each arm in the object frame, ``r_i`` (2,) [m].
        grasp_angles: End-effector orientation relative to the object, ``psi_i`` [rad].
        elbows: Elbow branch of each arm (+1 or -1, the sign of the elbow angle).
        motors: One :class:`DCMotor` for every joint (6, arm-major), one motor used for all
            six, or ``None`` for ideal torque sources (no reflected inertia or damping).
        ee_frames: Names of the end-effector frames in the two URDFs.
        gravity: Magnitude of gravity along world ``-y`` [m/s^2].

    Raises:
        ModelError: A URDF is not a planar 3R serial arm (see :class:`PlanarArm`).
        ParameterError: A geometric or motor argument has the wrong shape.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> cell = qp.CooperativeCell.default()  # DESIGN section 3: the shipped URDFs
        >>> x_o = np.array([0.0, 1.65, 0.0])  # object pose (x, y, phi) [m, m, rad]
        >>> q = cell.ik(x_o)  # both arms, closed form, fixed elbow branches [rad]
        >>> q.round(3).tolist(), bool(cell.closure_residual(q, x_o) < 1e-12)
        ([2.489, -2.236, -0.252, 0.653, 2.236, 0.252], True)
        >>> tau = cell.holding_torques(x_o, q)  # hold it still, no squeeze [N m]
        >>> xdd_o, F = cell.forward_dynamics(x_o, np.zeros(3), tau, q=q)
        >>> bool(np.allclose(xdd_o, 0.0)), bool(np.allclose(cell.internal_force(x_o, F), 0.0))
        (True, True)
    """

    #: Task axes of the cell (x, y, phi) (:class:`~qbss_pin.model.cell_protocol.CellModel`).
    n_task = 3
    #: Joints of both arms, and of each arm.
    nq = 6
    arm_sizes = (3, 3)

    def __init__(
        self,
        arm_urdfs: tuple[str | Path, str | Path],
        base_poses: tuple[Pose2, Pose2],
        rigid_object: RigidObject,
        grasp_offsets: tuple[ArrayLike, ArrayLike] = ((-0.25, 0.0), (0.25, 0.0)),
        grasp_angles: tuple[float, float] = (0.0, math.pi),
        elbows: tuple[int, int] = (-1, 1),
        motors: DCMotor | Sequence[DCMotor] | None = None,
        ee_frames: tuple[str, str] = ("end_effector", "end_effector"),
        gravity: float = 9.81,
    ) -> None:
        if len(arm_urdfs) != 2 or len(base_poses) != 2:
            raise ParameterError("a cell needs exactly two arm URDFs and two base poses")
        _check_gravity(gravity)
        arms = tuple(
            PlanarArm(path, pose, ee_frame=frame, elbow=elbow, gravity=gravity)
            for path, pose, frame, elbow in zip(
                arm_urdfs, base_poses, ee_frames, elbows, strict=True
            )
        )
        self._assemble(arms, rigid_object, grasp_offsets, grasp_angles, motors, gravity)

    def _assemble(
        self,
        arms: Sequence[PlanarArm],
        rigid_object: RigidObject,
        grasp_offsets: tuple[ArrayLike, ArrayLike],
        grasp_angles: tuple[float, float],
        motors: DCMotor | Sequence[DCMotor] | None,
        gravity: float,
    ) -> None:
        """Build the cell from its two arms (both constructors end here)."""
        if len(arms) != 2 or not all(isinstance(a, PlanarArm) for a in arms):
            raise ParameterError("a cell needs exactly two arms (PlanarArm or SubchainArm)")
        self.arms: tuple[PlanarArm, PlanarArm] = (arms[0], arms[1])
        self.rigid_object = rigid_object
        self.gravity = float(gravity)
        offsets = np.array([np.asarray(r, dtype=float) for r in grasp_offsets])
        if offsets.shape != (2, 2) or not np.all(np.isfinite(offsets)):
            raise ParameterError(
                f"grasp_offsets must be two finite points (x, y) in the object frame [m], "
                f"got {grasp_offsets!r}"
            )
        self.grasp_offsets: Array = offsets
        self.grasp_angles = (float(grasp_angles[0]), float(grasp_angles[1]))
        self._grasp_angle_array = np.array(self.grasp_angles)
        self.motors = _expand_motors(motors)
        if self.motors is None:
            self.reflected_inertia: Array = np.zeros(6)
            self.reflected_damping: Array = np.zeros(6)
        else:
            self.reflected_inertia = np.array([m.reflected_inertia for m in self.motors])
            self.reflected_damping = np.array([m.reflected_damping for m in self.motors])
        self.model, self.ee_frame_ids = _append_arms(self.arms, self.gravity)
        self.data = self.model.createData()
        self._ik_table = np.array(
            [
                arm.ik_parameters(self.grasp_offsets[i], self.grasp_angles[i])
                for i, arm in enumerate(self.arms)
            ]
        )
        self.M_o: Array = rigid_object.mass_matrix()
        self.G_o: Array = rigid_object.gravity_vector(self.gravity)
        self._zeros6 = np.zeros(6)
        # every arm joint revolute about +-z: the end effectors' drifts in closed form
        # (kernels.planar_chain_bias_into) instead of three Pinocchio calls
        q0 = pin.neutral(self.model)
        _joint_jacobians(self.model, self.data, q0)
        #: Whether the arms' joints are all revolute about the world z axis (the hot path's
        #: closed-form end-effector drift, :func:`~qbss_pin.model.kernels.planar_chain_bias_into`).
        self.planar_z_chain: bool = is_planar_z_chain(
            *(_frame_jacobian(self.model, self.data, f, _LWA) for f in self.ee_frame_ids)
        )
        # scratch of the public calls whose buffers do not escape (forward and object-space
        # dynamics): the velocity block and the state it is computed at
        self._scratch_velocity = velocity_buffers()
        self._scratch_state = np.zeros(6)
        # constants of the compiled acceleration kernel: M_o (9), G_o (3), J_r (6), B_r (6)
        self._constants = np.concatenate(
            [self.M_o.ravel(), self.G_o, self.reflected_inertia, self.reflected_damping]
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arms(
        cls,
        arms: Sequence[PlanarArm],
        rigid_object: RigidObject,
        grasp_offsets: tuple[ArrayLike, ArrayLike] = ((-0.25, 0.0), (0.25, 0.0)),
        grasp_angles: tuple[float, float] = (0.0, math.pi),
        motors: DCMotor | Sequence[DCMotor] | None = None,
        gravity: float = 9.81,
    ) -> CooperativeCell:
        """A cell of two arms already built: planar URDF arms or robot sub-chains.

        Args:
            arms: Arm 1 (left) and arm 2 (right): :class:`PlanarArm` or
                :class:`~qbss_pin.model.subchain_arm.SubchainArm`, built with the same
                ``gravity``.
            rigid_object: The carried object.
            grasp_offsets: Grasp point of each arm in the object frame, ``r_i`` (2,) [m].
            grasp_angles: End-effector orientation relative to the object, ``psi_i`` [rad].
            motors: As for the constructor.
            gravity: Magnitude of gravity along world ``-y`` [m/s^2].

        Raises:
            ParameterError: Not two arms, or a geometric or motor argument is invalid.
        """
        _check_gravity(gravity)
        cell = cls.__new__(cls)
        cell._assemble(tuple(arms), rigid_object, grasp_offsets, grasp_angles, motors, gravity)
        return cell

    @classmethod
    def default(cls, motors: bool = True) -> CooperativeCell:
        """The default cell of DESIGN section 3 (shipped URDFs, bases at (-0.7, 0.5), (0.7, 0.5)).

        Args:
            motors: Include the six default :class:`DCMotor` (reflected inertia and damping).
        """
        return cls(
            arm_urdfs=(urdf_path("arm_left"), urdf_path("arm_right")),
            base_poses=((-0.7, 0.5, 0.0), (0.7, 0.5, 0.0)),
            rigid_object=RigidObject.box(1.0, (0.5, 0.1, 0.05)),
            grasp_offsets=((-0.25, 0.0), (0.25, 0.0)),
            grasp_angles=(0.0, math.pi),
            elbows=(-1, 1),
            motors=DCMotor() if motors else None,
        )

    # ------------------------------------------------------------------ kinematics
    def grasp_poses(self, x_o: ArrayLike) -> Array:
        """Poses the two end effectors must have for object pose ``x_o``.

        Returns:
            (2, 3) array of ``(x, y, phi)`` [m, m, rad], row ``i`` for arm ``i + 1``.
        """
        x, y, phi = _pose(x_o)
        rho = self._rho(phi)
        return np.array(
            [
                [x + rho[0, 0], y + rho[0, 1], phi + self.grasp_angles[0]],
                [x + rho[1, 0], y + rho[1, 1], phi + self.grasp_angles[1]],
            ]
        )

    def ik(self, x_o: ArrayLike) -> Array:
        """Closed-chain inverse kinematics: joint angles ``q`` (6,) [rad] holding ``x_o``.

        Each arm is solved in closed form on its elbow branch; the loop-closure residual of
        the result is at rounding level (below 1e-12 m).

        Raises:
            UnreachablePoseError: An arm cannot reach its grasp pose (the error names the arm
                and by how much the pose is out of reach).
        """
        x = _pose(x_o)
        q, cos_beta = closed_chain_ik(x, self._ik_table)
        if abs(cos_beta[0]) > 1.0 or abs(cos_beta[1]) > 1.0:
            poses = self.grasp_poses(x)
            for i, arm in enumerate(self.arms):  # the reference solver raises the error
                arm.ik(tuple(poses[i]), arm_label=i + 1)
        return q

    def ik_rows(self, poses: ArrayLike) -> tuple[Array, int]:
        """:meth:`ik` of many object poses, up to the first one out of reach.

        Args:
            poses: Object poses (n, 3) [m, m, rad].

        Returns:
            ``(q, reached)``: joint angles (n, 6) [rad], valid in the first ``reached`` rows;
            ``reached < n`` is the first pose an arm cannot reach (:meth:`ik` of that pose
            raises the error that says which arm and by how much).
        """
        x = np.ascontiguousarray(poses, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ParameterError(f"object poses must have shape (n, 3), got {x.shape}")
        q = np.zeros((len(x), 6))
        reached = closed_chain_ik_rows(x, self._ik_table, q, np.empty((len(x), 2)))
        return q, int(reached)

    def end_effector_poses(self, q: ArrayLike) -> Array:
        """Forward kinematics of both arms: (2, 3) end-effector poses [m, m, rad]."""
        q = np.asarray(q, dtype=float)
        pin.framesForwardKinematics(self.model, self.data, q)
        out = np.empty((2, 3))
        for i, fid in enumerate(self.ee_frame_ids):
            oMf = self.data.oMf[fid]
            out[i] = planar.pose_of_se3(oMf.rotation, oMf.translation)
        return out

    def object_pose(self, q: ArrayLike) -> Array:
        """Object pose ``x_o`` (3,) [m, m, rad] from the joint angles, through arm 1.

        This is what a controller measures with joint encoders; use
        :meth:`closure_residual` to see how well arm 2 agrees.
        """
        ee = self.end_effector_poses(q)[0]
        phi = planar.wrap_angle(ee[2] - self.grasp_angles[0])
        rho = planar.rotation(phi) @ self.grasp_offsets[0]
        return np.array([ee[0] - rho[0], ee[1] - rho[1], phi])

    def closure_residual(self, q: ArrayLike, x_o: ArrayLike) -> float:
        """Largest loop-closure error between the end effectors and the grasp poses.

        Returns:
            ``max_i max(|p_ei - p_gi|, |wrap(phi_ei - phi_gi)|)`` in [m] and [rad].
        """
        model, data = self.model, self.data
        pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
        f1, f2 = self.ee_frame_ids
        distance, angle1, angle2 = closure_errors(
            data.oMf[f1].homogeneous,
            data.oMf[f2].homogeneous,
            np.asarray(x_o, dtype=float),
            self.grasp_offsets,
            self._grasp_angle_array,
        )
        wrap = planar.wrap_angle
        return max(distance, abs(wrap(angle1)), abs(wrap(angle2)))

    def jacobian_ee_in_world(self, q: ArrayLike) -> Array:
        """``J_e(q)``: 6x6 block-diagonal planar end-effector Jacobians (world-aligned).

        Block ``i`` maps ``qd_i`` [rad/s] to the end-effector twist ``(xdot, ydot, omega)``.
        """
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, q)
        return _block_diag(self._arm_jacobians())

    def jacobian_ee_dot_times_qd(self, q: ArrayLike, qd: ArrayLike) -> Array:
        """``Jdot_e(q, qd) qd`` (6,): end-effector accelerations at ``qdd = 0`` [m/s^2, rad/s^2].

        The classical (point) acceleration of each end-effector origin and its angular
        acceleration, world-aligned.
        """
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        pin.forwardKinematics(self.model, self.data, q, qd, self._zeros6)
        return self._ee_bias_accelerations().reshape(6)

    def jacobian_ee_time_variation(self, q: ArrayLike, qd: ArrayLike) -> Array:
        """``Jdot_e(q, qd)``: 6x6 block-diagonal time derivative of :meth:`jacobian_ee_in_world`."""
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, qd)
        blocks = [
            pin.getFrameJacobianTimeVariation(self.model, self.data, fid, _LWA)[_ROWS][
                :, 3 * i : 3 * i + 3
            ]
            for i, fid in enumerate(self.ee_frame_ids)
        ]
        return _block_diag(np.stack(blocks))

    def grasp_matrix(self, x_o: ArrayLike) -> Array:
        """``J_o(x_o)`` (6x3): maps the object twist to the two end-effector twists."""
        return self._grasp_blocks(_pose(x_o)[2]).reshape(6, 3)

    def grasp_jacobian(self, x_o: ArrayLike) -> Array:
        """``J_o(x_o)`` (6x3), as :meth:`grasp_matrix` (the name shared with the spatial cell)."""
        return self.grasp_matrix(x_o)

    def pose_error(self, x_o: ArrayLike, x_d: ArrayLike) -> Array:
        """The laws' tracking error ``e = x_o - x_d`` (3,) [m, m, rad] (unwrapped, as (11))."""
        return _pose(x_o) - _pose(x_d)

    def twist_error(self, xd_o: ArrayLike, xd_d: ArrayLike) -> Array:
        """The laws' error rate ``e_dot = xd_o - xd_d`` (3,) [m/s, m/s, rad/s]."""
        return _pose(xd_o) - _pose(xd_d)

    def grasp_matrix_dot_times_xd(self, x_o: ArrayLike, xd_o: ArrayLike) -> Array:
        """``Jdot_o xd_o`` (6,): centripetal accelerations of the grasp points [m/s^2, rad/s^2]."""
        phi = _pose(x_o)[2]
        omega = float(np.asarray(xd_o, dtype=float)[2])
        rho = self._rho(phi)
        out = np.zeros((2, 3))
        out[:, :2] = -(omega * omega) * rho
        return out.reshape(6)

    def grasp_matrix_transpose_pinv(self, x_o: ArrayLike) -> Array:
        """``pinv(J_o^T) = J_o (J_o^T J_o)^-1`` (6x3), the load-sharing map of (17)."""
        J_o = self.grasp_matrix(x_o)
        return J_o @ np.linalg.inv(J_o.T @ J_o)

    def grasp_matrix_pinv(self, x_o: ArrayLike) -> Array:
        """:meth:`grasp_matrix_transpose_pinv` under the name the spatial cell shares (6x3)."""
        return self.grasp_matrix_transpose_pinv(x_o)

    def internal_force_projector(self, x_o: ArrayLike) -> Array:
        """``I_6 - pinv(J_o^T) J_o^T`` (6x6): projects a grasp wrench onto its internal part."""
        J_o = self.grasp_matrix(x_o)
        return np.eye(6) - J_o @ np.linalg.solve(J_o.T @ J_o, J_o.T)

    def internal_wrench_projector(self, x_o: ArrayLike) -> Array:
        """:meth:`internal_force_projector` under the name the spatial cell shares (6x6)."""
        return self.internal_force_projector(x_o)

    def internal_force(self, x_o: ArrayLike, F: ArrayLike) -> Array:
        """Internal force ``F_I = (I_6 - pinv(J_o^T) J_o^T) F`` (6,) [N, N, N m]."""
        return self.internal_force_projector(x_o) @ np.asarray(F, dtype=float)

    def internal_wrench(self, x_o: ArrayLike, F: ArrayLike) -> Array:
        """:meth:`internal_force` under the name the spatial cell shares (6,) [N, N, N m]."""
        return self.internal_force(x_o, F)

    def joint_velocities(
        self, x_o: ArrayLike, xd_o: ArrayLike, q: ArrayLike | None = None
    ) -> Array:
        """Joint rates ``qd = J_e^-1 J_o xd_o`` (6,) [rad/s] that keep the grasps closed."""
        q = self.ik(x_o) if q is None else np.asarray(q, dtype=float)
        return self._kinematics(q, _pose(x_o)[2], np.asarray(xd_o, dtype=float)).qd

    # ------------------------------------------------------------------ dynamics
    def object_space_dynamics(
        self, x_o: ArrayLike, xd_o: ArrayLike, q: ArrayLike | None = None
    ) -> ObjectSpaceDynamics:
        """The object-space model ``(M_c, C_c, G_c)`` at ``(x_o, xd_o)``.

        With motors, ``M_c`` includes the reflected rotor inertia and ``C_c`` the reflected
        rotor damping (so ``Mdot_c - 2 C_c`` is skew-symmetric only without damping).

        Args:
            x_o: Object pose (3,) [m, m, rad].
            xd_o: Object twist (3,) [m/s, m/s, rad/s].
            q: Joint angles (6,) consistent with ``x_o``; solved by :meth:`ik` if omitted.
        """
        xd = np.asarray(xd_o, dtype=float)
        x = _pose(x_o)
        q = self.ik(x) if q is None else np.asarray(q, dtype=float)
        model, data = self.model, self.data
        f1, f2 = self.ee_frame_ids
        velocity, state = self._scratch_velocity, self._scratch_state
        state[2], state[3:6] = x[2], xd
        _joint_jacobians(model, data, q)
        singular = closed_chain_velocity_block(
            _frame_jacobian(model, data, f1, _LWA),
            _frame_jacobian(model, data, f2, _LWA),
            state, self.grasp_offsets, velocity.block,
        )  # fmt: skip
        if singular:
            _raise_singular(velocity.J, singular, q)
        qd = velocity.qd
        M = _crba(model, data, q)
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        G = pin.computeGeneralizedGravity(model, data, q)
        pin.computeJointJacobiansTimeVariation(model, data, q, qd)
        Jdot1 = pin.getFrameJacobianTimeVariation(model, data, f1, _LWA)
        Jdot2 = pin.getFrameJacobianTimeVariation(model, data, f2, _LWA)
        M_c, C_c, G_c = object_space_terms(
            velocity.J_inv, velocity.A, M, C, G, Jdot1, Jdot2, velocity.rho, float(xd[2]),
            self._constants,
        )  # fmt: skip
        return ObjectSpaceDynamics(M_c, C_c, G_c)

    def forward_dynamics(
        self,
        x_o: ArrayLike,
        xd_o: ArrayLike,
        tau: ArrayLike,
        tau_d: ArrayLike | None = None,
        q: ArrayLike | None = None,
    ) -> tuple[Array, Array]:
        """Closed-chain forward dynamics under six joint torques.

        Args:
            x_o: Object pose (3,) [m, m, rad].
            xd_o: Object twist (3,) [m/s, m/s, rad/s].
            tau: Joint torques delivered by the actuators (6,) [N m] (with motors, the motor
                torque ``K_m I / r``; the reflected rotor inertia and damping are included).
            tau_d: Joint disturbance torques (6,) [N m], entering as
                ``M qdd + C qd + G + tau_d = tau - J^T F``; zero if omitted.
            q: Joint angles (6,) consistent with ``x_o`` (the plant carries them); solved by
                :meth:`ik` if omitted.

        Returns:
            ``(xdd_o, F)``: object acceleration (3,) [m/s^2, m/s^2, rad/s^2] and the grasp
            wrenches the end effectors apply on the object (6,) [N, N, N m].

        Raises:
            SingularConfigurationError: An arm Jacobian is singular at ``q``.
        """
        x = _pose(x_o)
        q = self.ik(x) if q is None else np.asarray(q, dtype=float)
        tau = np.asarray(tau, dtype=float)
        if tau_d is not None:
            tau = tau - np.asarray(tau_d, dtype=float)
        xd = np.asarray(xd_o, dtype=float)
        velocity, state = self._scratch_velocity, self._scratch_state  # nothing escapes
        state[0:3], state[3:6] = x, xd
        return self._accelerate(q, state, velocity, tau)

    def closed_chain_dynamics(
        self, x_o: Array, xd_o: Array, tau_net: Array, q: Array
    ) -> ChainDynamics:
        """Hot-path form of :meth:`forward_dynamics` (no argument checks).

        Args:
            x_o: Object pose (3,) [m, m, rad], float64.
            xd_o: Object twist (3,) [m/s, m/s, rad/s], float64.
            tau_net: Actuator torques minus disturbance torques (6,) [N m], float64.
            q: Joint angles (6,) consistent with ``x_o`` [rad], float64.

        Returns:
            Object acceleration, grasp wrenches on the object, joint rates and grasp points.
        """
        velocity = velocity_buffers()  # fresh: the result keeps qd, rho and J
        xdd, F = self._accelerate(q, np.concatenate((x_o, xd_o)), velocity, tau_net)
        return ChainDynamics(xdd, F, velocity.qd, velocity.rho, velocity.J)

    def _accelerate(
        self, q: Array, state: Array, velocity: VelocityBuffers, tau_net: Array
    ) -> tuple[Array, Array]:
        """Object acceleration and grasp wrenches at the plant state (internal).

        Args:
            q: Joint angles (6,) [rad], float64.
            state: Starts with the object pose and twist (the plant state ``y``), float64.
            velocity: Buffers that receive the velocity-level terms.
            tau_net: Actuator torques minus disturbance torques (6,) [N m], float64.

        Returns:
            ``(xdd_o, F)`` (3,) [m/s^2, m/s^2, rad/s^2] and (6,) [N, N, N m].
        """
        M, h, bias1, bias2 = self._chain_terms(q, state, velocity)
        return closed_chain_acceleration(
            velocity.J_inv, velocity.A, velocity.qd, M, h, bias1, bias2, velocity.rho,
            float(state[5]), tau_net, self._constants,
        )  # fmt: skip

    def chain_terms(
        self,
        q: Array,
        phi: float,
        xd_o: Array,
        out: VelocityBuffers | None = None,
    ) -> tuple[Array, ...]:
        """The nine Pinocchio calls of the closed-chain dynamics at ``(q, xd_o)``.

        The simulation's hot path calls :meth:`_chain_terms` with the plant state instead.

        Args:
            q: Joint angles (6,) [rad], float64.
            phi: Object orientation [rad].
            xd_o: Object twist (3,) [m/s, m/s, rad/s], float64.
            out: :class:`~qbss_pin.model.kernels.VelocityBuffers` to write the
                velocity-level terms into (scratch buffers of a caller that does not let
                them escape); fresh ones if omitted.

        Returns:
            ``(J, J_inv, A, qd, rho, M, h, bias1, bias2)``: planar Jacobian blocks and their
            inverses (2, 3, 3), ``A = J_e^-1 J_o`` blocks (2, 3, 3), joint rates (6,), grasp
            points (2, 2), joint inertia (6x6, ``crba``), nonlinear effects ``C qd + G`` (6,),
            and the end effectors' classical accelerations at ``qdd = 0`` (6,) each.

        Raises:
            SingularConfigurationError: An arm Jacobian is singular at ``q``.
        """
        velocity = velocity_buffers() if out is None else out
        state = np.array([0.0, 0.0, phi, xd_o[0], xd_o[1], xd_o[2]])
        M, h, bias1, bias2 = self._chain_terms(q, state, velocity)
        return (velocity.J, velocity.J_inv, velocity.A, velocity.qd, velocity.rho, M, h, bias1,
                bias2)  # fmt: skip

    def _chain_terms(
        self, q: Array, state: Array, velocity: VelocityBuffers
    ) -> tuple[Array, Array, Array, Array]:
        """:meth:`chain_terms` at the plant state (the ODE hot path; internal).

        Args:
            q: Joint angles (6,) [rad], float64.
            state: Starts with the object pose and twist (the plant state ``y``), float64.
            velocity: Buffers that receive the velocity-level terms.

        Returns:
            ``(M, h, bias1, bias2)``; the velocity-level terms are in ``velocity``.
        """
        model, data = self.model, self.data
        f1, f2 = self.ee_frame_ids
        _joint_jacobians(model, data, q)
        J1, J2 = _frame_jacobian(model, data, f1, _LWA), _frame_jacobian(model, data, f2, _LWA)
        qd = velocity.qd
        if self.planar_z_chain:  # the drifts in closed form, in the same compiled call
            bias = np.empty((2, 6))
            singular = closed_chain_velocity_bias_block(
                J1, J2, state, self.grasp_offsets, velocity.block, bias
            )
            if singular:
                _raise_singular(velocity.J, singular, q)
            bias1, bias2 = bias[0], bias[1]
        else:
            singular = closed_chain_velocity_block(
                J1, J2, state, self.grasp_offsets, velocity.block
            )
            if singular:
                _raise_singular(velocity.J, singular, q)
            _forward_kinematics(model, data, q, qd, self._zeros6)
            bias1 = _classical_acceleration(model, data, f1, _LWA).vector
            bias2 = _classical_acceleration(model, data, f2, _LWA).vector
        return (
            _crba(model, data, q),
            _nonlinear_effects(model, data, q, qd),
            bias1,
            bias2,
        )  # h = C qd + G

    # ------------------------------------------------------------------ energy and statics
    def mechanical_energy(
        self, x_o: ArrayLike, xd_o: ArrayLike, q: ArrayLike | None = None
    ) -> float:
        """Kinetic plus gravitational potential energy of arms, rotors and object [J]."""
        xd = np.asarray(xd_o, dtype=float)
        M_c = self.object_space_dynamics(x_o, xd, q).M_c
        q = self.ik(x_o) if q is None else np.asarray(q, dtype=float)
        arms_potential = pin.computePotentialEnergy(self.model, self.data, q)
        object_potential = self.rigid_object.mass * self.gravity * float(np.asarray(x_o)[1])
        return float(0.5 * xd @ M_c @ xd + arms_potential + object_potential)

    def holding_torques(self, x_o: ArrayLike, q: ArrayLike | None = None) -> Array:
        """Joint torques (6,) [N m] that hold the object at rest with zero internal force.

        ``tau = G + J_e^T pinv(J_o^T) G_o``: each arm carries its own weight and its share
        ``pinv(J_o^T) G_o`` of the object's weight.
        """
        q = self.ik(x_o) if q is None else np.asarray(q, dtype=float)
        F = self.grasp_matrix_transpose_pinv(x_o) @ self.G_o
        G = pin.computeGeneralizedGravity(self.model, self.data, q)
        return G + self.jacobian_ee_in_world(q).T @ F

    def jacobian_condition_numbers(self, q: ArrayLike) -> Array:
        """2-norm condition numbers of the two planar arm Jacobians at ``q`` (2,)."""
        model, data = self.model, self.data
        f1, f2 = self.ee_frame_ids
        pin.computeJointJacobians(model, data, np.asarray(q, dtype=float))
        return frame_condition_numbers(
            pin.getFrameJacobian(model, data, f1, _LWA),
            pin.getFrameJacobian(model, data, f2, _LWA),
        )

    def jacobian_condition_number_rows(self, q: ArrayLike) -> Array:
        """:meth:`jacobian_condition_numbers` at each row of ``q`` (n, 6) [rad]: (n, 2).

        One compiled call for all rows, from the arms' planar chains (the same Jacobians
        as Pinocchio's, without a Pinocchio call per row).
        """
        rows = np.ascontiguousarray(q, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != 6:
            raise ParameterError(f"joint angles must have shape (n, 6), got {rows.shape}")
        out = np.empty((len(rows), 2))
        arm_condition_numbers_rows(rows, self._ik_table, out)
        return out

    def planar_jacobians(self, q: ArrayLike) -> Array:
        """Planar end-effector Jacobian blocks ``J_1, J_2`` (2, 3, 3) at ``q``."""
        pin.computeJointJacobians(self.model, self.data, np.asarray(q, dtype=float))
        return self._arm_jacobians()

    def task_space_voltages_from_jacobians(
        self, J: Array, phi: float, u: Array, F_Ic: Array
    ) -> Array:
        """The voltage map (17) from planar Jacobian blocks ``J`` (2, 3, 3) already computed.

        Same as :meth:`task_space_voltages` (for a controller that has ``J`` from its
        measurements): ``v = J_e^T F_Ic + J_e^T pinv(J_o^T) u`` (6,) [V].
        """
        return task_space_voltages_from_jacobians(J, float(phi), self.grasp_offsets, u, F_Ic)

    def task_space_voltages(self, q: Array, phi: float, u: Array, F_Ic: Array) -> Array:
        """The paper's voltage map (17): ``v = J_e^T(q) F_Ic + J_e^T(q) pinv(J_o^T) u``.

        Kinematics only (no dynamics): what a controller computes from its encoders.

        Args:
            q: Joint angles (6,) [rad].
            phi: Object orientation [rad] (for the grasp matrix).
            u: Task-space input (3,) of (11) or (36).
            F_Ic: Internal-force command (6,) of (18).

        Returns:
            Voltages (6,) [V].
        """
        return self.task_space_voltages_from_jacobians(self.planar_jacobians(q), phi, u, F_Ic)

    def voltage_map(self, q: ArrayLike, x_o: ArrayLike, u: ArrayLike, F_Ic: ArrayLike) -> Array:
        """The voltage map (17) at the object pose, the member shared with the spatial cell.

        :meth:`task_space_voltages` with ``phi = x_o[2]``: ``v = J_e^T F_Ic + J_e^T
        pinv(J_o^T) u`` (6,) [V].

        Args:
            q: Joint angles (6,) [rad].
            x_o: Object pose ``(x, y, phi)`` [m, m, rad] (its ``phi`` sets the grasp matrix).
            u: Task-space input (3,) of (11) or (36).
            F_Ic: Internal-force command (6,) of (18).
        """
        return self.task_space_voltages(
            np.asarray(q, dtype=float),
            float(_pose(x_o)[2]),
            np.asarray(u, dtype=float),
            np.asarray(F_Ic, dtype=float),
        )

    # ------------------------------------------------------------------ internals
    def _rho(self, phi: float) -> Array:
        """Grasp points relative to the object origin, world-aligned, (2, 2) [m]."""
        return self.grasp_offsets @ planar.rotation(phi).T

    def _grasp_blocks(self, phi: float) -> Array:
        rho = self._rho(phi)
        J_o = np.zeros((2, 3, 3))
        J_o[:, 0, 0] = J_o[:, 1, 1] = J_o[:, 2, 2] = 1.0
        J_o[:, 0, 2] = -rho[:, 1]
        J_o[:, 1, 2] = rho[:, 0]
        return J_o

    def _arm_jacobians(self) -> Array:
        """Planar Jacobian blocks (2, 3, 3) from joint Jacobians already computed in data."""
        model, data = self.model, self.data
        f1, f2 = self.ee_frame_ids
        J1 = pin.getFrameJacobian(model, data, f1, _LWA)
        J2 = pin.getFrameJacobian(model, data, f2, _LWA)
        return np.stack([J1[_ROWS, :3], J2[_ROWS, 3:]])

    def _ee_bias_accelerations(self) -> Array:
        """``Jdot_i qd_i`` (2, 3) from the velocities and accelerations already in data."""
        model, data = self.model, self.data
        out = np.empty((2, 3))
        for i, fid in enumerate(self.ee_frame_ids):
            a = pin.getFrameClassicalAcceleration(model, data, fid, _LWA)
            out[i, :2] = a.linear[:2]
            out[i, 2] = a.angular[2]
        return out

    def _kinematics(self, q: Array, phi: float, xd: Array) -> _Kinematics:
        """Planar Jacobians, ``A = J_e^-1 J_o`` and ``qd`` at ``q`` (internal)."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        f1, f2 = self.ee_frame_ids
        block, J_arm, J_inv, A, qd, rho = velocity_buffers()
        singular = closed_chain_velocity_block(
            pin.getFrameJacobian(model, data, f1, _LWA),
            pin.getFrameJacobian(model, data, f2, _LWA),
            np.array([0.0, 0.0, phi, xd[0], xd[1], xd[2]], dtype=float), self.grasp_offsets,
            block,
        )  # fmt: skip
        if singular:
            _raise_singular(J_arm, singular, q)
        return _Kinematics(J_arm, J_inv, A, qd, rho)


def _raise_singular(J_arm: Array, arm: int, q: Array) -> None:
    """Raise SingularConfigurationError for ``arm`` (1 or 2), whose Jacobian is singular."""
    cond = float(np.linalg.cond(J_arm[arm - 1]))
    raise SingularConfigurationError(
        f"arm {arm}: the end-effector Jacobian is singular at q = {np.round(q, 6)} "
        f"(condition number {cond:.3g})",
        arm=arm,
        condition_number=cond,
    )


def _pose(x_o: ArrayLike) -> Array:
    x = np.asarray(x_o, dtype=float)
    if x.shape != (3,):
        raise ParameterError(f"an object pose must have shape (3,) = (x, y, phi), got {x.shape}")
    return x


def _block_diag(blocks: Array) -> Array:
    out = np.zeros((6, 6))
    out[:3, :3] = blocks[0]
    out[3:, 3:] = blocks[1]
    return out


def _expand_motors(motors: DCMotor | Sequence[DCMotor] | None) -> tuple[DCMotor, ...] | None:
    if motors is None:
        return None
    if isinstance(motors, DCMotor):
        return (motors,) * 6
    motors = tuple(motors)
    if len(motors) != 6 or not all(isinstance(m, DCMotor) for m in motors):
        raise ParameterError(
            f"motors must be one DCMotor, six DCMotor (arm-major) or None; got {len(motors)} items"
        )
    return motors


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


def _check_gravity(gravity: float) -> None:
    if not (math.isfinite(gravity) and gravity >= 0):
        raise ParameterError(f"gravity = {gravity!r} is invalid: must be finite and >= 0")


def _append_arms(arms: Sequence[PlanarArm], gravity: float) -> tuple[pin.Model, tuple[int, int]]:
    """One Pinocchio model with both arms at their root placements; it and the EE frame ids."""
    combined = pin.Model()
    frame_ids = []
    for i, arm in enumerate(arms, start=1):
        prefixed = _prefixed(arm.model, f"arm{i}_")
        combined = pin.appendModel(combined, prefixed, 0, arm.root_placement)
        frame_ids.append(combined.getFrameId(f"arm{i}_{arm.ee_frame}"))
    combined.gravity.linear = np.array([0.0, -gravity, 0.0])
    return combined, (frame_ids[0], frame_ids[1])
