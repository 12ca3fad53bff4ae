"""Cell description files: which two planar 3R arms, where, holding which object.

A cell file is TOML; ``qbss_pin/cells/*.toml`` are the shipped ones (``default``,
``light``, ``asymmetric``, ``long-reach``). Every key::

    name = "light"
    description = "..."
    package_dirs = ["../my_ws/src"]   # optional: folders searched for package://NAME/...

    [arm1]                           # the left arm (arm 1)
    urdf = "arm_light.urdf"          # shipped name, path relative to this file, or
                                     # package://pkg/urdf/arm.urdf
    base = [-0.55, 0.7, 0.0]         # pose of the URDF root: x [m], y [m], yaw [rad]
    ee_frame = "end_effector"        # end-effector frame, attached to the third joint
    elbow = -1                       # IK branch: sign of the elbow angle (+1 or -1)

    [arm2]                           # the right arm (arm 2), same keys

    [object]
    mass = 0.5                       # [kg], > 0
    size = [0.4, 0.08, 0.05]         # box edges x, y, z [m] (viewer; default inertia)
    inertia = 0.0069                 # I_zz [kg m^2], > 0; optional: m (a^2 + b^2) / 12

    [grasp]
    offsets = [[-0.2, 0.0], [0.2, 0.0]]   # grasp points r_i in the object frame [m]
    angles = [0.0, 3.141592653589793]     # end-effector orientation psi_i [rad]

    [motors]                         # optional: DCMotor fields, applied to all six motors
    gear_ratio = 0.01                # (omit the section for the default motors)

    gravity = 9.81                   # optional, top level: along world -y [m/s^2]

``package://PKG/rest`` resolves to ``DIR/PKG/rest`` for the first ``DIR`` of
``package_dirs`` (relative to the file), then of ``$ROS_PACKAGE_PATH``, that holds it.
Unknown sections or keys, wrong types and out-of-range values raise
:class:`~qbss_pin.errors.CellDescriptionError` naming the file and the key; a URDF that is
not a planar 3R arm raises :class:`~qbss_pin.errors.ModelError` (see
:class:`~qbss_pin.model.planar_arm.PlanarArm`).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from qbss_pin.errors import CellDescriptionError, ModelError, ParameterError
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.resources import shipped_urdfs, urdf_directory
from qbss_pin.model.rigid_object import RigidObject
from qbss_pin.utils.text_file import read_text_file

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

Pose2 = tuple[float, float, float]

_TOP_KEYS = ("name", "description", "package_dirs", "gravity")
_SECTIONS: dict[str, tuple[str, ...]] = {
    "arm1": ("urdf", "base", "ee_frame", "elbow"),
    "arm2": ("urdf", "base", "ee_frame", "elbow"),
    "object": ("mass", "size", "inertia"),
    "grasp": ("offsets", "angles"),
    "motors": tuple(f.name for f in fields(DCMotor)),
}
_REQUIRED: dict[str, tuple[str, ...]] = {
    "arm1": ("urdf", "base"),
    "arm2": ("urdf", "base"),
    "object": ("mass", "size"),
    "grasp": ("offsets", "angles"),
}


@dataclass(frozen=True)
class ArmDescription:
    """One arm of a cell file.

    Attributes:
        urdf: The URDF entry as written (shipped name, relative path or package:// URI).
        urdf_path: The resolved URDF file.
        base: Pose ``(x, y, yaw)`` of the URDF root in the world [m, m, rad].
        ee_frame: Name of the end-effector frame.
        elbow: IK branch, +1 or -1.
    """

    urdf: str
    urdf_path: Path
    base: Pose2
    ee_frame: str = "end_effector"
    elbow: int = 1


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
                joints, non-planar axes, missing end-effector frame, bad masses/inertias).
        """
        from qbss_pin.model.cooperative_cell import CooperativeCell

        try:
            return CooperativeCell(
                arm_urdfs=(self.arms[0].urdf_path, self.arms[1].urdf_path),
                base_poses=(self.arms[0].base, self.arms[1].base),
                rigid_object=self.rigid_object,
                grasp_offsets=self.grasp_offsets,
                grasp_angles=self.grasp_angles,
                elbows=(self.arms[0].elbow, self.arms[1].elbow),
                motors=self.motor if motors else None,
                ee_frames=(self.arms[0].ee_frame, self.arms[1].ee_frame),
                gravity=self.gravity,
            )
        except ModelError as exc:
            raise ModelError(f"cell {self.source}: {exc}") from exc


# ---------------------------------------------------------------------- shipped cells
def shipped_cells_directory() -> Path:
    """Folder of the shipped cell files."""
    return Path(__file__).resolve().parent / "cells"


def shipped_cells() -> list[str]:
    """Names of the shipped cells."""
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
    text = str(name_or_path)
    candidate = Path(text)
    if relative_to is not None and not candidate.is_absolute():
        candidate = relative_to / candidate
    if text.endswith(".toml") or "/" in text or os.sep in text or candidate.is_file():
        if not candidate.is_file():
            raise CellDescriptionError(f"cell file not found: {candidate}")
        return candidate
    shipped = shipped_cells_directory() / f"{text}.toml"
    if text and shipped.is_file():
        return shipped
    raise CellDescriptionError(
        f"unknown cell {text!r}: not a file, and not one of the shipped cells: "
        f"{', '.join(shipped_cells())}"
    )


def load_cell_description(name_or_path: str | Path) -> CellDescription:
    """Read and validate a shipped cell or a cell file (URDF files are not parsed yet).

    Raises:
        CellDescriptionError: Missing or malformed file, unknown or missing key, wrong type
            or out-of-range value, unresolvable URDF (the message names file and key).
    """
    path = cell_path(name_or_path)
    text = read_text_file(path, CellDescriptionError, "cell")
    return cell_description_from_text(text, str(path), base_dir=path.parent)


def load_cell(name_or_path: str | Path, motors: bool = True) -> Any:
    """The :class:`~qbss_pin.model.cooperative_cell.CooperativeCell` of a shipped cell or cell file.

    Args:
        name_or_path: A shipped name (``default``, ``light``, ...) or a ``.toml`` path.
        motors: Include the motors (reflected inertia and damping).

    Raises:
        CellDescriptionError: The cell file is invalid (see :func:`load_cell_description`).
        ModelError: A URDF is not a planar 3R arm.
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
def _arm(
    table: dict[str, Any], label: str, where: str, base: Path, package_dirs: list[Path]
) -> ArmDescription:
    urdf = table["urdf"]
    if not isinstance(urdf, str) or not urdf.strip():
        raise CellDescriptionError(
            f"{where}: {label}.urdf = {urdf!r} must be a non-empty string: a shipped URDF "
            f"({', '.join(shipped_urdfs())}), a path relative to the cell file, or "
            "package://PKG/path.urdf"
        )
    path = resolve_urdf(urdf, base, package_dirs, f"{where}: {label}.urdf")
    pose = _vector(table["base"], 3, f"{label}.base", where)
    ee = table.get("ee_frame", "end_effector")
    if not isinstance(ee, str) or not ee:
        raise CellDescriptionError(f"{where}: {label}.ee_frame = {ee!r} must be a frame name")
    elbow = table.get("elbow", 1)
    if isinstance(elbow, bool) or elbow not in (1, -1):
        raise CellDescriptionError(f"{where}: {label}.elbow = {elbow!r} is invalid: use 1 or -1")
    return ArmDescription(urdf, path, pose, ee, int(elbow))  # type: ignore[arg-type]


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
