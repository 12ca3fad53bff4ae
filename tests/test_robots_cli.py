"""``qbss-pin robots``: the robots with a planar 3R chain, and the cell file of a pair."""

from __future__ import annotations

from pathlib import Path

import pytest

from qbss_pin.cli.commands import main
from qbss_pin.model.cell_description import load_cell_description
from qbss_pin.studies.scenario import load_scenario
from qbss_pin.studies.workspace_check import check_workspace


def test_the_list_names_the_triples_locks_and_lengths(capsys) -> None:
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    ur5 = out[out.index("ur5 (arm, 6 joints):") :]
    assert "joints shoulder_lift_joint, elbow_joint, wrist_1_joint" in ur5.splitlines()[1]
    assert "in-plane links 0.4250, 0.3923, 0.0946 (to tool0) m" in ur5
    assert "lock [rad]: shoulder_pan_joint = 0, wrist_2_joint = 0, wrist_3_joint = 0" in ur5
    panda = out[out.index("panda (arm, 9 joints):") :]
    assert (
        "panda_joint2, panda_joint4, panda_joint6  (axes relative to the first: +1 -1 -1)" in panda
    )
    assert "keep panda_joint3, panda_joint5 at these values" in panda
    assert "xarm7 (arm, 7 joints)" in out and "z1 (arm, 7 joints)" in out
    assert "talos (" not in out  # humanoids only with --all


@pytest.mark.parametrize("name", ["ur10", "xarm7"])
def test_the_cell_file_of_a_robot_is_ready_to_run(tmp_path: Path, capsys, name: str) -> None:
    """The printed file loads, builds, and its suggested path passes the workspace check
    (reach and joint limits over the whole 20 s), with the scenario keys it names."""
    cell = tmp_path / f"{name}-pair.toml"
    assert main(["robots", name, "-o", str(cell)]) == 0
    text = cell.read_text()
    description = load_cell_description(cell)
    assert [a.robot for a in description.arms] == [name, name]
    assert [a.mount.facing for a in description.arms] == ["+x", "-x"]
    center = next(line for line in text.splitlines() if line.startswith("#   center = "))
    scale = next(line for line in text.splitlines() if line.startswith("#   scale = "))
    overrides = [
        f"cell={cell}",
        f"trajectory.center={center.split('=')[1].split('#')[0].strip()}",
        f"trajectory.scale={scale.split('=')[1].split('#')[0].strip()}",
        "trajectory.initial_offset=[0.0, 0.0, 0.0]",
    ]
    check = check_workspace(load_scenario("ur5-pair", overrides))
    assert check.samples == 2001 and check.max_condition_number < 100
    capsys.readouterr()
    assert main(["robots", name]) == 0
    assert capsys.readouterr().out == text  # printed: the same file


def test_an_unknown_robot_exits_2_with_the_list(capsys) -> None:
    assert main(["robots", "iiwa"]) == 2
    err = capsys.readouterr().err
    assert "robot 'iiwa' is not a known robot; available robots: " in err and "ur10" in err
