"""Cell description files: which two arms, where, holding which object.

A cell file is TOML; ``qbss_pin/model/cells/*.toml`` are the shipped ones (``default``,
``light``, ``asymmetric``, ``long-reach``, and the real-robot cells ``ur5-pair``,
``panda-pair``, ``ur5-panda``). An arm is either a planar URDF (three revolute joints about
z, placed by ``base``) or the planar sub-chain of a spatial robot (placed by ``mount``).
Every key::

    name = "light"
    description = "..."
    package_dirs = ["../my_ws/src"]   # optional: folders searched for package://NAME/...

    [arm1]                           # the left arm (arm 1), a planar URDF
    urdf = "arm_light.urdf"          # shipped name, path relative to this file, or
                                     # package://pkg/urdf/arm.urdf
    base = [-0.55, 0.7, 0.0]         # pose of the URDF root: x [m], y [m], yaw [rad]
    ee_frame = "end_effector"        # end-effector frame, attached to the third joint
    elbow = -1                       # IK branch: sign of the elbow angle (+1 or -1)

    [arm2]                           # the right arm (arm 2): a robot's planar sub-chain
    robot = "ur5"                    # example-robot-data short name (qbss-pin robots), or
                                     # urdf = "..." (any robot's URDF, as above)
    joints = ["shoulder_lift_joint", "elbow_joint", "wrist_1_joint"]
                                     # the planar chain, base to tip (default: the robot's
                                     # preset); their axes must be (anti)parallel
    ee_frame = "tool0"               # default: the robot's tool frame (registry)
    ee_axis = "auto"                 # ee-frame axis whose in-plane direction is phi:
                                     # "auto" (closest to the plane, z first), "x", "y", "z"
    elbow = 1                        # IK branch: sign of sin(in-plane angle link 1 -> 2)
    meshes = "collision"             # viewer meshes: "collision" (STL, small) or "visual"
    [arm2.lock]                      # locked joints [rad]; the others at neutral (0
    wrist_2_joint = 1.5707963267948966   # projected onto the joint's limits)
    [arm2.mount]                     # where the robot stands (its root z along cell +y)
    x = 0.6                          # root origin in the cell plane [m]
    y = 0.0                          # height of its floor or pedestal top [m]
    facing = "-x"                    # "+x" or "-x": the side its arm reaches towards

    [object]
    mass = 0.5                       # [kg], > 0
    size = [0.4, 0.08, 0.05]         # box edges x, y, z [m] (viewer; default inertia)
    inertia = 0.0069                 # I_zz [kg m^2], > 0; optional: m (a^2 + b^2) / 12

    [grasp]
    offsets = [[-0.2, 0.0], [0.2, 0.0]]   # grasp points r_i in the object frame [m]
    angles = [0.0, 3.141592653589793]     # end-effector orientation psi_i [rad]

    [motors]                         # optional: DCMotor fields, applied to all six motors
    gear_ratio = 0.01                # (omit the section for the default motors)
    current_limit = 10.0             # optional: I_max [A] of the current-limiting drives

    gravity = 9.81                   # optional, top level: along world -y [m/s^2]

``package://PKG/rest`` resolves to ``DIR/PKG/rest`` for the first ``DIR`` of
``package_dirs`` (relative to the file), then of ``$ROS_PACKAGE_PATH``, that holds it; the
meshes of a robot URDF are resolved the same way, then in the installed example-robot-data.
Unknown sections or keys, wrong types and out-of-range values raise
:class:`~qbss_pin.errors.CellDescriptionError` naming the file and the key; an unknown robot
raises :class:`~qbss_pin.errors.UnknownRobotError`; a URDF that is not a planar 3R arm raises
:class:`~qbss_pin.errors.ModelError` (see :class:`~qbss_pin.model.planar_arm.PlanarArm`),
and joints, locks or frames that make no planar sub-chain a
:class:`~qbss_pin.errors.SubchainError` (see :class:`~qbss_pin.model.subchain_arm.SubchainArm`).
"""

from __future__ import annotations

import functools
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from qbss_pin.errors import CellDescriptionError, ModelError, ParameterError, UnknownRobotError
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.mount import FACINGS, StandingMount
from qbss_pin.model.planar_arm import PlanarArm
from qbss_pin.model.resources import shipped_urdfs, urdf_directory
from qbss_pin.model.rigid_object import RigidObject
from qbss_pin.model.robot_loading import load_robot, robot_source_files
from qbss_pin.model.robot_registry import robot_files
from qbss_pin.model.subchain_arm import SubchainArm
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.text_file import read_text_file

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

