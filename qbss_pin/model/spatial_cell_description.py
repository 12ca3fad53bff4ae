"""Spatial cell files: two full arms with SE(3) bases holding one object with SE(3) grasps.

A spatial cell file is TOML, the sibling of the planar cell files
(:mod:`~qbss_pin.model.cell_description`); the shipped ones are
``qbss_pin/model/spatial_cells/*.toml`` (``ur5-pair-spatial``, ``panda-pair-spatial``). It
describes a :class:`~qbss_pin.model.spatial_cell.SpatialCell` (docs/spatial-cells-design.md).
Every key::

    name = "ur5-pair-spatial"
    description = "..."
    package_dirs = ["../my_ws/src"]  # optional: folders searched for package://NAME/...
    gravity = 9.81                  # optional: along world -z [m/s^2]

    [arm1]
    robot = "ur5"                   # example-robot-data short name, or urdf = "path.urdf"
    ee_frame = "tool0"              # optional: the grasp frame (default: the registry's)
    home = [0.0, -1.6, ...]         # optional: IK seed [rad], the branch (section 6)
    self_motion_joint = "panda_joint3"  # optional, arms with more joints than task axes:
                                    # the joint whose angle is the self-motion coordinate
    meshes = "collision"            # viewer meshes: "collision" or "visual"
    base = { xyz = [0.0, -0.6, 0.0], rpy = [0.0, 0.0, 1.5708] }  # world_M_root [m, rad]
    grasp = { xyz = [0.0, -0.15, 0.0], rpy = [-1.5708, 0.0, 0.0] }  # object_M_ee [m, rad]
    [arm1.lock]                     # optional: joints locked besides those off the chain
    [arm1.motors.wrist_3_joint]     # optional: DCMotor fields of one joint's motor,
    gear_ratio = 0.02               # overriding [motors] for that joint

    [arm2]                          # the same keys

    [object]
    mass = 3.0                      # [kg], > 0
    size = [0.2, 0.3, 0.15]         # box edges x, y, z [m] (viewer; default inertia)
    inertia = [[...], [...], [...]] # optional: 3x3 about the centre of mass, object axes
                                    # [kg m^2] (default: the solid box's)
    pose = { xyz = [0, 0, 0.45], rpy = [0, 0, 0] }  # optional: the nominal pose (the
                                    # path's centre and orientation) [m, rad]

    [motors]                        # optional: DCMotor fields of every joint's motor

``rpy`` is (roll, pitch, yaw) [rad], ``R = Rz(yaw) Ry(pitch) Rx(roll)`` as in URDF. Unknown
sections or keys, wrong types and out-of-range values raise
:class:`~qbss_pin.errors.CellDescriptionError` naming the file and the key.
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qbss_pin.errors import CellDescriptionError, ModelError, ParameterError, UnknownRobotError
from qbss_pin.model.cell_description import (
    _number,
    _package_dirs,
    _string,
    _vector,
    resolve_urdf,
    shipped_or_file,
)
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.robot_registry import robot_files
from qbss_pin.model.spatial_arm import SpatialArm
from qbss_pin.model.spatial_object import SpatialObject
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.text_file import read_text_file

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

_TOP_KEYS = ("name", "description", "package_dirs", "gravity")
_ARM_KEYS = (
    "robot", "urdf", "ee_frame", "home", "self_motion_joint", "meshes", "base", "grasp", "lock",
    "motors",
)  # fmt: skip
_MOTOR_KEYS = tuple(f.name for f in fields(DCMotor))
_SECTIONS: dict[str, tuple[str, ...]] = {
    "arm1": _ARM_KEYS,
    "arm2": _ARM_KEYS,
    "object": ("mass", "size", "inertia", "pose"),
    "motors": _MOTOR_KEYS,
}
_PLACEMENT_KEYS = ("xyz", "rpy")


def placement_from_xyz_rpy(xyz: Any, rpy: Any) -> pin.SE3:
    """``pin.SE3`` from a position (3,) [m] and ``(roll, pitch, yaw)`` [rad] (URDF's order)."""
    r = np.asarray(rpy, dtype=float)
    return pin.SE3(np.array(pin.rpy.rpyToMatrix(r[0], r[1], r[2])), np.asarray(xyz, dtype=float))


@dataclass(frozen=True)
class SpatialArmDescription:
    """One arm of a spatial cell file.

    Attributes:
        robot: The example-robot-data short name, or ``None`` for a URDF path.
        urdf_path: The robot's URDF file.
        base: ``world_M_root`` (``pin.SE3``).
        grasp: ``object_M_ee`` (``pin.SE3``): the end-effector frame in the object frame.
        ee_frame: The grasp frame (``None``: the registry's end-effector frame).
        home: The IK seed (n,) [rad], or ``None`` (the middle of the limits).
        self_motion_joint: The joint whose angle is the self-motion coordinate (redundant
            arms), or ``None`` (the default of :class:`~qbss_pin.model.spatial_cell.SpatialCell`).
        lock: Locked joints' values [rad] by name.
        motors: Per-joint motor fields overriding the cell's ``[motors]``, by joint name.
        meshes: ``"collision"`` or ``"visual"`` (the viewer).
        package_dirs: Folders for ``package://`` URIs.
    """

    robot: str | None
    urdf_path: Path
    base: pin.SE3
    grasp: pin.SE3
    ee_frame: str | None = None
    home: tuple[float, ...] | None = None
    self_motion_joint: str | None = None
    lock: dict[str, float] = field(default_factory=dict)
    motors: dict[str, dict[str, float]] = field(default_factory=dict)
    meshes: str = "collision"
    package_dirs: tuple[Path, ...] = ()

    def build(self, gravity: float = 9.81) -> SpatialArm:
        """The :class:`~qbss_pin.model.spatial_arm.SpatialArm` of this description."""
        arm = SpatialArm(
            self.robot if self.robot is not None else self.urdf_path,
            self.base,
            ee_frame=self.ee_frame,
            locked=self.lock,
            home=None if self.home is None else np.array(self.home),
            gravity=gravity,
            package_dirs=self.package_dirs,
        )
        arm.display_geometry = self.meshes  # what the viewer draws, as the planar arms
        return arm


@dataclass(frozen=True)
class SpatialCellDescription:
    """A validated spatial cell file (see the module docstring).

    Attributes:
        name: Cell name.
        description: One line for listings.
        arms: Arm 1 and arm 2.
        rigid_object: The carried object.
        nominal_pose: The object's nominal pose (``pin.SE3``): the path's centre.
        motor: The motor of every joint unless an arm overrides it.
        gravity: Along world ``-z`` [m/s^2].
        source: The file it was read from.

    Examples:
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> description = load_spatial_cell_description("ur5-pair-spatial")
        >>> description.rigid_object.mass, description.nominal_pose.translation.tolist()
        (3.0, [0.0, 0.0, 0.45])
    """

    name: str
    description: str
    arms: tuple[SpatialArmDescription, SpatialArmDescription]
    rigid_object: SpatialObject
    nominal_pose: pin.SE3
    motor: DCMotor = field(default_factory=DCMotor)
    gravity: float = 9.81
    source: str = "<text>"

    def build_arms(self) -> tuple[SpatialArm, SpatialArm]:
        """The two arms.

        Raises:
            ModelError: An arm cannot be built (the message starts with the file and the arm).
        """
        arms = []
        for i, arm in enumerate(self.arms):
            try:
                arms.append(arm.build(self.gravity))
            except (ModelError, ParameterError) as exc:
                raise CellDescriptionError(f"cell {self.source}: arm{i + 1}: {exc}") from exc
        return arms[0], arms[1]

    def motors_per_joint(self, arms: tuple[SpatialArm, SpatialArm]) -> tuple[DCMotor, ...]:
        """One :class:`DCMotor` per joint (n, arm-major): ``[motors]`` with each arm's overrides.

        Raises:
            CellDescriptionError: An override names a joint the arm does not have, or its
                fields make no valid motor.
        """
        out = []
        base = {f.name: getattr(self.motor, f.name) for f in fields(DCMotor)}
        for i, (arm, described) in enumerate(zip(arms, self.arms, strict=True), start=1):
            unknown = sorted(set(described.motors) - set(arm.joint_names))
            if unknown:
                raise CellDescriptionError(
                    f"cell {self.source}: arm{i}.motors.{unknown[0]}: no such joint on the "
                    f"chain; joints: {', '.join(arm.joint_names)}"
                )
            for joint in arm.joint_names:
                override = described.motors.get(joint)
                if override is None:
                    out.append(self.motor)
                    continue
                try:
                    out.append(DCMotor(**{**base, **override}))
                except ParameterError as exc:
                    raise CellDescriptionError(
                        f"cell {self.source}: [arm{i}.motors.{joint}]: {exc}"
                    ) from exc
        return tuple(out)

    def build(self, motors: bool = True) -> Any:
        """The :class:`~qbss_pin.model.spatial_cell.SpatialCell` of this description.

        Args:
            motors: Include the motors (reflected inertia and damping).
        """
        from qbss_pin.model.spatial_cell import SpatialCell

        arms = self.build_arms()
        try:
            return SpatialCell(
                arms,
                self.rigid_object,
                (self.arms[0].grasp, self.arms[1].grasp),
                motors=self.motors_per_joint(arms) if motors else None,
                gravity=self.gravity,
                self_motion_joints=(self.arms[0].self_motion_joint, self.arms[1].self_motion_joint),
            )
        except (ModelError, ParameterError) as exc:
            raise CellDescriptionError(f"cell {self.source}: {exc}") from exc


# ---------------------------------------------------------------------- shipped cells
@functools.cache  # the package does not move while it runs
def shipped_spatial_cells_directory() -> Path:
    """Folder of the shipped spatial cell files."""
    return Path(__file__).resolve().parent / "spatial_cells"


def shipped_spatial_cells() -> list[str]:
    """Names of the shipped spatial cells.

    Examples:
        >>> from qbss_pin.model.spatial_cell_description import shipped_spatial_cells
        >>> shipped_spatial_cells()
        ['panda-pair-spatial', 'ur5-pair-spatial']
    """
    return sorted(p.stem for p in shipped_spatial_cells_directory().glob("*.toml"))


def spatial_cell_path(name_or_path: str | Path) -> Path:
    """Path of a shipped spatial cell (by name) or of a spatial cell file.

    Raises:
        CellDescriptionError: Neither a shipped name nor an existing file.
    """
    return shipped_or_file(
        name_or_path, shipped_spatial_cells_directory(), shipped_spatial_cells, "spatial cell"
    )


@checked_arguments
def load_spatial_cell_description(name_or_path: str | Path) -> SpatialCellDescription:
    """Read and validate a shipped spatial cell or a spatial cell file.

    Args:
        name_or_path: A shipped spatial cell's name (:func:`shipped_spatial_cells`) or the
            path of a spatial cell file (TOML, the keys of the module docstring).

    Raises:
        CellDescriptionError: Not found, not valid TOML, or a key is unknown, missing, of
            the wrong type or out of range (the message names the file and the key).

    Examples:
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> described = load_spatial_cell_description("panda-pair-spatial")
        >>> [a.robot for a in described.arms], described.arms[0].self_motion_joint
        (['panda', 'panda'], 'panda_joint3')
        >>> described.arms[0].base.translation.tolist()  # world_M_root of arm 1 [m]
        [0.0, -0.65, 0.0]
    """
    path = spatial_cell_path(name_or_path)
    text = read_text_file(path, CellDescriptionError, "cell")
    return spatial_cell_description_from_text(text, str(path), base_dir=path.parent)


@checked_arguments
def load_spatial_cell(name_or_path: str | Path, motors: bool = True) -> Any:
    """The :class:`~qbss_pin.model.spatial_cell.SpatialCell` of a spatial cell file.

    Examples:
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell
        >>> cell = load_spatial_cell("panda-pair-spatial")
        >>> cell.arm_sizes, cell.n_task, cell.self_motion_joints
        ((7, 7), 6, (2, 2))
    """
    return load_spatial_cell_description(name_or_path).build(motors=motors)


def spatial_cell_description_from_text(
    text: str, where: str = "<text>", base_dir: Path | None = None
) -> SpatialCellDescription:
    """Validated :class:`SpatialCellDescription` from TOML text.

    Args:
        text: The TOML document.
        where: Name of the source used in messages.
        base_dir: Folder that relative URDF paths and package_dirs resolve against.
    """
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CellDescriptionError(f"{where}: not valid TOML: {exc}") from exc
    bad = CellDescriptionError
    base = base_dir if base_dir is not None else Path.cwd()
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
                f"{', '.join(_TOP_KEYS)} and the sections {', '.join(f'[{s}]' for s in _SECTIONS)}"
            )
    for section in ("arm1", "arm2", "object"):
        if section not in table:
            raise bad(f"{where}: missing section [{section}]")
    name = _string(table, "name", where, default=Path(where).stem)
    description = _string(table, "description", where, default="")
    package_dirs = _package_dirs(table.get("package_dirs", []), where, base)
    gravity = _number(table.get("gravity", 9.81), "gravity", where, minimum=0.0)
    arms = tuple(_arm(table[label], label, where, base, package_dirs) for label in ("arm1", "arm2"))

    obj = table["object"]
    for key in ("mass", "size"):
        if key not in obj:
            raise bad(f"{where}: missing key object.{key}")
    mass = _number(obj["mass"], "object.mass", where, positive=True)
    size = _vector(obj["size"], 3, "object.size", where, positive=True)
    try:
        if "inertia" in obj:
            rows = obj["inertia"]
            if not isinstance(rows, list) or len(rows) != 3:
                raise bad(
                    f"{where}: object.inertia = {rows!r} must be a 3x3 matrix [kg m^2] "
                    "(three rows of three numbers)"
                )
            inertia = tuple(
                _vector(r, 3, f"object.inertia[{i}]", where) for i, r in enumerate(rows)
            )
            rigid = SpatialObject(mass=mass, inertia=inertia, size=size)  # type: ignore[arg-type]
        else:
            rigid = SpatialObject.box(mass, size)  # type: ignore[arg-type]
    except ParameterError as exc:
        raise bad(f"{where}: [object]: {exc}") from exc
    pose = _placement(obj.get("pose", {}), "object.pose", where)

    motor = DCMotor()
    if "motors" in table:
        kwargs = {k: _number(v, f"motors.{k}", where) for k, v in table["motors"].items()}
        try:
            motor = DCMotor(**kwargs)
        except ParameterError as exc:
            raise bad(f"{where}: [motors]: {exc}") from exc
    return SpatialCellDescription(
        name=name,
        description=description,
        arms=arms,  # type: ignore[arg-type]
        rigid_object=rigid,
        nominal_pose=pose,
        motor=motor,
        gravity=gravity,
        source=where,
    )


