"""Meshcat with the robots' own meshes: STL normals, the cell of a result, the size budget."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshcat")

from qbss_pin.model.robot_loading import load_robot
from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import run_controller
from qbss_pin.viewer.html import write_html
from qbss_pin.viewer.meshes import stl_with_normals, with_stl_normals
from qbss_pin.viewer.scene import cell_of_result

_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (9,)), ("attribute", "<u2")])


def _stl(normals: np.ndarray, vertices: np.ndarray) -> bytes:
    records = np.zeros(len(vertices), dtype=_RECORD)
    records["normal"] = normals
    records["vertices"] = vertices.reshape(len(vertices), 9)
    header = b"\0" * 80 + np.uint32(len(vertices)).tobytes()
    return header + records.tobytes()


def test_zero_stl_normals_are_recomputed_from_the_vertices() -> None:
    triangles = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0], [0, 0, 2], [0, 3, 0]]])
    fixed = stl_with_normals(_stl(np.zeros((2, 3)), triangles))
    assert fixed is not None and len(fixed) == 84 + 2 * 50
    records = np.frombuffer(fixed[84:], dtype=_RECORD)
    np.testing.assert_allclose(records["normal"], [[0, 0, 1], [-1, 0, 0]])  # right-hand rule
    np.testing.assert_array_equal(records["vertices"].reshape(2, 3, 3), triangles)
    assert stl_with_normals(fixed) is None  # nothing left to repair
    assert stl_with_normals(b"solid ascii\nendsolid\n") is None


def test_the_ur5_collision_meshes_get_repaired_copies(tmp_path: Path) -> None:
    robot = load_robot("ur5", ("collision",))
    geometry = robot.geometry["collision"]
    fixed = with_stl_normals(geometry, tmp_path)
    moved = [
        (a, b)
        for a, b in zip(geometry.geometryObjects, fixed.geometryObjects, strict=True)
        if a.meshPath != b.meshPath
    ]
    assert len(moved) == 7 and all(Path(b.meshPath).parent == tmp_path for _, b in moved)
    for original, copy in moved:
        assert Path(copy.meshPath).stat().st_size == Path(original.meshPath).stat().st_size
    before = {p: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    with_stl_normals(geometry, tmp_path)  # written once
    assert {p: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == before


@pytest.fixture(scope="module")
def short_runs():
    scenario = with_horizon(load_scenario("ur5-pair"), 0.2)
    return {c: run_controller(scenario, c, progress=False) for c in ("full", "observer")}


def test_a_result_knows_its_cell(short_runs) -> None:
    cell = cell_of_result(short_runs["observer"])
    assert cell is not None and cell.arms[0].robot_name == "ur5"
    paper = run_controller(with_horizon(load_scenario("paper"), 0.01), "full", progress=False)
    assert cell_of_result(paper) is None  # the default cell


def test_run_html_of_a_20s_study_fits_the_budget(short_runs, tmp_path: Path) -> None:
    """The HTML's size depends on the meshes and on the number of frames (30 per second per
    run), not on the motion: the short runs stretched to 20 s and three runs give the size
    of the 20 s three-controller study of ur5-pair."""
    scale = 20.0 / float(short_runs["full"].t[-1])
    stretched = {
        name: dataclasses.replace(result, t=np.asarray(result.t) * scale)
        for name, result in {**short_runs, "full-filtered": short_runs["observer"]}.items()
    }
    path = write_html(stretched, tmp_path / "run.html")
    size = path.stat().st_size
    assert 2e6 < size <= 25e6, f"{size / 1e6:.1f} MB"