Pose2 = tuple[float, float, float]

_TOP_KEYS = ("name", "description", "package_dirs", "gravity")
#: Keys of an arm: both kinds, a planar URDF only, a robot sub-chain only.
_ARM_KEYS = ("urdf", "ee_frame", "elbow")
_PLANAR_ARM_KEYS = ("base",)
_SUBCHAIN_ARM_KEYS = ("robot", "joints", "lock", "ee_axis", "meshes", "mount")
_MOUNT_KEYS = ("x", "y", "facing")
_ARM_SECTION = (*_ARM_KEYS, *_PLANAR_ARM_KEYS, *_SUBCHAIN_ARM_KEYS)
_SECTIONS: dict[str, tuple[str, ...]] = {
    "arm1": _ARM_SECTION,
    "arm2": _ARM_SECTION,
    "object": ("mass", "size", "inertia"),
    "grasp": ("offsets", "angles"),
    "motors": tuple(f.name for f in fields(DCMotor)),
}
_REQUIRED: dict[str, tuple[str, ...]] = {
    "object": ("mass", "size"),
    "grasp": ("offsets", "angles"),
}


@dataclass(frozen=True)
class ArmDescription:
    """One arm of a cell file: a planar URDF (``base``) or a robot sub-chain (``mount``).

    Attributes:
        urdf: The URDF entry as written (shipped name, relative path or package:// URI), or
            the robot's short name for a ``robot`` arm.
        urdf_path: The resolved URDF file.
        base: Pose ``(x, y, yaw)`` of the URDF root in the world [m, m, rad] (planar URDF;
            for a sub-chain ``(mount.x, mount.y, 0)``).
        ee_frame: Name of the end-effector frame (``None``: the robot's default).
        elbow: IK branch, +1 or -1.
        robot: The example-robot-data short name, or ``None``.
        mount: Where a sub-chain's robot stands, or ``None`` for a planar URDF.
        joints: The sub-chain's three joints (``None``: the robot's preset).
        lock: Locked joints' values [rad] by name (the others at neutral).
        ee_axis: End-effector axis defining ``phi`` (``"auto"``, ``"x"``, ``"y"``, ``"z"``).
        meshes: Geometry the viewer shows: ``"collision"`` or ``"visual"``.
        package_dirs: Folders for ``package://`` URIs (the cell file's ``package_dirs``).
    """

    urdf: str
    urdf_path: Path
    base: Pose2
    ee_frame: str | None = "end_effector"
    elbow: int = 1
    robot: str | None = None
    mount: StandingMount | None = None
    joints: tuple[str, str, str] | None = None
    lock: dict[str, float] = field(default_factory=dict)
    ee_axis: str = "auto"
    meshes: str = "collision"
    package_dirs: tuple[Path, ...] = ()

    @property
    def is_subchain(self) -> bool:
        """Whether the arm is a spatial robot's planar sub-chain (it has a ``mount``)."""
        return self.mount is not None

    def build(self, gravity: float = 9.81, urdf_path: Path | None = None) -> Any:
        """The :class:`~qbss_pin.model.planar_arm.PlanarArm` of this description.

        Args:
            gravity: Magnitude of gravity along world ``-y`` [m/s^2].
            urdf_path: Read this URDF instead of :attr:`urdf_path` (a perturbed copy, see
                :mod:`qbss_pin.sweeps.cell_variation`).

        Returns:
            A :class:`~qbss_pin.model.planar_arm.PlanarArm`, or a
            :class:`~qbss_pin.model.subchain_arm.SubchainArm` for a sub-chain.
        """
        path = self.urdf_path if urdf_path is None else urdf_path
        if self.mount is None:
            ee = self.ee_frame or "end_effector"
            return PlanarArm(path, self.base, ee_frame=ee, elbow=self.elbow, gravity=gravity)
        if self.robot is not None and urdf_path is None:
            source: Any = self.robot
        else:
            files = robot_source_files(self.urdf_path, self.package_dirs)
            if self.robot is not None:
                files = robot_files(self.robot)
            source = load_robot(replace(files, urdf=path), (), self.package_dirs)
        arm = SubchainArm(
            source,
            self.mount,
            joints=self.joints,
            lock=self.lock,
            ee_frame=self.ee_frame,
            elbow=self.elbow,
            gravity=gravity,
            ee_axis=self.ee_axis,
            package_dirs=self.package_dirs,
        )
        arm.display_geometry = self.meshes
        return arm