# ---------------------------------------------------------------------- helpers
def _placement(value: Any, key: str, where: str) -> pin.SE3:
    """A ``{xyz, rpy}`` table as ``pin.SE3`` (both default to zeros)."""
    if not isinstance(value, dict):
        raise CellDescriptionError(
            f"{where}: {key} = {value!r} must be a table {{ xyz = [x, y, z] [m], "
            "rpy = [roll, pitch, yaw] [rad] }"
        )
    for sub in value:
        if sub not in _PLACEMENT_KEYS:
            raise CellDescriptionError(
                f"{where}: unknown key {sub!r} in {key}; valid keys: xyz [m], rpy [rad]"
            )
    xyz = _vector(value.get("xyz", [0.0, 0.0, 0.0]), 3, f"{key}.xyz", where)
    rpy = _vector(value.get("rpy", [0.0, 0.0, 0.0]), 3, f"{key}.rpy", where)
    return placement_from_xyz_rpy(xyz, rpy)


def _arm(
    table: dict[str, Any], label: str, where: str, base: Path, package_dirs: list[Path]
) -> SpatialArmDescription:
    bad = CellDescriptionError
    if ("robot" in table) == ("urdf" in table):
        raise bad(
            f"{where}: [{label}] needs exactly one of robot (an example-robot-data short name) "
            "and urdf (the path of a robot's URDF)"
        )
    for key in ("base", "grasp"):
        if key not in table:
            raise bad(
                f"{where}: missing key {label}.{key} ({{ xyz = [x, y, z] [m], rpy = [roll, "
                "pitch, yaw] [rad] }})"
            )
    robot = table.get("robot")
    if robot is not None:
        if not isinstance(robot, str) or not robot.strip():
            raise bad(f"{where}: {label}.robot = {robot!r} must be a robot's short name")
        try:
            path = robot_files(robot).urdf
        except UnknownRobotError as exc:
            raise UnknownRobotError(f"{where}: {label}.robot = {robot!r}: {exc}") from exc
    else:
        entry = table["urdf"]
        if not isinstance(entry, str) or not entry.strip():
            raise bad(f"{where}: {label}.urdf = {entry!r} must be the path of a robot's URDF")
        path = resolve_urdf(entry, base, package_dirs, f"{where}: {label}.urdf")
    ee = table.get("ee_frame")
    if ee is not None and (not isinstance(ee, str) or not ee):
        raise bad(f"{where}: {label}.ee_frame = {ee!r} must be a frame name")
    home = table.get("home")
    if home is not None:
        if not isinstance(home, list) or not home:
            raise bad(f"{where}: {label}.home = {home!r} must be a list of joint angles [rad]")
        home = tuple(_number(v, f"{label}.home[{i}]", where) for i, v in enumerate(home))
    smj = table.get("self_motion_joint")
    if smj is not None and (not isinstance(smj, str) or not smj):
        raise bad(f"{where}: {label}.self_motion_joint = {smj!r} must be a joint name")
    lock = table.get("lock", {})
    if not isinstance(lock, dict):
        raise bad(f"{where}: {label}.lock = {lock!r} must be a table of joint = value [rad]")
    locked = {str(k): _number(v, f"{label}.lock.{k}", where) for k, v in lock.items()}
    motors_table = table.get("motors", {})
    if not isinstance(motors_table, dict) or not all(
        isinstance(v, dict) for v in motors_table.values()
    ):
        raise bad(
            f"{where}: {label}.motors must hold one table per joint, [{label}.motors.JOINT] "
            f"with DCMotor fields ({', '.join(_MOTOR_KEYS)})"
        )
    motors: dict[str, dict[str, float]] = {}
    for joint, fields_ in motors_table.items():
        for key in fields_:
            if key not in _MOTOR_KEYS:
                raise bad(
                    f"{where}: unknown key {key!r} in [{label}.motors.{joint}]; valid keys: "
                    f"{', '.join(_MOTOR_KEYS)}"
                )
        motors[str(joint)] = {
            k: _number(v, f"{label}.motors.{joint}.{k}", where) for k, v in fields_.items()
        }
    meshes = table.get("meshes", "collision")
    if meshes not in ("collision", "visual"):
        raise bad(f"{where}: {label}.meshes = {meshes!r} is invalid; use collision or visual")
    return SpatialArmDescription(
        robot=None if robot is None else robot,
        urdf_path=path,
        base=_placement(table["base"], f"{label}.base", where),
        grasp=_placement(table["grasp"], f"{label}.grasp", where),
        ee_frame=ee,
        home=home,
        self_motion_joint=smj,
        lock=locked,
        motors=motors,
        meshes=meshes,
        package_dirs=tuple(package_dirs),
    )
