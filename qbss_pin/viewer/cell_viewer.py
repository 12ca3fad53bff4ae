"""The live Meshcat viewer of recorded runs (:class:`CellViewer`, :func:`open_viewer`).

:func:`open_viewer` starts a Meshcat server as a child process
(:mod:`~qbss_pin.viewer.server`; web page, websocket and ZeroMQ on 127.0.0.1 unless ``host=``
says otherwise) and prints its URL; :meth:`CellViewer.play` plays the runs in real time (or
``speed`` times faster); :meth:`CellViewer.close` (also a context manager) shuts the server
down so that no orphan server remains. The scene is built on Pinocchio's
:class:`pinocchio.visualize.MeshcatVisualizer` (:mod:`~qbss_pin.viewer.scene`); for a file
that plays offline, see :mod:`~qbss_pin.viewer.html`.

In a notebook, ``CellViewer.show_inline()`` returns an ``IPython.display.HTML`` object (an
iframe on the live server's URL, which the browser showing the notebook must reach: see
:func:`open_viewer`'s ``host``; make it the last expression of a cell), and
:func:`~qbss_pin.viewer.html.inline_html` returns one for an offline animation.
"""

from __future__ import annotations

import contextlib
import math
import subprocess
import time
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ViewerError
from qbss_pin.simulation.result import named_results
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.viewer.scene import (
    BACKGROUND,
    DESIRED_COLOUR,
    LINE_Z,
    RUN_COLOURS,
    RUN_Z_STEP,
    SPATIAL_BOX_OPACITY,
    SPATIAL_RUN_GAP,
    SPATIAL_VIEW,
    _arm_models,
    _decimate,
    _node_name,
    _object_models,
    _rgb_int,
    _Run,
    _sample,
    _sample_spatial,
    _spatial_arm_models,
    cell_of_result,
    is_spatial_cell,
    is_spatial_result,
    spatial_cell_of_result,
)
from qbss_pin.viewer.server import (
    DEFAULT_HOST,
    _register_cleanup,
    connect_visualizer,
    start_server,
    stop_server,
)

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------
# Scene geometry
# --------------------------------------------------------------------------------------


