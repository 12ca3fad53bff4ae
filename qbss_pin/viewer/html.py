"""One self-contained HTML file of a run (or several): Meshcat's JavaScript and the animation.

:func:`write_html` writes a file (about 1 MB plus ~0.1 MB per run and 10 s at 30 fps) that
plays in any browser with no network. The file is built without a server: the scene commands
are recorded in memory and packed exactly as meshcat's server does for
``Visualizer.static_html()``, but with single-precision floats (half the size). Meshcat has
no legend: the colour of each run is given in the page title and in a small overlay.
:func:`inline_html` gives the same animation for a notebook (an ``srcdoc`` iframe).
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ViewerError
from qbss_pin.simulation.result import named_results
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import write_text_atomic
from qbss_pin.viewer.cell_viewer import CellViewer
from qbss_pin.viewer.scene import (
    DESIRED_COLOUR,
    LINE_Z,
    RUN_COLOURS,
    TRAIL_PIECE_S,
    _decimate,
    _frame_times,
    _rgb_int,
    _Run,
    _sample,
    _sample_spatial,
)

Array = NDArray[np.float64]


class _Node:
    __slots__ = ("animation", "object", "properties", "transform")

    def __init__(self) -> None:
        self.object: bytes | None = None
        self.properties: list[bytes] = []
        self.transform: bytes | None = None
        self.animation: bytes | None = None


def _pack(data: Any) -> bytes:
    """``data`` as msgpack with single-precision floats, as meshcat's server packs it.

    With the ``msgpack`` C extension when it is installed (Dask brings it; the bytes are
    those of ``umsgpack``, meshcat's own packer, about 30 times sooner), else ``umsgpack``.
    """
    try:
        import msgpack
    except ImportError:  # pragma: no cover - the dask extra is not installed
        import umsgpack

        return umsgpack.packb(data, force_float_precision="single")
    return msgpack.packb(data, use_single_float=True, default=_msgpack_ext)


def _msgpack_ext(value: Any) -> Any:
    """Meshcat's typed arrays (``umsgpack.Ext``) as msgpack extension types."""
    import msgpack
    import umsgpack

    if isinstance(value, umsgpack.Ext):
        return msgpack.ExtType(value.type, value.data)
    raise TypeError(f"cannot pack {type(value).__name__}")


def _quaternion(matrix: Array) -> list[float]:
    """The rotation of a homogeneous ``matrix`` as meshcat's ``[x, y, z, w]``, ``w >= 0``.

    One matrix of :func:`_quaternions` (the closed form for a rigid placement, meshcat's
    nearest quaternion for a scaled one).
    """
    return _quaternions(np.asarray(matrix, dtype=float)[None])[0].tolist()


def _animation_frame_class() -> type:
    """Meshcat's frame of an animation, with :func:`_quaternion` for its transforms."""
    import meshcat.animation as ma

    class Frame(ma.AnimationFrameVisualizer):
        __slots__ = ()

        def set_transform(self, matrix: Array) -> None:
            clip = self.get_clip()
            clip.set_property(self.current_frame, "position", "vector3", list(matrix[:3, 3]))
            clip.set_property(self.current_frame, "quaternion", "quaternion", _quaternion(matrix))

        def __getitem__(self, path: str) -> Any:
            return Frame(self.animation, self.path.append(path), self.current_frame)

    return Frame


class _RecordingWindow:
    """Stands in for ``meshcat.visualizer.ViewerWindow``: keeps the scene like the server.

    The scene tree follows ``meshcat.servers.zmqserver.ZMQWebSocketBridge.handle_zmq``;
    commands are packed with single-precision floats.
    """

    web_url = "about:blank"
    zmq_url = None
    server_proc = None

    def __init__(self) -> None:
        self.nodes: dict[tuple[str, ...], _Node] = {}

    def send(self, command: Any) -> None:
        data = command.lower()
        path = tuple(p for p in str(data.get("path", "")).split("/") if p)
        packed = _pack(data)
        kind = data["type"]
        if kind == "delete":
            for key in [k for k in self.nodes if k[: len(path)] == path]:
                del self.nodes[key]
            return
        node = self.nodes.setdefault(path, _Node())
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_animation":
            node.animation = packed

    def commands(self) -> list[bytes]:
        """Packed commands in the order meshcat's ``static_html`` emits them (per node)."""
        out: list[bytes] = []
        for node in self.nodes.values():
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        out.extend(n.animation for n in self.nodes.values() if n.animation is not None)
        return out

    def get_scene(self) -> str:
        return _page(self.commands(), "MeshCat", "")


def _command_js(packed: bytes) -> str:
    """One drawing command, as meshcat's ``static_html`` embeds it (base64 msgpack)."""
    b64 = base64.b64encode(packed).decode("ascii")
    return (
        f'fetch("data:application/octet-binary;base64,{b64}")\n'
        "    .then(res => res.arrayBuffer())\n"
        "    .then(buffer => viewer.handle_command_bytearray(new Uint8Array(buffer)));\n"
    )


def _page(commands: list[bytes], title: str, overlay: str) -> str:
    import meshcat

    js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text()
    return _PAGE.format(
        title=html.escape(title),
        overlay=overlay,
        mainminjs=js,
        commands="".join(_command_js(c) for c in commands),
    )


def _legend(runs: Iterable[_Run], horizon: float, spatial: bool = False) -> tuple[str, str]:
    runs = list(runs)
    title = "qbss_pin: " + ", ".join(f"{r.name} = {_colour_name(r.colour)}" for r in runs)
    rows = "".join(
        f'<div><span class="sw" style="background:#{_rgb_int(r.colour):06x}"></span>'
        f"{html.escape(r.name)}</div>"
        for r in runs
    )
    desired = (
        f'<div><span class="sw" style="background:#{_rgb_int(DESIRED_COLOUR):06x};'
        'height:2px;vertical-align:3px"></span>desired path</div>'
    )
    axes = "world z up; drag to turn, scroll to zoom" if spatial else "x right, y up"
    overlay = (
        f'<div id="qbss-legend">{rows}{desired}'
        f'<div style="color:#666">{horizon:g} s; {axes}</div></div>'
    )
    return title, overlay


def _colour_name(rgb: tuple[float, float, float]) -> str:
    names = ("orange", "blue", "green", "purple", "red", "brown")
    for name, c in zip(names, RUN_COLOURS, strict=False):
        if np.allclose(c, rgb):
            return name
    return f"#{_rgb_int(rgb):06x}"


def build_animation_html(
    results: Mapping[str, Any] | Any,
    fps: float = 30.0,
    forces: str | None = None,
    cell: Any | None = None,
    trail: bool = True,
) -> str:
    """The self-contained HTML page of :func:`write_html`, as a string.

    Args:
        results: The runs: one result, ``{name: SimulationResult}`` or a sequence of
            results (named by their controllers, made unique when repeated: ``observer``,
            ``observer-2``).
        fps: Animation frame rate [Hz]; the runs are sampled at ``k / fps`` (linear
            interpolation), ``k = 0 .. floor(horizon * fps)``.
        forces: Force arrows: ``None``, ``"grasp"`` or ``"internal"``.
        cell: The cell to draw (default: the cell of the first run's scenario, the
            default cell for a run without one). A spatial run is drawn on a
            :class:`~qbss_pin.model.spatial_cell.SpatialCell`: the full arms, the box in
            SE(3), the paths in 3D (see :class:`~qbss_pin.viewer.cell_viewer.CellViewer`).
        trail: Reveal the travelled path progressively (pieces of
            :data:`TRAIL_PIECE_S` shown as the object reaches them); if false, the whole
            path is drawn from the start.

    Returns:
        The HTML text (Meshcat's JavaScript inline, no external URL).

    Raises:
        ViewerError: No runs, ``fps`` not positive, planar and spatial runs together, or
            a spatial run without ``cell`` whose scenario names no spatial cell to rebuild.
    """
    import meshcat
    import meshcat.animation as ma

    runs = named_results(results)
    if not runs:
        raise ViewerError("no results to animate")
    if not (math.isfinite(fps) and fps > 0):
        raise ViewerError(f"fps must be positive, got {fps}")
    window = _RecordingWindow()
    vis = meshcat.Visualizer(window=window)
    viewer = CellViewer(vis, cell=cell, forces=forces)
    pieces: list[tuple[str, int]] = []
    for name, result in runs.items():
        viewer.add_run(name, result)
        if trail:
            pieces += _progressive_trail(viewer, viewer.runs[name], fps)
    horizon = max(float(r.t[-1]) for r in runs.values())
    times = _frame_times(horizon, fps)
    anim = ma.Animation(default_framerate=fps)
    _record_runs(anim, vis, viewer, times, forces)
    # A trail piece has scale ~0 (a dot) until its first frame, then 1. The scale track
    # interpolates between keys, so the piece grows within one frame (1 / fps).
    hidden, shown = [1e-6, 1e-6, 1e-6], [1.0, 1.0, 1.0]
    for name, first in pieces:
        if first > 0:
            anim.at_frame(vis, 0)[name].set_property("scale", "vector3", hidden)
            if first > 1:
                anim.at_frame(vis, first - 1)[name].set_property("scale", "vector3", hidden)
        anim.at_frame(vis, first)[name].set_property("scale", "vector3", shown)
        if first < len(times) - 1:
            anim.at_frame(vis, len(times) - 1)[name].set_property("scale", "vector3", shown)
    vis.set_animation(anim, play=True, repetitions=1)
    title, overlay = _legend(viewer.runs.values(), horizon, viewer.spatial)
    return _page(window.commands(), title, overlay)


def _record_runs(anim: Any, vis: Any, viewer: CellViewer, times: Array, forces: str | None) -> None:
    """Every run's keyframes at ``times``: its arms and object, then its force arrows.

    The placements of all frames of one arm are computed together: Pinocchio's forward
    kinematics frame by frame, then the positions and quaternions of each body at once
    (:func:`_quaternions`). The keys are those that Pinocchio's ``MeshcatVisualizer.display``
    records through meshcat's ``AnimationFrameVisualizer`` frame by frame (the same
    placements, scalings and quaternions, in the same clips and tracks, in the same order),
    at a fifth of the time (``tests/test_viewer_html_frames.py`` compares the two). A frame
    where a run is not finite (after a divergence) has no key: the run stays where it was.
    """
    sample = _sample_spatial if viewer.spatial else _sample
    for run in viewer.runs.values():
        samples = [sample(run.result, float(t)) for t in times]
        finite = [
            k for k, (x, q, _, _) in enumerate(samples)
            if np.all(np.isfinite(x)) and np.all(np.isfinite(q))
        ]  # fmt: skip
        q = np.array([samples[k][1] for k in finite], dtype=float).reshape(len(finite), -1)
        x = np.array([samples[k][0] for k in finite], dtype=float).reshape(len(finite), -1)
        if finite and viewer.spatial:  # the arms' joints by the cell's slices, x_o as q
            first, second = viewer.cell.arm_slices
            for viz, configs in ((run.arms[0], q[:, first]), (run.arms[1], q[:, second]),
                                 (run.obj, x)):  # fmt: skip
                _record_placements(anim, vis.path, viz, finite, configs)
        elif finite:
            pose = np.column_stack([x[:, 0], x[:, 1], np.cos(x[:, 2]), np.sin(x[:, 2])])
            for viz, configs in (
                (run.arms[0], q[:, :3]),
                (run.arms[1], q[:, 3:6]),
                (run.obj, pose),
            ):
                _record_placements(anim, vis.path, viz, finite, configs)
        if forces is not None:
            Frame = _animation_frame_class()
            for k, (x_o, _, F, F_I) in enumerate(samples):
                transforms = viewer._arrow_transforms(x_o, F if forces == "grasp" else F_I)
                for i, (T, length) in enumerate(transforms):
                    arrow = Frame(anim, vis.path, k)[f"qbss_pin/{run.node}/forces/arm{i + 1}"]
                    arrow.set_transform(T)
                    arrow.set_property("scale", "vector3", [1.0, length, 1.0])


def _record_placements(anim: Any, root: Any, viz: Any, frames: list[int], configs: Array) -> None:
    """The keys of one Pinocchio ``MeshcatVisualizer`` at ``frames``, configurations ``configs``.

    What ``viz.display(q)`` records frame by frame (``updatePlacements``): the collision
    and then the visual geometries as displayed, and the static objects; each placement
    ``oMg`` (a plane or half-space moved along its normal), scaled by the mesh scale.
    """
    import meshcat.animation as ma
    import pinocchio as pin

    kinds = []
    if viz.display_collisions:
        kinds.append((pin.GeometryType.COLLISION, viz.collision_model, viz.collision_data))
    if viz.display_visuals:
        kinds.append((pin.GeometryType.VISUAL, viz.visual_model, viz.visual_data))
    bodies = [_drawn_bodies(viz, kind, model) for kind, model, _ in kinds]
    scale_of = {name: scale for drawn in bodies for name, _, _, scale in drawn}
    static = {viz.getViewerNodeName(g, pin.GeometryType.VISUAL): g for g in viz.static_objects}
    keys: dict[str, list[tuple[int, Array]]] = {}  # node name: (frame, placement) in order
    for frame, config in zip(frames, configs, strict=True):
        pin.forwardKinematics(viz.model, viz.data, config)
        for (_, model, data), drawn in zip(kinds, bodies, strict=True):
            pin.updateGeometryPlacements(viz.model, viz.data, model, data)
            for name, index, flat, _ in drawn:
                if index is None:
                    placement = static[name].placement.homogeneous
                elif flat:
                    placement = _moved_along_normal(model.geometryObjects[index], data.oMg[index])
                else:
                    placement = data.oMg[index].homogeneous
                keys.setdefault(name, []).append((frame, placement))
    for name, pairs in keys.items():
        at = [frame for frame, _ in pairs]
        T = np.array([placement for _, placement in pairs])
        T[:, :, :3] *= np.asarray(scale_of[name], dtype=float).reshape(3)  # T @ diag(scale, 1)
        clip = anim.clips.setdefault(
            root.append(name), ma.AnimationClip(fps=anim.default_framerate)
        )
        clip.tracks["position"] = ma.AnimationTrack("position", "vector3", at, T[:, :3, 3].tolist())
        clip.tracks["quaternion"] = ma.AnimationTrack(
            "quaternion", "quaternion", list(at), _quaternions(T).tolist()
        )


def _drawn_bodies(viz: Any, kind: Any, model: Any) -> list[tuple[str, int | None, bool, Any]]:
    """What ``updatePlacements(kind)`` draws: ``(node name, geometry index, flat, scale)``.

    The geometries of ``model`` in order, then the static objects (index ``None``).
    """
    import pinocchio as pin

    drawn: list[tuple[str, int | None, bool, Any]] = [
        (viz.getViewerNodeName(g, kind), index, _is_flat(g), g.meshScale)
        for index, g in enumerate(model.geometryObjects)
    ]
    drawn += [
        (viz.getViewerNodeName(g, pin.GeometryType.VISUAL), None, False, g.meshScale)
        for g in viz.static_objects
    ]
    return drawn


def _is_flat(geometry: Any) -> bool:
    """A plane or half-space: Pinocchio's visualiser moves it along its normal."""
    try:
        import coal
    except ImportError:  # pragma: no cover - coal comes with Pinocchio 3
        return False
    return isinstance(geometry.geometry, (coal.Plane, coal.Halfspace))


def _moved_along_normal(geometry: Any, placement: Any) -> Array:
    """The 4x4 placement Pinocchio's visualiser draws a plane or half-space at."""
    moved = placement.copy()
    moved.translation += placement.rotation @ (geometry.geometry.d * geometry.geometry.n)
    return moved.homogeneous


def _quaternions(T: Array) -> Array:
    """The rotation of each homogeneous matrix of ``T`` (n, 4, 4) as meshcat's ``[x, y, z, w]``.

    A rigid placement (an orthonormal rotation: the arms' links and the object) takes the
    exact closed form (Shepperd's method, its four branches taken element by element; 30
    times sooner than meshcat's eigenvalue problem per matrix); a scaled one (a mesh with a
    scale) the nearest quaternion, as meshcat's animation computes it for every matrix
    (``meshcat.transformations.quaternion_from_matrix``). Both give the same quaternion to
    rounding (``tests/test_viewer_html_frames.py``); ``w >= 0``. Returns (n, 4).
    """
    R = T[:, :3, :3]
    out = np.empty((len(T), 4))
    rigid = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2)) < 1e-9
    if not rigid.all():
        import meshcat.transformations as tf

        for k in np.flatnonzero(~rigid):
            q = tf.quaternion_from_matrix(T[k])  # (w, x, y, z), w >= 0
            out[k] = [q[1], q[2], q[3], q[0]]
    r00, r01, r02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
    r10, r11, r12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
    r20, r21, r22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    trace = r00 + r11 + r22
    first = trace > 0.0
    second = ~first & (r00 > r11) & (r00 > r22)
    third = ~first & ~second & (r11 > r22)
    fourth = ~first & ~second & ~third
    w, x, y, z = (np.empty(len(T)) for _ in range(4))
    with np.errstate(invalid="ignore", divide="ignore"):  # each branch is kept where it holds
        s = 2.0 * np.sqrt(trace + 1.0)
        _take(first, (w, x, y, z), (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s))
        s = 2.0 * np.sqrt(1.0 + r00 - r11 - r22)
        _take(second, (w, x, y, z), ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s))
        s = 2.0 * np.sqrt(1.0 + r11 - r00 - r22)
        _take(third, (w, x, y, z), ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s))
        s = 2.0 * np.sqrt(1.0 + r22 - r00 - r11)
        _take(fourth, (w, x, y, z), ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s))
    flip = w < 0.0
    quats = np.column_stack([x, y, z, w])
    quats[flip] = -quats[flip]
    out[rigid] = quats[rigid]
    return out


