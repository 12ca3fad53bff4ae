"""Cell description files, URDF swapping and the checks run before a study (issue 6).

One test per error class: each asserts the exception type and that the message names the
culprit (file, key, link, joint, frame, arm, time). The study is run on every shipped cell
with a short horizon.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from qbss_pin.cli.commands import main
from qbss_pin.errors import (
    CellDescriptionError,
    ModelError,
    QbssPinError,
    UnreachablePoseError,
    WorkspaceError,
)
from qbss_pin.model.cell_description import (
    cell_description_from_text,
    load_cell,
    load_cell_description,
    shipped_cells,
)
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.planar_arm import PlanarArm
from qbss_pin.model.urdf_writer import planar_arm_urdf
from qbss_pin.studies.builders import build_cell, build_trajectory
from qbss_pin.studies.scenario import ScenarioError, load_scenario, scenario_from_text
from qbss_pin.studies.study import run_controller
from qbss_pin.studies.workspace_check import check_workspace

ERD_ROBOTS = (
    Path(__import__("pinocchio").__file__).resolve().parents[4]  # .../cmeel.prefix
    / "share"
    / "example-robot-data"
    / "robots"
)


def arm_text(lengths=(1.0, 0.9, 0.3), masses=(1.5, 1.2, 0.5), **kwargs) -> str:
    return planar_arm_urdf("test_arm", lengths, masses, **kwargs)


def cell_text(urdf1: str = "arm_light.urdf", urdf2: str = "arm_light.urdf", **extra: str) -> str:
    """A valid cell file (the shipped light cell) with the two URDF entries replaced."""
    text = f"""
name = "test"
{extra.get("top", "")}
[arm1]
urdf = "{urdf1}"
base = {extra.get("base1", "[-0.55, 0.7, 0.0]")}
ee_frame = "{extra.get("ee1", "end_effector")}"
elbow = -1

[arm2]
urdf = "{urdf2}"
base = {extra.get("base2", "[0.55, 0.7, 0.0]")}
elbow = 1