class CellViewer:
    """Runs of the cooperative cell in one Meshcat scene (see the module docstring).

    A spatial cell (:class:`~qbss_pin.model.spatial_cell.SpatialCell`, or a spatial run
    without ``cell``: the cell of its scenario) is drawn in 3D: both full arms (every joint,
    the meshes of the robot, at their SE(3) bases), the box placed by the pose ``x_o``
    (position and quaternion), the desired and travelled paths in 3D; several runs stand
    side by side (with a gap of :data:`~qbss_pin.viewer.scene.SPATIAL_RUN_GAP`), each with its own
    copy of the desired path.

    Args:
        visualizer: A ``meshcat.Visualizer`` (live, or recording for :func:`write_html`).
        cell: The cell (default: :meth:`CooperativeCell.default`; for a spatial run, the
            cell of its scenario).
        forces: ``None`` (no arrows), ``"grasp"`` (the grasp wrenches ``F`` on the object) or
            ``"internal"`` (the internal forces ``F_I``): one arrow per arm at its grasp point
            (forces only; moments are not drawn).
        force_scale: Arrow length per newton [m/N].
        server: The server subprocess owned by this viewer (closed by :meth:`close`), if any.
            A live viewer with its own server comes from :func:`open_viewer` (``host=``
            chooses where that server listens).

    Examples:
        >>> import qbss_pin as qp
        >>> result = qp.simulate_scenario("paper", "observer", horizon=0.05)
        >>> with qp.open_viewer() as viewer:  # its own server, on 127.0.0.1; prints the URL
        ...     run = viewer.add_run("observer", result)  # its name in the scene
        ...     viewer.show("observer", 0.02)  # the cell as it was at t = 0.02 s
        ...     sorted(viewer.runs)
        ...
        You can open the visualizer by visiting the following URL:
        http://127.0.0.1:.../static/
        ['observer']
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
        # without a cell, the first run's own cell (its scenario metadata) is shown
        self._cell_from_first_run = cell is None
        self.forces = forces
        self.force_scale = float(force_scale)
        self.runs: dict[str, _Run] = {}
        self._server = server
        self._closed = False
        self._desired_drawn = False
        self.spatial = is_spatial_cell(self.cell)
        self._spatial_frame: tuple[Array, Array, float] | None = None
        self._setup_scene()
        if server is not None:
            _register_cleanup(self)

    # -- scene ------------------------------------------------------------------------

    def _setup_scene(self) -> None:
        if self.spatial:
            self._setup_spatial_scene()
            return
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
        # the arms work above their bases (pedestals 0.5 m below, elbows out to the sides);
        # margins for the default arms' 3 m reach, scaled to the longest arm
        reach = max(sum(math.hypot(p[0], p[1]) for p in arm.chain[1:]) for arm in self.cell.arms)
        lo = bases.min(axis=0) - np.array([1.8, 0.6]) * (reach / 3.0)
        hi = bases.max(axis=0) + np.array([1.8, 1.6]) * (reach / 3.0)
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
            result: The :class:`~qbss_pin.simulation.result.SimulationResult` (its desired
                path is drawn once, its travelled path as the trail, and its first sample is
                shown).
            colour: RGB in [0, 1] (default: the next of :data:`RUN_COLOURS`).

        Returns:
            The run's node name.
        """
        from pinocchio.visualize import MeshcatVisualizer

        if self._cell_from_first_run and not self.runs and result is not None:
            if is_spatial_result(result):  # its cell, rebuilt from its scenario
                self.cell = spatial_cell_of_result(result)
                self.spatial = True
                self._setup_scene()
            else:
                own = cell_of_result(result)
                if own is not None:  # a run on another cell than the default: show that one
                    self.cell = own
                    self._setup_scene()
        if result is not None and is_spatial_result(result) != self.spatial:
            run_kind, cell_kind = (
                ("spatial", "planar") if self.spatial is False else ("planar", "spatial")
            )
            raise ViewerError(
                f"run {name!r} is a {run_kind} run and the viewer draws a {cell_kind} cell; "
                f"pass cell= a {run_kind} cell (or view the runs of each kind separately)"
            )
        if self.spatial:
            return self._add_spatial_run(name, result, colour)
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
            model, visual = _arm_models(arm)
            viz = MeshcatVisualizer(model, None, visual)  # a collision model would be sent too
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
        x_o, q, F, F_I = (_sample_spatial if self.spatial else _sample)(run.result, t)
        self.display(name, x_o, q, F if self.forces == "grasp" else F_I)

    def display(
        self, name: str, x_o: ArrayLike, q: ArrayLike, forces: ArrayLike | None = None
    ) -> None:
        """Place run ``name`` at object pose ``x_o`` [m, m, rad] and joint angles ``q`` [rad].

        Args:
            name: The run.
            x_o: Object pose ``(x, y, phi)`` (3,) [m, m, rad]; of a spatial cell
                ``[p (3) [m], quaternion (x, y, z, w)]`` (7,).
            q: Joint angles (6,) ``[q_1; q_2]`` [rad]; of a spatial cell (n,).
            forces: Arrow forces (6,) ``(f_x, f_y, m_z)`` per arm [N, N, N m] (moments are
                not drawn); of a spatial cell ``[f_1, m_1, f_2, m_2]`` (12,) [N, N m];
                ignored without arrows.
        """
        run = self.runs[name]
        x = np.asarray(x_o, dtype=float)
        qq = np.asarray(q, dtype=float)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(qq))):
            return  # a diverged run stays where it was
        if self.spatial:
            self._display_spatial(run, x, qq, forces)
            return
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
        if self.spatial:
            return self._spatial_arrow_transforms(x, F)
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

    # -- spatial cells ----------------------------------------------------------------

    def _setup_spatial_scene(self) -> None:
        """Background, grid and camera of a spatial cell (re-framed as runs are added)."""
        vis = self.vis
        vis["/Background"].set_property("top_color", list(BACKGROUND))
        vis["/Background"].set_property("bottom_color", list(BACKGROUND))
        vis["/Axes"].set_property("visible", False)
        vis["/Grid"].set_property("visible", True)
        vis["/Lights/FillLight"].set_property("intensity", 0.6)
        self._spatial_frame = None
        self._frame_spatial(max(len(self.runs), 1))

    def _spatial_points(self) -> Array:
        """Points that the drawing of one run spans [m]: the arms' joints and the object.

        At the first run's first finite sample (else the arms' IK seeds ``home`` and the
        bases), world axes.
        """
        import pinocchio as pin

        cell = self.cell
        q = np.concatenate([arm.home for arm in cell.arms])
        pose = None
        first = next((r.result for r in self.runs.values() if r.result is not None), None)
        if first is not None:
            qs = np.asarray(first.q, dtype=float)
            xs = np.asarray(first.x_o, dtype=float)
            ok = np.flatnonzero(np.all(np.isfinite(qs), axis=1) & np.all(np.isfinite(xs), axis=1))
            if ok.size:
                q, pose = qs[ok[0]], xs[ok[0], :3]
        points = []
        for arm, sl in zip(cell.arms, cell.arm_slices, strict=True):
            model, _ = _spatial_arm_models(arm)
            data = model.createData()
            pin.forwardKinematics(model, data, q[sl])
            points += [data.oMi[j].translation.copy() for j in range(1, model.njoints)]
            points.append(arm.base_placement.translation.copy())
        if pose is not None:
            points.append(pose)
        return np.array(points)

    def _frame_spatial(self, runs: int) -> None:
        """Centre the scene on ``runs`` runs side by side and aim the camera at them all."""
        if self._spatial_frame is None:
            points = self._spatial_points()
            lo, hi = points.min(axis=0) - 0.15, points.max(axis=0) + 0.15
            bases = [arm.base_placement.translation for arm in self.cell.arms]
            line = np.array([bases[1][0] - bases[0][0], bases[1][1] - bases[0][1], 0.0])
            if np.linalg.norm(line) < 1e-9:
                line = np.array([0.0, 1.0, 0.0])
            side = np.array([line[1], -line[0], 0.0]) / np.linalg.norm(line)
            if side @ np.array([1.0, 0.0, 0.0]) < 0:
                side = -side
            corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                                for c in (lo[2], hi[2])])  # fmt: skip
            width = float(np.ptp(corners @ side))
            self._spatial_frame = (np.array([lo, hi]), side, width + SPATIAL_RUN_GAP)
        box, side, step = self._spatial_frame
        lo = box[0]
        hi = box[1] + side * step * (runs - 1) * (side > 0)
        lo = lo + side * step * (runs - 1) * (side < 0)
        centre = (lo + hi) / 2.0
        centre[2] = max(centre[2], 0.0)
        radius = 0.5 * float(np.linalg.norm(hi - lo))
        half_fov = math.radians(75.0 / 2.0)  # meshcat's default camera (vertical)
        dist = 0.8 * radius / math.sin(half_fov)  # the runs (a sphere round their corners) in view
        view = np.asarray(SPATIAL_VIEW, dtype=float)
        eye = dist * view / np.linalg.norm(view)
        shift = np.eye(4)
        shift[:3, 3] = -centre
        self.vis["qbss_pin"].set_transform(shift)
        self.vis["/Grid"].set_transform(shift)
        # meshcat's camera frame "rotated" is Rx(pi/2) (y up): world (X, Y, Z) is (X, Z, -Y)
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(eye[0]), float(eye[2]), float(-eye[1])]
        )

    def _add_spatial_run(
        self, name: str, result: Any | None, colour: tuple[float, float, float] | None
    ) -> str:
        """:meth:`add_run` for a spatial cell (the run's group placed beside the earlier ones)."""
        from pinocchio.visualize import MeshcatVisualizer

        index = len(self.runs)
        rgb = tuple(colour) if colour is not None else RUN_COLOURS[index % len(RUN_COLOURS)]
        node = _node_name(name)
        if node in {r.node for r in self.runs.values()}:
            node = f"{node}_{index}"
        root = f"qbss_pin/{node}"
        vizs = []
        for i, arm in enumerate(self.cell.arms):
            model, visual = _spatial_arm_models(arm)
            viz = MeshcatVisualizer(model, None, visual)
            viz.initViewer(viewer=self.vis)
            viz.loadViewerModel(rootNodeName=f"{root}/arm{i + 1}", visual_color=[*rgb, 1.0])
            vizs.append(viz)
        model, visual = _object_models(tuple(self.cell.rigid_object.size), spatial=True)
        obj = MeshcatVisualizer(model, visual, visual)
        obj.initViewer(viewer=self.vis)
        dark = [*(0.55 * c for c in rgb), SPATIAL_BOX_OPACITY]
        obj.loadViewerModel(rootNodeName=f"{root}/object", visual_color=dark)
        run = _Run(name, node, rgb, (vizs[0], vizs[1]), obj, result)
        self.runs[name] = run
        if index == 0:
            self._spatial_frame = None  # framed anew on the first run's first sample
        self._frame_spatial(len(self.runs))
        _, side, step = self._spatial_frame  # type: ignore[misc]
        place = np.eye(4)
        place[:3, 3] = side * step * index
        self.vis[root].set_transform(place)
        if self.forces is not None:
            self._add_arrows(run)
        if result is not None:
            x_d = np.asarray(result.x_d, dtype=float)[:, :3]
            x_d = x_d[np.all(np.isfinite(x_d), axis=1)]
            if len(x_d) >= 2:
                self._line3(f"{root}/desired", _decimate(x_d, 2000), DESIRED_COLOUR)
            xyz = np.asarray(result.x_o, dtype=float)[:, :3]
            xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
            if len(xyz) >= 2:
                self._line3(f"{root}/trail/full", _decimate(xyz, 2000), rgb)
            self.show(name, float(np.asarray(result.t, dtype=float)[0]))
        return node

    def _line3(self, path: str, xyz: Array, rgb: Iterable[float]) -> None:
        import meshcat.geometry as mg

        pts = np.ascontiguousarray(np.asarray(xyz, dtype=float).T, dtype=np.float32)
        self.vis[path].set_object(
            mg.Line(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=_rgb_int(rgb)))
        )

    def _display_spatial(self, run: _Run, x: Array, q: Array, forces: ArrayLike | None) -> None:
        cell = self.cell
        run.arms[0].display(q[cell.arm_slices[0]])
        run.arms[1].display(q[cell.arm_slices[1]])
        run.obj.display(_unit_pose(x))
        if self.forces is not None and forces is not None:
            arrows = self._spatial_arrow_transforms(x, np.asarray(forces, dtype=float))
            for i, (T, length) in enumerate(arrows):
                self.vis[f"qbss_pin/{run.node}/forces/arm{i + 1}"].set_transform(
                    T @ np.diag([1.0, length, 1.0, 1.0])
                )

    def _spatial_arrow_transforms(self, x: Array, F: Array) -> list[tuple[Array, float]]:
        """Pose (4x4, unscaled) and length [m] of the two force arrows of a spatial cell.

        Each starts at its grasp point (``p + R r_i``) along the arm's force ``f_i`` (the
        first three of its wrench, world axes); the arrow's own axis is its local y.
        """
        import pinocchio as pin

        pose = _unit_pose(x)
        R = pin.Quaternion(float(pose[6]), *map(float, pose[3:6])).matrix()
        out = []
        for i in range(2):
            p = pose[:3] + R @ self.cell.grasps[i].translation
            f = F[6 * i : 6 * i + 3] if np.all(np.isfinite(F)) else np.zeros(3)
            norm = float(np.linalg.norm(f))
            T = np.eye(4)
            if norm > 0:
                turn = pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), f / norm)
                T[:3, :3] = turn.matrix()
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
            results: One result, ``{name: SimulationResult}`` or a sequence of results
                (named by their controllers, made unique when repeated), added as runs if
                not yet in the scene; default: the runs already added.
            speed: Playback speed (1 = real time).
            fps: Update rate of the scene [Hz].
        """
        if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not speed > 0:
            raise ViewerError(f"speed must be a positive number, got {speed!r}")
        if results is not None:
            for name, result in named_results(results).items():
                if name not in self.runs:
                    self.add_run(name, result)
                else:
                    self.runs[name].result = result
        shown = [n for n, r in self.runs.items() if r.result is not None]
        if not shown:
            raise ViewerError("nothing to play: add a run with a result first")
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
            stop_server(self._server)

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


def _unit_pose(x: Array) -> Array:
    """``[p, quaternion (x, y, z, w)]`` (7,) with the quaternion normalised (Pinocchio's q)."""
    pose = np.array(x, dtype=float)
    pose[3:7] /= np.linalg.norm(pose[3:7])
    return pose


# --------------------------------------------------------------------------------------
# Live server
# --------------------------------------------------------------------------------------


@checked_arguments
def open_viewer(
    zmq_url: str | None = None,
    forces: str | None = None,
    cell: Any | None = None,
    host: str | None = None,
    results: Any | None = None,
) -> CellViewer:
    """Open a live viewer and print its URL.

    Args:
        zmq_url: Connect to a running server (e.g. ``tcp://127.0.0.1:6000``); default:
            start a server subprocess that :meth:`CellViewer.close` shuts down.
        forces: Force arrows, see :class:`CellViewer`.
        cell: The cell (default: :meth:`CooperativeCell.default`).
        host: Where the started server's web page and websocket listen: ``127.0.0.1``
            (default: this machine only), ``0.0.0.0`` (every IPv4 interface), ``::`` or one
            interface's address. Any address other than loopback prints a one-line warning
            that the viewer is then reachable from the network. Its ZeroMQ command socket
            stays on loopback. The printed URL (and :attr:`CellViewer.url`, the notebook
            iframe's) is the one a browser on this machine opens: ``127.0.0.1`` for
            ``0.0.0.0``, ``[::1]`` for ``::``, else the given address.
        results: Runs to add to the scene at once, each shown at its first sample (one
            result, ``{name: SimulationResult}`` or a sequence of results named by their
            controllers, made unique when repeated); :meth:`CellViewer.play` plays them.

    Returns:
        The viewer (use it as a context manager, or call :meth:`CellViewer.close`).

    Raises:
        ViewerError: ``host`` with ``zmq_url`` (the server is not started here), ``host``
            not an IP address or not one of this machine, or the server did not start.
        ResultTypeError: ``results`` is not in one of these forms (a ``TypeError``),
            raised before any server starts.

    Examples:
        >>> import qbss_pin as qp
        >>> runs = {name: qp.simulate_scenario("paper", name, horizon=0.05)
        ...         for name in ("full", "observer")}
        >>> with qp.open_viewer(forces="internal") as viewer:
        ...     viewer.play(runs, speed=10.0)  # both runs overlaid, 10 x real time
        ...     viewer.url.startswith("http://127.0.0.1:")
        You can open the visualizer by visiting the following URL:
        http://127.0.0.1:.../static/
        True
    """
    runs = named_results(results) if results is not None else {}
    proc = None
    if zmq_url is None:
        proc, zmq_url = start_server(DEFAULT_HOST if host is None else host)[:2]
    elif host is not None:
        raise ViewerError("host= applies to the server open_viewer starts; not with zmq_url=")
    try:
        vis = connect_visualizer(zmq_url)  # prints the URL
    except BaseException:
        if proc is not None:
            stop_server(proc)
        raise
    viewer = CellViewer(vis, cell=cell, forces=forces, server=proc)
    try:
        for name, result in runs.items():
            viewer.add_run(name, result)
    except BaseException:
        viewer.close()
        raise
    return viewer


# --------------------------------------------------------------------------------------
# Self-contained HTML
# --------------------------------------------------------------------------------------