def _take(mask: NDArray[np.bool_], into: tuple[Array, ...], values: tuple[Array, ...]) -> None:
    for target, value in zip(into, values, strict=True):
        target[mask] = value[mask]


def _progressive_trail(viewer: CellViewer, run: _Run, fps: float) -> list[tuple[str, int]]:
    """Replace the full trail by pieces that appear as the object reaches them.

    Returns:
        ``(node path, first visible frame)`` of each piece, for the animation's scale keys.
    """
    import meshcat.geometry as mg

    result = run.result
    ts = np.asarray(result.t, dtype=float)
    x_o = np.asarray(result.x_o, dtype=float)
    if viewer.spatial:  # the object's path in 3D
        points = x_o[:, :3]
    else:  # the planar path, drawn at the height of the scene's lines
        points = np.column_stack([x_o[:, :2], np.full(len(x_o), LINE_Z)])
    ok = np.all(np.isfinite(points), axis=1)
    ts, points = ts[ok], points[ok]
    if len(ts) < 2:
        return []
    viewer.vis[f"qbss_pin/{run.node}/trail/full"].delete()
    edges = np.arange(ts[0], ts[-1] + TRAIL_PIECE_S, TRAIL_PIECE_S)
    material = mg.LineBasicMaterial(color=_rgb_int(run.colour))
    pieces = []
    for j in range(len(edges) - 1):
        sel = (ts >= edges[j]) & (ts <= edges[j + 1] + 1e-12)
        piece = _decimate(points[sel], 200)
        if len(piece) < 2:
            continue
        pts = np.ascontiguousarray(piece.T, dtype=np.float32)
        name = f"qbss_pin/{run.node}/trail/p{j:04d}"
        viewer.vis[name].set_object(mg.Line(mg.PointsGeometry(pts), material))
        pieces.append((name, max(math.ceil(edges[j] * fps - 1e-9), 0)))
    return pieces