[object]
mass = {extra.get("mass", "0.5")}
size = [0.4, 0.08, 0.05]
{extra.get("object", "")}
[grasp]
offsets = [[-0.2, 0.0], [0.2, 0.0]]
angles = [0.0, 3.141592653589793]
{extra.get("tail", "")}
"""
    return text


def write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def load_with_arm(tmp_path: Path, urdf_text: str | bytes, name: str = "arm.urdf", **extra):
    """Write ``urdf_text`` as arm 1 of a cell file and build the cell."""
    write(tmp_path / name, urdf_text)
    cell_file = write(tmp_path / "cell.toml", cell_text(name, **extra))
    return load_cell(cell_file)


# ---------------------------------------------------------------- shipped cells
def test_shipped_cells_exist_and_build():
    assert {"default", "light", "asymmetric", "long-reach"} <= set(shipped_cells())
    for name in shipped_cells():
        cell = load_cell(name)
        assert isinstance(cell, CooperativeCell)
        for arm in cell.arms:
            assert arm.urdf_path.is_file()  # the viewer loads these


def test_default_cell_file_equals_the_built_in_default():
    from_file, built_in = load_cell("default"), CooperativeCell.default()
    x = np.array([-0.277, 1.6, 0.1])
    assert np.allclose(from_file.ik(x), built_in.ik(x), atol=1e-14)
    assert np.allclose(from_file.M_o, built_in.M_o)
    assert np.allclose(from_file.reflected_inertia, built_in.reflected_inertia)
    assert [a.base_pose for a in from_file.arms] == [a.base_pose for a in built_in.arms]


def test_asymmetric_cell_has_different_arms():
    cell = load_cell("asymmetric")
    assert cell.arms[0].urdf_path.name != cell.arms[1].urdf_path.name
    assert cell.arms[1].ee_frame == "tool0"
    assert cell.arms[0].reach != cell.arms[1].reach


# ---------------------------------------------------------------- URDF errors, via a cell
def test_missing_urdf_file(tmp_path):
    cell_file = write(tmp_path / "cell.toml", cell_text("nowhere.urdf"))
    with pytest.raises(CellDescriptionError, match=r"nowhere\.urdf") as info:
        load_cell(cell_file)
    message = str(info.value)
    assert "arm1.urdf" in message and "cell.toml" in message and "arm_light.urdf" in message
    with pytest.raises(ModelError, match=r"nowhere\.urdf"):
        PlanarArm(tmp_path / "nowhere.urdf")


def test_unreadable_urdf_a_directory(tmp_path):
    (tmp_path / "arm_dir.urdf").mkdir()
    cell_file = write(tmp_path / "cell.toml", cell_text("arm_dir.urdf"))
    with pytest.raises(ModelError, match="not a regular file") as info:
        load_cell(cell_file)
    assert "arm_dir.urdf" in str(info.value)


def test_unreadable_urdf_invalid_utf8(tmp_path):
    bad = arm_text().encode().replace(b'name="test_arm"', b'name="\xff\xfe"')
    with pytest.raises(ModelError, match="malformed XML") as info:
        load_with_arm(tmp_path, bad, "binary.urdf")
    assert "binary.urdf" in str(info.value)


def test_malformed_xml_names_file_and_line(tmp_path):
    with pytest.raises(ModelError, match=r"malformed XML.*line \d+") as info:
        load_with_arm(tmp_path, arm_text()[:700], "truncated.urdf")
    assert "truncated.urdf" in str(info.value)


def test_not_a_urdf_root(tmp_path):
    with pytest.raises(ModelError, match="<sdf>"):
        load_with_arm(tmp_path, "<sdf version='1.6'/>", "model.urdf")


@pytest.mark.parametrize(
    ("old", "new", "culprit"),
    [
        (
            '<joint name="joint2" type="revolute">',
            '<joint name="joint2" type="prismatic">',
            "joint2",
        ),
        ('<joint name="joint3" type="revolute">', '<joint name="joint3" type="fixed">', "found 2"),
        (
            '<joint name="joint1" type="revolute">',
            '<joint name="joint1" type="continuous">',
            "continuous",
        ),
    ],
)
def test_not_three_revolute_joints(tmp_path, old, new, culprit):
    text = arm_text()
    assert old in text
    with pytest.raises(ModelError, match=culprit) as info:
        load_with_arm(tmp_path, text.replace(old, new), "joints.urdf")
    assert "joints.urdf" in str(info.value)


def test_four_joints(tmp_path):
    text = arm_text((0.5,) * 4, (1.0,) * 4)
    with pytest.raises(ModelError, match=r"expected exactly three.*found 4 joint"):
        load_with_arm(tmp_path, text, "four.urdf")


@pytest.mark.parametrize("axis", ["1 0 0", "0 1 0", "0.3 0 1", "0 0 -1"])
def test_non_planar_axis(tmp_path, axis):
    text = arm_text().replace('<axis xyz="0 0 1"/>', f'<axis xyz="{axis}"/>', 1)
    with pytest.raises(ModelError, match="not planar") as info:
        load_with_arm(tmp_path, text, "tilted.urdf")
    message = str(info.value)
    assert "joint1" in message and "tilted.urdf" in message and "axis" in message


def test_missing_end_effector_frame_lists_frames(tmp_path):
    with pytest.raises(ModelError, match="'gripper' not found") as info:
        load_with_arm(tmp_path, arm_text(), ee1="gripper")
    message = str(info.value)
    assert "end_effector" in message and "link3" in message and "cell.toml" in message


@pytest.mark.parametrize("mass", ["0", "-2.5"])
def test_zero_or_negative_link_mass(tmp_path, mass):
    text = arm_text().replace('<mass value="1.2"/>', f'<mass value="{mass}"/>')
    assert f'value="{mass}"' in text
    with pytest.raises(ModelError, match=f"link 'link2'.*mass {float(mass):g} kg") as info:
        load_with_arm(tmp_path, text, "massless.urdf")
    assert "massless.urdf" in str(info.value)


def test_link_without_inertial_has_zero_mass(tmp_path):
    text = arm_text()
    start = text.index("<inertial>", text.index('<link name="link3">'))
    end = text.index("</inertial>", start) + len("</inertial>")
    with pytest.raises(ModelError, match=r"link 'link3'.*mass 0 kg"):
        load_with_arm(tmp_path, text[:start] + text[end:], "no_inertial.urdf")


def test_non_positive_definite_inertia(tmp_path):
    text = arm_text()
    marker = '<link name="link1">'
    head, tail = text.split(marker)
    tail = tail.replace('ixx="', 'ixx="-', 1)
    with pytest.raises(ModelError, match=r"link 'link1'.*not positive definite") as info:
        load_with_arm(tmp_path, head + marker + tail, "bad_inertia.urdf")
    assert "eigenvalues" in str(info.value)


def test_not_three_joints_from_example_robot_data(tmp_path):
    """asr_twodof of example-robot-data is planar (z axes) but has two joints only."""
    if not (ERD_ROBOTS / "asr_twodof_description").is_dir():
        pytest.skip("example-robot-data not installed")
    text = cell_text(
        "package://asr_twodof_description/urdf/TwoDofs.urdf",
        top=f'package_dirs = ["{ERD_ROBOTS}"]',
    )
    with pytest.raises(ModelError, match=r"found 2 joint") as info:
        load_cell(write(tmp_path / "cell.toml", text))
    assert "TwoDofs.urdf" in str(info.value)


# ---------------------------------------------------------------- cell file errors
@pytest.mark.parametrize(
    ("snippet", "where", "culprit"),
    [
        ("colour = 'red'", "top", "'colour' at the top level"),
        ("friction = 0.1", "object", "'friction' in [object]"),
        ("[camera]\nfov = 1.0", "tail", "unknown section [camera]"),
    ],
)
def test_unknown_key_names_key_and_valid_ones(tmp_path, snippet, where, culprit):
    cell_file = write(tmp_path / "cell.toml", cell_text(**{where: snippet}))
    with pytest.raises(CellDescriptionError) as info:
        load_cell(cell_file)
    message = str(info.value)
    assert culprit in message and "cell.toml" in message and "valid" in message
    if where == "object":
        assert "mass, size, inertia" in message


@pytest.mark.parametrize(
    ("key", "value", "culprit"),
    [
        ("mass", "'heavy'", "object.mass = 'heavy' must be a number"),
        ("mass", "-1.0", "object.mass = -1.0 is out of range"),
        ("base1", "[0.0, 1.0]", "arm1.base"),
        ("base1", "[0.0, 'x', 1.0]", "arm1.base[1]"),
    ],
)
def test_wrong_type_or_range_in_cell(tmp_path, key, value, culprit):
    cell_file = write(tmp_path / "cell.toml", cell_text(**{key: value}))
    with pytest.raises(CellDescriptionError, match=r"cell.toml") as info:
        load_cell(cell_file)
    assert culprit in str(info.value)


def test_malformed_cell_toml_and_missing_section(tmp_path):
    with pytest.raises(CellDescriptionError, match="not valid TOML"):
        cell_description_from_text("[arm1\nurdf = ", "broken.toml")
    with pytest.raises(CellDescriptionError, match=r"missing section \[grasp\]"):
        cell_description_from_text(cell_text().split("[grasp]")[0], "short.toml")
    with pytest.raises(CellDescriptionError, match=r"unknown cell 'nope'.*default"):
        load_cell("nope")


def test_motor_section(tmp_path):
    cell_file = write(tmp_path / "cell.toml", cell_text(tail="[motors]\ngear_ratio = 0.02"))
    assert load_cell_description(cell_file).motor.gear_ratio == 0.02
    bad = write(tmp_path / "bad.toml", cell_text(tail="[motors]\ngear_ratio = -1"))
    with pytest.raises(CellDescriptionError, match="gear_ratio"):
        load_cell(bad)


# ---------------------------------------------------------------- path resolution
def test_relative_urdf_path_resolves_against_the_cell_file(tmp_path, monkeypatch):
    urdf = write(tmp_path / "robots" / "mine.urdf", arm_text())
    cell_file = write(tmp_path / "cells" / "mine.toml", cell_text("../robots/mine.urdf"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    cell = load_cell(cell_file)
    assert cell.arms[0].urdf_path.resolve() == urdf.resolve()
    assert cell.arms[1].urdf_path.name == "arm_light.urdf"  # shipped name


def test_package_uri_with_package_dirs(tmp_path, monkeypatch):
    urdf = write(tmp_path / "ws" / "src" / "my_arms" / "urdf" / "a.urdf", arm_text())
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    text = cell_text("package://my_arms/urdf/a.urdf", top='package_dirs = ["ws/src"]')
    cell = load_cell(write(tmp_path / "cell.toml", text))
    assert cell.arms[0].urdf_path.resolve() == urdf.resolve()
    missing = cell_text("package://other_pkg/urdf/a.urdf", top='package_dirs = ["ws/src"]')
    with pytest.raises(CellDescriptionError, match="'other_pkg'") as info:
        load_cell(write(tmp_path / "missing.toml", missing))
    assert "ws/src" in str(info.value)


def test_package_uri_with_ros_package_path(tmp_path, monkeypatch):
    urdf = write(tmp_path / "share" / "my_arms" / "a.urdf", arm_text())
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"/nonexistent{os.pathsep}{tmp_path / 'share'}")
    cell = load_cell(write(tmp_path / "cell.toml", cell_text("package://my_arms/a.urdf")))
    assert cell.arms[0].urdf_path.resolve() == urdf.resolve()


def test_scenario_cell_path_relative_to_scenario(tmp_path, monkeypatch):
    write(tmp_path / "robots" / "mine.urdf", arm_text())
    write(tmp_path / "cells" / "mine.toml", cell_text("../robots/mine.urdf"))
    scenario_file = write(tmp_path / "study.toml", 'name = "mine"\ncell = "cells/mine.toml"\n')
    monkeypatch.chdir(tmp_path / "robots")
    scenario = load_scenario(scenario_file)
    assert Path(scenario.cell).is_absolute()
    assert build_cell(scenario).arms[0].urdf_path.name == "mine.urdf"
    assert load_scenario("paper", ["cell=light"]).cell == "light"


def test_scenario_unknown_cell(tmp_path):
    with pytest.raises(ScenarioError, match=r"cell = 'tiny'.*light") as info:
        scenario_from_text('cell = "tiny"', "s.toml")
    assert "s.toml" in str(info.value)
    with pytest.raises(ScenarioError, match="cell file not found"):
        scenario_from_text('cell = "cells/none.toml"', "s.toml", base_dir=tmp_path)
    with pytest.raises(ScenarioError, match="cell = 3"):
        scenario_from_text("cell = 3", "s.toml")


# ---------------------------------------------------------------- workspace checks
def test_unreachable_initial_pose_names_arm_and_shortfall():
    scenario = load_scenario("paper-light", ["trajectory.initial_offset=[-1.5, 0.0, 0.0]"])
    with pytest.raises(UnreachablePoseError, match="initial object pose") as info:
        run_controller(scenario, "full")
    assert info.value.arm == 1 and info.value.shortfall > 0
    assert "arm 1" in str(info.value) and f"{info.value.shortfall:.3g} m" in str(info.value)


def short_reach_scenario(tmp_path: Path):
    """A cell whose arms reach the initial pose but not the whole lemniscate."""
    write(tmp_path / "short.urdf", arm_text((0.55, 0.5, 0.3), (1.0, 0.8, 0.4)))
    write(tmp_path / "short.toml", cell_text("short.urdf", "short.urdf"))
    return load_scenario("paper", [f"cell={tmp_path / 'short.toml'}"])


def test_path_not_covered_names_first_unreachable_time(tmp_path):
    scenario = short_reach_scenario(tmp_path)
    cell = build_cell(scenario)
    with pytest.raises(WorkspaceError, match=r"first at t = \d+\.\d{3} s") as info:
        check_workspace(scenario, cell)
    error = info.value
    assert error.time > 0 and error.shortfall > 0 and error.arm in (1, 2)
    assert f"arm {error.arm}" in str(error) and f"t = {error.time:.3f} s" in str(error)
    trajectory = build_trajectory(scenario)
    for t in np.arange(0.0, error.time - 1e-9, 0.01):  # reachable before the reported time
        cell.ik(trajectory.evaluate(float(t))[0])
    with pytest.raises(UnreachablePoseError):
        cell.ik(trajectory.evaluate(error.time)[0])


def test_study_refuses_uncovered_path_before_any_output(tmp_path, capsys):
    scenario_cell = short_reach_scenario(tmp_path).cell
    out = tmp_path / "out"
    status = main(["run", "paper", "--set", f"cell={scenario_cell}", "--out", str(out)])
    assert status == 2
    assert "leaves the workspace of arm" in capsys.readouterr().err
    assert not out.exists()


def test_near_singular_path_warns(tmp_path):
    from qbss_pin.studies.workspace_check import NearSingularPathWarning

    scenario = load_scenario("paper-light")
    with pytest.warns(NearSingularPathWarning, match=r"arm \d.*condition number"):
        check = check_workspace(scenario, condition_warning=1.5)
    assert check.samples == 2001 and check.max_condition_number > 1.5


# ---------------------------------------------------------------- the study on each cell
@pytest.mark.parametrize("cell", ["light", "asymmetric", "long-reach"])
def test_study_runs_on_each_shipped_cell(tmp_path, capsys, cell):
    out = tmp_path / cell
    argv = ["run", f"paper-{cell}", "--controller", "all", "--out", str(out)]
    assert main([*argv, "--set", "simulation.horizon=1.0"]) == 0, capsys.readouterr().err
    report = (out / "report.md").read_text()
    assert f'cell = "{cell}"' in report
    for name in ("full", "observer", "full-filtered"):
        assert (out / name / "result.npz").is_file()
    # an existing output folder is never silently overwritten
    before = (out / "metrics.json").read_bytes()
    assert main([*argv, "--set", "simulation.horizon=0.5"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "metrics.json").read_bytes() == before


def test_list_shows_cells(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "cells" in out
    for name in ("default", "light", "asymmetric", "long-reach"):
        assert f"  {name} " in out


def test_errors_are_package_errors():
    for cls in (CellDescriptionError, ModelError, UnreachablePoseError, WorkspaceError):
        assert issubclass(cls, QbssPinError)
    assert math.isfinite(WorkspaceError("m", arm=1, shortfall=0.1, time=2.0).time)
