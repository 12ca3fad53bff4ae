"""The compiled fast path of a spatial cell's state evaluation (the plant's hot path).

:class:`SpatialFastPath` holds the tables the kernels of :mod:`~qbss_pin.model.spatial_kernels`
read (the arms' joint placements, axes and bodies from the cell's Pinocchio model, the grasps,
the limits, the object) and their preallocated outputs, and runs one state in one call
(:meth:`SpatialFastPath.mechanics`: warm-started IK, joint rates, Jacobians, ``Jdot_e qd``,
the arms' ``M`` and ``C qd + G``, the closed-chain dynamics), or its kinematic part alone
(:meth:`SpatialFastPath.joint_state`); :meth:`SpatialFastPath.chain_dynamics` takes ``M`` and
``C qd + G`` from Pinocchio's ``crba`` and ``nonLinearEffects`` instead (the tests compare
the two). The formulas are those of
:meth:`SpatialCell._state_dynamics <qbss_pin.model.spatial_cell.SpatialCell>`, the readable
reference that the tests hold the fast path to.

It applies to cells on all six task axes whose arms are serial chains of revolute joints
with six joints besides the self-motion joint (a UR5, a Panda with one held joint):
:func:`spatial_fast_path` gives ``None`` for any other cell, and a state it cannot take
(IK not converging from the warm start in a few Newton steps, a Jacobian near singular)
comes back with a nonzero status for the Python path, which answers or raises as before.
"""

from __future__ import annotations

import inspect

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qbss_pin.model import spatial_kernels as sk
from qbss_pin.model.grasp import ALL_AXES
from qbss_pin.model.spatial_cell import _SINGULAR_CONDITION, SpatialCell
from qbss_pin.model.spatial_ik import arm_ik

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
         "JointModelRZ": (0.0, 0.0, 1.0)}  # fmt: skip
#: The IK's parameters of the plant: :func:`~qbss_pin.model.spatial_ik.arm_ik`'s defaults.
_IK_DEFAULTS = inspect.signature(arm_ik).parameters
_IK_TOLERANCE = float(_IK_DEFAULTS["tolerance"].default)
_IK_MAX_STEP = float(_IK_DEFAULTS["max_step"].default)


def _placement_row(placement: pin.SE3) -> Array:
    """``[R row-major (9), t (3)]`` of a placement."""
    return np.concatenate([np.asarray(placement.rotation).reshape(-1), placement.translation])


