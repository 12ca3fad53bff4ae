"""One planar 3R arm loaded from URDF: validation, planar geometry, inverse kinematics.

The arm's dynamics are always taken from Pinocchio (the cell appends both arms into one
model); this module extracts the planar chain of joint placements so that the inverse
kinematics of an end-effector pose can be solved in closed form on the chosen elbow branch.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qbss_pin.errors import ModelError, UnreachablePoseError
from qbss_pin.model import planar

Pose2 = tuple[float, float, float]

#: Tolerance on out-of-plane components of joint placements (rotation about z only).
_PLANAR_TOL = 1e-9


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
        ee_frame_id: Index of the end-effector frame in :attr:`model`.
        chain: The planar placements ``(P1, P2, P3, P_ee)``: joint 1 in the world (base
            pose applied), joint 2 in link 1, joint 3 in link 2, end effector in link 3.

    Raises:
        ModelError: The file is missing or unreadable, or the model is not a serial chain of
            three revolute joints about z, or the end-effector frame does not exist.
    """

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
        self.model = model
        placements = [_planar_placement(model.jointPlacements[k], path) for k in (1, 2, 3)]
        placements[0] = planar.compose(self.base_pose, placements[0])
        ee = _planar_placement(model.frames[self.ee_frame_id].placement, path)
        self.chain: tuple[Pose2, Pose2, Pose2, Pose2] = (*placements, ee)  # type: ignore[assignment]
        p2, p3 = self.chain[1], self.chain[2]
        self._a2 = math.hypot(p2[0], p2[1])  # joint 2 -> joint 3 distance is |t3|
        self._a3 = math.hypot(p3[0], p3[1])
        self._alpha2 = math.atan2(p2[1], p2[0])
        self._alpha3 = math.atan2(p3[1], p3[0])
        self._ee_inverse = planar.inverse(ee)

    def ik_parameters(self, grasp_offset: tuple[float, float], grasp_angle: float) -> list[float]:
        """This arm's row of the compiled IK table (see ``closed_chain_kernel.IK_FIELDS``)."""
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
        ]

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
            ``q`` (3,) [rad], each wrapped to ``(-pi, pi]``.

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
        return np.array([planar.wrap_angle(q1), planar.wrap_angle(q2), planar.wrap_angle(q3)])


def _read_urdf(path: Path) -> pin.Model:
    """Pinocchio model of the URDF at ``path``; every failure becomes a :class:`ModelError`.

    The file is first parsed with the standard XML parser, so that a malformed document is
    reported with its line and column rather than by Pinocchio's URDF parser.
    """
    if not path.exists():
        raise ModelError(f"URDF file not found: {path}")
    if not path.is_file():
        raise ModelError(f"URDF path {path} is not a regular file (a directory?)")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read URDF file {path}: {exc.strerror or exc}") from exc
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise ModelError(f"{path}: malformed XML: {exc}") from exc
    except ValueError as exc:  # e.g. an encoding the parser does not know
        raise ModelError(f"{path}: malformed XML: {exc}") from exc
    if root.tag != "robot":
        raise ModelError(f"{path}: not a URDF: the root element is <{root.tag}>, not <robot>")
    try:
        return pin.buildModelFromUrdf(str(path))
    except Exception as exc:  # Pinocchio raises several unrelated types
        detail = " ".join(str(exc).split())
        raise ModelError(f"cannot read URDF {path}: {detail}") from exc


def _check_link_inertias(model: pin.Model, path: Path) -> None:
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
