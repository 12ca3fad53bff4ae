"""Meshcat viewer of recorded runs: live playback and self-contained HTML animations.

The scene is built on Pinocchio's :class:`pinocchio.visualize.MeshcatVisualizer`. Each run
(one controller of a study) gets its own group of nodes, so several runs overlay in one
scene, each in its own colour::

    /meshcat/qbss_pin/<run>/arm1      left arm (URDF visuals, placed at its base pose)
    /meshcat/qbss_pin/<run>/arm2      right arm
    /meshcat/qbss_pin/<run>/object    the carried box (cell.rigid_object.size) on a planar joint
    /meshcat/qbss_pin/<run>/trail     the travelled path of the object (a line)
    /meshcat/qbss_pin/<run>/forces    optional grasp / internal force arrows
    /meshcat/qbss_pin/desired         the desired path x_d (a grey line)

The camera looks at the plane of motion (world x to the right, y up, z out of the screen).
Meshcat has no legend: the colour of each run is given in the HTML page title and in a small
HTML overlay at the top left of the page.

Two ways to watch a run:

- live: :func:`open_viewer` starts a Meshcat server (bound to 127.0.0.1) as a subprocess and
  prints its URL; :meth:`CellViewer.play` plays the runs in real time (or ``speed`` times
  faster); :meth:`CellViewer.close` (also a context manager, ``atexit``, SIGTERM/SIGHUP, and
  ``PR_SET_PDEATHSIG`` on Linux) shuts the server down so that no orphan server remains;
- offline: :func:`write_html` writes one self-contained HTML file (Meshcat's JavaScript and
  the whole animation embedded, about 1 MB plus ~0.1 MB per run and 10 s at 30 fps) that
  plays in any browser with no network. The file is built without a server: the scene
  commands are recorded in memory and packed exactly as meshcat's server does for
  ``Visualizer.static_html()``, but with single-precision floats (half the size).

In a notebook, ``CellViewer.show_inline()`` returns an ``IPython.display.HTML`` object (an
iframe on the live server; make it the last expression of a cell), and
:func:`inline_html` returns one for an offline animation (``srcdoc`` iframe).
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import html
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import QbssPinError
from qbss_pin.utils.atomic_io import write_text_atomic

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


class ViewerError(QbssPinError):
    """The Meshcat viewer could not be started or used."""


# --------------------------------------------------------------------------------------
# Scene geometry
# --------------------------------------------------------------------------------------


def _rgb_int(rgb: Iterable[float]) -> int:
    r, g, b = (round(255 * min(max(c, 0.0), 1.0)) for c in rgb)
    return (r << 16) + (g << 8) + b


def _planar_se3(x: float, y: float, yaw: float, z: float = 0.0) -> Any:
    import pinocchio as pin

    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pin.SE3(R, np.array([x, y, z]))


def _arm_models(urdf: Path, base_pose: tuple[float, float, float]) -> tuple[Any, Any]:
    """Model and visual model of one arm, attached to the world at its base pose."""
    import pinocchio as pin

    arm = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(arm, str(urdf), pin.GeometryType.VISUAL)
    model, visual = pin.appendModel(
        pin.Model(), arm, pin.GeometryModel(), geom, 0, _planar_se3(*base_pose)
    )
    return model, visual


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


class CellViewer:
    """Runs of the cooperative cell in one Meshcat scene (see the module docstring).

    Args:
        visualizer: A ``meshcat.Visualizer`` (live, or recording for :func:`write_html`).
        cell: The cell (default: :meth:`CooperativeCell.default`).
        forces: ``None`` (no arrows), ``"grasp"`` (the grasp wrenches ``F`` on the object) or
            ``"internal"`` (the internal forces ``F_I``): one arrow per arm at its grasp point.
        force_scale: Arrow length per newton [m/N].
        server: The server subprocess owned by this viewer (closed by :meth:`close`), if any.
    """

    def __init__(
        self,
        visualizer: Any,
        cell: Any | None = None,
        forces: str | None = None,
        force_scale: float = 0.03,
        server: subprocess.Popen | None = None,
    ) -> None:
        from qbss_pin.model.cooperative_cell import CooperativeCell

        if forces not in (None, "grasp", "internal"):
            raise ViewerError(f"forces must be None, 'grasp' or 'internal', got {forces!r}")
        self.vis = visualizer
        self.cell = cell if cell is not None else CooperativeCell.default()
        self.forces = forces
        self.force_scale = float(force_scale)
        self.runs: dict[str, _Run] = {}
        self._server = server
        self._closed = False
        self._desired_drawn = False
        self._setup_scene()
        if server is not None:
            _register_cleanup(self)

    # -- scene ------------------------------------------------------------------------

    def _setup_scene(self) -> None:
        vis = self.vis
        vis["/Background"].set_property("top_color", list(BACKGROUND))
        vis["/Background"].set_property("bottom_color", list(BACKGROUND))
        vis["/Axes"].set_property("visible", False)
        vis["/Grid"].set_property("visible", True)
        # The camera orbits the origin and this meshcat cannot move its target: the scene
        # (and the grid) is shifted so that the workspace centre sits at the origin, and the
        # camera looks down the world z axis from above (x right, y up on the screen). Its
        # "rotated" frame is Rx(pi/2) (y-up): position (0, d, e) is world (0, -e, d); the
        # tiny e fixes which way is up.
        cx, cy, dist = self._framing()
        shift = np.eye(4)
        shift[:3, 3] = [-cx, -cy, 0.0]
        vis["qbss_pin"].set_transform(shift)
        vis["/Grid"].set_transform(shift)
        vis["/Cameras/default/rotated/<object>"].set_property("position", [0.0, dist, 1e-3])
        vis["/Lights/FillLight"].set_property("intensity", 0.6)

    def _framing(self) -> tuple[float, float, float]:
        """Workspace centre ``(x, y)`` [m] and a camera distance [m] that shows it all."""
        bases = np.array([arm.base_pose[:2] for arm in self.cell.arms], dtype=float)
        # the arms work above their bases (pedestals 0.5 m below, elbows out to the sides)
        lo = bases.min(axis=0) - np.array([1.8, 0.6])
        hi = bases.max(axis=0) + np.array([1.8, 1.6])
        cx, cy = (lo + hi) / 2.0
        span_x, span_y = hi - lo
        half_fov = math.radians(75.0 / 2.0)  # meshcat's default camera
        dist = 1.05 * max(span_y, span_x / (4.0 / 3.0)) / (2.0 * math.tan(half_fov))
        return float(cx), float(cy), float(dist)

    def add_run(
        self,
        name: str,
        result: Any | None = None,
        colour: tuple[float, float, float] | None = None,
    ) -> str:
        """Add the nodes of one run (arms, object, trail, force arrows) to the scene.

        Args:
            name: Run name (e.g. the controller); the node is ``/qbss_pin/<name>``.
            result: The :class:`~qbss_pin.simulation.result.SimulationResult` (its desired path is drawn
                once, its travelled path as the trail, and its first sample is shown).
            colour: RGB in [0, 1] (default: the next of :data:`RUN_COLOURS`).

        Returns:
            The run's node name.
        """
        from pinocchio.visualize import MeshcatVisualizer

        index = len(self.runs)
        rgb = tuple(colour) if colour is not None else RUN_COLOURS[index % len(RUN_COLOURS)]
        node = _node_name(name)
        if node in {r.node for r in self.runs.values()}:
            node = f"{node}_{index}"
        root = f"qbss_pin/{node}"
        lift = np.eye(4)
        lift[2, 3] = -RUN_Z_STEP * index
        self.vis[root].set_transform(lift)
        arm_rgba = [*rgb, 1.0]
        vizs = []
        for i, arm in enumerate(self.cell.arms):
            model, visual = _arm_models(Path(arm.urdf_path), tuple(arm.base_pose))
            viz = MeshcatVisualizer(model, visual, visual)
            viz.initViewer(viewer=self.vis)
            viz.loadViewerModel(rootNodeName=f"{root}/arm{i + 1}", visual_color=arm_rgba)
            vizs.append(viz)
        model, visual = _object_models(tuple(self.cell.rigid_object.size))
        obj = MeshcatVisualizer(model, visual, visual)
        obj.initViewer(viewer=self.vis)
        dark = [0.55 * c for c in rgb]
        obj.loadViewerModel(rootNodeName=f"{root}/object", visual_color=[*dark, 1.0])
        run = _Run(name, node, rgb, (vizs[0], vizs[1]), obj, result)
        self.runs[name] = run
        if self.forces is not None:
            self._add_arrows(run)
        if result is not None:
            self._draw_desired(result)
            self._draw_trail(run, result)
            self.show(name, 0.0)
        return node

    def _add_arrows(self, run: _Run) -> None:
        import meshcat.geometry as mg

        material = mg.MeshLambertMaterial(color=_rgb_int([0.55 * c for c in run.colour]))
        for i in range(2):
            arrow = self.vis[f"qbss_pin/{run.node}/forces/arm{i + 1}"]
            # meshcat cylinders are along their local y axis; unit length, base at the origin
            shaft = np.eye(4)
            shaft[1, 3] = 0.5
            arrow["shaft"].set_object(mg.Cylinder(1.0, 0.012), material)
            arrow["shaft"].set_transform(shaft)

    def _line(self, path: str, xy: Array, rgb: Iterable[float], z: float = LINE_Z) -> None:
        import meshcat.geometry as mg

        pts = np.vstack([xy[:, 0], xy[:, 1], np.full(len(xy), z)]).astype(np.float32)
        self.vis[path].set_object(
            mg.Line(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=_rgb_int(rgb)))
        )

    def _draw_desired(self, result: Any) -> None:
        if self._desired_drawn:
            return
        xd = np.asarray(result.x_d, dtype=float)[:, :2]
        xd = xd[np.all(np.isfinite(xd), axis=1)]
        if len(xd) >= 2:
            self._line("qbss_pin/desired", _decimate(xd, 2000), DESIRED_COLOUR, LINE_Z + 0.01)
            self._desired_drawn = True

    def _draw_trail(self, run: _Run, result: Any) -> None:
        xy = np.asarray(result.x_o, dtype=float)[:, :2]
        ok = np.all(np.isfinite(xy), axis=1)
        if ok.sum() >= 2:
            self._line(f"qbss_pin/{run.node}/trail/full", _decimate(xy[ok], 2000), run.colour)

    # -- state ------------------------------------------------------------------------

    def show(self, name: str, t: float) -> None:
        """Show run ``name`` at time ``t`` [s] of its result (linear interpolation)."""
        run = self.runs[name]
        if run.result is None:
            raise ViewerError(f"run {name!r} has no result to show")
        x_o, q, F, F_I = _sample(run.result, t)
        self.display(name, x_o, q, F if self.forces == "grasp" else F_I)

    def display(
        self, name: str, x_o: ArrayLike, q: ArrayLike, forces: ArrayLike | None = None
    ) -> None:
        """Place run ``name`` at object pose ``x_o`` [m, m, rad] and joint angles ``q`` [rad].

        Args:
            name: The run.
            x_o: Object pose ``(x, y, phi)`` (3,) [m, m, rad].
            q: Joint angles (6,) ``[q_1; q_2]`` [rad].
            forces: Arrow forces (6,) ``(f_x, f_y, m_z)`` per arm [N, N, N m] (moments are
                not drawn); ignored without arrows.
        """
        run = self.runs[name]
        x = np.asarray(x_o, dtype=float)
        qq = np.asarray(q, dtype=float)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(qq))):
            return  # a diverged run stays where it was
        run.arms[0].display(qq[:3])
        run.arms[1].display(qq[3:6])
        run.obj.display(np.array([x[0], x[1], math.cos(x[2]), math.sin(x[2])]))
        if self.forces is not None and forces is not None:
            arrows = self._arrow_transforms(x, np.asarray(forces, dtype=float))
            for i, (T, length) in enumerate(arrows):
                self.vis[f"qbss_pin/{run.node}/forces/arm{i + 1}"].set_transform(
                    T @ np.diag([1.0, length, 1.0, 1.0])
                )

    def _arrow_transforms(self, x: Array, F: Array) -> list[tuple[Array, float]]:
        """Pose (4x4, unscaled) and length [m] of the two force arrows."""
        c, s = math.cos(x[2]), math.sin(x[2])
        out = []
        for i in range(2):
            r = self.cell.grasp_offsets[i]
            p = np.array([x[0] + c * r[0] - s * r[1], x[1] + s * r[0] + c * r[1], LINE_Z])
            f = F[3 * i : 3 * i + 2] if np.all(np.isfinite(F)) else np.zeros(2)
            norm = float(np.hypot(f[0], f[1]))
            # the arrow is along its local y axis: rotate y onto f
            angle = math.atan2(f[1], f[0]) - math.pi / 2 if norm > 0 else 0.0
            ca, sa = math.cos(angle), math.sin(angle)
            T = np.eye(4)
            T[:2, :2] = [[ca, -sa], [sa, ca]]
            T[:3, 3] = p
            out.append((T, max(norm * self.force_scale, 1e-6)))
        return out

    # -- live -------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """URL of the viewer's web page."""
        return str(self.vis.url())

    def play(
        self,
        results: Mapping[str, Any] | Any | None = None,
        speed: float = 1.0,
        fps: float = 30.0,
    ) -> None:
        """Play runs in real time (``speed`` times faster) in the live viewer.

        Args:
            results: ``{name: SimulationResult}`` or one result (added as runs if not yet in
                the scene); default: the runs already added.
            speed: Playback speed (1 = real time).
            fps: Update rate of the scene [Hz].
        """
        if results is not None:
            for name, result in _as_mapping(results).items():
                if name not in self.runs:
                    self.add_run(name, result)
                else:
                    self.runs[name].result = result
        shown = [n for n, r in self.runs.items() if r.result is not None]
        if not shown:
            raise ViewerError("nothing to play: add a run with a result first")
        if speed <= 0:
            raise ViewerError(f"speed must be positive, got {speed}")
        horizon = max(float(self.runs[n].result.t[-1]) for n in shown)
        start = time.perf_counter()
        while True:
            t = (time.perf_counter() - start) * speed
            for n in shown:
                self.show(n, min(t, horizon))
            if t >= horizon:
                break
            time.sleep(max(0.0, 1.0 / fps - (time.perf_counter() - start) * speed + t))

    def show_inline(self, height: int = 500) -> Any:
        """The live viewer as an ``IPython.display.HTML`` iframe (last expression of a cell)."""
        return self.vis.jupyter_cell(height=height)

    def close(self) -> None:
        """Shut the server subprocess down (if this viewer started it); idempotent."""
        if self._closed:
            return
        self._closed = True
        window = getattr(self.vis, "window", None)
        sock = getattr(window, "zmq_socket", None)
        if sock is not None:
            with contextlib.suppress(Exception):
                sock.close(linger=0)
        if self._server is not None:
            _stop_server(self._server)

    @property
    def server_process(self) -> subprocess.Popen | None:
        """The server subprocess owned by this viewer, if any."""
        return self._server

    def __enter__(self) -> CellViewer:
        """Return the viewer; :meth:`close` runs on leaving the block."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close the viewer (and its server)."""
        self.close()