class SpatialFastPath:
    """Tables and buffers of the compiled evaluation of one spatial cell (internal).

    Args:
        cell: The cell (it must qualify: :func:`spatial_fast_path`).
        twist_at: Offset of the twist in the plant state; the self-motion angles, their rates
            and the currents follow (the layout of :class:`~qbss_pin.plant.spatial_plant.
            SpatialPlant`).

    Attributes:
        q, qd: The last state's joint angles and rates (n,) [rad, rad/s] (overwritten).
        work: The joint-state block (:data:`~qbss_pin.model.spatial_kernels.JOINT_STATE_BLOCK`).
        dynamics: The dynamics block (``Vdot``, ``F``, ``F_I``, ``qdd``).
    """

    def __init__(self, cell: SpatialCell, twist_at: int) -> None:
        model = cell.model
        n = cell.nq
        self.cell = cell
        self.model, self.data = model, model.createData()
        self.chain = chain_table(model)
        self.inertias = inertia_table(model)
        self.frames = np.array(
            [_placement_row(model.frames[f].placement) for f in cell.ee_frame_ids]
        )
        self.grasps = np.array([_placement_row(g) for g in cell.grasps])
        self.limits = np.array([cell.lower, cell.upper])
        r = sum(j is not None for j in cell.self_motion_joints)
        fixed = [-1 if j is None else int(j) for j in cell.self_motion_joints]
        self.layout = np.array(
            [cell.arm_sizes[0], cell.arm_sizes[1], fixed[0], fixed[1], twist_at,
             twist_at + 6, twist_at + 6 + r, twist_at + 6 + 2 * r],
            dtype=np.int64,
        )  # fmt: skip
        parameters = np.zeros(sk.PARAMETERS)
        parameters[sk.TOL], parameters[sk.MAX_STEP] = _IK_TOLERANCE, _IK_MAX_STEP
        parameters[sk.SINGULAR_COND] = _SINGULAR_CONDITION
        parameters[sk.MASS], parameters[sk.GRAVITY] = cell.rigid_object.mass, cell.gravity
        parameters[sk.INERTIA :] = cell.rigid_object.inertia_matrix().reshape(-1)
        self.parameters = parameters
        self.reflected = np.array([cell.reflected_inertia, cell.reflected_damping])
        self.homes = np.concatenate([a.home for a in cell.arms])
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self.work = np.zeros(sk.JOINT_STATE_BLOCK)
        self.dynamics = np.zeros(sk.QDD_AT + n)
        self.M = np.zeros((n, n))
        self.nle = np.zeros(n)

    def joint_state(self, y: Array, seed: Array | None) -> int:
        """IK, joint rates, Jacobians and ``Jdot_e qd`` at state ``y`` into the buffers.

        Args:
            y: The plant state (float64, contiguous).
            seed: The IK's warm start (n,) [rad], or ``None`` (the arms' homes).

        Returns:
            0, or the kernel's status for the Python path (the buffers are then undefined).
        """
        return sk.spatial_joint_state(
            y, self.homes if seed is None else seed, self.chain, self.frames, self.grasps,
            self.limits, self.layout, self.parameters, self.q, self.qd, self.work,
        )  # fmt: skip

    def mechanics(self, y: Array, seed: Array | None, tau_net: Array) -> int:
        """:meth:`joint_state` and the dynamics in one compiled call (the plant's hot path).

        The arms' ``M`` and ``C qd + G`` come from the kernel
        (:func:`~qbss_pin.model.spatial_kernels.arm_inertia_and_bias`), not Pinocchio.

        Args:
            y: The plant state (float64, contiguous).
            seed: The IK's warm start (n,) [rad], or ``None`` (the arms' homes).
            tau_net: ``tau - tau_d`` (n,) [N m].

        Returns:
            0, or the kernels' status for the Python path.
        """
        return sk.spatial_mechanics(
            y, self.homes if seed is None else seed, tau_net, self.chain, self.frames,
            self.grasps, self.limits, self.inertias, self.reflected, self.layout,
            self.parameters, self.q, self.qd, self.work, self.dynamics,
        )  # fmt: skip

    def chain_dynamics(self, y: Array, tau_net: Array) -> int:
        """``Vdot``, ``F``, ``F_I``, ``qdd`` into :attr:`dynamics` after :meth:`joint_state`.

        Args:
            y: The same state.
            tau_net: ``tau - tau_d`` (n,) [N m].

        Returns:
            0, or the kernel's status for the Python path.
        """
        model, data = self.model, self.data
        M = pin.crba(model, data, self.q)
        nle = pin.nonLinearEffects(model, data, self.q, self.qd)
        return sk.spatial_chain_dynamics(
            M, nle, self.qd, tau_net, y, self.work, self.reflected, self.layout,
            self.parameters, self.dynamics,
        )  # fmt: skip

    def last_jacobians(self) -> tuple[Array, Array]:
        """The arms' Jacobians (6 x n_i) of the last state the kernels solved (contiguous copies).

        What :meth:`arm_jacobians` gives at :attr:`q` to rounding (the kernels' forward
        kinematics, world axes at the end-effector frames), read from :attr:`work` without
        another Pinocchio pass; valid only while the buffers hold that state.
        """
        n1, n2 = self.cell.arm_sizes
        J = self.work[sk.J_AT : sk.J_AT + 84].reshape(2, 6, 7)
        return np.ascontiguousarray(J[0, :, :n1]), np.ascontiguousarray(J[1, :, :n2])

    def arm_jacobians(self, q: Array) -> tuple[Array, Array]:
        """The arms' Jacobians (6 x n_i) at ``q`` (n,) [rad], by Pinocchio.

        The same numbers as :meth:`SpatialCell.arm_jacobians
        <qbss_pin.model.spatial_cell.SpatialCell.arm_jacobians>` (contiguous copies); the
        kernels' own, in :attr:`work`, agree to rounding.
        """
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        f1, f2 = self.cell.ee_frame_ids
        s1, s2 = self.cell.arm_slices
        return (
            pin.getFrameJacobian(model, data, f1, _LWA)[:, s1].copy(),
            pin.getFrameJacobian(model, data, f2, _LWA)[:, s2].copy(),
        )


