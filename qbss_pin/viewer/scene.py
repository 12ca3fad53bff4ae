"""The scene of a run in Meshcat: the arms, the object, the paths, colours and frame times.

Each run (one controller of a study) gets its own group of nodes, so several runs overlay in
one scene, each in its own colour::

    /meshcat/qbss_pin/<run>/arm1      left arm (URDF visuals, placed at its base pose)
    /meshcat/qbss_pin/<run>/arm2      right arm
    /meshcat/qbss_pin/<run>/object    the carried box (cell.rigid_object.size) on a planar joint
    /meshcat/qbss_pin/<run>/trail     the travelled path of the object (a line)
    /meshcat/qbss_pin/<run>/forces    optional grasp / internal force arrows
    /meshcat/qbss_pin/desired         the desired path x_d (a grey line)

The camera looks at the plane of motion (world x to the right, y up, z out of the screen).
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.viewer.meshes import with_stl_normals

Array = NDArray[np.float64]


#: Run colours (RGB in [0, 1]), in the order the runs are added.
RUN_COLOURS: tuple[tuple[float, float, float], ...] = (
    (0.85, 0.37, 0.01),  # orange
    (0.12, 0.47, 0.71),  # blue
    (0.17, 0.63, 0.17),  # green
    (0.58, 0.40, 0.74),  # purple
    (0.84, 0.15, 0.16),  # red
    (0.55, 0.34, 0.29),  # brown
)


#: Background colour of the scene (RGB in [0, 1]).
BACKGROUND = (1.0, 1.0, 1.0)


#: Colour of the desired path (RGB in [0, 1]).
DESIRED_COLOUR = (0.25, 0.25, 0.25)


#: Vertical offset between runs [m]: later runs are drawn slightly below earlier ones
#: (the camera looks down the z axis), which avoids z-fighting of overlapping arms.
RUN_Z_STEP = 0.12


#: Height of the path lines above the run's plane [m].
LINE_Z = 0.1


#: Duration of one piece of the progressively revealed trail [s].
TRAIL_PIECE_S = 0.25


def _rgb_int(rgb: Iterable[float]) -> int:
    r, g, b = (round(255 * min(max(c, 0.0), 1.0)) for c in rgb)
    return (r << 16) + (g << 8) + b


def _arm_models(arm: Any) -> tuple[Any, Any]:
    """Model and geometry of one arm placed in the cell (the arm's :attr:`display_geometry`).

    A planar URDF arm shows its visual geometry; a robot's sub-chain the meshes of its cell
    key ``meshes`` (collision STLs by default, normals repaired: :mod:`~qbss_pin.viewer.
    meshes`), its locked links at their locked values. Built once per arm and kept on it.
    """
    cache = arm.__dict__.setdefault("_viewer_models", {})
    kind = getattr(arm, "display_geometry", "visual")
    if kind not in cache:
        model, geometry = arm.display_models(kind)
        cache[kind] = (model, with_stl_normals(geometry))
    return cache[kind]


def cell_of_result(result: Any) -> Any | None:
    """The cell a result was run on, from its scenario metadata; ``None`` for the default cell.

    A study stores the effective scenario (TOML) in ``metadata["scenario"]``; its ``cell``
    key names a shipped cell or a cell file. ``None`` when the result has no scenario, names
    the default cell, or its cell file is gone (the viewer then shows the default cell).
    """
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib

    from qbss_pin.errors import QbssPinError
    from qbss_pin.model.cell_description import load_cell

    text = getattr(result, "metadata", {}).get("scenario")
    if not isinstance(text, str):
        return None
    try:
        name = tomllib.loads(text).get("cell", "default")
    except tomllib.TOMLDecodeError:
        return None
    if not isinstance(name, str) or name == "default":
        return None
    try:
        return load_cell(name)
    except QbssPinError:
        return None


def _object_models(size: tuple[float, float, float], spatial: bool = False) -> tuple[Any, Any]:
    """A joint carrying a box of edge lengths ``size`` [m] for the viewer.

    Planar (q = x, y, cos, sin), or with ``spatial`` a free flyer (q = p, quaternion xyzw).
    """
    import coal
    import pinocchio as pin

    if spatial:
        joint_model, joint_name = pin.JointModelFreeFlyer(), "object_free_flyer"
    else:
        joint_model, joint_name = pin.JointModelPlanar(), "object_planar"
    model = pin.Model()
    joint = model.addJoint(0, joint_model, pin.SE3.Identity(), joint_name)
    model.appendBodyToJoint(joint, pin.Inertia.Zero(), pin.SE3.Identity())
    visual = pin.GeometryModel()
    box = pin.GeometryObject("object_box", joint, pin.SE3.Identity(), coal.Box(*map(float, size)))
    box.meshColor = np.array([0.15, 0.45, 0.85, 1.0])
    visual.addGeometryObject(box)
    return model, visual


def _node_name(name: str) -> str:
    """A Meshcat path element for a run name (no slashes or spaces)."""
    cleaned = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")
    return cleaned or "run"


@dataclass
class _Run:
    """The viewer nodes of one run."""

    name: str
    node: str
    colour: tuple[float, float, float]
    arms: tuple[Any, Any]  # MeshcatVisualizer of arm1, arm2
    obj: Any  # MeshcatVisualizer of the object
    result: Any | None = None


def _sample(result: Any, t: float) -> tuple[Array, Array, Array, Array]:
    """Object pose, joint angles and force arrays of ``result`` at time ``t`` [s] (linear)."""
    ts = np.asarray(result.t, dtype=float)
    t = float(np.clip(t, ts[0], ts[-1]))
    i = int(np.searchsorted(ts, t, side="right")) - 1
    i = min(max(i, 0), len(ts) - 2) if len(ts) > 1 else 0
    if len(ts) == 1 or ts[i + 1] == ts[i]:
        w = 0.0
    else:
        w = (t - ts[i]) / (ts[i + 1] - ts[i])

    def lerp(a: ArrayLike) -> Array:
        a = np.asarray(a, dtype=float)
        j = min(i + 1, len(a) - 1)
        return (1.0 - w) * a[i] + w * a[j]

    return lerp(result.x_o), lerp(result.q), lerp(result.F), lerp(result.F_I)


def _frame_times(horizon: float, fps: float) -> Array:
    """Animation frame times ``k / fps`` for ``k = 0 .. floor(horizon * fps)`` [s]."""
    n = math.floor(horizon * fps + 1e-9) + 1
    return np.arange(n) / fps


def expected_frame_count(horizon: float, fps: float) -> int:
    """Number of animation frames :func:`write_html` writes for a run of ``horizon`` [s]."""
    return len(_frame_times(horizon, fps))


def _decimate(xy: Array, n_max: int) -> Array:
    """At most ``n_max`` points of a polyline (evenly spaced indices, ends kept)."""
    if len(xy) <= n_max:
        return xy
    idx = np.unique(np.linspace(0, len(xy) - 1, n_max).round().astype(int))
    return xy[idx]


# -------------------------------------------------------------------------- spatial cells
#: Direction from the scene's centre to the camera for a spatial cell (world axes): from
#: above arm 1's side, so that both arms, the box and a path in a tilted plane are seen.
SPATIAL_VIEW = (0.35, -0.75, 0.55)


#: Opacity of a spatial cell's box: the object's path runs through it (its centre's path).
SPATIAL_BOX_OPACITY = 0.6


#: Gap between the drawings of two runs of a spatial cell, side by side [m].
SPATIAL_RUN_GAP = 0.3


def is_spatial_cell(cell: Any) -> bool:
    """Whether ``cell`` is a :class:`~qbss_pin.model.spatial_cell.SpatialCell`."""
    from qbss_pin.model.spatial_cell import SpatialCell

    return isinstance(cell, SpatialCell)


def is_spatial_result(result: Any) -> bool:
    """Whether ``result`` is a spatial run (``metadata["task_dimension"] == 6``, 7-column poses)."""
    metadata = getattr(result, "metadata", None)
    dim = metadata.get("task_dimension") if isinstance(metadata, dict) else None
    if dim is not None:
        return int(dim) == 6
    x_o = np.asarray(getattr(result, "x_o", np.zeros((0, 3))))
    return x_o.ndim == 2 and x_o.shape[1] == 7


def spatial_cell_of_result(result: Any) -> Any:
    """The spatial cell a spatial run was made on, from its scenario's ``cell`` key.

    The study stores the effective scenario (TOML) in ``metadata["scenario"]``; its ``cell``
    names a shipped spatial cell (``ur5-pair-spatial``) or a spatial cell file, loaded with
    :func:`~qbss_pin.model.spatial_cell_description.load_spatial_cell`.

    Raises:
        ViewerError: The run has no scenario, or its cell is not a spatial cell that can be
            loaded: the message asks for ``cell=``.
    """
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib

    from qbss_pin.errors import QbssPinError, ViewerError
    from qbss_pin.model.spatial_cell_description import load_spatial_cell

    ask = (
        "pass the cell to draw: cell=SpatialCell (for example "
        "load_spatial_cell('ur5-pair-spatial'))"
    )
    text = getattr(result, "metadata", {}).get("scenario")
    if not isinstance(text, str):
        raise ViewerError(
            f"this spatial run has no scenario in its metadata to rebuild its cell; {ask}"
        )
    try:
        name = tomllib.loads(text).get("cell")
    except tomllib.TOMLDecodeError as exc:
        raise ViewerError(f"this spatial run's scenario is not valid TOML ({exc}); {ask}") from None
    if isinstance(name, dict):  # a [cell] table naming its file
        name = name.get("name", name.get("file", name.get("path")))
    if not isinstance(name, str):
        raise ViewerError(f"this spatial run's scenario names no cell (key 'cell'); {ask}")
    try:
        return load_spatial_cell(name, motors=False)
    except QbssPinError as exc:
        raise ViewerError(
            f"cannot rebuild the spatial cell {name!r} of this run ({exc}); {ask}"
        ) from None


def _robot_source(arm: Any) -> Any:
    """The robot ``arm`` was loaded from: its registry name, else its URDF file."""
    from qbss_pin.errors import QbssPinError
    from qbss_pin.model.robot_loading import robot_source_files

    try:
        files = robot_source_files(arm.robot_name)
    except QbssPinError:
        return arm.urdf
    same = Path(files.urdf).resolve() == Path(arm.urdf).resolve()
    return arm.robot_name if same else arm.urdf


def _spatial_arm_models(arm: Any) -> tuple[Any, Any]:
    """Model and geometry of a :class:`~qbss_pin.model.spatial_arm.SpatialArm`, in the world.

    The robot is loaded again with the meshes of the arm's ``display_geometry`` (collision
    STLs unless set to ``"visual"``; normals repaired: :mod:`~qbss_pin.viewer.meshes`),
    reduced to the arm's chain with its locked joints at their values, and appended at the
    arm's base placement; its configuration is the arm's joint angles ``q_i`` (n_i,) [rad].
    Checked against the arm's own model (the end-effector placement at ``home``). Built once
    per arm and kept on it.

    Raises:
        ViewerError: The reloaded robot is not the arm's (its chain or kinematics differ).
    """
    import pinocchio as pin

    from qbss_pin.errors import ViewerError
    from qbss_pin.model.robot_loading import load_robot

    cache = arm.__dict__.setdefault("_viewer_models", {})
    kind = getattr(arm, "display_geometry", "collision")
    if kind in cache:
        return cache[kind]
    loaded = load_robot(_robot_source(arm), (kind,), arm.package_dirs)
    full = loaded.model
    keep = set(arm.joint_names)
    to_lock = [j for j in range(1, full.njoints) if full.names[j] not in keep]
    q_lock = np.asarray(arm.locked_configuration, dtype=float)
    if len(q_lock) != full.nq:
        raise ViewerError(
            f"arm {arm.robot_name}: the reloaded robot has {full.nq} joints, not {len(q_lock)}"
        )
    if to_lock:
        reduced, geometry = pin.buildReducedModel(full, loaded.geometry[kind], to_lock, q_lock)
    else:
        reduced, geometry = full, loaded.geometry[kind]
    if reduced.nq != arm.nq or not reduced.existFrame(arm.ee_frame):
        raise ViewerError(f"arm {arm.robot_name}: the reloaded chain differs from the arm's")
    data = reduced.createData()
    pin.framesForwardKinematics(reduced, data, arm.home)
    placed = arm.base_placement * data.oMf[reduced.getFrameId(arm.ee_frame)]
    expected = arm.end_effector_placement(arm.home)
    if not np.allclose(placed.homogeneous, expected.homogeneous, atol=1e-9):
        raise ViewerError(
            f"arm {arm.robot_name}: the reloaded robot's kinematics differ from the arm's"
        )
    model, geometry = pin.appendModel(
        pin.Model(), reduced, pin.GeometryModel(), geometry, 0, arm.base_placement
    )
    cache[kind] = (model, with_stl_normals(geometry))
    return cache[kind]


def _sample_spatial(result: Any, t: float) -> tuple[Array, Array, Array, Array]:
    """As :func:`_sample` for a spatial run: the pose's quaternion interpolated on the sphere.

    The quaternions of the two neighbouring samples are put in one hemisphere, blended
    linearly and normalised (the rotation between samples is small).
    """
    ts = np.asarray(result.t, dtype=float)
    t = float(np.clip(t, ts[0], ts[-1]))
    i = int(np.searchsorted(ts, t, side="right")) - 1
    i = min(max(i, 0), len(ts) - 2) if len(ts) > 1 else 0
    j = min(i + 1, len(ts) - 1)
    w = 0.0 if j == i or ts[j] == ts[i] else (t - ts[i]) / (ts[j] - ts[i])

    def lerp(a: ArrayLike) -> Array:
        a = np.asarray(a, dtype=float)
        return (1.0 - w) * a[i] + w * a[j]

    x_o = np.asarray(result.x_o, dtype=float)
    a, b = x_o[i].copy(), x_o[j].copy()
    if np.dot(a[3:], b[3:]) < 0.0:
        b[3:] = -b[3:]
    x = (1.0 - w) * a + w * b
    norm = float(np.linalg.norm(x[3:]))
    if np.isfinite(norm) and norm > 0.0:
        x[3:] /= norm
    return x, lerp(result.q), lerp(result.F), lerp(result.F_I)
