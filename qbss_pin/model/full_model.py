"""The whole cooperative cell as one Pinocchio model with two weld constraints.

This is the second, independent formulation of the closed chain (DESIGN section 7). The
reduced model of :class:`~qbss_pin.model.cooperative_cell.CooperativeCell` eliminates the joint
accelerations and the grasp wrenches by hand (``A = J_e^-1 J_o``); here nothing is
eliminated. The model has 9 velocity coordinates, ``v = [qd_1; qd_2; v_o]``:

- the six revolute joints of the two arms, copied from ``cell.model``, with the motors'
  reflected rotor inertia ``J_m / r^2`` in ``model.armature`` and the reflected damping
  ``B_m / r^2`` applied as the joint torque ``-B qd``;
- the object on a ``JointModelPlanar`` attached to the universe (configuration
  ``(x, y, cos phi, sin phi)``, nq 4, nv 3), carrying a body of the object's mass and
  ``I_zz`` (``I_xx``, ``I_yy`` from the box size: they are never excited);

and two ``CONTACT_6D`` welds, one per grasp, between the end-effector frame of arm ``i``
and the object frame placed at ``SE3(Rz(psi_i), [r_i, z_i])``. Pinocchio's
``constraintDynamics`` solves ``M vdot + h = tau + J_c^T lambda``, ``J_c vdot + gamma = 0``
for the 9 accelerations and the 12 weld forces at once.

Conventions established for Pinocchio 4.1 (checked by experiment, see the tests):

- The planar joint's velocity is expressed in the object's LOCAL frame: ``v_o =
  (R(phi)^T [xdot, ydot], omega)``, and its derivative ``vdot_o = (a_x, a_y, omegadot)`` is the
  time derivative of that local vector, so the world-aligned object acceleration is
  ``[xddot, yddot] = R(phi) [a_x, a_y] + omega (-ydot, xdot)``.
- ``data.lambda_c`` holds, for each weld in order, the 6D force ``(f, m)`` that the constraint
  applies ON joint1's body (the arm) at the contact frame origin, expressed in the contact
  frame (LOCAL, i.e. the end-effector frame). The object receives the opposite wrench, so the
  package's grasp wrench is ``F_i = planar(-R_c1 lambda_i)`` (rows f_x, f_y, m_z).

Caveats (DESIGN section 8, Pinocchio 4.1):

- ``initConstraintDynamics(model, data, cmodels, cdatas)`` allocates the solver; it is called
  once in :func:`build_full_model`.
- A 6D weld of two planar bodies has three rows (f_z, m_x, m_y) whose Jacobian is zero: with
  ``ProximalSettings.mu = 0`` the KKT factorisation hits zero pivots and returns NaN. The
  proximal regularisation ``mu > 0`` (default 1e-8) makes it solvable and the proximal
  iterations remove the ``O(mu)`` bias (one iteration alone leaves a relative error of about
  ``mu / sigma_min(J M^-1 J^T)``, 1.6e-8 on the default cell; three iterations reach rounding).
- Baumgarte gains are set to zero: the state handed in is consistent (closure from
  :meth:`CooperativeCell.ik`, velocities from :meth:`CooperativeCell.joint_velocities`).
- ``constraintDynamics`` honours ``model.armature`` (it adds it to the mass matrix), but not
  ``model.damping``; the damping therefore enters through the torque.
- ``ProximalSettings.absolute_residual`` reported by ``constraintDynamics`` omits the free-motion
  term and is not the constraint residual (about 10 at converged solutions); convergence is
  declared on the relative (fixed-point) residual.
- ``RigidConstraintModel.jacobian`` returns unwritten (uninitialised) columns for joints outside
  the supports of the two welded joints; this module does not use it.

The returned :class:`FullModel` owns one ``pin.Data`` and the constraint datas: it is not safe
to share between threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ModelError, ParameterError
from qbss_pin.model.cooperative_cell import CooperativeCell

Array = NDArray[np.float64]

#: Name of the planar joint (and body frame) that carries the object.
OBJECT_JOINT_NAME = "object_planar"
OBJECT_FRAME_NAME = "object"


@dataclass(frozen=True)
class FullModel:
    """The cell as one Pinocchio model (two arms and the object) with two welds.

    Attributes:
        model: Both arms (copied from ``cell.model``, with ``armature = J_m / r^2``) and the
            object on a planar joint; ``nq = 10``, ``nv = 9``; gravity ``(0, -g, 0)``.
        data: Data of ``model``, initialised for constraint dynamics.
        constraint_models: The two ``CONTACT_6D`` welds (``LOCAL``), weld ``i`` between the
            parent joint of arm ``i``'s end-effector frame and the object joint.
        constraint_datas: Their datas.
        object_joint_id: Index of the object's planar joint in ``model``.
        object_frame_id: Index of the object's body frame (at the object's centre of mass).
        reflected_damping: ``B_m / r^2`` of the six arm joints [N m s/rad], applied as
            ``-B qd``.
        settings: The proximal settings used by :func:`constrained_forward_dynamics`; after a
            call, ``settings.iter`` and ``settings.relative_residual`` describe the solve.
    """

    model: pin.Model
    data: pin.Data
    constraint_models: pin.StdVec_RigidConstraintModel
    constraint_datas: pin.StdVec_RigidConstraintData
    object_joint_id: int
    object_frame_id: int
    reflected_damping: Array
    settings: pin.ProximalSettings

    @property
    def object_idx_q(self) -> int:
        """First index of the object's ``(x, y, cos phi, sin phi)`` in the configuration."""
        return int(self.model.joints[self.object_joint_id].idx_q)

    @property
    def object_idx_v(self) -> int:
        """First index of the object's local planar velocity in the velocity vector."""
        return int(self.model.joints[self.object_joint_id].idx_v)