@dataclass(frozen=True)
class CellDescription:
    """A validated cell file (see the module docstring).

    Attributes:
        name: Cell name.
        description: One line for ``qbss-pin list``.
        arms: Arm 1 (left) and arm 2 (right).
        rigid_object: The carried object.
        grasp_offsets: ``r_i`` (2,) in the object frame [m], per arm.
        grasp_angles: ``psi_i`` [rad], per arm.
        motor: The motor used for all six joints.
        gravity: Along world ``-y`` [m/s^2].
        source: The file it was read from.

    Examples:
        >>> import qbss_pin as qp
        >>> description = qp.load_cell_description("light")
        >>> description.name, description.rigid_object.mass  # [kg]
        ('light', 0.5)
    """

    name: str
    description: str
    arms: tuple[ArmDescription, ArmDescription]
    rigid_object: RigidObject
    grasp_offsets: tuple[tuple[float, float], tuple[float, float]]
    grasp_angles: tuple[float, float]
    motor: DCMotor = field(default_factory=DCMotor)
    gravity: float = 9.81
    source: str = "<text>"

    def build(self, motors: bool = True) -> Any:
        """The :class:`~qbss_pin.model.cooperative_cell.CooperativeCell` of this description.

        Args:
            motors: Include the motors (reflected inertia and damping).

        Raises:
            ModelError: A URDF is not a planar 3R arm (missing file, malformed XML, wrong
                joints, non-planar axes, missing end-effector frame, bad masses/inertias), or
                a robot arm's joints, locks, frame or mount make no planar sub-chain (a
                subclass: SubchainError, UnknownJointError, NonParallelAxesError, ...).
        """
        return self.assemble(self.build_arms(), motors=self.motor if motors else None)

    def build_arms(self, urdf_paths: tuple[Path, Path] | None = None) -> tuple[Any, Any]:
        """The two arms (:class:`~qbss_pin.model.planar_arm.PlanarArm` or a subclass).

        Args:
            urdf_paths: Read these URDFs instead of the described ones (perturbed copies).

        Raises:
            ModelError: An arm cannot be built (the message starts with the cell file and
                the arm; the class says why: UnknownRobotError, SubchainError, ...).
        """
        arms = []
        for i, arm in enumerate(self.arms):
            try:
                arms.append(arm.build(self.gravity, None if urdf_paths is None else urdf_paths[i]))
            except ModelError as exc:
                raise _with_prefix(exc, f"cell {self.source}: arm{i + 1}: ") from exc
        return arms[0], arms[1]

    def assemble(
        self,
        arms: tuple[Any, Any],
        motors: Any = None,
        rigid_object: RigidObject | None = None,
    ) -> Any:
        """The cell of two built arms with this description's object, grasps and gravity.

        Args:
            arms: From :meth:`build_arms`.
            motors: One :class:`DCMotor`, six, or ``None`` (no motors).
            rigid_object: Another object than the described one (a perturbed copy).
        """
        from qbss_pin.model.cooperative_cell import CooperativeCell

        return CooperativeCell.from_arms(
            arms,
            self.rigid_object if rigid_object is None else rigid_object,
            grasp_offsets=self.grasp_offsets,
            grasp_angles=self.grasp_angles,
            motors=motors,
            gravity=self.gravity,
        )


# ---------------------------------------------------------------------- shipped cells
@functools.cache  # the package does not move while it runs
def shipped_cells_directory() -> Path:
    """Folder of the shipped cell files."""
    return Path(__file__).resolve().parent / "cells"


def shipped_cells() -> list[str]:
    """Names of the shipped cells (``qbss-pin list`` prints them with their descriptions).

    Examples:
        >>> import qbss_pin as qp
        >>> qp.shipped_cells()
        ['asymmetric', 'default', 'light', 'long-reach', 'panda-pair', 'ur5-pair', 'ur5-panda']
    """
    return sorted(p.stem for p in shipped_cells_directory().glob("*.toml"))


