"""One serial arm of a spatial cell: a URDF robot (by name or path) with an SE(3) base placement.

The arm is the chain of revolute joints from the robot's root to its end-effector frame; every
other joint (a Panda's fingers, a mobile base's wheels) is locked with
``pin.buildReducedModel`` at its neutral value clipped to its limits, or at a value given in
``locked``. The model is kept in the robot's root frame (gravity rotated into it), as the planar
arms are; the cell appends it at :attr:`SpatialArm.base_placement` into one model holding
both arms, world z up, gravity ``(0, 0, -g)``.

Each kept joint must be a one-degree-of-freedom revolute joint (``nq = nv = 1``: Pinocchio's
RX, RY, RZ or unaligned revolute; a URDF ``continuous`` joint loads with ``nq = 2`` and is
refused, as are prismatic joints on the chain).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ModelError, ParameterError
from qbss_pin.model.robot_loading import frame_id, load_robot
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_IDENTITY = pin.SE3.Identity()
_XYZQUAT_TO_SE3, _SE3_TO_XYZQUAT = pin.XYZQUATToSE3, pin.SE3ToXYZQUAT
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


def se3_placement(placement: pin.SE3 | ArrayLike) -> pin.SE3:
    """A placement as ``pin.SE3``, from an ``SE3``, a 4x4 homogeneous matrix or ``(x, y, z)``.

    Raises:
        ParameterError: Not one of these, or the rotation is not orthonormal to 1e-9.
    """
    if isinstance(placement, pin.SE3):
        return pin.SE3(placement)
    try:
        array = np.asarray(placement, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            "a placement must be a pin.SE3, a 4x4 homogeneous matrix or a position (x, y, z) [m]; "
            f"got {type(placement).__name__} {placement!r:.60}"
        ) from None
    if array.shape == (3,):
        return pin.SE3(np.eye(3), array.copy())
    if array.shape != (4, 4) or not np.all(np.isfinite(array)):
        raise ParameterError(
            "a placement must be a pin.SE3, a 4x4 homogeneous matrix or a position (x, y, z) [m]; "
            f"got shape {array.shape}"
        )
    R = array[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
        raise ParameterError(f"the placement's rotation is not a rotation matrix: {R.tolist()}")
    return pin.SE3(R.copy(), array[:3, 3].copy())


def pose_placement(pose: ArrayLike) -> pin.SE3:
    """``pin.SE3`` of a pose ``[p (3), quaternion (x, y, z, w)]`` (7,) [m, 1] (normalised).

    Raises:
        ParameterError: Not seven finite numbers, or a zero quaternion.
    """
    x = np.asarray(pose, dtype=float)
    if x.shape != (7,) or not np.isfinite(x).all():
        raise ParameterError(
            f"a spatial pose must be seven finite numbers [p (3), quaternion (x, y, z, w)], "
            f"got shape {x.shape}"
        )
    quat = x[3:]
    norm = math.sqrt(quat.dot(quat))  # numpy.linalg.norm's arithmetic for a vector
    if norm < 1e-12:
        raise ParameterError("a spatial pose's quaternion must not be zero")
    unit = x.copy()
    unit[3:] /= norm
    # Eigen's toRotationMatrix of the unit quaternion, as pin.Quaternion(...) gives it
    return _XYZQUAT_TO_SE3(unit)


def placement_pose(placement: pin.SE3 | ArrayLike) -> Array:
    """The pose ``[p (3), quaternion (x, y, z, w)]`` (7,) of a placement (``w >= 0``)."""
    M = placement if isinstance(placement, pin.SE3) else se3_placement(placement)
    pose = _SE3_TO_XYZQUAT(M)  # pin.Quaternion(M.rotation)'s coefficients
    if pose[6] < 0:
        pose[3:] = -pose[3:]
    return pose


@checked_arguments
class SpatialArm:
    """A serial chain of revolute joints from a URDF, placed in the world.

    Args:
        robot: An example-robot-data short name (``"ur5"``, ``"panda"``) or a URDF path.
        base_placement: ``world_M_root`` of the robot's root (``pin.SE3``, a 4x4 matrix or a
            position [m]).
        ee_frame: The end-effector frame (the grasp frame); default: the registry's
            end-effector frame of a named robot.
        locked: Values of joints to lock besides those off the chain [rad or m], by name.
        home: Joint angles (n,) [rad] that seed the inverse kinematics (its branch choice);
            default: the middle of each joint's finite limits (0 for a joint with limits wider
            than +-pi, which is the UR's and a planar URDF's convention).
        gravity: Magnitude of gravity along world ``-z`` [m/s^2].
        package_dirs: Extra folders for ``package://`` URIs of a URDF given by path.

    Attributes:
        model: The arm in its root frame (only the chain's revolute joints), gravity
            ``R_root^T (0, 0, -g)``.
        base_placement: ``world_M_root`` (``pin.SE3``).
        ee_frame, ee_frame_id: The end-effector frame's name and index in :attr:`model`.
        nq: Number of joints ``n_i``.
        joint_names: The chain's joints, base to tip.
        lower, upper: Position limits (n,) [rad]; velocity_limit (n,) [rad/s];
            effort_limit (n,) [N m].
        home: The IK seed (n,) [rad].

    Raises:
        ModelError: The robot cannot be loaded, the frame does not exist, or a chain joint is
            not a one-degree-of-freedom revolute joint.

    Examples:
        >>> import numpy as np, pinocchio as pin
        >>> from qbss_pin.model.spatial_arm import SpatialArm
        >>> arm = SpatialArm("panda", pin.SE3(np.eye(3), np.array([0.0, -0.5, 0.0])))
        >>> arm.nq, arm.ee_frame, arm.joint_names[-1]  # the fingers are locked
        (7, 'panda_hand_tcp', 'panda_joint7')
    """

    def __init__(
        self,
        robot: str | os.PathLike[str],
        base_placement: pin.SE3 | ArrayLike = _IDENTITY,
        ee_frame: str | None = None,
        locked: Mapping[str, float] | None = None,
        home: ArrayLike | None = None,
        gravity: float = 9.81,
        package_dirs: Sequence[str | os.PathLike[str]] = (),
    ) -> None:
        if not (math.isfinite(gravity) and gravity >= 0):
            raise ParameterError(f"gravity = {gravity!r} is invalid: must be finite and >= 0")
        if not isinstance(robot, (str, os.PathLike)):
            raise ParameterError(
                f"robot must be an example-robot-data short name or a URDF path, got "
                f"{type(robot).__name__} {robot!r:.60}"
            )
        if isinstance(package_dirs, (str, bytes)) or not all(
            isinstance(d, (str, os.PathLike)) for d in package_dirs
        ):
            raise ParameterError(
                f"package_dirs must be folders (str or paths), got {package_dirs!r:.40}"
            )
        try:
            base = se3_placement(base_placement)
        except ParameterError as exc:
            raise ParameterError(f"base_placement: {exc}") from None
        loaded = load_robot(robot, package_dirs=package_dirs)
        full = loaded.model
        name = ee_frame if ee_frame is not None else loaded.default_ee_frame
        if name is None:
            raise ModelError(f"robot {loaded.name!r}: give ee_frame (the registry has none)")
        try:
            fid = frame_id(full, name)
        except KeyError:
            frames = ", ".join(f.name for f in full.frames)
            raise ModelError(
                f"robot {loaded.name!r}: end-effector frame {name!r} not found; frames: {frames}"
            ) from None
        chain = [j for j in full.supports[full.frames[fid].parentJoint] if j > 0]
        locked = dict(locked or {})
        for joint in locked:
            if not full.existJointName(joint):
                names = ", ".join(full.names[j] for j in range(1, full.njoints))
                raise ModelError(
                    f"robot {loaded.name!r}: no joint {joint!r} to lock; joints: {names}"
                )
        to_lock = [j for j in range(1, full.njoints) if j not in chain or full.names[j] in locked]
        for j in chain:
            if full.names[j] in locked:
                continue
            kind = full.joints[j].shortname()
            if kind not in _REVOLUTE or full.joints[j].nq != 1:
                raise ModelError(
                    f"robot {loaded.name!r}: joint {full.names[j]!r} on the chain to {name!r} is "
                    f"{kind} (nq {full.joints[j].nq}); a spatial arm needs one-degree-of-freedom "
                    "revolute joints (lock it with locked={name: value})"
                )
        q_lock = pin.neutral(full)
        q_lock = np.clip(q_lock, full.lowerPositionLimit, full.upperPositionLimit)
        for joint, value in locked.items():
            j = full.getJointId(joint)
            q_lock[full.joints[j].idx_q] = float(value)
        model = pin.buildReducedModel(full, to_lock, q_lock) if to_lock else full.copy()
        if model.nq == 0:
            raise ModelError(
                f"robot {loaded.name!r}: no revolute joint left on the chain to {name!r}"
            )
        self.robot_name = loaded.name
        self.urdf = loaded.urdf
        self.package_dirs = loaded.package_dirs
        self.base_placement = base
        self.model = model
        self.ee_frame = name
        self.ee_frame_id = frame_id(model, name)
        self.nq = int(model.nq)
        self.joint_names = tuple(model.names[j] for j in range(1, model.njoints))
        self.lower: Array = np.array(model.lowerPositionLimit, dtype=float)
        self.upper: Array = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limit: Array = np.array(model.velocityLimit, dtype=float)
        self.effort_limit: Array = np.array(model.effortLimit, dtype=float)
        self.locked_configuration: Array = q_lock
        self.gravity = float(gravity)
        model.gravity.linear = self.base_placement.rotation.T @ np.array([0.0, 0.0, -gravity])
        self.data = model.createData()
        self.home: Array = self._home(home)

    def _home(self, home: ArrayLike | None) -> Array:
        if home is None:
            mid = 0.5 * (self.lower + self.upper)
            wide = (self.upper - self.lower) > 2.0 * math.pi + 1e-9
            return np.where(wide | ~np.isfinite(mid), 0.0, mid)
        seed = np.asarray(home, dtype=float)
        if seed.shape != (self.nq,) or not np.all(np.isfinite(seed)):
            raise ParameterError(
                f"home must be {self.nq} finite joint angles [rad] for {self.robot_name}, "
                f"got shape {seed.shape}"
            )
        return seed

    # ------------------------------------------------------------------ reference kinematics
    def end_effector_placement(self, q: ArrayLike) -> pin.SE3:
        """``world_M_ee`` at joint angles ``q`` (n,) [rad] (the base placement applied)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.base_placement * self.data.oMf[self.ee_frame_id]

    def jacobian_in_world(self, q: ArrayLike) -> Array:
        """End-effector Jacobian (6 x n), ``LOCAL_WORLD_ALIGNED`` in world axes [m/rad, 1]."""
        J = pin.computeFrameJacobian(self.model, self.data, np.asarray(q, dtype=float),
                                     self.ee_frame_id, _LWA)  # fmt: skip
        R = self.base_placement.rotation
        return np.vstack([R @ J[:3], R @ J[3:]])