def build_full_model(
    cell: CooperativeCell,
    mu: float = 1e-8,
    accuracy: float = 1e-12,
    max_iter: int = 50,
) -> FullModel:
    """Build the 9-coordinate model of ``cell`` with its two grasp welds.

    Args:
        cell: The cooperative cell (arms, object, grasps, motors).
        mu: Proximal regularisation of the constraint solver [(m/s^2)/N]; must be > 0 (see the
            module caveats).
        accuracy: Absolute and relative accuracy of the proximal iterations.
        max_iter: Maximum number of proximal iterations.

    Returns:
        The :class:`FullModel`, with ``initConstraintDynamics`` already called.

    Raises:
        ParameterError: ``mu``, ``accuracy`` or ``max_iter`` is out of range.
        ModelError: An end-effector frame is not planar (its z axis is not the world z axis).
    """
    if not (math.isfinite(mu) and mu > 0):
        raise ParameterError(f"mu = {mu!r} is out of range: must be finite and > 0")
    if not (math.isfinite(accuracy) and accuracy > 0):
        raise ParameterError(f"accuracy = {accuracy!r} is out of range: must be finite and > 0")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise ParameterError(f"max_iter = {max_iter!r} is out of range: must be an integer >= 1")

    model = cell.model.copy()
    n_arm_v = cell.model.nv
    obj = cell.rigid_object
    joint_id = model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), OBJECT_JOINT_NAME)
    a, b, c = obj.size
    inertia = np.diag(
        [obj.mass * (b * b + c * c) / 12.0, obj.mass * (a * a + c * c) / 12.0, obj.inertia]
    )
    model.appendBodyToJoint(
        joint_id, pin.Inertia(obj.mass, np.zeros(3), inertia), pin.SE3.Identity()
    )
    joint_frame = model.addJointFrame(joint_id, 0)
    frame_id = model.addBodyFrame(OBJECT_FRAME_NAME, joint_id, pin.SE3.Identity(), joint_frame)
    model.gravity.linear = np.array([0.0, -cell.gravity, 0.0])
    armature = np.array(model.armature, dtype=float)
    armature[:n_arm_v] = cell.reflected_inertia
    model.armature = armature
    data = model.createData()

    # The end-effector frames' height above the plane (constant for planar arms).
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    constraint_models = pin.StdVec_RigidConstraintModel()
    zero_gains = pin.BaumgarteCorrectorParameters(0.0, 0.0)
    for i, fid in enumerate(cell.ee_frame_ids):
        frame = model.frames[fid]
        oMf = data.oMf[fid]
        if abs(oMf.rotation[2, 2] - 1.0) > 1e-12:
            raise ModelError(
                f"arm {i + 1}: end-effector frame {frame.name!r} is not planar "
                f"(its z axis is {oMf.rotation[:, 2]}, expected the world z axis)"
            )
        r = cell.grasp_offsets[i]
        on_object = pin.SE3(
            pin.utils.rotate("z", cell.grasp_angles[i]),
            np.array([r[0], r[1], oMf.translation[2]]),
        )
        weld = pin.RigidConstraintModel(
            pin.ContactType.CONTACT_6D,
            model,
            frame.parentJoint,
            frame.placement,
            joint_id,
            on_object,
            pin.ReferenceFrame.LOCAL,
        )
        weld.name = f"grasp_{i + 1}"
        weld.setBaumgarteCorrectorParameters(zero_gains)
        constraint_models.append(weld)
    constraint_datas = pin.StdVec_RigidConstraintData()
    for weld in constraint_models:
        constraint_datas.append(weld.createData())
    pin.initConstraintDynamics(model, data, constraint_models, constraint_datas)
    return FullModel(
        model=model,
        data=data,
        constraint_models=constraint_models,
        constraint_datas=constraint_datas,
        object_joint_id=int(joint_id),
        object_frame_id=int(frame_id),
        reflected_damping=np.array(cell.reflected_damping, dtype=float),
        settings=pin.ProximalSettings(accuracy, mu, max_iter),
    )


