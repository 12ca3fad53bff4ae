"""One planar 3R arm of the cell: its Pinocchio model, planar chain, limits and closed-form IK.

The arm's dynamics are always taken from Pinocchio (the cell appends both arms into one
model); this module extracts the planar chain of joint placements so that the inverse
kinematics of an end-effector pose can be solved in closed form on the chosen elbow branch.

:class:`PlanarArm` reads a planar URDF (three revolute joints about z). A planar sub-chain
of a spatial robot (a UR5, a Panda) is the subclass
:class:`~qbss_pin.model.subchain_arm.SubchainArm`; both hand the cell the same things: a
model in the arm's root frame, its placement in the cell, the planar chain
``(P1, T2, T3, P_ee)`` and the joint signs ``s_i`` (joint ``i`` turns the distal links by
``s_i q_i`` about the plane normal +z; -1 for an axis along -z), the position, velocity and
effort limits of the three joints, and the wrap centres of the IK (each angle is returned
within ``(c_i - pi, c_i + pi]``, a window that lies inside the joint's limits when it can).
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import JointLimitError, ModelError, ParameterError, UnreachablePoseError
from qbss_pin.model import planar
from qbss_pin.model.robot_loading import check_urdf_file
from qbss_pin.utils.arguments import checked_arguments

Pose2 = tuple[float, float, float]

#: Tolerance on out-of-plane components of joint placements (rotation about z only).
_PLANAR_TOL = 1e-9
#: Rounding margin of the position-limit checks [rad].
_LIMIT_TOL = 1e-9


@checked_arguments
class PlanarArm:
    """A planar serial arm with three revolute z-axis joints, read from a URDF file.

    Args:
        urdf_path: Path of the URDF file.
        base_pose: Planar pose ``(x, y, yaw)`` of the URDF root in the world [m, m, rad].
        ee_frame: Name of the end-effector frame in the URDF.
        elbow: Elbow branch of the inverse kinematics: ``+1`` or ``-1``, the sign of the
            sine of the elbow angle (for an arm whose links lie along their x axes, the
            sign of ``q_2``).
        gravity: Magnitude of gravity along world ``-y`` [m/s^2].

    Attributes:
        model: The Pinocchio model of the arm in its own URDF frame, gravity along ``-y``
            rotated into that frame (the base pose is applied when the cell appends it).
        ee_frame: Name of the end-effector frame in :attr:`model` (the cell's weld frame).
        ee_frame_id: Index of the end-effector frame in :attr:`model`.
        root_placement: ``cell_M_root`` (``pin.SE3``): where the cell appends the model.
        chain: The planar placements ``(P1, P2, P3, P_ee)``: joint 1 in the world (base
            pose applied), joint 2 in link 1, joint 3 in link 2, end effector in link 3.
        signs: Joint signs ``s_i``: joint ``i`` turns the distal links by ``s_i q_i`` about
            +z (always +1 here; -1 for a sub-chain joint whose axis points along -z).
        joint_names: The three joints' names in the URDF.
        lower, upper: Position limits (3,) [rad]; velocity_limit (3,) [rad/s];
            effort_limit (3,) [N m], from the URDF's ``<limit>`` elements.
        wrap_centres: Centres ``c_i`` [rad] of the IK's wrap windows (:func:`wrap_centre`).

    Raises:
        ModelError: The file is missing or unreadable, or the model is not a serial chain of
            three revolute joints about z, or the end-effector frame does not exist.

    Examples:
        >>> import qbss_pin as qp
        >>> from qbss_pin.model.resources import urdf_path
        >>> arm = qp.PlanarArm(urdf_path("arm_left"), base_pose=(-0.7, 0.5, 0.0), elbow=-1)
        >>> arm.joint_names, arm.signs, arm.upper.round(2).tolist()  # limits [rad]
        (('joint1', 'joint2', 'joint3'), (1, 1, 1), [6.28, 6.28, 6.28])
    """

    #: Geometry :meth:`display_models` shows by default in the viewer.
    display_geometry = "visual"

    def __init__(
        self,
        urdf_path: str | Path,
        base_pose: Pose2 = (0.0, 0.0, 0.0),
        ee_frame: str = "end_effector",
        elbow: int = 1,
        gravity: float = 9.81,
    ) -> None:
        path = Path(urdf_path)
        if elbow not in (1, -1):
            raise ModelError(f"elbow = {elbow!r} is invalid: use +1 or -1")
        if not (math.isfinite(gravity) and gravity >= 0):
            raise ParameterError(
                f"gravity = {gravity!r} is invalid: a finite magnitude >= 0 [m/s^2]"
            )
        model = _read_urdf(path)
        _check_serial_planar_3r(model, path)
        _check_link_inertias(model, path)
        if not model.existFrame(ee_frame):
            frames = ", ".join(f.name for f in model.frames)
            raise ModelError(f"{path}: end-effector frame {ee_frame!r} not found; frames: {frames}")
        self.urdf_path = path
        self.base_pose: Pose2 = tuple(float(v) for v in base_pose)  # type: ignore[assignment]
        self.ee_frame = ee_frame
        self.elbow = elbow
        self.ee_frame_id = model.getFrameId(ee_frame)
        if model.frames[self.ee_frame_id].parentJoint != 3:
            raise ModelError(
                f"{path}: end-effector frame {ee_frame!r} is not attached to the third joint"
            )
        yaw = self.base_pose[2]
        model.gravity.linear = np.array([-gravity * math.sin(yaw), -gravity * math.cos(yaw), 0.0])
        placements = [_planar_placement(model.jointPlacements[k], path) for k in (1, 2, 3)]
        placements[0] = planar.compose(self.base_pose, placements[0])
        ee = _planar_placement(model.frames[self.ee_frame_id].placement, path)
        x, y = self.base_pose[:2]
        self._set_chain(
            model,
            root_placement=pin.SE3(pin.utils.rotate("z", yaw), np.array([x, y, 0.0])),
            chain=(placements[0], placements[1], placements[2], ee),
            signs=(1, 1, 1),
            joint_names=(model.names[1], model.names[2], model.names[3]),
            limits=_joint_limits(model, (1, 2, 3)),
        )

    def _set_chain(
        self,
        model: pin.Model,
        root_placement: pin.SE3,
        chain: tuple[Pose2, Pose2, Pose2, Pose2],
        signs: tuple[int, int, int],
        joint_names: tuple[str, str, str],
        limits: tuple[NDArray[np.float64], ...],
    ) -> None:
        """Set what the cell needs of the arm (both constructors end here).

        Args:
            model: The arm in its root frame, gravity rotated into it.
            root_placement: ``cell_M_root``, where the cell appends :attr:`model`.
            chain: ``(P1, T2, T3, P_ee)``: joint 1 in the cell, joint 2 in link 1, joint 3 in
                link 2, end effector in link 3, planar poses [m, m, rad] for the planar
                angles ``theta_i = s_i q_i``.
            signs: ``s_i`` (+1 or -1) of the three joints.
            joint_names: The three joints as the URDF names them.
            limits: ``(lower, upper, velocity, effort)`` (3,) each [rad, rad, rad/s, N m].
        """
        self.model = model
        self.root_placement = root_placement
        self.chain: tuple[Pose2, Pose2, Pose2, Pose2] = chain
        self.signs: tuple[int, int, int] = signs
        self.joint_names = joint_names
        lower, upper, velocity, effort = (np.asarray(v, dtype=float) for v in limits)
        self.lower: NDArray[np.float64] = lower
        self.upper: NDArray[np.float64] = upper
        self.velocity_limit: NDArray[np.float64] = velocity
        self.effort_limit: NDArray[np.float64] = effort
        self.wrap_centres = tuple(
            wrap_centre(float(lo), float(hi)) for lo, hi in zip(lower, upper, strict=True)
        )
        p2, p3 = chain[1], chain[2]
        self._a2 = math.hypot(p2[0], p2[1])  # joint 2 -> joint 3 distance is |t3|
        self._a3 = math.hypot(p3[0], p3[1])
        self._alpha2 = math.atan2(p2[1], p2[0])
        self._alpha3 = math.atan2(p3[1], p3[0])
        self._ee_inverse = planar.inverse(chain[3])

    def ik_parameters(self, grasp_offset: tuple[float, float], grasp_angle: float) -> list[float]:
        """This arm's row of the compiled IK table (:data:`~qbss_pin.model.kernels.IK_FIELDS`)."""
        p1, t2, t3, _ = self.chain
        return [
            *p1,
            *t2,
            *t3,
            *self._ee_inverse,
            self._a2,
            self._a3,
            self._alpha2,
            self._alpha3,
            float(self.elbow),
            float(grasp_offset[0]),
            float(grasp_offset[1]),
            float(grasp_angle),
            *(float(s) for s in self.signs),
            *self.wrap_centres,
        ]

    def display_models(self, kind: str = "visual") -> tuple[pin.Model, pin.GeometryModel]:
        """The arm's model and geometry placed in the cell, for a viewer.

        Args:
            kind: ``"visual"`` or ``"collision"``.

        Returns:
            ``(model, geometry)``: the arm appended to an empty model at
            :attr:`root_placement` (its configuration is the joint angles ``q_i`` [rad]),
            and its geometry of that kind.
        """
        types = {"visual": pin.GeometryType.VISUAL, "collision": pin.GeometryType.COLLISION}
        if kind not in types:
            raise ModelError(f"geometry kind {kind!r} is invalid; use 'visual' or 'collision'")
        arm = pin.buildModelFromUrdf(str(self.urdf_path))
        geom = pin.buildGeomFromUrdf(arm, str(self.urdf_path), types[kind])
        model, geometry = pin.appendModel(
            pin.Model(), arm, pin.GeometryModel(), geom, 0, self.root_placement
        )
        return model, geometry

    def limit_violation(self, q: ArrayLike) -> int | None:
        """Index (0, 1, 2) of the first joint of ``q`` [rad] outside its limits, or ``None``."""
        qa = np.asarray(q, dtype=float)
        for i in range(3):
            if not self.lower[i] - _LIMIT_TOL <= qa[i] <= self.upper[i] + _LIMIT_TOL:
                return i
        return None

    def within_limits(self, q: ArrayLike) -> NDArray[np.bool_]:
        """Whether each row of ``q`` (n, 3) [rad] lies within the joint limits (n,).

        The batch form of :meth:`limit_violation` (same tolerance): row ``k`` is ``True``
        exactly when ``limit_violation(q[k])`` is ``None``.
        """
        qa = np.asarray(q, dtype=float)
        lower, upper = self.lower - _LIMIT_TOL, self.upper + _LIMIT_TOL
        return np.all((lower <= qa) & (qa <= upper), axis=-1)

    def check_limits(self, q: ArrayLike, arm_label: int = 1, what: str = "the pose") -> None:
        """Raise :class:`~qbss_pin.errors.JointLimitError` if ``q`` [rad] leaves a joint's limits.

        Args:
            q: Joint angles (3,) [rad], as :meth:`ik` returns them (each within its wrap
                window, which lies inside the limits when they allow).
            arm_label: Arm number used in the message (1 or 2).
            what: What needs ``q``, for the message.
        """
        i = self.limit_violation(q)
        if i is None:
            return
        value, lo, hi = float(np.asarray(q)[i]), float(self.lower[i]), float(self.upper[i])
        limit = lo if value < lo else hi
        raise JointLimitError(
            f"arm {arm_label}: {what} needs joint {self.joint_names[i]!r} at {value:.6g} rad "
            f"(or a multiple of 2 pi away), outside its position limits [{lo:.6g}, {hi:.6g}] "
            f"rad by {abs(value - limit):.3g} rad (limit {limit:.6g} rad)",
            arm=arm_label,
            joint=self.joint_names[i],
            value=value,
            lower=lo,
            upper=hi,
        )

    @property
    def reach(self) -> tuple[float, float]:
        """Inner and outer radius of the annulus reachable by joint 3 around joint 1 [m]."""
        return abs(self._a2 - self._a3), self._a2 + self._a3

    def ik(self, ee_pose: Pose2, arm_label: int = 1) -> NDArray[np.float64]:
        """Joint angles that put the end effector at ``ee_pose``, on this arm's elbow branch.

        Closed form: the pose of link 3 follows from ``ee_pose`` and the fixed end-effector
        placement; the distance from joint 1 to joint 3 then fixes the elbow angle, its
        direction the first angle, and the orientation the third.

        Args:
            ee_pose: End-effector pose ``(x, y, phi)`` in the world [m, m, rad].
            arm_label: Arm number used in error messages (1 or 2).

        Returns:
            ``q`` (3,) [rad], each wrapped to ``(c_i - pi, c_i + pi]`` about its wrap centre
            (``(-pi, pi]`` for a joint limited to +-2 pi). Limits are not checked here: see
            :meth:`check_limits`.

        Raises:
            UnreachablePoseError: The wrist point lies outside the reachable annulus; the
                message says by how much.
        """
        f3 = planar.compose(ee_pose, self._ee_inverse)  # pose of link 3 (after joint 3)
        p1 = self.chain[0]
        dx, dy = f3[0] - p1[0], f3[1] - p1[1]
        d2 = dx * dx + dy * dy
        a2, a3 = self._a2, self._a3
        cos_beta = (d2 - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
        if not -1.0 <= cos_beta <= 1.0:
            inner, outer = self.reach
            d = math.sqrt(d2)
            shortfall = d - outer if d > outer else inner - d
            raise UnreachablePoseError(
                f"arm {arm_label}: end-effector pose ({ee_pose[0]:.6g}, {ee_pose[1]:.6g}, "
                f"{ee_pose[2]:.6g}) is unreachable: its wrist is {d:.6g} m from joint 1, "
                f"outside the reachable range [{inner:.6g}, {outer:.6g}] m by "
                f"{shortfall:.3g} m",
                arm=arm_label,
                shortfall=shortfall,
            )
        beta = self.elbow * math.acos(cos_beta)
        # beta is the angle between the link-1 direction of t2 and the rotated t3.
        theta2 = self.chain[1][2]
        q2 = beta - theta2 - self._alpha3 + self._alpha2
        # u: joint 1 -> joint 3 vector in the frame after joint 1.
        ux = (
            self.chain[1][0]
            + math.cos(theta2 + q2) * self.chain[2][0]
            - math.sin(theta2 + q2) * self.chain[2][1]
        )
        uy = (
            self.chain[1][1]
            + math.sin(theta2 + q2) * self.chain[2][0]
            + math.cos(theta2 + q2) * self.chain[2][1]
        )
        angle1 = math.atan2(dy, dx) - math.atan2(uy, ux)  # theta1 + q1
        q1 = angle1 - p1[2]
        q3 = f3[2] - angle1 - (theta2 + q2) - self.chain[2][2]
        # q1..q3 so far are the planar angles theta_i; the joint angles are s_i theta_i
        s1, s2, s3 = self.signs
        c1, c2, c3 = self.wrap_centres
        return np.array(
            [_wrap_about(s1 * q1, c1), _wrap_about(s2 * q2, c2), _wrap_about(s3 * q3, c3)]
        )


def _read_urdf(path: Path) -> pin.Model:
    """Pinocchio model of the URDF at ``path``; every failure becomes a :class:`ModelError`.

    The file is first parsed with the standard XML parser, so that a malformed document is
    reported with its line and column rather than by Pinocchio's URDF parser. A file with
    the same path and the same bytes as one read before is not parsed again: the model is
    a copy of the one read then.
    """
    try:
        key = (os.path.realpath(path), hashlib.blake2b(path.read_bytes()).digest())
    except OSError:
        key = None  # check_urdf_file names the problem
    model = _READ_MODELS.get(key) if key is not None else None
    if model is None:
        check_urdf_file(path)
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises several unrelated types
            detail = " ".join(str(exc).split())
            raise ModelError(f"cannot read URDF {path}: {detail}") from exc
        if key is not None:
            while len(_READ_MODELS) >= _READ_MODELS_KEPT:
                del _READ_MODELS[next(iter(_READ_MODELS))]  # the oldest
            _READ_MODELS[key] = model
    return pin.Model(model)


#: The models of the URDF files read, by real path and digest of the file's bytes.
_READ_MODELS: dict[tuple[str, bytes], pin.Model] = {}
_READ_MODELS_KEPT = 64


def wrap_centre(lower: float, upper: float) -> float:
    """Centre ``c`` [rad] of the IK's wrap window ``(c - pi, c + pi]`` for limits [rad].

    The window lies inside ``[lower, upper]`` when the limits are at least 2 pi wide (then
    ``c`` is the value nearest to 0 that allows it: 0 for +-2 pi, the paper's convention),
    and contains them otherwise (``c`` their midpoint), so that an angle the limits allow is
    returned as the equivalent within them.
    """
    if not (math.isfinite(lower) and math.isfinite(upper)):
        return 0.0
    if upper - lower >= 2.0 * math.pi:
        return min(max(0.0, lower + math.pi), upper - math.pi)
    return 0.5 * (lower + upper)


def _wrap_about(angle: float, centre: float) -> float:
    """``angle`` wrapped to ``(centre - pi, centre + pi]`` [rad]."""
    return centre + planar.wrap_angle(angle - centre)


def _joint_limits(model: pin.Model, joints: tuple[int, ...]) -> tuple[NDArray[np.float64], ...]:
    """``(lower, upper, velocity, effort)`` of one-coordinate joints, from the URDF's limits."""
    iq = [model.joints[k].idx_q for k in joints]
    iv = [model.joints[k].idx_v for k in joints]
    return (
        np.array(model.lowerPositionLimit)[iq],
        np.array(model.upperPositionLimit)[iq],
        np.array(model.velocityLimit)[iv],
        np.array(model.effortLimit)[iv],
    )


def _check_link_inertias(model: pin.Model, path: Path | str) -> None:
    """Raise ModelError unless every moving link has mass > 0 and a positive-definite inertia.

    The inertia checked is the rotational inertia about the centre of mass (3x3) that
    Pinocchio attaches to each joint (fixed child links merged in).
    """
    for k in (1, 2, 3):
        inertia = model.inertias[k]
        links = [
            f.name for f in model.frames if f.parentJoint == k and f.type == pin.FrameType.BODY
        ]
        link = links[0] if links else model.names[k]
        where = f"{path}: link {link!r} (moved by joint {model.names[k]!r})"
        mass = float(inertia.mass)
        if not (math.isfinite(mass) and mass > 0.0):
            raise ModelError(
                f"{where} has mass {mass:g} kg; every link of the arm needs a finite mass > 0 "
                "(add or fix its <inertial><mass value=.../>)"
            )
        matrix = np.asarray(inertia.inertia, dtype=float)
        if not np.all(np.isfinite(matrix)):
            raise ModelError(f"{where} has a non-finite inertia matrix")
        eigenvalues = np.linalg.eigvalsh(0.5 * (matrix + matrix.T))
        if eigenvalues[0] <= 0.0:
            values = ", ".join(f"{v:.6g}" for v in eigenvalues)
            raise ModelError(
                f"{where} has a rotational inertia that is not positive definite "
                f"(eigenvalues {values} kg m^2; ixx={matrix[0, 0]:.6g}, iyy={matrix[1, 1]:.6g}, "
                f"izz={matrix[2, 2]:.6g}); every eigenvalue must be > 0"
            )


def _check_serial_planar_3r(model: pin.Model, path: Path) -> None:
    """Raise ModelError unless ``model`` is a serial chain of three revolute z joints."""
    if model.njoints - 1 != 3 or model.nq != 3 or model.nv != 3:
        kinds = ", ".join(j.shortname() for j in list(model.joints)[1:]) or "none"
        raise ModelError(
            f"{path}: expected exactly three actuated revolute joints, found "
            f"{model.njoints - 1} joint(s) ({kinds}) with nq = {model.nq}, nv = {model.nv}"
            + (
                '; continuous joints are not supported: use type="revolute" with wide limits'
                if "RUB" in kinds
                else ""
            )
        )
    for k in (1, 2, 3):
        kind = model.joints[k].shortname()
        if kind != "JointModelRZ":
            axis = _joint_axis(model.joints[k])
            what = f"revolute about axis {axis}" if axis else kind
            raise ModelError(
                f"{path}: joint {model.names[k]!r} is {what} ({kind}); the arm is not planar: "
                "every joint must be revolute with its axis along +z, the plane normal "
                '(<axis xyz="0 0 1"/>, i.e. JointModelRZ)'
            )
        if model.parents[k] != k - 1:
            raise ModelError(
                f"{path}: joints do not form a serial chain (joint {model.names[k]!r})"
            )


def _joint_axis(joint: pin.JointModel) -> str:
    """The axis of a revolute joint as text (``""`` if it is not revolute)."""
    name = joint.shortname()
    fixed = {"JointModelRX": "(1, 0, 0)", "JointModelRY": "(0, 1, 0)", "JointModelRZ": "(0, 0, 1)"}
    if name in fixed:
        return fixed[name]
    if name == "JointModelRevoluteUnaligned":
        try:
            axis = np.asarray(joint.extract().axis, dtype=float)
        except Exception:  # older Pinocchio bindings
            return "not along z"
        return "(" + ", ".join(f"{v:.3g}" for v in axis) + ")"
    return ""


def _planar_placement(placement: pin.SE3, path: Path) -> Pose2:
    """Return the planar pose of an SE3 placement that is a rotation about z."""
    rot = placement.rotation
    if abs(rot[2, 2] - 1.0) > _PLANAR_TOL:
        raise ModelError(
            f"{path}: a joint or frame placement tilts the z axis (R_zz = {rot[2, 2]:.6g}); "
            "the arm must move in the xy plane"
        )
    return planar.pose_of_se3(rot, placement.translation)
