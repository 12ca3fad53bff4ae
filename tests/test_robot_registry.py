"""Finding the example-robot-data robots from the installed package, and loading them."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import pinocchio as pin
import pytest

from qbss_pin.errors import ModelError, UnknownRobotError
from qbss_pin.model.robot_loading import frame_id, load_robot, robot_source_files
from qbss_pin.model.robot_registry import (
    REGISTRY,
    available_robots,
    installed_urdfs,
    robot_files,
    robots_root,
)


def test_root_comes_from_the_installed_distribution() -> None:
    root = robots_root()
    assert root.is_dir() and (root / "ur_description").is_dir()
    assert root.parts[-3:] == ("share", "example-robot-data", "robots")
    dist = importlib.metadata.distribution("example-robot-data")
    if not any(str(f).startswith("cmeel.prefix/") for f in dist.files or ()):
        pytest.skip("not a cmeel (pip) installation")
    located = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    assert located.resolve() == root


def test_defaults_for_robots_with_several_urdfs() -> None:
    assert robot_files("ur5").urdf.name == "ur5_robot.urdf"
    assert robot_files("ur5_limited").urdf.name == "ur5_joint_limited_robot.urdf"
    assert robot_files("ur3").urdf.name == "ur3_robot.urdf"  # upstream maps ur3 to the UR5
    assert robot_files("panda").urdf.name == "panda.urdf"
    assert robot_files("xarm").name == "xarm7"
    assert robot_files("SO_ARM").name == "so100"


def test_every_available_robot_has_its_files() -> None:
    names = available_robots()
    assert {"ur3", "ur5", "ur10", "panda", "kinova", "xarm7", "z1", "so100", "so101"} <= set(names)
    for name in names:
        files = robot_files(name)
        assert files.urdf.is_file()
        assert all(p.is_dir() for p in files.package_dirs)
    registered = {(robots_root() / e.urdf).name for e in REGISTRY.values()}
    assert "ur3.urdf" in {p.name for p in installed_urdfs()} - registered  # empty xacro left out


def test_unknown_robot_lists_the_available_names() -> None:
    with pytest.raises(UnknownRobotError, match=r"'iiwa' is not a known robot.*ur5"):
        robot_files("iiwa")
    with pytest.raises(UnknownRobotError, match=r"available robots: .*panda"):
        load_robot("kuka")
    with pytest.raises(ModelError, match="URDF file not found"):
        robot_source_files("/no/such/robot.urdf")


def test_default_end_effector_frames_exist() -> None:
    for name in ("ur5", "ur10", "panda", "xarm7", "z1", "so100", "kinova"):
        ee = REGISTRY[name].ee_frame
        model = load_robot(name).model
        assert model.existFrame(ee), (name, ee)
        frame_id(model, ee)  # unambiguous (the SO-100 has a joint and a link "gripper")


def test_package_dirs_resolve_the_meshes() -> None:
    robot = load_robot("ur5", ("visual", "collision"))
    visual = {Path(o.meshPath).suffix for o in robot.geometry["visual"].geometryObjects}
    collision = {
        Path(o.meshPath).suffix
        for o in robot.geometry["collision"].geometryObjects
        if Path(o.meshPath).is_file()
    }
    assert visual == {".dae"} and collision == {".stl"}
    assert all(Path(o.meshPath).is_file() for o in robot.geometry["visual"].geometryObjects)


def test_names_that_break_pinocchio_are_renamed() -> None:
    """A joint named like a link (SO-100 ``gripper``) and a fixed joint named like its link
    (Z1 ``gripperStator``) make ``buildReducedModel`` and ``appendModel`` fail."""
    so100 = load_robot("so100")
    assert so100.renamed_joints == {"gripper": "gripper_joint"}
    assert so100.joint_name("gripper") == "gripper_joint"
    assert so100.urdf_joint_name("gripper_joint") == "gripper"
    z1 = load_robot("z1")
    names = [f.name for f in z1.model.frames]
    assert names.count("gripperStator") == 1 and "gripperStator_joint" in names
    pin.appendModel(pin.Model(), z1.model, 0, pin.SE3.Identity())  # no duplicate names


def test_the_registry_snaps_the_xarms_rounded_right_angles() -> None:
    assert load_robot("xarm7").snapped == 6
    assert load_robot("xarm7", snap=False).snapped == 0