def cell_path(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    """Path of a shipped cell (by name) or of a cell file.

    Args:
        name_or_path: A shipped name (``light``) or a path to a ``.toml`` file.
        relative_to: Folder that a relative path is resolved against (default: the
            current folder).

    Raises:
        CellDescriptionError: Neither a shipped name nor an existing file (lists the
            shipped cells).
    """
    return shipped_or_file(
        name_or_path, shipped_cells_directory(), shipped_cells, "cell", relative_to
    )


def shipped_or_file(
    name_or_path: str | Path,
    directory: Path,
    names: Callable[[], list[str]],
    kind: str,
    relative_to: Path | None = None,
) -> Path:
    """A file path as it is (it must exist), else ``directory / NAME.toml`` of a shipped one.

    Args:
        name_or_path: A shipped name or a path (one ending in ``.toml``, with a folder, or
            an existing file).
        directory: The shipped files' folder.
        names: The shipped names, for the message.
        kind: What the file is (``"cell"``, ``"spatial cell"``), for the message.
        relative_to: Folder a relative path is resolved against (default: the current one).

    Raises:
        CellDescriptionError: Neither a shipped name nor an existing file.
    """
    text = str(name_or_path)
    candidate = Path(text)
    if relative_to is not None and not candidate.is_absolute():
        candidate = relative_to / candidate
    if text.endswith(".toml") or "/" in text or os.sep in text or candidate.is_file():
        if not candidate.is_file():
            raise CellDescriptionError(f"{kind} file not found: {candidate}")
        return candidate
    shipped = directory / f"{text}.toml"
    if text and shipped.is_file():
        return shipped
    raise CellDescriptionError(
        f"unknown {kind} {text!r}: not a file, and not one of the shipped {kind}s: "
        f"{', '.join(names())}"
    )


@checked_arguments
def load_cell_description(name_or_path: str | Path) -> CellDescription:
    """Read and validate a shipped cell or a cell file (URDF files are not parsed yet).

    Raises:
        CellDescriptionError: Missing or malformed file, unknown or missing key, wrong type
            or out-of-range value, unresolvable URDF (the message names file and key).

    Examples:
        >>> import qbss_pin as qp
        >>> qp.load_cell_description("default").grasp_offsets  # per arm, object frame [m]
        ((-0.25, 0.0), (0.25, 0.0))
    """
    path = cell_path(name_or_path)
    text = read_text_file(path, CellDescriptionError, "cell")
    return cell_description_from_text(text, str(path), base_dir=path.parent)


@checked_arguments
def load_cell(name_or_path: str | Path, motors: bool = True) -> Any:
    """The :class:`~qbss_pin.model.cooperative_cell.CooperativeCell` of a shipped cell or cell file.

    Args:
        name_or_path: A shipped name (``default``, ``light``, ...) or a ``.toml`` path.
        motors: Include the motors (reflected inertia and damping).

    Raises:
        CellDescriptionError: The cell file is invalid (see :func:`load_cell_description`).
        ModelError: A URDF is not a planar 3R arm.

    Examples:
        >>> import qbss_pin as qp
        >>> cell = qp.load_cell("ur5-pair")  # two UR5s from example-robot-data, standing
        >>> [(type(arm).__name__, arm.joint_names) for arm in cell.arms][0]
        ('SubchainArm', ('shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint'))
    """
    return load_cell_description(name_or_path).build(motors=motors)


def cell_description_from_text(
    text: str, where: str = "<text>", base_dir: Path | None = None
) -> CellDescription:
    """Validated :class:`CellDescription` from TOML text.

    Args:
        text: The TOML document.
        where: Name of the source used in messages.
        base_dir: Folder that relative URDF paths and package_dirs resolve against
            (default: the current folder).
    """
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CellDescriptionError(f"{where}: not valid TOML: {exc}") from exc
    base = base_dir if base_dir is not None else Path.cwd()
    bad = CellDescriptionError
    for key, value in table.items():
        if isinstance(value, dict):
            if key not in _SECTIONS:
                valid = ", ".join(f"[{s}]" for s in _SECTIONS)
                raise bad(f"{where}: unknown section [{key}]; valid sections: {valid}")
            for sub in value:
                if sub not in _SECTIONS[key]:
                    raise bad(
                        f"{where}: unknown key {sub!r} in [{key}]; valid keys: "
                        f"{', '.join(_SECTIONS[key])}"
                    )
        elif key not in _TOP_KEYS:
            raise bad(
                f"{where}: unknown key {key!r} at the top level; valid keys: "
                f"{', '.join(_TOP_KEYS)} and the sections "
                f"{', '.join(f'[{s}]' for s in _SECTIONS)}"
            )
    for section, keys in _REQUIRED.items():
        if section not in table:
            raise bad(f"{where}: missing section [{section}] (keys: {', '.join(keys)})")
        for key in keys:
            if key not in table[section]:
                raise bad(f"{where}: missing key {section}.{key}")

    name = _string(table, "name", where, default=Path(where).stem)
    description = _string(table, "description", where, default="")
    package_dirs = _package_dirs(table.get("package_dirs", []), where, base)
    gravity = _number(table.get("gravity", 9.81), "gravity", where, minimum=0.0)

    arms = tuple(_arm(table[label], label, where, base, package_dirs) for label in ("arm1", "arm2"))

    obj = table["object"]
    mass = _number(obj["mass"], "object.mass", where, positive=True)
    size = _vector(obj["size"], 3, "object.size", where, positive=True)
    try:
        if "inertia" in obj:
            inertia = _number(obj["inertia"], "object.inertia", where, positive=True)
            rigid = RigidObject(mass=mass, inertia=inertia, size=size)  # type: ignore[arg-type]
        else:
            rigid = RigidObject.box(mass, size)  # type: ignore[arg-type]
    except ParameterError as exc:
        raise bad(f"{where}: [object]: {exc}") from exc

    grasp = table["grasp"]
    offsets = grasp["offsets"]
    if not isinstance(offsets, list) or len(offsets) != 2:
        raise bad(
            f"{where}: grasp.offsets = {offsets!r} must be two points [[x1, y1], [x2, y2]] [m]"
        )
    r1 = _vector(offsets[0], 2, "grasp.offsets[0]", where)
    r2 = _vector(offsets[1], 2, "grasp.offsets[1]", where)
    if math.hypot(r1[0] - r2[0], r1[1] - r2[1]) < 1e-6:
        raise bad(
            f"{where}: grasp.offsets: the two grasp points coincide ({r1}); the grasp matrix "
            "needs distinct points"
        )
    angles = _vector(grasp["angles"], 2, "grasp.angles", where)

    motor = DCMotor()
    if "motors" in table:
        kwargs = {}
        for key, value in table["motors"].items():
            kwargs[key] = _number(value, f"motors.{key}", where)
        try:
            motor = DCMotor(**kwargs)
        except ParameterError as exc:
            raise bad(f"{where}: [motors]: {exc}") from exc

    return CellDescription(
        name=name,
        description=description,
        arms=arms,  # type: ignore[arg-type]
        rigid_object=rigid,
        grasp_offsets=(r1, r2),  # type: ignore[arg-type]
        grasp_angles=angles,  # type: ignore[arg-type]
        motor=motor,
        gravity=gravity,
        source=where,
    )


# ---------------------------------------------------------------------- helpers
def _with_prefix(exc: ModelError, prefix: str) -> ModelError:
    """A copy of a one-message ModelError (or subclass) with ``prefix`` before its message."""
    try:
        return type(exc)(prefix + str(exc))
    except TypeError:  # pragma: no cover - every ModelError subclass takes one message
        return ModelError(prefix + str(exc))


def _arm(
    table: dict[str, Any], label: str, where: str, base: Path, package_dirs: list[Path]
) -> ArmDescription:
    bad = CellDescriptionError
    if "mount" in table and "base" in table:
        raise bad(
            f"{where}: [{label}] has both base (a planar URDF's root pose) and mount (where a "
            "robot's sub-chain stands); give one"
        )
    if "mount" not in table:
        extra = [k for k in _SUBCHAIN_ARM_KEYS if k in table]
        if extra:
            raise bad(
                f"{where}: {label}.{extra[0]} belongs to a robot sub-chain arm, which needs "
                f"{label}.mount (x, y, facing); a planar URDF arm has the keys "
                f"{', '.join((*_ARM_KEYS, *_PLANAR_ARM_KEYS))}"
            )
        if "urdf" not in table or "base" not in table:
            raise bad(
                f"{where}: [{label}] needs urdf and base (a planar URDF arm), or robot (or "
                "urdf) and mount (a robot's planar sub-chain)"
            )
    elbow = table.get("elbow", 1)
    if isinstance(elbow, bool) or elbow not in (1, -1):
        raise bad(f"{where}: {label}.elbow = {elbow!r} is invalid: use 1 or -1")
    if "mount" in table:
        return _subchain_arm(table, label, where, base, package_dirs, int(elbow))
    urdf = table["urdf"]
    if not isinstance(urdf, str) or not urdf.strip():
        raise bad(
            f"{where}: {label}.urdf = {urdf!r} must be a non-empty string: a shipped URDF "
            f"({', '.join(shipped_urdfs())}), a path relative to the cell file, or "
            "package://PKG/path.urdf"
        )
    path = resolve_urdf(urdf, base, package_dirs, f"{where}: {label}.urdf")
    pose = _vector(table["base"], 3, f"{label}.base", where)
    ee = table.get("ee_frame", "end_effector")
    if not isinstance(ee, str) or not ee:
        raise bad(f"{where}: {label}.ee_frame = {ee!r} must be a frame name")
    return ArmDescription(urdf, path, pose, ee, int(elbow))  # type: ignore[arg-type]


def _subchain_arm(
    table: dict[str, Any],
    label: str,
    where: str,
    base: Path,
    package_dirs: list[Path],
    elbow: int,
) -> ArmDescription:
    """The :class:`ArmDescription` of a robot sub-chain arm (``robot`` or ``urdf``, ``mount``)."""
    bad = CellDescriptionError
    if ("robot" in table) == ("urdf" in table):
        raise bad(
            f"{where}: [{label}] with a mount needs exactly one of robot (an example-robot-data "
            "short name, see qbss-pin robots) and urdf (the path of a robot's URDF)"
        )
    robot = table.get("robot")
    if robot is not None:
        if not isinstance(robot, str) or not robot.strip():
            raise bad(f"{where}: {label}.robot = {robot!r} must be a robot's short name")
        try:
            files = robot_files(robot)
        except UnknownRobotError as exc:
            raise UnknownRobotError(f"{where}: {label}.robot = {robot!r}: {exc}") from exc
        entry, path = files.name, files.urdf
    else:
        entry = table["urdf"]
        if not isinstance(entry, str) or not entry.strip():
            raise bad(f"{where}: {label}.urdf = {entry!r} must be the path of a robot's URDF")
        path = resolve_urdf(entry, base, package_dirs, f"{where}: {label}.urdf")
    mount = _mount(table["mount"], label, where)
    joints = table.get("joints")
    if joints is not None and (
        not isinstance(joints, list)
        or len(joints) != 3
        or not all(isinstance(j, str) and j for j in joints)
    ):
        raise bad(
            f"{where}: {label}.joints = {joints!r} must be three joint names, base to tip "
            "(qbss-pin robots NAME lists a robot's qualifying triples)"
        )
    lock = table.get("lock", {})
    if not isinstance(lock, dict):
        raise bad(f"{where}: {label}.lock = {lock!r} must be a table of joint = value [rad]")
    values = {str(k): _number(v, f"{label}.lock.{k}", where) for k, v in lock.items()}
    ee = table.get("ee_frame")
    if ee is not None and (not isinstance(ee, str) or not ee):
        raise bad(f"{where}: {label}.ee_frame = {ee!r} must be a frame name")
    ee_axis = table.get("ee_axis", "auto")
    if ee_axis not in ("auto", "x", "y", "z"):
        raise bad(f"{where}: {label}.ee_axis = {ee_axis!r} is invalid; use auto, x, y or z")
    meshes = table.get("meshes", "collision")
    if meshes not in ("collision", "visual"):
        raise bad(
            f"{where}: {label}.meshes = {meshes!r} is invalid; use collision (STL, small run.html)"
            " or visual"
        )
    return ArmDescription(
        urdf=entry,
        urdf_path=path,
        base=(mount.x, mount.y, 0.0),
        ee_frame=ee,
        elbow=elbow,
        robot=None if robot is None else entry,
        mount=mount,
        joints=None if joints is None else (joints[0], joints[1], joints[2]),
        lock=values,
        ee_axis=ee_axis,
        meshes=meshes,
        package_dirs=tuple(package_dirs),
    )


def _mount(value: Any, label: str, where: str) -> StandingMount:
    """The ``[armN.mount]`` table as a :class:`StandingMount`."""
    bad = CellDescriptionError
    if not isinstance(value, dict):
        raise bad(
            f"{where}: {label}.mount = {value!r} must be a table: x [m], y [m], facing "
            "('+x' or '-x')"
        )
    for key in value:
        if key not in _MOUNT_KEYS:
            raise bad(
                f"{where}: unknown key {key!r} in [{label}.mount]; valid keys: "
                f"{', '.join(_MOUNT_KEYS)}"
            )
    for key in _MOUNT_KEYS:
        if key not in value:
            raise bad(f"{where}: missing key {label}.mount.{key} (x [m], y [m], facing)")
    facing = value["facing"]
    if facing not in FACINGS:
        raise bad(
            f"{where}: {label}.mount.facing = {facing!r} is invalid; use '+x' (the robot reaches "
            "towards +x) or '-x'"
        )
    x = _number(value["x"], f"{label}.mount.x", where)
    y = _number(value["y"], f"{label}.mount.y", where)
    return StandingMount(x, y, facing)


def resolve_urdf(entry: str, base: Path, package_dirs: list[Path], where: str) -> Path:
    """The URDF file named by a cell entry.

    Args:
        entry: ``package://PKG/rest``, a path (absolute, or relative to ``base``), or the
            name of a shipped URDF (``arm_light`` or ``arm_light.urdf``).
        base: Folder of the cell file.
        package_dirs: Folders searched for ``package://`` URIs (``$ROS_PACKAGE_PATH`` is
            searched after them).
        where: Prefix of error messages (file and key).

    Raises:
        CellDescriptionError: Nothing found; the message lists what was tried.
    """
    if entry.startswith("package://"):
        rest = entry[len("package://") :]
        if "/" not in rest or rest.startswith("/"):
            raise CellDescriptionError(
                f"{where} = {entry!r}: a package URI must be package://PKG/path/to/file.urdf"
            )
        searched = [*package_dirs, *_ros_package_path()]
        for folder in searched:
            candidate = folder / rest
            if candidate.is_file():
                return candidate
        tried = ", ".join(str(d) for d in searched) or "none (set package_dirs or ROS_PACKAGE_PATH)"
        raise CellDescriptionError(
            f"{where} = {entry!r}: package {rest.split('/')[0]!r} file not found in the package "
            f"folders: {tried}"
        )
    candidate = Path(entry).expanduser()
    if not candidate.is_absolute():
        candidate = base / candidate
    if candidate.exists():
        return candidate  # PlanarArm reports a directory or an unreadable file
    shipped = entry if entry.endswith(".urdf") else f"{entry}.urdf"
    if "/" not in entry and (urdf_directory() / shipped).is_file():
        return urdf_directory() / shipped
    raise CellDescriptionError(
        f"{where} = {entry!r}: URDF file not found (looked for {candidate} and for a shipped "
        f"URDF; shipped: {', '.join(shipped_urdfs())})"
    )


def _ros_package_path() -> list[Path]:
    value = os.environ.get("ROS_PACKAGE_PATH", "")
    return [Path(p) for p in value.split(os.pathsep) if p]


def _package_dirs(value: Any, where: str, base: Path) -> list[Path]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise CellDescriptionError(
            f"{where}: package_dirs = {value!r} must be a list of folder paths (strings)"
        )
    return [p if p.is_absolute() else base / p for p in (Path(v).expanduser() for v in value)]


def _string(table: dict[str, Any], key: str, where: str, default: str) -> str:
    value = table.get(key, default)
    if not isinstance(value, str):
        raise CellDescriptionError(f"{where}: {key} = {value!r} must be a string")
    return value


def _number(
    value: Any,
    key: str,
    where: str,
    positive: bool = False,
    minimum: float | None = None,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CellDescriptionError(f"{where}: {key} = {value!r} must be a number")
    x = float(value)
    if not math.isfinite(x):
        raise CellDescriptionError(f"{where}: {key} = {value!r} must be finite")
    if positive and not x > 0:
        raise CellDescriptionError(f"{where}: {key} = {value!r} is out of range: must be > 0")
    if minimum is not None and x < minimum:
        raise CellDescriptionError(
            f"{where}: {key} = {value!r} is out of range: must be >= {minimum:g}"
        )
    return x


def _vector(value: Any, n: int, key: str, where: str, positive: bool = False) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise CellDescriptionError(f"{where}: {key} = {value!r} must be a list of {n} numbers")
    return tuple(_number(v, f"{key}[{i}]", where, positive=positive) for i, v in enumerate(value))
