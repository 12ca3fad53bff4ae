"""Perturbed copies of a cell: the true plant of a robustness study, the model left nominal.

A sweep varies what the controller does not know: the object mass, the arms' link masses
and lengths, the spread of the motors' resistance, inductance and torque constant.
:class:`CellVariation` holds those values and builds the perturbed
:class:`~qbss_pin.model.cooperative_cell.CooperativeCell` from a planar cell description, or
the perturbed :class:`~qbss_pin.model.spatial_cell.SpatialCell` from a spatial one; the sweep
gives it to the plant only, the controller keeps the nominal cell (its kinematic and motor
model).

- ``object_mass`` [kg] replaces ``m_o``; ``I_zz`` (a spatial object: its 3x3 inertia) scales
  with it (same radius of gyration).
- ``link_mass_scale`` multiplies every link mass and inertia of both URDFs.
- ``link_length_scale`` scales every length of both URDFs (joint and inertial origins, the
  end-effector frame, visual and collision geometry) about each link's own frame, with the
  inertias scaled by the square: the arms stay geometrically similar, the bases, grasp
  offsets and the path do not move (a long scale can make the path unreachable, which the
  workspace check reports).
- ``*_spread`` is a relative half-width ``s`` in [0, 1): motor ``k`` (of six on a planar
  cell, of every joint's on a spatial one) gets ``R (1 + s u_k)``
  with ``u_k`` uniform on [-1, 1), one independent draw per motor and per parameter from the
  run's seed. The torque-constant factor also multiplies the back-EMF constant (in SI units
  they are one physical constant).
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from qbss_pin.errors import CellDescriptionError, ModelError, ParameterError
from qbss_pin.model.motor import DCMotor

#: Cell parameters a sweep can vary (``cell.NAME`` in a sweep file): name -> (unit, rule).
CELL_PARAMETERS: dict[str, tuple[str, str]] = {
    "object_mass": ("kg", "> 0"),
    "link_mass_scale": ("-", "> 0"),
    "link_length_scale": ("-", "> 0"),
    "motor_resistance_spread": ("-", "in [0, 1)"),
    "motor_inductance_spread": ("-", "in [0, 1)"),
    "motor_torque_constant_spread": ("-", "in [0, 1)"),
}

#: Motor fields each spread multiplies.
_SPREAD_FIELDS: dict[str, tuple[str, ...]] = {
    "motor_resistance_spread": ("resistance",),
    "motor_inductance_spread": ("inductance",),
    "motor_torque_constant_spread": ("torque_constant", "back_emf_constant"),
}


def check_cell_value(where: str, name: str, value: Any) -> float:
    """Validate one cell parameter; return it as a float.

    Raises:
        ParameterError: Unknown name, not a number, not finite or out of range.
    """
    if name not in CELL_PARAMETERS:
        valid = ", ".join(f"cell.{k}" for k in CELL_PARAMETERS)
        raise ParameterError(f"{where}: unknown cell parameter 'cell.{name}'; valid: {valid}")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{where}: cell.{name} = {value!r} must be a number")
    x = float(value)
    rule = CELL_PARAMETERS[name][1]
    ok = math.isfinite(x) and (x > 0 if rule == "> 0" else 0 <= x < 1)
    if not ok:
        raise ParameterError(f"{where}: cell.{name} = {value!r} is out of range: must be {rule}")
    return x


@dataclass(frozen=True)
class CellVariation:
    """The perturbations of one run (``None``: nominal) and the seed of its motor draws.

    Attributes:
        object_mass: Object mass ``m_o`` [kg].
        link_mass_scale: Factor on every link mass and inertia.
        link_length_scale: Factor on every link length.
        motor_resistance_spread: Relative half-width of the per-motor ``R`` factors.
        motor_inductance_spread: Relative half-width of the per-motor ``L`` factors.
        motor_torque_constant_spread: Relative half-width of the per-motor ``K_m`` (= ``K_b``).
        seed: Entropy of the per-motor draws (a sweep passes its seed and the sample index).
    """

    object_mass: float | None = None
    link_mass_scale: float | None = None
    link_length_scale: float | None = None
    motor_resistance_spread: float | None = None
    motor_inductance_spread: float | None = None
    motor_torque_constant_spread: float | None = None
    seed: tuple[int, ...] = (0,)

    def __post_init__(self) -> None:
        """Validate every value that is set."""
        for name in CELL_PARAMETERS:
            value = getattr(self, name)
            if value is not None:
                check_cell_value("CellVariation", name, value)

    @property
    def is_nominal(self) -> bool:
        """Whether nothing is perturbed."""
        return all(getattr(self, name) is None for name in CELL_PARAMETERS)

    def motors(self, nominal: DCMotor) -> list[DCMotor]:
        """The six motors (arm-major): ``nominal`` with this variation's spread factors."""
        return self.spread_motors([nominal] * 6)

    def spread_motors(self, nominals: Sequence[DCMotor]) -> list[DCMotor]:
        """One motor per joint (arm-major): each nominal motor with its own spread factors.

        Motor ``k`` gets ``R_k (1 + s u_k)`` (and the same for ``L``, ``K_m`` = ``K_b``), with
        one draw ``u_k`` uniform on [-1, 1) per motor and per parameter from :attr:`seed`,
        drawn in a fixed order (all resistance factors, then inductance, then torque constant),
        so six nominal motors give the factors of :meth:`motors`.

        Args:
            nominals: The nominal motor of every joint (6 on a planar cell, ``n`` on a spatial
                one, where an arm may override the motor of a joint).
        """
        n = len(nominals)
        rng = np.random.default_rng(np.random.SeedSequence(list(self.seed)))
        factors = {name: rng.uniform(-1.0, 1.0, n) for name in _SPREAD_FIELDS}  # fixed order
        motors = []
        for k, nominal in enumerate(nominals):
            changes: dict[str, float] = {}
            for name, motor_fields in _SPREAD_FIELDS.items():
                spread = getattr(self, name)
                if spread:
                    for f in motor_fields:
                        changes[f] = getattr(nominal, f) * (1.0 + spread * float(factors[name][k]))
            motors.append(replace(nominal, **changes))
        return motors

    def build(self, description: Any, motors: bool = True) -> Any:
        """The perturbed cell of a planar or a spatial cell description.

        Args:
            description: A :class:`~qbss_pin.model.cell_description.CellDescription` (gives a
                :class:`~qbss_pin.model.cooperative_cell.CooperativeCell`) or a
                :class:`~qbss_pin.model.spatial_cell_description.SpatialCellDescription`
                (gives a :class:`~qbss_pin.model.spatial_cell.SpatialCell`, see
                :meth:`build_spatial`).
            motors: Include the motors (with their spread).

        Raises:
            ModelError: A scaled URDF is no longer a valid planar 3R arm (planar cell), or
                cannot be loaded.
        """
        from qbss_pin.model.spatial_cell_description import SpatialCellDescription

        if isinstance(description, SpatialCellDescription):
            return self.build_spatial(description, motors)
        obj = description.rigid_object
        if self.object_mass is not None:
            ratio = self.object_mass / obj.mass
            obj = replace(obj, mass=self.object_mass, inertia=obj.inertia * ratio)
        with tempfile.TemporaryDirectory(prefix="qbss_pin_cell_") as tmp:
            urdfs = []
            for i, arm in enumerate(description.arms):
                path = arm.urdf_path
                if self.link_mass_scale is not None or self.link_length_scale is not None:
                    path = self._scaled_urdf_file(arm.urdf_path, Path(tmp), i)
                urdfs.append(path)
            arms = description.build_arms((urdfs[0], urdfs[1]))
            return description.assemble(
                arms, motors=self.motors(description.motor) if motors else None, rigid_object=obj
            )

    def _scaled_urdf_file(self, urdf: str | Path, folder: Path, index: int) -> Path:
        """Arm ``index``'s URDF with the link scales applied, written into ``folder``."""
        path = folder / f"arm{index + 1}_{Path(urdf).name}"
        path.write_text(
            scaled_urdf(
                Path(urdf).read_text(encoding="utf-8"),
                mass_scale=self.link_mass_scale or 1.0,
                length_scale=self.link_length_scale or 1.0,
            ),
            encoding="utf-8",
        )
        return path

    def build_spatial(self, description: Any, motors: bool = True) -> Any:
        """The perturbed :class:`~qbss_pin.model.spatial_cell.SpatialCell` of a description.

        The same perturbations as the planar cell's: ``object_mass`` replaces ``m_o`` and
        scales the 3x3 inertia with it (same radii of gyration); the URDF scales act on every
        link of both arms' URDFs (:func:`scaled_urdf`), the bases, grasps and nominal pose
        unchanged; the spreads give every joint's motor (``n`` of them, each arm's per-joint
        overrides kept as the nominal) its own factors (:meth:`spread_motors`). An arm given
        by a registry name is loaded from its scaled URDF file, with the registry's
        end-effector frame and ``package://`` folders (a registry robot whose placements are
        snapped to right angles, such as the xArm7, is then loaded unsnapped).

        Args:
            description: A
                :class:`~qbss_pin.model.spatial_cell_description.SpatialCellDescription`.
            motors: Include the motors (with their spread).

        Raises:
            CellDescriptionError: A scaled arm cannot be built (names the arm).
        """
        from qbss_pin.model.robot_registry import robot_files
        from qbss_pin.model.spatial_cell import SpatialCell

        obj = description.rigid_object
        if self.object_mass is not None:
            ratio = self.object_mass / obj.mass
            inertia = tuple(tuple(ratio * float(v) for v in row) for row in obj.inertia)
            obj = replace(obj, mass=self.object_mass, inertia=inertia)
        arms = description.arms
        with tempfile.TemporaryDirectory(prefix="qbss_pin_cell_") as tmp:
            if self.link_mass_scale is not None or self.link_length_scale is not None:
                scaled = []
                for i, arm in enumerate(arms):
                    changes: dict[str, Any] = {}
                    if arm.robot is not None:  # the file of a registry name
                        files = robot_files(arm.robot)
                        changes = {
                            "robot": None,
                            "ee_frame": arm.ee_frame or files.ee_frame,
                            "package_dirs": (*arm.package_dirs, *files.package_dirs),
                        }
                    path = self._scaled_urdf_file(arm.urdf_path, Path(tmp), i)
                    scaled.append(replace(arm, urdf_path=path, **changes))
                arms = (scaled[0], scaled[1])
            perturbed = replace(description, arms=arms, rigid_object=obj)
            built = perturbed.build_arms()  # reads the URDFs while they exist
        try:
            return SpatialCell(
                built,
                obj,
                (arms[0].grasp, arms[1].grasp),
                motors=self.spread_motors(perturbed.motors_per_joint(built)) if motors else None,
                gravity=description.gravity,
                self_motion_joints=(arms[0].self_motion_joint, arms[1].self_motion_joint),
            )
        except (ModelError, ParameterError) as exc:
            raise CellDescriptionError(f"cell {description.source} (perturbed): {exc}") from exc

    @classmethod
    def from_values(cls, values: dict[str, float], seed: tuple[int, ...]) -> CellVariation:
        """From ``{"object_mass": 1.2, ...}`` (names of :data:`CELL_PARAMETERS`)."""
        known = {f.name for f in fields(cls)} - {"seed"}
        unknown = set(values) - known
        if unknown:
            check_cell_value("CellVariation", sorted(unknown)[0], 0.0)  # raises, naming it
        return cls(**values, seed=tuple(seed))


