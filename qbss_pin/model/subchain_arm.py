"""An arm of the cell that is the planar sub-chain of a spatial robot (a UR5, a Panda).

:class:`SubchainArm` loads a robot (an example-robot-data short name or a URDF file), keeps
three revolute joints with parallel axes and locks the others (:class:`~qbss_pin.model.
subchain.Subchain`), stands it in the cell (:mod:`~qbss_pin.model.mount`), and extracts
the planar chain that the closed-form IK needs, from the mounted model with the kept joints
at zero (DESIGN section 10):

- joint points ``p_1, p_2, p_3`` (the axes' traces in the plane) and the end-effector origin
  ``p_e``; the link vectors ``p_2 - p_1``, ``p_3 - p_2``, ``p_e - p_3`` give the chain
  ``P1 = (p_1, 0)``, ``T2 = (p_2 - p_1, 0)``, ``T3 = (p_3 - p_2, 0)``,
  ``P_ee = (p_e - p_3, phi_0)``, so that with ``theta_i = s_i q_i``
  ``p_e = p_1 + sum_k R(Theta_k) v_k`` and ``phi = phi_0 + Theta_3``,
  ``Theta_k = theta_1 + ... + theta_k`` (in-plane offsets in both directions are just the
  directions of the link vectors);
- the joint signs ``s_i`` from the cell z component of each axis (+1 along +z, -1 along -z);
- the in-plane end-effector orientation ``phi``: the angle of the projection of one axis
  ``u`` of the end-effector frame (``ee_axis``: ``"auto"`` takes the axis closest to the
  plane, preferring z, the approach axis of ROS tool frames, then x, then y). A frame
  ``<ee>_planar`` with the end effector's origin, x along that projection and z along +z is
  added to the model: the cell welds it to the object and reads ``(x, y, phi)`` from it
  exactly as from a planar URDF's end-effector frame.

The model the cell appends is the reduced model in the robot's root frame with gravity
rotated into it (``R^T (0, -g, 0)``) and :attr:`root_placement` its placement in the cell,
the contract of :class:`~qbss_pin.model.planar_arm.PlanarArm`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qbss_pin.errors import ModelError, MountError, SubchainError
from qbss_pin.model.mount import StandingMount, standing_root_placement
from qbss_pin.model.planar_arm import PlanarArm, Pose2, _check_link_inertias
from qbss_pin.model.robot_joints import is_continuous, joint_axes
from qbss_pin.model.robot_loading import LoadedRobot, frame_id, load_robot
from qbss_pin.model.subchain import Subchain

Array = NDArray[np.float64]

_AXES = {"x": 0, "y": 1, "z": 2}
#: Values of ``ee_axis``.
EE_AXES = ("auto", "x", "y", "z")
#: Largest angle between a kept axis and the plane normal, and largest distance of the
#: end effector from the plane z = 0, accepted after mounting [rad], [m].
_MOUNT_TOL = 1e-9


class SubchainArm(PlanarArm):
    """A spatial robot's planar 3R sub-chain standing in the cell (see the module docstring).

    Args:
        robot: An example-robot-data short name (``"ur5"``, ``"panda"``; see
            :func:`~qbss_pin.model.robot_registry.available_robots`), the path of a URDF
            file, or a robot already loaded.
        mount: Where it stands and which way it faces.
        joints: The three kept joints, base to tip (URDF names); default: the robot's
            preset (:data:`~qbss_pin.model.subchain.PRESETS`).
        lock: Values [rad] of locked joints by URDF name; the others are locked at their
            neutral value projected onto their limits.
        ee_frame: End-effector frame (moved by the third kept joint); default: the
            registry's (``tool0`` for a UR, ``panda_hand_tcp`` for a Panda).
        elbow: IK branch, +1 or -1: the sign of the sine of the in-plane angle from link 1
            to link 2 (geometric; for a robot facing +x, -1 is "elbow up").
        gravity: Magnitude of gravity along world ``-y`` [m/s^2].
        ee_axis: End-effector frame axis whose in-plane direction is the orientation
            ``phi``: ``"auto"``, ``"x"``, ``"y"`` or ``"z"``.
        package_dirs: Extra folders for ``package://`` URIs of a URDF given by path.

    Attributes:
        subchain: The sub-chain (reduced model in the root frame, locks, limits).
        mount: The mount.
        robot_name: The robot's short name (or the URDF file stem).
        urdf_path: The robot's URDF file.
        ee_axis: The end-effector axis used for ``phi``.
        axis_offsets: Out-of-plane (cell z) positions of joints 1-3 [m] (picture only).
        Others: as :class:`~qbss_pin.model.planar_arm.PlanarArm`.

    Raises:
        UnknownRobotError: An unknown short name (lists the available robots).
        SubchainError: The joints, locks or end-effector frame are invalid (a subclass
            naming the culprit and the valid choices).
        MountError: The chain cannot stand in the cell (its axis is not horizontal).
        ModelError: The URDF is missing or malformed, or a kept link has no valid inertia.
    """

    #: Geometry :meth:`display_models` shows by default (the cell key ``meshes``).
    display_geometry = "collision"

    def __init__(
        self,
        robot: str | os.PathLike[str] | LoadedRobot,
        mount: StandingMount,
        joints: Sequence[str] | None = None,
        lock: Mapping[str, float] | None = None,
        ee_frame: str | None = None,
        elbow: int = 1,
        gravity: float = 9.81,
        ee_axis: str = "auto",
        package_dirs: Sequence[str | os.PathLike[str]] = (),
    ) -> None:
        if elbow not in (1, -1):
            raise ModelError(f"elbow = {elbow!r} is invalid: use +1 or -1")
        if ee_axis not in EE_AXES:
            raise ModelError(f"ee_axis = {ee_axis!r} is invalid; use {', '.join(EE_AXES)}")
        loaded = robot if isinstance(robot, LoadedRobot) else load_robot(robot, (), package_dirs)
        # how display_models loads the robot again, with its meshes
        self._reload: tuple[str | os.PathLike[str], bool | None] = (
            (loaded.urdf, loaded.snapped > 0) if isinstance(robot, LoadedRobot) else (robot, None)
        )
        self._package_dirs = tuple(package_dirs)
        sub = Subchain(loaded, joints, ee_frame, lock)
        for k, name in enumerate(sub.urdf_joint_names()):
            if is_continuous(sub.model, k + 1):
                raise SubchainError(
                    f"robot {loaded.name!r}: kept joint {name!r} is continuous (no position "
                    "limits); the cell needs bounded revolute joints: choose another triple"
                )
        self.subchain = sub
        self.mount = mount
        self.robot_name = loaded.name
        self.urdf_path = Path(loaded.urdf)
        self.elbow = elbow
        self.base_pose: Pose2 = (float(mount.x), float(mount.y), 0.0)
        root = standing_root_placement(sub, mount)
        model, ee_frame_id, chain, signs = self._planar_chain(root, ee_axis, gravity)
        where = f"robot {loaded.name!r} ({loaded.urdf})"
        _check_link_inertias(model, where)
        self.ee_frame = model.frames[ee_frame_id].name
        self.ee_frame_id = ee_frame_id
        self._set_chain(
            model,
            root_placement=root,
            chain=chain,
            signs=signs,
            joint_names=sub.urdf_joint_names(),
            limits=(sub.lower, sub.upper, sub.velocity_limit, sub.effort_limit),
        )

    def _planar_chain(
        self, root: pin.SE3, ee_axis: str, gravity: float
    ) -> tuple[pin.Model, int, tuple[Pose2, Pose2, Pose2, Pose2], tuple[int, int, int]]:
        """The arm model (root frame, with the planar frame), its id, the chain and the signs."""
        sub = self.subchain
        name = self.robot_name
        mounted = pin.appendModel(pin.Model(), sub.model, 0, root)
        data = mounted.createData()
        q0 = sub.reduced_configuration(np.zeros(3))
        axes = joint_axes(mounted, data, q0, (1, 2, 3))  # also forward kinematics at q0
        for k in range(3):
            off = math.atan2(float(np.linalg.norm(axes[k, :2])), abs(float(axes[k, 2])))
            if off > _MOUNT_TOL:  # pragma: no cover - standing_root_placement makes it exact
                raise MountError(
                    f"robot {name!r}: joint {sub.joints[k]!r} axis is "
                    f"{np.round(axes[k], 9).tolist()} in the cell, {math.degrees(off):.6g} deg "
                    "from the plane normal"
                )
        signs = (int(np.sign(axes[0, 2])), int(np.sign(axes[1, 2])), int(np.sign(axes[2, 2])))
        pin.updateFramePlacements(mounted, data)
        ee_id = frame_id(mounted, sub.model.frames[sub.ee_frame_id].name)
        oMee = data.oMf[ee_id]
        if abs(oMee.translation[2]) > _MOUNT_TOL:  # pragma: no cover - the mount shifts it
            raise MountError(
                f"robot {name!r}: end-effector frame {sub.ee_frame!r} is at "
                f"z = {oMee.translation[2]:.6g} m, not in the cell plane z = 0"
            )
        self.ee_axis = _pick_axis(oMee.rotation, ee_axis, name, sub.ee_frame)
        u = oMee.rotation[:, _AXES[self.ee_axis]]
        phi0 = math.atan2(u[1], u[0])
        points = [data.oMi[k].translation.copy() for k in (1, 2, 3)] + [oMee.translation.copy()]
        self.axis_offsets = (float(points[0][2]), float(points[1][2]), float(points[2][2]))
        v = [points[k + 1][:2] - points[k][:2] for k in range(3)]
        if min(np.hypot(*v[0]), np.hypot(*v[1])) < 1e-6:
            raise SubchainError(
                f"robot {name!r}: two consecutive kept axes of {', '.join(sub.urdf_joint_names())} "
                "coincide (an in-plane link of length 0): the two-link IK is undefined; choose "
                "another triple (qbss-pin robots lists them)"
            )
        chain: tuple[Pose2, Pose2, Pose2, Pose2] = (
            (float(points[0][0]), float(points[0][1]), 0.0),
            (float(v[0][0]), float(v[0][1]), 0.0),
            (float(v[1][0]), float(v[1][1]), 0.0),
            (float(v[2][0]), float(v[2][1]), phi0),
        )
        # the planar frame: ee origin, rotation Rz(phi0) in the cell; attached to joint 3
        oMplanar = pin.SE3(pin.utils.rotate("z", phi0), oMee.translation.copy())
        placement = data.oMi[3].inverse() * oMplanar
        model = sub.model.copy()
        frame_name = f"{sub.ee_frame}_planar"
        ee_frame_id = model.addFrame(
            pin.Frame(frame_name, 3, sub.ee_frame_id, placement, pin.FrameType.OP_FRAME), False
        )
        model.gravity = pin.Motion(root.rotation.T @ np.array([0.0, -gravity, 0.0]), np.zeros(3))
        return model, int(ee_frame_id), chain, signs

    @property
    def locked(self) -> dict[str, float]:
        """Locked joints (URDF names) and their values [rad or m]."""
        robot = self.subchain.robot
        return {robot.urdf_joint_name(k): v for k, v in self.subchain.locked.items()}

    def display_models(self, kind: str = "collision") -> tuple[pin.Model, pin.GeometryModel]:
        """The reduced model and its geometry placed in the cell, for a viewer.

        The robot is loaded again with the meshes of ``kind`` and reduced with the same
        joints and locks: the locked links are drawn at their locked values.

        Args:
            kind: ``"collision"`` (binary STL meshes for the UR and Panda: small; the
                default) or ``"visual"`` (DAE meshes with colours: 6.7 MB per UR5, 10.5 MB
                per Panda).

        Returns:
            ``(model, geometry)``: the reduced model appended at :attr:`root_placement`
            (configuration: the three kept angles [rad]) and its geometry.
        """
        if kind not in ("visual", "collision"):
            raise ModelError(f"geometry kind {kind!r} is invalid; use 'visual' or 'collision'")
        source, snap = self._reload
        robot = load_robot(source, (kind,), self._package_dirs, snap=snap)
        sub = self.subchain
        with_geometry = Subchain(robot, sub.urdf_joint_names(), sub.ee_frame, self.locked)
        model, geometry = pin.appendModel(
            pin.Model(),
            with_geometry.model,
            pin.GeometryModel(),
            with_geometry.geometry[kind],
            0,
            self.root_placement,
        )
        return model, geometry


def _pick_axis(rotation: Array, choice: str, robot: str, frame: str) -> str:
    """The end-effector axis whose in-plane direction defines ``phi`` (see the module doc)."""
    normal = {a: abs(float(rotation[2, k])) for a, k in _AXES.items()}
    if choice == "auto":
        best = min(normal.values())
        return next(a for a in ("z", "x", "y") if normal[a] <= best + 1e-9)
    if normal[choice] > 1.0 - 1e-6:
        raise MountError(
            f"robot {robot!r}: the {choice} axis of {frame!r} is along the plane normal; it "
            "defines no in-plane orientation: choose another ee_axis (x, y, z or auto)"
        )
    return choice