def warm_up() -> None:
    """Import what :func:`write_html` uses (Meshcat, its geometry and animation, msgpack).

    Called by a study's drawing helper while the study simulates, so that the child that
    writes ``run.html`` starts with them loaded (see :mod:`qbss_pin.studies.outputs`).
    """
    import meshcat
    import meshcat.animation
    import meshcat.geometry
    import meshcat.transformations  # noqa: F401
    import umsgpack  # noqa: F401

    try:
        import msgpack  # noqa: F401
    except ImportError:  # pragma: no cover - the dask extra is not installed
        pass
    _page([], "warm-up", "")  # reads meshcat's inlined script once
    global _warm
    _warm = True


_warm = False


def is_warm() -> bool:
    """Whether :func:`warm_up` has run in this process (or in the one it was forked from)."""
    return _warm


@checked_arguments
def write_html(
    results: Mapping[str, Any] | Any,
    path: str | Path,
    fps: float = 30.0,
    forces: str | None = None,
    cell: Any | None = None,
    trail: bool = True,
) -> Path:
    """Write an animation of whole runs as ONE self-contained HTML file, atomically.

    The file plays offline in a browser (Meshcat's controls: play, pause, time scrubber);
    append ``#t=5`` to its URL to open it paused at 5 s.

    Args:
        results: The runs: one result, ``{name: SimulationResult}`` or a sequence of
            results (named by their controllers, made unique when repeated: ``observer``,
            ``observer-2``).
        path: Output file (``.html``).
        fps: Animation frame rate [Hz].
        forces: Force arrows: ``None``, ``"grasp"`` or ``"internal"``.
        cell: The cell to draw (default: the cell of the first run's scenario, from its
            ``metadata["scenario"]``, so a Panda result draws Pandas; the default cell
            for a run without a scenario).
        trail: Reveal the travelled path progressively (else drawn whole).

    Returns:
        The path written.

    Raises:
        ViewerError: No runs, or ``fps`` not positive.
        ResultTypeError: ``results`` is not in one of these forms (a ``TypeError``).

    Examples:
        >>> import pathlib, tempfile
        >>> import qbss_pin as qp
        >>> result = qp.simulate_scenario("paper", "observer", horizon=0.05)
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "run.html"
        >>> qp.write_html({"observer": result}, path, fps=20.0, forces="internal") == path
        True
        >>> "MeshCat" in path.read_text()  # one self-contained page: Meshcat inlined, offline
        True
    """
    text = build_animation_html(results, fps=fps, forces=forces, cell=cell, trail=trail)
    return write_text_atomic(Path(path), text)


