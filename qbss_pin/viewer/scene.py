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


def _object_models(size: tuple[float, float, float]) -> tuple[Any, Any]:
    """A planar joint carrying a box of edge lengths ``size`` [m] (q = x, y, cos, sin)."""
    import coal
    import pinocchio as pin

    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "object_planar")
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