def full_configuration(
    cell: CooperativeCell, x_o: ArrayLike, q: ArrayLike | None = None
) -> tuple[Array, Array]:
    """Pack the object pose and the joint angles into the full configuration.

    Args:
        cell: The cooperative cell.
        x_o: Object pose ``(x, y, phi)`` (3,) [m, m, rad].
        q: Joint angles (6,) [rad] consistent with ``x_o``; solved by :meth:`CooperativeCell.ik`
            if omitted.

    Returns:
        ``(q_full, q)``: the configuration of :attr:`FullModel.model` (10,)
        ``[q_1; q_2; x; y; cos phi; sin phi]`` and the joint angles used (6,) [rad].
    """
    x = _pose(x_o)
    q = cell.ik(x) if q is None else np.asarray(q, dtype=float)
    if q.shape != (6,):
        raise ParameterError(f"q must have shape (6,), got {q.shape}")
    q_full = np.concatenate([q, [x[0], x[1], math.cos(x[2]), math.sin(x[2])]])
    return q_full, q


def full_velocity(x_o: ArrayLike, xd_o: ArrayLike, qd: ArrayLike) -> Array:
    """Pack the object twist and the joint rates into the full velocity (9,).

    The planar joint's velocity is local: ``v_o = (R(phi)^T [xdot, ydot], omega)``, which is why
    the object pose is needed.

    Args:
        x_o: Object pose ``(x, y, phi)`` (3,) [m, m, rad].
        xd_o: World-aligned object twist ``(xdot, ydot, omega)`` (3,) [m/s, m/s, rad/s].
        qd: Joint rates (6,) [rad/s].

    Returns:
        ``[qd_1; qd_2; v_o]`` (9,) [rad/s, m/s, rad/s].
    """
    phi = _pose(x_o)[2]
    xd = np.asarray(xd_o, dtype=float)
    qd = np.asarray(qd, dtype=float)
    if xd.shape != (3,) or qd.shape != (6,):
        raise ParameterError(
            f"xd_o must have shape (3,) and qd shape (6,), got {xd.shape} and {qd.shape}"
        )
    c, s = math.cos(phi), math.sin(phi)
    local = [c * xd[0] + s * xd[1], -s * xd[0] + c * xd[1], xd[2]]
    return np.concatenate([qd, local])


def object_state(full: FullModel, q_full: ArrayLike, v_full: ArrayLike) -> tuple[Array, Array]:
    """Object pose and world-aligned twist from a full configuration and velocity.

    Returns:
        ``(x_o, xd_o)``: ``(x, y, phi)`` [m, m, rad] and ``(xdot, ydot, omega)``
        [m/s, m/s, rad/s].
    """
    q_full = np.asarray(q_full, dtype=float)
    v_full = np.asarray(v_full, dtype=float)
    iq, iv = full.object_idx_q, full.object_idx_v
    x, y, c, s = q_full[iq : iq + 4]
    phi = math.atan2(s, c)
    vx, vy, omega = v_full[iv : iv + 3]
    c, s = math.cos(phi), math.sin(phi)
    return np.array([x, y, phi]), np.array([c * vx - s * vy, s * vx + c * vy, omega])