@checked_arguments
def inline_html(
    results: Mapping[str, Any] | Any, height: int = 500, fps: float = 30.0, cell: Any | None = None
) -> Any:
    """An offline animation as an ``IPython.display.HTML`` (``srcdoc`` iframe) for notebooks.

    Args:
        results: The runs: one result, ``{name: SimulationResult}`` or a sequence of
            results (named by their controllers, made unique when repeated: ``observer``,
            ``observer-2``).
        height: Height of the frame [px].
        fps: Animation frame rate [Hz].
        cell: The cell to draw (default: the first run's, as :func:`write_html`).

    Returns:
        The ``IPython.display.HTML`` object (the page of :func:`write_html`, inlined).

    Examples:
        >>> import qbss_pin as qp
        >>> result = qp.simulate_scenario("paper", "observer", horizon=0.05)
        >>> page = qp.inline_html(result, height=400)  # in a notebook: the last line of a cell
        >>> type(page).__name__, page.data.startswith('<div style="height:400px')
        ('HTML', True)
    """
    from IPython.display import HTML

    page = build_animation_html(results, fps=fps, cell=cell)
    escaped = page.replace("&", "&amp;").replace('"', "&quot;")
    return HTML(
        f'<div style="height:{height}px;width:100%"><iframe srcdoc="{escaped}" '
        'style="width:100%;height:100%;border:none"></iframe></div>'
    )


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title></head>
<body>
<div id="meshcat-pane"></div>
{overlay}
<script>
{mainminjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{commands}
</script>
<script>
// #t=<seconds> in the URL: pause the animation at that time (for screenshots and links).
(function () {{
  var m = /[#&]t=([0-9.]+)/.exec(window.location.hash);
  if (!m) return;
  var t = parseFloat(m[1]);
  var tries = 0;
  var timer = setInterval(function () {{
    tries += 1;
    var a = viewer.animator;
    if ((a && a.actions.length > 0) || tries > 200) {{
      clearInterval(timer);
      if (a && a.actions.length > 0) {{ a.pause(); a.seek(t); a.display_progress(t); }}
      document.title = document.title + " [t=" + t + " s]";
    }}
  }}, 25);
}})();
</script>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#qbss-legend {{ position: absolute; left: 8px; top: 8px; padding: 6px 10px;
  background: rgba(255,255,255,0.85); border: 1px solid #bbb; border-radius: 4px;
  font: 13px sans-serif; color: #222; pointer-events: none; }}
#qbss-legend span.sw {{ display: inline-block; width: 12px; height: 12px;
  margin-right: 6px; vertical-align: -1px; }}
</style>
</body>
</html>
"""
