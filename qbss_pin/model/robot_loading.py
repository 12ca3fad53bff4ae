"""Load a robot from URDF (an example-robot-data short name or a file): model and meshes.

:func:`load_robot` returns a :class:`LoadedRobot`: the fixed-base Pinocchio model in the
robot's root frame and, when asked, its visual or collision geometry with every
``package://`` mesh URI resolved. Two repairs happen at loading, both found on the installed
example-robot-data 6.0 with Pinocchio 4.1 (docs/real-robots.md):

- a joint that has the same name as a link (SO-100: ``gripper``; the fixed joint
  ``gripperStator`` of the Z1) is renamed ``<name>_joint``: ``pin.buildReducedModel`` with
  geometry and ``pin.appendModel`` fail on such names ("Several frames match the filter");
  the URDF name of a moving joint is accepted everywhere;
- URDFs that write right angles with few digits (xArm7: ``rpy="1.5708 0 0"``, 3.7e-6 rad
  off) get exact right angles (:func:`snap_right_angles`), otherwise no joint triple of the
  robot is parallel to 1e-9 rad.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from qbss_pin.errors import ModelError, UnknownRobotError
from qbss_pin.model.robot_registry import RobotFiles, robot_files, robots_root

#: Geometry kinds :func:`load_robot` can load.
GEOMETRY_KINDS = ("visual", "collision")


@dataclass
class LoadedRobot:
    """A robot as loaded from URDF (kinematics, optionally geometry), in its root frame.

    Attributes:
        name: Registry short name, or the URDF file stem for a file given by path.
        urdf: The URDF file.
        package_dirs: Folders used to resolve ``package://`` mesh URIs.
        model: Kinematic and dynamic model (fixed base; Pinocchio's default gravity, -z).
        geometry: Loaded geometry models by kind (``"visual"``, ``"collision"``).
        default_ee_frame: The registry's end-effector frame for this robot, or ``None``.
        renamed_joints: Joints renamed because a link has the same name (URDF name -> new
            name, e.g. SO-100 ``gripper`` -> ``gripper_joint``).
        snapped: Number of placements snapped to exact right angles at loading.
    """

    name: str
    urdf: Path
    package_dirs: tuple[Path, ...]
    model: pin.Model
    geometry: dict[str, pin.GeometryModel] = field(default_factory=dict)
    default_ee_frame: str | None = None
    renamed_joints: dict[str, str] = field(default_factory=dict)
    snapped: int = 0

    def joint_name(self, name: str) -> str:
        """The model's name of a joint given by its URDF name (see :attr:`renamed_joints`)."""
        return self.renamed_joints.get(name, name)

    def urdf_joint_name(self, name: str) -> str:
        """The URDF name of a joint given by its model name (inverse of :meth:`joint_name`)."""
        for urdf_name, model_name in self.renamed_joints.items():
            if model_name == name:
                return urdf_name
        return name

    def joint_names(self) -> list[str]:
        """Names of the model's joints, base to tip (``universe`` excluded)."""
        return [self.model.names[j] for j in range(1, self.model.njoints)]


def robot_source_files(
    robot: str | os.PathLike[str],
    package_dirs: Sequence[str | os.PathLike[str]] = (),
) -> RobotFiles:
    """The files of a robot given by short name (``"ur5"``) or by the path of a URDF file.

    Args:
        robot: An example-robot-data short name (see
            :func:`~qbss_pin.model.robot_registry.available_robots`) or a URDF path (any
            string ending in ``.urdf``, or a path object).
        package_dirs: Extra folders for ``package://`` URIs of a URDF given by path (the
            installed example-robot-data folders are always searched after them).

    Raises:
        UnknownRobotError: An unknown short name (the message lists the available ones).
        ModelError: A URDF path that does not exist.
    """
    if isinstance(robot, str) and not robot.lower().endswith(".urdf"):
        return robot_files(robot)
    path = Path(robot)
    if not path.is_file():
        raise ModelError(f"URDF file not found: {path}")
    dirs = [Path(p) for p in package_dirs]
    try:
        root = robots_root()
        dirs += [root.parent.parent, root]
    except UnknownRobotError:
        pass
    return RobotFiles(path.stem, path, None, (*dirs, path.parent), None, "arm")


def check_urdf_file(path: Path) -> None:
    """Raise :class:`ModelError` unless ``path`` is a readable, well-formed URDF document.

    The file is parsed with the standard XML parser first, so that a malformed document is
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


def load_robot(
    robot: str | os.PathLike[str] | RobotFiles,
    geometry: Sequence[str] = (),
    package_dirs: Sequence[str | os.PathLike[str]] = (),
    snap: bool | None = None,
) -> LoadedRobot:
    """Load a robot's model and (optionally) its visual and/or collision geometry.

    Args:
        robot: A registry short name (``"ur5"``, ``"panda"``, ...), resolved files, or the
            path of a URDF file.
        geometry: Geometry kinds to load, among ``"visual"`` and ``"collision"``. Mesh
            loading dominates the cost (about 0.4 s for a UR5, more for a Panda's DAE files).
        package_dirs: Extra folders for ``package://`` URIs of a URDF given by path.
        snap: Snap near-right-angle placements to exact ones (:func:`snap_right_angles`);
            default: the registry's choice (xArm7, iCub), no for a file path.

    Raises:
        UnknownRobotError: ``robot`` is an unknown short name.
        ModelError: The URDF is missing or malformed, or Pinocchio cannot load it or its
            meshes.
    """
    files = robot if isinstance(robot, RobotFiles) else robot_source_files(robot, package_dirs)
    kinds = tuple(geometry)
    for kind in kinds:
        if kind not in GEOMETRY_KINDS:
            raise ModelError(f"geometry kind {kind!r} is invalid; use {', '.join(GEOMETRY_KINDS)}")
    check_urdf_file(files.urdf)
    urdf = str(files.urdf)
    types = {"visual": pin.GeometryType.VISUAL, "collision": pin.GeometryType.COLLISION}
    loaded: dict[str, pin.GeometryModel] = {}
    try:
        if kinds:
            # buildModelsFromUrdf returns the geometry models in the order of geometry_types
            built = pin.buildModelsFromUrdf(
                urdf,
                package_dirs=[str(p) for p in files.package_dirs],
                geometry_types=[types[k] for k in kinds],
            )
            model = built[0]
            loaded = dict(zip(kinds, built[1:], strict=True))
        else:
            model = pin.buildModelFromUrdf(urdf)
    except Exception as exc:  # Pinocchio raises several unrelated types
        detail = " ".join(str(exc).split())
        raise ModelError(f"cannot load robot {files.name!r} from {urdf}: {detail}") from exc
    do_snap = files.snap if snap is None else snap
    snapped = snap_right_angles(model, list(loaded.values())) if do_snap else 0
    renamed = _rename_joints_named_like_links(model)
    return LoadedRobot(
        files.name, files.urdf, tuple(files.package_dirs), model, loaded, files.ee_frame,
        renamed, snapped,
    )  # fmt: skip


def _rename_joints_named_like_links(model: pin.Model) -> dict[str, str]:
    """Rename (in place) joints whose name is also a non-joint frame's; return the map."""
    others = {f.name for f in model.frames if f.type != pin.FrameType.JOINT}
    taken = {f.name for f in model.frames} | set(model.names)
    renamed: dict[str, str] = {}
    for j in range(1, model.njoints):
        old = model.names[j]
        if old not in others:
            continue
        new = f"{old}_joint"
        while new in taken:
            new += "_"
        taken.add(new)
        model.names[j] = new
        for k in range(len(model.frames)):
            frame = model.frames[k]
            if frame.type == pin.FrameType.JOINT and frame.name == old and frame.parentJoint == j:
                frame.name = new
                model.frames[k] = frame
        renamed[old] = new
    # fixed joints named like their link (Z1: gripperStator): appendModel refuses such names
    bodies = {f.name for f in model.frames if f.type == pin.FrameType.BODY}
    for k in range(len(model.frames)):
        frame = model.frames[k]
        if frame.type == pin.FrameType.FIXED_JOINT and frame.name in bodies:
            new = f"{frame.name}_joint"
            while new in taken:
                new += "_"
            taken.add(new)
            frame.name = new
            model.frames[k] = frame
    return renamed


def snap_right_angles(
    model: pin.Model,
    geometry_models: Sequence[pin.GeometryModel] = (),
    tolerance: float = 1e-4,
) -> int:
    """Make near-right-angle placement rotations exact, in place.

    Every joint, frame and geometry placement whose rotation is within ``tolerance`` (largest
    entry-wise distance) of a signed permutation matrix gets that matrix exactly.
    Translations, inertias and limits are untouched.

    Args:
        model: The model to modify.
        geometry_models: Geometry models of ``model`` to modify the same way.
        tolerance: Largest entry-wise distance to snap (dimensionless, about an angle [rad]).

    Returns:
        The number of placements changed.
    """

    def snapped(placement: pin.SE3) -> pin.SE3 | None:
        R = placement.rotation
        P = np.round(R)
        exact = (np.abs(P).sum(axis=0) == 1).all() and (np.abs(P).sum(axis=1) == 1).all()
        if not exact or np.array_equal(P, R) or np.abs(R - P).max() > tolerance:
            return None
        return pin.SE3(P, placement.translation.copy())

    changed = 0
    for j in range(1, model.njoints):
        new = snapped(model.jointPlacements[j])
        if new is not None:
            model.jointPlacements[j] = new
            changed += 1
    for k in range(len(model.frames)):
        frame = model.frames[k]
        new = snapped(frame.placement)
        if new is not None:
            frame.placement = new
            model.frames[k] = frame
            changed += 1
    for geometry in geometry_models:
        for obj in geometry.geometryObjects:
            new = snapped(obj.placement)
            if new is not None:
                obj.placement = new
                changed += 1
    return changed


def frame_id(model: pin.Model, name: str) -> int:
    """Id of the frame called ``name``, unambiguously.

    If several frames share the name (a joint and a link, as the SO-100's ``gripper``), the
    first of BODY, OP_FRAME, FIXED_JOINT, JOINT, SENSOR is returned. (``model.getFrameId``
    raises ``ValueError`` in that case and returns ``len(model.frames)`` for an unknown name.)

    Raises:
        KeyError: No frame has that name.
    """
    for kind in (
        pin.FrameType.BODY,
        pin.FrameType.OP_FRAME,
        pin.FrameType.FIXED_JOINT,
        pin.FrameType.JOINT,
        pin.FrameType.SENSOR,
    ):
        if model.existFrame(name, kind):
            return int(model.getFrameId(name, kind))
    raise KeyError(name)