def constraint_residuals(full: FullModel, q_full: ArrayLike) -> Array:
    """Placement error of each weld at ``q_full`` (2,).

    Returns:
        ``|log6(oMc1^-1 oMc2)|`` of each weld, the norm of the 6D twist (m and rad mixed)
        that carries the end-effector frame onto its grasp frame on the object.
    """
    model, data = full.model, full.data
    pin.forwardKinematics(model, data, np.asarray(q_full, dtype=float))
    out = np.empty(len(full.constraint_models))
    for k, weld in enumerate(full.constraint_models):
        oMc1 = data.oMi[weld.joint1_id] * weld.joint1_placement
        oMc2 = data.oMi[weld.joint2_id] * weld.joint2_placement
        out[k] = np.linalg.norm(pin.log6(oMc1.actInv(oMc2)).vector)
    return out


def constrained_forward_dynamics(
    full: FullModel,
    cell: CooperativeCell,
    x_o: ArrayLike,
    xd_o: ArrayLike,
    tau: ArrayLike,
    tau_d: ArrayLike | None = None,
    q: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """Closed-chain forward dynamics through ``pin.constraintDynamics`` on the full model.

    Same interface and result as :meth:`CooperativeCell.forward_dynamics`, computed without
    the reduced object-space elimination.

    Args:
        full: The model built by :func:`build_full_model` from ``cell``.
        cell: The cooperative cell (inverse kinematics and joint rates of the state).
        x_o: Object pose (3,) [m, m, rad].
        xd_o: World-aligned object twist (3,) [m/s, m/s, rad/s].
        tau: Joint torques delivered by the actuators (6,) [N m].
        tau_d: Joint disturbance torques (6,) [N m], entering as ``tau - tau_d``; zero if
            omitted.
        q: Joint angles (6,) consistent with ``x_o``; solved by :meth:`CooperativeCell.ik` if
            omitted.

    Returns:
        ``(xdd_o, F)``: world-aligned object acceleration (3,) [m/s^2, m/s^2, rad/s^2] and the
        grasp wrenches ``(f_x, f_y, m_z)`` the end effectors apply ON the object at the grasp
        points, world-aligned (6,) [N, N, N m].
    """
    x = _pose(x_o)
    xd = np.asarray(xd_o, dtype=float)
    q_full, q = full_configuration(cell, x, q)
    qd = cell.joint_velocities(x, xd, q)
    v_full = full_velocity(x, xd, qd)
    tau_arm = np.asarray(tau, dtype=float) - full.reflected_damping * qd
    if tau_d is not None:
        tau_arm = tau_arm - np.asarray(tau_d, dtype=float)
    tau_full = np.zeros(full.model.nv)
    tau_full[: tau_arm.size] = tau_arm
    model, data = full.model, full.data
    ddq = pin.constraintDynamics(
        model,
        data,
        q_full,
        v_full,
        tau_full,
        full.constraint_models,
        full.constraint_datas,
        full.settings,
    )
    iv = full.object_idx_v
    ax, ay, omega_dot = ddq[iv : iv + 3]
    c, s = math.cos(x[2]), math.sin(x[2])
    omega = xd[2]
    xdd = np.array([c * ax - s * ay - omega * xd[1], s * ax + c * ay + omega * xd[0], omega_dot])
    lam = np.asarray(data.lambda_c, dtype=float).reshape(-1, 6)
    F = np.empty(6)
    for i, cdata in enumerate(full.constraint_datas):
        R = cdata.oMc1.rotation
        force = -(R @ lam[i, :3])
        moment = -(R @ lam[i, 3:])
        F[3 * i : 3 * i + 3] = (force[0], force[1], moment[2])
    return xdd, F


def _pose(x_o: ArrayLike) -> Array:
    x = np.asarray(x_o, dtype=float)
    if x.shape != (3,):
        raise ParameterError(f"an object pose must have shape (3,) = (x, y, phi), got {x.shape}")
    return x
