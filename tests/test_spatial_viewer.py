"""Figures and run.html of a spatial run (issue 27, step 6: the figures and viewer side).

One short UR5-pair run (0.1 s, the spatial lemniscate, sampled at 1 kHz) serves every test:

- ``plot_study`` writes the spatial figures (new stems, non-empty PNGs) and none of the planar
  ones that have no meaning in SE(3); the 3D path figure draws ``x_o``'s positions and the
  desired ``x_d``'s; the pose-error figure's rotation rows are ``log(R R_d^T)`` computed here
  by SciPy's rotations (an independent formulation), which is also the engine's recorded
  ``pose_error``; the internal-wrench rows are ``F_I``'s columns; planar and spatial runs in
  one study are refused;
- run.html is self-contained (no URL but XML namespaces, no external script), draws every
  link of both arms (the meshes of the UR5's URDF, read here by Pinocchio directly) and the
  box for each run, and its keys are those Pinocchio's own ``display`` gives frame by frame
  (meshcat's stock animation frames, as ``tests/test_viewer_html_frames.py`` checks the planar
  file); the box is keyed at the recorded poses, and each arm's last link moves rigidly with
  the box (the grasp is rigid);
- headless Chromium renders it offline with no JavaScript error and as many meshes under the
  arms' and the box's nodes as drawn links (the probe also catches a planted error, so it can
  fail), and a screenshot shows the coloured robots;
- the size of a 20 s study of three runs at the study's 30 fps, from this run's file at two
  frame rates (the bytes per frame) and its samples (the bytes per trail sample), is at most
  30 MB;
- the cell comes from ``cell=``, else from the run's scenario (``cell = "ur5-pair-spatial"``);
  without one, a ``ViewerError`` asks for ``cell=``; a planar cell for a spatial run is refused.
"""

from __future__ import annotations

import dataclasses
import html
import json
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("meshcat")

import meshcat.animation as ma
from chromium import chromium_executable
from html_content import html_commands
from scipy.spatial.transform import Rotation

import qbss_pin as qp
from qbss_pin.control.spatial_adaptive_controller import SpatialFullStateController
from qbss_pin.control.spatial_trajectories import SpatialLemniscate
from qbss_pin.errors import ParameterError, ViewerError
from qbss_pin.model.robot_registry import robot_files
from qbss_pin.model.spatial_arm import pose_placement
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.studies import figures as figures_module
from qbss_pin.studies import spatial_figures
from qbss_pin.viewer import html as html_module
from qbss_pin.viewer import scene
from qbss_pin.viewer.html import build_animation_html, write_html
from qbss_pin.viewer.scene import expected_frame_count

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs_gen"))
ARTIFACTS = ROOT / "test-artifacts"
HORIZON = 0.1  # [s]
FPS = 30.0  # [Hz], the study's run.html
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
URL = re.compile(r"https?://[^\s\"'<>()\\]+")


@pytest.fixture(scope="module")
def ur5():
    described = load_spatial_cell_description("ur5-pair-spatial")
    return described, described.build()


@pytest.fixture(scope="module")
def run(ur5):
    """A 0.1 s run of the ``full`` law on the UR5 pair along the spatial lemniscate."""
    described, cell = ur5
    nominal = described.nominal_pose
    path = SpatialLemniscate(
        center=tuple(nominal.translation), plane_rotation=(0.5, 0.0, 0.0), rotation=nominal.rotation
    )
    plant = SpatialPlant(cell, voltage_limit=48.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        gains = qp.ControlGains(k_v=45.0, mu=80.0, k_internal=0.3)
    controller = SpatialFullStateController(
        cell, path, qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0), gains=gains,
        adaptation_gain=0.0,
    )  # fmt: skip
    offset = pin.SE3(pin.exp3(np.array([0.0, 0.03, 0.03])), np.array([0.01, -0.01, 0.01]))
    y0 = plant.initial_state(pose_placement(path.evaluate(0.0)[0]) * offset)
    options = qp.SimulationOptions(t_final=HORIZON, mode="sampled", rate=1000.0, output_rate=200.0)
    result = qp.simulate(plant, controller, y0, options)
    assert result.completed and result.x_o.shape == (21, 7)
    result.metadata["controller"] = "full"
    return result


