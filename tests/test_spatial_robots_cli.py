"""``qbss-pin robots NAME --spatial``: a spatial cell file for any qualifying robot.

The written files are read back by the loader of the shipped spatial cells, built, closed at
their nominal pose and checked along the design path again (an independent run of the check
on the file as written, not on the generator's objects); the UR5 file is the shipped
``ur5-pair-spatial`` cell (the same placement), so its dynamics must be the shipped cell's.
Robots that do not qualify get an error naming what was found and what qualifies.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from qbss_pin.cli.commands import main
from qbss_pin.cli.robots import design_path_check
from qbss_pin.model.spatial_arm import SpatialArm
from qbss_pin.model.spatial_cell_description import (
    load_spatial_cell,
    load_spatial_cell_description,
)
from qbss_pin.model.spatial_cell_template import UR5_CHAIN_LENGTH, chain_length

URDF_DIR = Path(__file__).resolve().parents[1] / "urdf"


def _written(tmp_path_factory, name: str):
    folder = tmp_path_factory.mktemp(f"spatial-{name}")
    path = folder / f"{name}-pair-spatial.toml"
    assert main(["robots", name, "--spatial", "-o", str(path)]) == 0
    described = load_spatial_cell_description(path)
    return path, described, described.build()


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    return _written(tmp_path_factory, "ur5")


@pytest.fixture(scope="module")
def panda(tmp_path_factory):
    return _written(tmp_path_factory, "panda")


@pytest.mark.parametrize("which", ["ur5", "panda"])
def test_the_written_file_loads_builds_closes_and_keeps_the_design_path(which, request):
    path, described, cell = request.getfixturevalue(which)
    text = path.read_text()
    assert [a.robot for a in described.arms] == [which, which]
    n = {"ur5": 6, "panda": 7}[which]
    assert cell.arm_sizes == (n, n) and cell.n_task == 6
    # the bases face each other across y
    y1, y2 = (a.base.translation[1] for a in described.arms)
    assert y1 < 0 < y2 and math.isclose(y1, -y2)
    nominal = described.nominal_pose
    home = np.concatenate([a.home for a in cell.arms])
    assert cell.closure_residual(home, nominal) < 1e-9  # home is the solution, not a seed only
    q = cell.ik(nominal)
    assert cell.closure_residual(q, nominal) < 1e-9
    assert np.abs(q - home).max() < 1e-5  # the IK from home stays on home's branch
    scale = float(text.split("# by s = ")[1].split(",")[0])
    check = design_path_check(cell, nominal, scale, 1.0, None)
    assert check.samples == 127 and check.max_closure < 1e-9
    assert check.max_condition_number <= 20.0 and check.min_limit_margin >= 0.2
    assert check.max_joint_step < 0.5  # no branch change
    assert f"condition\n# numbers <= {check.max_condition_number:.3g}" in text  # as reported
    larger = design_path_check(cell, nominal, scale, 1.1, None)
    assert larger.samples == 64
    if n == 7:
        assert cell.self_motion_joints[0] is not None
        assert described.arms[0].self_motion_joint in cell.arms[0].joint_names
    else:
        assert described.arms[0].self_motion_joint is None


def test_the_ur5_file_is_the_shipped_ur5_pair_spatial_cell(ur5):
    """Same placement as the shipped cell, so the same dynamics at random states."""
    _, described, cell = ur5
    shipped = load_spatial_cell("ur5-pair-spatial")
    shipped_described = load_spatial_cell_description("ur5-pair-spatial")
    assert described.rigid_object.mass == shipped_described.rigid_object.mass
    assert described.nominal_pose.isApprox(shipped_described.nominal_pose, 1e-12)
    rng = np.random.default_rng(3)
    nominal = described.nominal_pose
    for _ in range(5):
        motion = pin.SE3(
            pin.exp3(rng.uniform(-0.1, 0.1, 3)), nominal.translation + rng.uniform(-0.05, 0.05, 3)
        )
        q = cell.ik(motion)
        q_shipped = shipped.ik(motion)
        # the same branch (joint angles equal up to whole turns)
        turns = (q - q_shipped) / (2 * math.pi)
        assert np.abs(turns - np.round(turns)).max() < 1e-8
        twist = rng.normal(size=6) * 0.2
        tau = rng.normal(size=12) * 5.0
        mine = cell.forward_dynamics(motion, twist, tau, q)
        theirs = shipped.forward_dynamics(motion, twist, tau, q_shipped)
        for a, b in zip(mine, theirs, strict=True):
            assert np.abs(np.asarray(a) - np.asarray(b)).max() <= 1e-9 * max(1.0, np.abs(b).max())
        M_c, C_c, G_c, _ = cell.object_space_dynamics(motion, twist, q)
        M_s, C_s, G_s, _ = shipped.object_space_dynamics(motion, twist, q_shipped)
        assert np.abs(M_c - M_s).max() < 1e-9 and np.abs(G_c - G_s).max() < 1e-9
        assert np.abs(C_c - C_s).max() < 1e-9


def test_printed_without_output_the_file_goes_to_stdout_and_the_checks_to_stderr(
    ur5, capsys
) -> None:
    path, _, _ = ur5
    capsys.readouterr()
    assert main(["robots", "ur5", "--spatial"]) == 0
    captured = capsys.readouterr()
    assert captured.out == path.read_text()
    assert "design path (127 poses" in captured.err and "condition number <=" in captured.err


def test_the_chain_length_unit_is_the_ur5s():
    assert math.isclose(chain_length(SpatialArm("ur5")), UR5_CHAIN_LENGTH, abs_tol=1e-4)


@pytest.mark.parametrize(
    ("robot", "found"),
    [
        ("so100", "has 5 revolute joints (shoulder_pan (revolute)"),  # example-robot-data
        (str(URDF_DIR / "arm_left.urdf"), "has 3 revolute joints (joint1 (revolute)"),
        ("kinova", "j2s6s200_joint_1 (continuous)"),
    ],
)
def test_a_robot_that_does_not_qualify_gets_a_clear_error(robot, found, capsys) -> None:
    assert main(["robots", robot, "--spatial"]) == 2
    err = capsys.readouterr().err
    assert "does not qualify" in err and found in err
    assert "six or seven one-degree-of-freedom revolute joints" in err


def test_spatial_options_are_refused_where_they_do_not_apply(capsys) -> None:
    assert main(["robots", "--spatial"]) == 2
    assert "needs NAME" in capsys.readouterr().err
    assert main(["robots", "ur5", "--spatial", "--joints", "a", "b", "c"]) == 2
    assert "--joints and --all" in capsys.readouterr().err
    assert main(["robots", "ur5", "--ee-frame", "tool0"]) == 2
    assert "--ee-frame is an option of robots NAME --spatial" in capsys.readouterr().err


@pytest.mark.parametrize(("robot", "axis"), [("ur5", (0, 0, 1)), ("z1", (1, 0, 0))])
def test_the_tool_axis_points_into_the_box_whatever_the_frame_convention(robot, axis) -> None:
    """A UR's tool0 has its tool axis along z, a Z1's gripperStator along x: the grasps put
    that axis into the box along +-y (``ends``) or down (``top``)."""
    from qbss_pin.model.spatial_cell_template import _grasp_rpy, approach_axis

    tool = approach_axis(SpatialArm(robot))
    assert tool.tolist() == list(map(float, axis))
    wanted = {"ends": ((0, 1, 0), (0, -1, 0)), "top": ((0, 0, -1), (0, 0, -1))}
    for style, directions in wanted.items():
        for rpy, direction in zip(_grasp_rpy(style, tool), directions, strict=True):
            R = np.array(pin.rpy.rpyToMatrix(*rpy))
            assert np.abs(R @ tool - direction).max() < 1e-12