def _decimate(xy: Array, n_max: int) -> Array:
    """At most ``n_max`` points of a polyline (evenly spaced indices, ends kept)."""
    if len(xy) <= n_max:
        return xy
    idx = np.unique(np.linspace(0, len(xy) - 1, n_max).round().astype(int))
    return xy[idx]


def _as_mapping(results: Mapping[str, Any] | Any) -> dict[str, Any]:
    if isinstance(results, Mapping):
        return dict(results)
    return {str(results.metadata.get("controller", "run")): results}


# --------------------------------------------------------------------------------------
# Live server
# --------------------------------------------------------------------------------------

_LIVE: weakref.WeakSet[CellViewer] = weakref.WeakSet()
_HANDLERS_INSTALLED = False


def _close_all() -> None:
    for viewer in list(_LIVE):
        viewer.close()


def _register_cleanup(viewer: CellViewer) -> None:
    """Close ``viewer`` at exit and on SIGTERM / SIGHUP (Ctrl-C raises KeyboardInterrupt)."""
    global _HANDLERS_INSTALLED
    _LIVE.add(viewer)
    if _HANDLERS_INSTALLED:
        return
    _HANDLERS_INSTALLED = True
    atexit.register(_close_all)
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in (signal.SIGTERM, signal.SIGHUP):
        previous = signal.getsignal(signum)

        def handler(sig: int, frame: Any, previous: Any = previous) -> None:
            _close_all()
            if callable(previous):
                previous(sig, frame)
            else:
                raise SystemExit(128 + sig)

        signal.signal(signum, handler)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Ask Linux to SIGTERM the server when the Python process dies (even by SIGKILL)."""
    os.setsid()
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _start_server(timeout: float = 20.0) -> tuple[subprocess.Popen, str, str]:
    """Start ``meshcat.servers.zmqserver`` (HTTP and zmq on 127.0.0.1).

    Returns:
        ``(process, zmq_url, web_url)``.
    """
    import meshcat

    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(meshcat.__file__).resolve().parent.parent)
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "meshcat.servers.zmqserver"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=log,  # the server logs every websocket there: never a pipe that can fill up
        env=env,
        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        start_new_session=not sys.platform.startswith("linux"),
    )
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while len(urls) < 2:
        line = proc.stdout.readline().decode("utf-8", "replace").strip()
        if "=" in line:
            key, value = line.split("=", 1)
            if key in ("zmq_url", "web_url"):
                urls[key] = value
        if (not line and proc.poll() is not None) or time.monotonic() > deadline:
            _stop_server(proc)
            log.seek(0)
            raise ViewerError(
                "the meshcat server did not start: " + log.read().decode("utf-8", "replace")
            )
    proc.stdout.close()  # nothing else is printed on stdout; do not leave a pipe to fill
    log.close()
    return proc, urls["zmq_url"], urls["web_url"]


def _stop_server(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def open_viewer(
    zmq_url: str | None = None, forces: str | None = None, cell: Any | None = None
) -> CellViewer:
    """Open a live viewer and print its URL.

    Args:
        zmq_url: Connect to a running server (e.g. ``meshcat-server``'s
            ``tcp://127.0.0.1:6000``); default: start a server subprocess on 127.0.0.1
            that :meth:`CellViewer.close` shuts down.
        forces: Force arrows, see :class:`CellViewer`.
        cell: The cell (default: :meth:`CooperativeCell.default`).

    Returns:
        The viewer (use it as a context manager, or call :meth:`CellViewer.close`).
    """
    import meshcat

    proc = None
    if zmq_url is None:
        proc, zmq_url, _ = _start_server()
    try:
        vis = meshcat.Visualizer(zmq_url=zmq_url)  # prints the URL
    except BaseException:
        if proc is not None:
            _stop_server(proc)
        raise
    return CellViewer(vis, cell=cell, forces=forces, server=proc)


# --------------------------------------------------------------------------------------
# Self-contained HTML
# --------------------------------------------------------------------------------------


class _Node:
    __slots__ = ("animation", "object", "properties", "transform")

    def __init__(self) -> None:
        self.object: bytes | None = None
        self.properties: list[bytes] = []
        self.transform: bytes | None = None
        self.animation: bytes | None = None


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
        import umsgpack

        data = command.lower()
        path = tuple(p for p in str(data.get("path", "")).split("/") if p)
        packed = umsgpack.packb(data, force_float_precision="single")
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


def _legend(runs: Iterable[_Run], horizon: float) -> tuple[str, str]:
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
    overlay = (
        f'<div id="qbss-legend">{rows}{desired}'
        f'<div style="color:#666">{horizon:g} s; x right, y up</div></div>'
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
        results: ``{name: SimulationResult}`` (e.g. one per controller) or one result.
        fps: Animation frame rate [Hz]; the runs are sampled at ``k / fps`` (linear
            interpolation), ``k = 0 .. floor(horizon * fps)``.
        forces: Force arrows: ``None``, ``"grasp"`` or ``"internal"``.
        cell: The cell (default: :meth:`CooperativeCell.default`).
        trail: Reveal the travelled path progressively (pieces of
            :data:`TRAIL_PIECE_S` shown as the object reaches them); if false, the whole
            path is drawn from the start.

    Returns:
        The HTML text (Meshcat's JavaScript inline, no external URL).
    """
    import meshcat
    import meshcat.animation as ma

    runs = _as_mapping(results)
    if not runs:
        raise ViewerError("no results to animate")
    if fps <= 0:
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
    real = {n: (r.arms, r.obj) for n, r in viewer.runs.items()}
    for k, t in enumerate(times):
        with anim.at_frame(vis, k) as frame:
            viewer.vis = frame
            for run in viewer.runs.values():
                for viz in (*run.arms, run.obj):
                    viz.viewer = frame
                x_o, q, F, F_I = _sample(run.result, float(t))
                viewer.display(run.name, x_o, q)
                if forces is not None:
                    Fs = F if forces == "grasp" else F_I
                    for i, (T, length) in enumerate(viewer._arrow_transforms(x_o, Fs)):
                        arrow = frame[f"qbss_pin/{run.node}/forces/arm{i + 1}"]
                        arrow.set_transform(T)
                        arrow.set_property("scale", "vector3", [1.0, length, 1.0])
    viewer.vis = vis
    for arms, obj in real.values():
        for viz in (*arms, obj):
            viz.viewer = vis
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
    title, overlay = _legend(viewer.runs.values(), horizon)
    return _page(window.commands(), title, overlay)


def _progressive_trail(viewer: CellViewer, run: _Run, fps: float) -> list[tuple[str, int]]:
    """Replace the full trail by pieces that appear as the object reaches them.

    Returns:
        ``(node path, first visible frame)`` of each piece, for the animation's scale keys.
    """
    import meshcat.geometry as mg

    result = run.result
    ts = np.asarray(result.t, dtype=float)
    xy = np.asarray(result.x_o, dtype=float)[:, :2]
    ok = np.all(np.isfinite(xy), axis=1)
    ts, xy = ts[ok], xy[ok]
    if len(ts) < 2:
        return []
    viewer.vis[f"qbss_pin/{run.node}/trail/full"].delete()
    edges = np.arange(ts[0], ts[-1] + TRAIL_PIECE_S, TRAIL_PIECE_S)
    material = mg.LineBasicMaterial(color=_rgb_int(run.colour))
    pieces = []
    for j in range(len(edges) - 1):
        sel = (ts >= edges[j]) & (ts <= edges[j + 1] + 1e-12)
        piece = _decimate(xy[sel], 200)
        if len(piece) < 2:
            continue
        pts = np.vstack([piece[:, 0], piece[:, 1], np.full(len(piece), LINE_Z)])
        name = f"qbss_pin/{run.node}/trail/p{j:04d}"
        viewer.vis[name].set_object(mg.Line(mg.PointsGeometry(pts.astype(np.float32)), material))
        pieces.append((name, max(math.ceil(edges[j] * fps - 1e-9), 0)))
    return pieces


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
        results: ``{name: SimulationResult}`` or one result.
        path: Output file (``.html``).
        fps: Animation frame rate [Hz].
        forces: Force arrows: ``None``, ``"grasp"`` or ``"internal"``.
        cell: The cell (default: :meth:`CooperativeCell.default`).
        trail: Reveal the travelled path progressively (else drawn whole).

    Returns:
        The path written.
    """
    text = build_animation_html(results, fps=fps, forces=forces, cell=cell, trail=trail)
    return write_text_atomic(Path(path), text)


def inline_html(results: Mapping[str, Any] | Any, height: int = 500, fps: float = 30.0) -> Any:
    """An offline animation as an ``IPython.display.HTML`` (``srcdoc`` iframe) for notebooks."""
    from IPython.display import HTML

    page = build_animation_html(results, fps=fps)
    escaped = page.replace("&", "&amp;").replace('"', "&quot;")
    return HTML(
        f'<div style="height:{height}px;width:100%"><iframe srcdoc="{escaped}" '
        'style="width:100%;height:100%;border:none"></iframe></div>'
    )
