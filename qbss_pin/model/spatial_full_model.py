"""The spatial cell as one Pinocchio model with two weld constraints (the second formulation).

The sibling of :mod:`~qbss_pin.model.full_model` for
:class:`~qbss_pin.model.spatial_cell.SpatialCell`: nothing is eliminated by hand. The model
holds both arms (copied from ``cell.model``, the motors' reflected inertia in
``model.armature``, their damping applied as the torque ``-B qd``)
and the object on a ``JointModelFreeFlyer`` with its mass and full inertia at the joint origin;
two ``CONTACT_6D`` welds (``LOCAL``) join the parent joint of each end-effector frame, at that
frame, to the object joint at the grasp offset. ``pinocchio.constraintDynamics`` then solves
``M vdot + h = tau + J_c^T lambda``, ``J_c vdot + gamma = 0`` for all accelerations and the 12
weld forces.

Conventions of Pinocchio 4.1 used here (checked by the tests that compare the two formulations):

- The free-flyer's configuration is ``(p, quaternion (x, y, z, w))``, its velocity is LOCAL
  ``(R^T v, R^T w)`` and its acceleration the derivative of that local vector, so the world
  twist's derivative is ``a = R a_local + w x v``, ``wdot = R wdot_local``.
- ``data.lambda_c`` holds, weld by weld, the wrench ``(f, m)`` the constraint applies ON joint1's
  body (the arm) at the contact frame, in the contact frame's axes: the grasp wrench on the
  object is ``F_i = -(R_c1 f, R_c1 m)``.
- The proximal solver needs ``mu > 0`` when a weld has rows without Jacobian (planar arms);
  Baumgarte gains are zero (the state handed in is consistent).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.model.spatial_arm import se3_placement
from qbss_pin.model.spatial_cell import SpatialCell, SpatialChainDynamics

Array = NDArray[np.float64]

#: Name of the free-flyer joint that carries the object.
OBJECT_JOINT_NAME = "object_free_flyer"


class WeldedSpatialModel:
    """Both arms and the object on a free-flyer, welded at the grasps (``constraintDynamics``).

    Args:
        cell: The spatial cell on all six task axes.
        mu: Proximal regularisation of the constraint solver, > 0.
        accuracy: Absolute and relative accuracy of the proximal iterations.
        max_iter: Iteration limit of the proximal iterations.

    Attributes:
        model: Arms and object (``nv = n + 6``), gravity ``(0, 0, -g)``.
        data: Its data, initialised for constraint dynamics (not thread-safe).
        object_joint_id: The free-flyer joint's index.

    Raises:
        ParameterError: The cell is restricted to fewer than six task axes, or a solver
            setting is out of range.

    Examples:
        >>> import numpy as np, pinocchio as pin
        >>> from qbss_pin.model.spatial_arm import SpatialArm
        >>> from qbss_pin.model.spatial_cell import SpatialCell
        >>> from qbss_pin.model.spatial_full_model import WeldedSpatialModel
        >>> from qbss_pin.model.spatial_object import SpatialObject
        >>> Rz = pin.utils.rotate("z", np.pi)
        >>> arms = (SpatialArm("ur5", np.array([0.0, -0.45, 0.0])),
        ...         SpatialArm("ur5", pin.SE3(Rz, np.array([0.0, 0.45, 0.0]))))
        >>> home = [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]  # [rad]
        >>> tcp = [arm.end_effector_placement(home) for arm in arms]
        >>> pose = pin.SE3(np.eye(3), 0.5 * (tcp[0].translation + tcp[1].translation))
        >>> cell = SpatialCell(arms, SpatialObject(), (pose.actInv(tcp[0]), pose.actInv(tcp[1])))
        >>> q = np.concatenate([home, home])
        >>> tau = cell.holding_torques(pose, q)  # [N m]
        >>> ours = cell.forward_dynamics(pose, np.zeros(6), tau, q)
        >>> welded = WeldedSpatialModel(cell)
        >>> theirs = welded.forward_dynamics(pose, np.zeros(6), tau, q, np.zeros(12))
        >>> float(np.abs(ours.F - theirs.F).max()) < 1e-9  # grasp wrenches [N, N m]
        True
    """

    def __init__(
        self, cell: SpatialCell, mu: float = 1e-9, accuracy: float = 1e-13, max_iter: int = 50
    ) -> None:
        if cell.n_task != 6:
            raise ParameterError(
                f"WeldedSpatialModel needs a cell on all six task axes, not {cell.task_axes}"
            )
        if not (math.isfinite(mu) and mu > 0):
            raise ParameterError(f"mu = {mu!r} is out of range: must be finite and > 0")
        if not (math.isfinite(accuracy) and accuracy > 0):
            raise ParameterError(f"accuracy = {accuracy!r} is out of range: must be finite and > 0")
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise ParameterError(f"max_iter = {max_iter!r} is out of range: an integer >= 1")
        model = cell.model.copy()
        obj = cell.rigid_object
        joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), OBJECT_JOINT_NAME)
        model.appendBodyToJoint(
            joint, pin.Inertia(obj.mass, np.zeros(3), obj.inertia_matrix()), pin.SE3.Identity()
        )
        model.armature = np.concatenate([cell.reflected_inertia, np.zeros(6)])
        model.gravity.linear = np.array([0.0, 0.0, -cell.gravity])
        self.cell = cell
        self.model = model
        self.data = model.createData()
        self.object_joint_id = int(joint)
        self.constraint_models = pin.StdVec_RigidConstraintModel()
        zero_gains = pin.BaumgarteCorrectorParameters(0.0, 0.0)
        for i, (fid, grasp) in enumerate(zip(cell.ee_frame_ids, cell.grasps, strict=True)):
            frame = model.frames[fid]
            weld = pin.RigidConstraintModel(
                pin.ContactType.CONTACT_6D, model, frame.parentJoint, frame.placement, joint,
                grasp, pin.ReferenceFrame.LOCAL,
            )  # fmt: skip
            weld.name = f"grasp_{i + 1}"
            weld.setBaumgarteCorrectorParameters(zero_gains)
            self.constraint_models.append(weld)
        self.constraint_datas = pin.StdVec_RigidConstraintData()
        for weld in self.constraint_models:
            self.constraint_datas.append(weld.createData())
        pin.initConstraintDynamics(model, self.data, self.constraint_models, self.constraint_datas)
        self.settings = pin.ProximalSettings(accuracy, mu, max_iter)

    def configuration(self, pose: pin.SE3 | ArrayLike, q: ArrayLike) -> Array:
        """The full configuration ``[q; p; quaternion (x, y, z, w)]`` (n + 7,)."""
        oMo = se3_placement(pose)
        quat = pin.Quaternion(oMo.rotation).coeffs()
        return np.concatenate([np.asarray(q, dtype=float), oMo.translation, quat])

    def constraint_residuals(self, pose: pin.SE3 | ArrayLike, q: ArrayLike) -> Array:
        """``|log6(oMc1^-1 oMc2)|`` of each weld (2,) [m and rad mixed]."""
        pin.forwardKinematics(self.model, self.data, self.configuration(pose, q))
        out = np.empty(2)
        for k, weld in enumerate(self.constraint_models):
            oMc1 = self.data.oMi[weld.joint1_id] * weld.joint1_placement
            oMc2 = self.data.oMi[weld.joint2_id] * weld.joint2_placement
            out[k] = np.linalg.norm(pin.log6(oMc1.actInv(oMc2)).vector)
        return out

    def forward_dynamics(
        self,
        pose: pin.SE3 | ArrayLike,
        twist: ArrayLike,
        tau: ArrayLike,
        q: ArrayLike,
        qd: ArrayLike,
    ) -> SpatialChainDynamics:
        """Closed-chain forward dynamics through ``pinocchio.constraintDynamics``.

        Args:
            pose: Object pose.
            twist: Object twist ``V`` (6,) [m/s, rad/s], world axes.
            tau: Net joint torques (actuators minus disturbance) (n,) [N m]; the reflected
                damping ``-B qd`` is added here.
            q: Joint angles (n,) [rad] holding the object at ``pose``.
            qd: Joint rates (n,) [rad/s] with ``J_e qd = J_o V``.

        Returns:
            The same :class:`~qbss_pin.model.spatial_cell.SpatialChainDynamics` as
            :meth:`SpatialCell.forward_dynamics`: ``Vdot`` (6,), ``F`` (12,), ``qdd`` (n,).
        """
        oMo = se3_placement(pose)
        R = oMo.rotation
        V = np.asarray(twist, dtype=float)
        qd = np.asarray(qd, dtype=float)
        n = self.cell.nq
        v_full = np.concatenate([qd, R.T @ V[:3], R.T @ V[3:]])
        tau_full = np.concatenate(
            [np.asarray(tau, dtype=float) - self.cell.reflected_damping * qd, np.zeros(6)]
        )
        ddq = pin.constraintDynamics(
            self.model, self.data, self.configuration(oMo, q), v_full, tau_full,
            self.constraint_models, self.constraint_datas, self.settings,
        )  # fmt: skip
        twist_dot = np.concatenate([R @ ddq[n : n + 3] + np.cross(V[3:], V[:3]), R @ ddq[n + 3 :]])
        lam = np.asarray(self.data.lambda_c, dtype=float).reshape(2, 6)
        F = np.concatenate(
            [np.concatenate([-(c.oMc1.rotation @ l[:3]), -(c.oMc1.rotation @ l[3:])])
             for c, l in zip(self.constraint_datas, lam, strict=True)]
        )  # fmt: skip
        return SpatialChainDynamics(twist_dot, F, np.array(ddq[:n]))