@pytest.fixture(scope="module")
def study(run):
    """Three runs as a study of three controllers would have (the same run, for the drawing)."""
    return {name: run for name in ("full", "observer", "full-filtered")}


# ---------------------------------------------------------------------- figures
def test_plot_study_writes_the_spatial_figures(run, tmp_path):
    study = {"full": run}
    paths = qp.plot_study(study, tmp_path)
    stems = [p.stem for p in paths]
    assert stems == [s for s in figures_module.SPATIAL_FIGURES if s != "weights"]  # no W_hat norm
    assert set(stems) <= set(figures_module.FIGURE_CAPTIONS)
    assert not set(stems) & set(figures_module.PLANAR_FIGURES)
    for path in paths:
        data = path.read_bytes()
        assert len(data) > 10_000, path
        assert data.startswith(PNG_SIGNATURE)
    only = qp.plot_study(study, tmp_path / "one", only=["spatial_path_3d", "fig1_xy_path"])
    assert [p.name for p in only] == ["spatial_path_3d.png"]  # the planar figure has no data


def _line(ax, label):
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return line


def test_the_figures_draw_the_recorded_poses_and_wrenches(study, run):
    names = list(study)
    fig = spatial_figures.fig_path_3d(study, names)
    ax = fig.axes[0]
    np.testing.assert_array_equal(np.array(_line(ax, "full").get_data_3d()).T, run.x_o[:, :3])
    np.testing.assert_array_equal(np.array(_line(ax, "desired").get_data_3d()).T, run.x_d[:, :3])
    spans = [np.ptp(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    np.testing.assert_allclose(spans, spans[0], rtol=1e-12)  # equal axes
    # rotation error log(R R_d^T) by SciPy (quaternions x, y, z, w), in degrees
    rotvec = (
        Rotation.from_quat(run.x_o[:, 3:]) * Rotation.from_quat(run.x_d[:, 3:]).inv()
    ).as_rotvec()
    assert np.degrees(np.abs(rotvec)).max() > 0.5  # a real rotation error to compare
    errors = spatial_figures.fig_pose_errors(study, names)
    for k in range(3):
        shown = _line(errors.axes[k], "full").get_ydata()
        np.testing.assert_allclose(shown, 1e3 * (run.x_o[:, k] - run.x_d[:, k]), atol=1e-12)
        shown = _line(errors.axes[3 + k], "full").get_ydata()
        np.testing.assert_allclose(shown, np.degrees(rotvec[:, k]), atol=1e-9)
    np.testing.assert_allclose(spatial_figures.pose_errors(run), run.signals["pose_error"],
                               atol=1e-12)  # fmt: skip
    wrench = spatial_figures.fig_internal_wrench(study, names, arm=2)
    for k in range(6):
        np.testing.assert_array_equal(_line(wrench.axes[k], "full").get_ydata(), run.F_I[:, 6 + k])


def test_planar_and_spatial_runs_in_one_study_are_refused(run, tmp_path):
    from test_study_outputs import make_result

    with pytest.raises(ParameterError, match="must all be planar or all spatial"):
        qp.plot_study({"spatial": run, "planar": make_result("full")}, tmp_path)


# ---------------------------------------------------------------------- run.html
def _urdf_links(stl: bool = False) -> int:
    """Collision geometries of the UR5's URDF (``stl``: its STL meshes), read by Pinocchio
    directly (every link of a UR5 is on the chain)."""
    files = robot_files("ur5")
    _, geometry = pin.buildModelsFromUrdf(
        str(files.urdf), package_dirs=[str(p) for p in files.package_dirs],
        geometry_types=pin.GeometryType.COLLISION,
    )  # fmt: skip
    if stl:
        return sum(g.meshPath.lower().endswith(".stl") for g in geometry.geometryObjects)
    return len(geometry.geometryObjects)


def test_run_html_is_self_contained_with_the_full_robots(study, ur5, tmp_path):
    _, cell = ur5
    text = write_html(study, tmp_path / "run.html", cell=cell, forces="internal").read_text()
    assert "<script src" not in text and "MeshCat.Viewer" in text
    assert [u for u in URL.findall(text) if "www.w3.org" not in u] == []  # nothing to fetch
    commands = html_commands(text)
    links = _urdf_links()
    assert links >= 7
    for run_name in study:
        node = re.sub(r"[^A-Za-z0-9_.-]+", "_", run_name)
        for arm in ("arm1", "arm2"):
            drawn = [c for c in commands if c["type"] == "set_object"
                     and f"/qbss_pin/{node}/{arm}/visuals/" in c["path"]]  # fmt: skip
            assert len(drawn) == links, (run_name, arm)
            meshes = [c["object"]["geometries"][0] for c in drawn]  # the STL files, embedded
            stl = [g for g in meshes if g["type"] == "_meshfile" and g.get("format") == "stl"]
            assert len(stl) == _urdf_links(stl=True) >= 6
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    tracks = {a["path"]: a["clip"]["tracks"] for a in animation["animations"]}
    n = expected_frame_count(HORIZON, FPS)
    box = tracks["/meshcat/qbss_pin/full/object/visuals/object_box"]
    assert [len(t["keys"]) for t in box] == [n, n]
    positions = np.array([k["value"] for k in box[0]["keys"]])
    quaternions = np.array([k["value"] for k in box[1]["keys"]])
    for frame in (0, n - 1):  # frame times k / fps fall on samples at 200 Hz every 3rd frame
        sample = round(frame / FPS * 200.0)
        np.testing.assert_allclose(positions[frame], study["full"].x_o[sample, :3], atol=1e-6)
        q = study["full"].x_o[sample, 3:] * np.sign(study["full"].x_o[sample, 6])
        np.testing.assert_allclose(quaternions[frame], q, atol=1e-6)
    # the last link of each arm moves rigidly with the box: a constant relative placement
    for arm in ("arm1", "arm2"):
        wrist = tracks[f"/meshcat/qbss_pin/full/{arm}/visuals/wrist_3_link_0"]
        relative = []
        for k in range(n):
            T_box = _placement(positions[k], quaternions[k])
            T_wrist = _placement(wrist[0]["keys"][k]["value"], wrist[1]["keys"][k]["value"])
            relative.append(np.linalg.inv(T_box) @ T_wrist)
        np.testing.assert_allclose(relative, [relative[0]] * n, atol=2e-5)  # single precision
    # the trail is the object's path in 3D
    pieces = [c for c in commands if c["type"] == "set_object" and "/full/trail/" in c["path"]]
    points = np.frombuffer(pieces[0]["object"]["geometries"][0]["data"]["attributes"]["position"]
                           ["array"][2], dtype=np.float32).reshape(-1, 3)  # fmt: skip
    np.testing.assert_allclose(points, study["full"].x_o[: len(points), :3], atol=1e-6)


def _placement(position, quaternion) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
    T[:3, 3] = position
    return T


def _stepwise(anim, vis, viewer, times, forces):
    """The reference: Pinocchio's ``display`` frame by frame into meshcat's stock frames."""
    for k, t in enumerate(times):
        frame = ma.AnimationFrameVisualizer(anim, vis.path, k)
        viewer.vis = frame
        for run in viewer.runs.values():
            for viz in (*run.arms, run.obj):
                viz.viewer = frame
            x_o, q, F, F_I = scene._sample_spatial(run.result, float(t))
            viewer.display(run.name, x_o, q)
            if forces is not None:
                arrows = viewer._arrow_transforms(x_o, F if forces == "grasp" else F_I)
                for i, (T, length) in enumerate(arrows):
                    arrow = frame[f"qbss_pin/{run.node}/forces/arm{i + 1}"]
                    arrow.set_transform(T)
                    arrow.set_property("scale", "vector3", [1.0, length, 1.0])
    viewer.vis = vis
    for run in viewer.runs.values():
        for viz in (*run.arms, run.obj):
            viz.viewer = vis


def test_the_keys_are_those_of_pinocchios_own_display(run, ur5, monkeypatch):
    _, cell = ur5
    runs = {"full": run, "observer": run}
    ours = html_commands(build_animation_html(runs, cell=cell, forces="grasp"))
    monkeypatch.setattr(html_module, "_record_runs", _stepwise)
    monkeypatch.setattr(
        html_module,
        "_animation_frame_class",
        lambda: lambda animation, path, frame: ma.AnimationFrameVisualizer(animation, path, frame),
    )
    stock = html_commands(build_animation_html(runs, cell=cell, forces="grasp"))
    assert ours[:-1] == stock[:-1]
    animation, reference = ours[-1]["animations"], stock[-1]["animations"]
    assert [a["path"] for a in animation] == [a["path"] for a in reference]
    for a, b in zip(animation, reference, strict=True):
        for track, expected in zip(a["clip"]["tracks"], b["clip"]["tracks"], strict=True):
            assert track["name"] == expected["name"]
            values = np.array([key["value"] for key in track["keys"]], dtype=float)
            wanted = np.array([key["value"] for key in expected["keys"]], dtype=float)
            np.testing.assert_allclose(values, wanted, atol=1e-6)


_PROBE_HEAD = """<script>
window.__probe_errors = [];
window.addEventListener("error", function (e) { window.__probe_errors.push(String(e.message)); });
window.addEventListener("unhandledrejection", function (e) {
  window.__probe_errors.push("rejection: " + String(e.reason)); });
(function () { var f = console.error; console.error = function () {
  window.__probe_errors.push(Array.prototype.join.call(arguments, " "));
  f.apply(console, arguments);
}; })();
</script>"""
_PROBE_TAIL = """<script>
setTimeout(function () {
  var meshes = [];
  viewer.scene.traverse(function (o) {
    if (!o.isMesh) return;
    var names = []; for (var p = o; p; p = p.parent) names.unshift(p.name);
    meshes.push(names.join("/"));
  });
  var pre = document.createElement("pre"); pre.id = "qbss-probe";
  pre.textContent = JSON.stringify({meshes: meshes, errors: window.__probe_errors,
    actions: viewer.animator ? viewer.animator.actions.length : -1});
  document.body.appendChild(pre);
}, 500);
</script>"""


def _probe(page: Path, tmp: Path, planted: str = "") -> dict:
    """Load ``page`` offline in headless Chromium; its meshes, errors and animation actions."""
    import screenshot

    text = page.read_text()
    text = text.replace("<head>", "<head>" + _PROBE_HEAD, 1)
    text = text.replace("</body>", planted + _PROBE_TAIL + "</body>", 1)
    probe = tmp / "probe.html"
    probe.write_text(text)
    flags = ["--dump-dom", "--virtual-time-budget=1500"]
    out = screenshot.chromium_run(chromium_executable(), probe.resolve().as_uri(), flags, str(tmp))
    found = re.search(r'<pre id="qbss-probe">(.*?)</pre>', out.stdout, re.S)
    assert out.returncode == 0 and found, out.stderr[-2000:]
    return json.loads(html.unescape(found.group(1)))


def test_run_html_renders_in_headless_chromium(run, ur5, tmp_path):
    _, cell = ur5
    study = {"full": run}
    page = write_html(study, tmp_path / "run.html", cell=cell)
    # a planted error shows that the probe sees errors: it must be the only one
    seen = _probe(
        page, tmp_path, "<script>setTimeout(function () { missingFunction(); }, 0);</script>"
    )
    assert len(seen["errors"]) == 1 and "missingFunction" in seen["errors"][0], seen["errors"]
    assert seen["actions"] > 0  # the animation's clips are playing
    links = _urdf_links()
    for run_name in study:
        for body, count in (("arm1", links), ("arm2", links), ("object", 1)):
            drawn = [m for m in seen["meshes"] if f"/qbss_pin/{run_name}/{body}/visuals/" in m]
            assert len(drawn) == count, (run_name, body, drawn)
    # and a screenshot shows the coloured robots (white background, grey grid)
    import screenshot
    from matplotlib.image import imread

    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "meshcat_spatial.png"
    screenshot.chromium_run(chromium_executable(), page.resolve().as_uri() + "#t=0.05",
                            [f"--screenshot={shot}", "--window-size=1024,768",
                             "--virtual-time-budget=1500"],
                            str(tmp_path / "shot"))  # fmt: skip
    image = imread(shot)[:, :, :3]
    saturation = image.max(axis=2) - image.min(axis=2)
    assert (saturation > 0.3).mean() > 0.05  # measured: 11 %


def test_a_20_s_study_page_stays_under_30_mb(study, ur5, run):
    """The size of three 20 s runs at 30 fps, from this run's page at two frame rates.

    A page is its fixed part (Meshcat's script, the meshes once per run and arm) plus the
    animation's keys (per frame) plus the paths (per recorded sample: the trail of each run,
    its desired path); the bytes per frame come from the pages at 30 and 10 fps, the bytes per
    sample from the trail and desired-path commands of this page.
    """
    _, cell = ur5
    at30 = build_animation_html(study, fps=30.0, cell=cell, forces="internal")
    at10 = build_animation_html(study, fps=10.0, cell=cell, forces="internal")
    frames30, frames10 = expected_frame_count(HORIZON, 30.0), expected_frame_count(HORIZON, 10.0)
    per_frame = (len(at30) - len(at10)) / (frames30 - frames10)
    assert per_frame > 0
    paths = sum(len(b) for b in re.findall(r"octet-binary;base64,([A-Za-z0-9+/=]+)", at30)
                if _is_path(b))  # fmt: skip
    per_sample = paths / len(run.t)
    samples20 = 20.0 * 200.0 + 1  # the study's output rate [Hz]
    projected = len(at30) + per_frame * (expected_frame_count(20.0, 30.0) - frames30)
    projected += per_sample * (samples20 - len(run.t))
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "spatial_viewer_size.txt").write_text(
        f"0.1 s, 3 runs: {len(at30)} B; {per_frame:.0f} B/frame, {per_sample:.0f} B/sample; "
        f"20 s projected: {projected / 1e6:.2f} MB\n"
    )
    assert projected <= 30e6


def _is_path(blob: str) -> bool:
    import base64

    import umsgpack

    command = umsgpack.unpackb(base64.b64decode(blob))
    path = command.get("path", "") if isinstance(command, dict) else ""
    return command.get("type") == "set_object" and ("/trail/" in path or path.endswith("/desired"))


# ---------------------------------------------------------------------- which cell
def test_the_cell_comes_from_the_scenario_or_cell_is_asked_for(run, ur5):
    from qbss_pin.model.cooperative_cell import CooperativeCell

    with pytest.raises(ViewerError, match=r"cell="):
        build_animation_html(run)  # no scenario in the metadata
    named = dataclasses.replace(
        run, metadata={**run.metadata, "scenario": 'name = "x"\ncell = "ur5-pair-spatial"\n'}
    )
    page = html_commands(build_animation_html(named, fps=10.0))
    assert any("/qbss_pin/full/arm2/visuals/wrist_3_link_0" in c.get("path", "") for c in page)
    unknown = dataclasses.replace(
        run, metadata={**run.metadata, "scenario": 'cell = "no-such-spatial-cell"\n'}
    )
    with pytest.raises(ViewerError, match=r"no-such-spatial-cell.*cell="):
        build_animation_html(unknown)
    with pytest.raises(ViewerError, match=r"spatial run.*planar cell"):
        build_animation_html(run, cell=CooperativeCell.default())