def _scale_attribute(element: ET.Element, name: str, factor: float) -> None:
    """Multiply every number of a space-separated attribute by ``factor``."""
    text = element.get(name)
    if text is not None:
        element.set(name, " ".join(repr(float(v) * factor) for v in text.split()))


def scaled_urdf(text: str, mass_scale: float = 1.0, length_scale: float = 1.0) -> str:
    """A URDF with every mass times ``mass_scale`` and every length times ``length_scale``.

    Lengths: ``origin xyz`` (joints, inertials, visuals, collisions), ``box size``,
    ``cylinder`` and ``sphere`` dimensions and ``mesh scale``. Inertia tensors scale by
    ``mass_scale * length_scale**2`` (a geometrically similar body). Angles are unchanged.

    Raises:
        ParameterError: A factor is not positive and finite, or the text is not XML.
    """
    for label, factor in (("mass_scale", mass_scale), ("length_scale", length_scale)):
        if not (math.isfinite(factor) and factor > 0):
            raise ParameterError(f"{label} = {factor!r} is invalid: must be finite and > 0")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ParameterError(f"not a valid URDF (XML) document: {exc}") from exc
    for origin in root.iter("origin"):
        _scale_attribute(origin, "xyz", length_scale)
    for mass in root.iter("mass"):
        _scale_attribute(mass, "value", mass_scale)
    for inertia in root.iter("inertia"):
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            _scale_attribute(inertia, key, mass_scale * length_scale**2)
    for box in root.iter("box"):
        _scale_attribute(box, "size", length_scale)
    for shape in (*root.iter("cylinder"), *root.iter("sphere")):
        _scale_attribute(shape, "radius", length_scale)
        _scale_attribute(shape, "length", length_scale)
    for mesh in root.iter("mesh"):
        if mesh.get("scale") is None:
            mesh.set("scale", "1 1 1")
        _scale_attribute(mesh, "scale", length_scale)
    return ET.tostring(root, encoding="unicode")


__all__ = ["CELL_PARAMETERS", "CellVariation", "check_cell_value", "scaled_urdf"]