def chain_table(model: pin.Model) -> Array:
    """The joints' rows (nq, 15) of :func:`~qbss_pin.model.spatial_kernels.chain_kinematics`.

    Row ``idx_q`` of each joint: its placement in its parent's frame (rotation row-major,
    translation [m]) and its unit axis; the model's joints must be one-degree-of-freedom
    revolute joints (RX, RY, RZ or unaligned).
    """
    chain = np.zeros((model.nq, 15))
    for j in range(1, model.njoints):
        joint = model.joints[j]
        axis = _AXES.get(joint.shortname())
        if axis is None:  # JointModelRevoluteUnaligned
            axis = tuple(np.asarray(joint.extract().axis, dtype=float))
        chain[joint.idx_q, :12] = _placement_row(model.jointPlacements[j])
        chain[joint.idx_q, 12:] = axis
    return chain


def inertia_table(model: pin.Model) -> Array:
    """The bodies' rows (nq, 14) of :func:`~qbss_pin.model.spatial_kernels.arm_inertia_and_bias`.

    Row ``idx_q`` of each joint: its body's mass [kg], centre of mass in the joint frame [m],
    rotational inertia about it (row-major) [kg m^2], and the joint's armature [kg m^2].
    """
    table = np.zeros((model.nq, 14))
    for j in range(1, model.njoints):
        joint, inertia = model.joints[j], model.inertias[j]
        row = table[joint.idx_q]
        row[0] = inertia.mass
        row[1:4] = inertia.lever
        row[4:13] = np.asarray(inertia.inertia).reshape(-1)
        row[13] = model.armature[joint.idx_v]
    return table


def spatial_fast_path(cell: SpatialCell, twist_at: int = 7) -> SpatialFastPath | None:
    """The fast path of ``cell``, or ``None`` when the kernels do not cover it.

    They cover cells on all six task axes whose arms are serial chains of one-degree-of-
    freedom revolute joints (arm-major in ``q``, the end-effector frame on the last joint)
    with six joints besides a self-motion joint.
    """
    if tuple(cell.task_axes) != ALL_AXES:
        return None
    model = cell.model
    for i, (s, fixed) in enumerate(zip(cell.arm_slices, cell.self_motion_joints, strict=True)):
        n_i = s.stop - s.start
        if n_i - (fixed is not None) != 6 or n_i > 7:
            return None
        joints = [j for j in range(1, model.njoints) if s.start <= model.joints[j].idx_q < s.stop]
        if len(joints) != n_i:
            return None
        for k, j in enumerate(joints):
            joint = model.joints[j]
            if joint.nq != 1 or joint.nv != 1 or joint.idx_q != s.start + k:
                return None
            if joint.shortname() not in (*_AXES, "JointModelRevoluteUnaligned"):
                return None
            if model.parents[j] != (0 if k == 0 else joints[k - 1]):
                return None
        if model.frames[cell.ee_frame_ids[i]].parentJoint != joints[-1]:
            return None
    return SpatialFastPath(cell, twist_at)
