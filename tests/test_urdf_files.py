"""Shipped URDF files: in sync with the generator, physically as DESIGN section 3 says, and
PlanarArm's validation of bad robot descriptions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import qbss_pin
from qbss_pin.errors import ModelError, ParameterError
from qbss_pin.model.planar_arm import PlanarArm, _read_urdf
from qbss_pin.model.resources import shipped_urdfs, urdf_directory, urdf_path
from qbss_pin.model.urdf_writer import default_files, planar_arm_urdf

# DESIGN section 3
LENGTHS = (1.4, 1.2, 0.4)
MASSES = (3.0, 2.5, 1.0)
OBJECT_SIZE = (0.5, 0.1, 0.05)
OBJECT_MASS = 1.0
REPO_URDF = Path(qbss_pin.__file__).resolve().parents[1] / "urdf"


# ---------------------------------------------------------------- files in sync
@pytest.mark.parametrize("folder", [REPO_URDF, urdf_directory()], ids=["repo", "package"])
def test_shipped_files_equal_generator_output(folder):
    expected = default_files()
    assert sorted(p.name for p in folder.glob("*.urdf")) == sorted(expected)
    for name, text in expected.items():
        assert (folder / name).read_text() == text, (
            f"{folder / name} is out of sync with qbss_pin.model.urdf_writer.default_files(); "
            "run `python -m qbss_pin.model.urdf_writer`"
        )


def test_resources_list_and_find_the_shipped_files():
    assert shipped_urdfs() == sorted(default_files())
    assert urdf_path("arm_left") == urdf_path("arm_left.urdf")
    assert urdf_path("arm_left").is_file()
    with pytest.raises(ParameterError, match="arm_middle") as info:
        urdf_path("arm_middle")
    assert "arm_left.urdf" in str(info.value)  # lists what exists


# ---------------------------------------------------------------- physical content
@pytest.mark.parametrize("name", ["arm_left", "arm_right"])
def test_shipped_arm_inertias_match_design(name):
    model = pin.buildModelFromUrdf(str(urdf_path(name)))
    assert model.nq == model.nv == 3 and model.njoints == 4
    for k, (length, mass) in enumerate(zip(LENGTHS, MASSES, strict=True), start=1):
        inertia = model.inertias[k]
        assert inertia.mass == pytest.approx(mass, rel=1e-14)
        assert np.allclose(inertia.lever, [length / 2.0, 0.0, 0.0], rtol=0, atol=1e-14)
        assert inertia.inertia[2, 2] == pytest.approx(mass * length**2 / 12.0, rel=1e-11)
        # principal axes along the link: no products of inertia in the plane
        assert abs(inertia.inertia[0, 2]) + abs(inertia.inertia[1, 2]) < 1e-15
        # joint k sits at the tip of link k - 1, and the joints turn about z
        offset = 0.0 if k == 1 else LENGTHS[k - 2]
        assert np.allclose(model.jointPlacements[k].translation, [offset, 0.0, 0.0], atol=1e-14)
        assert np.allclose(model.jointPlacements[k].rotation, np.eye(3), atol=1e-14)
        assert model.joints[k].shortname() == "JointModelRZ"
    ee = model.frames[model.getFrameId("end_effector")]
    assert ee.parentJoint == 3
    assert np.allclose(ee.placement.translation, [LENGTHS[2], 0.0, 0.0], atol=1e-14)
    assert np.allclose(ee.placement.rotation, np.eye(3), atol=1e-14)


def test_shipped_object_matches_design():
    model = pin.buildModelFromUrdf(str(urdf_path("object_box")))
    assert model.njoints == 1  # a single link: its inertia is attached to the universe
    inertia = model.inertias[0]
    a, b, _ = OBJECT_SIZE
    assert inertia.mass == pytest.approx(OBJECT_MASS, rel=1e-14)
    assert np.allclose(inertia.lever, 0.0, atol=1e-14)
    assert inertia.inertia[2, 2] == pytest.approx(OBJECT_MASS * (a * a + b * b) / 12.0, rel=1e-11)


def test_default_cell_uses_the_design_object():
    from qbss_pin.model.cooperative_cell import CooperativeCell

    cell = CooperativeCell.default(motors=False)
    a, b, _ = OBJECT_SIZE
    assert np.allclose(cell.M_o, np.diag([1.0, 1.0, (a * a + b * b) / 12.0]), rtol=1e-14)
    assert np.allclose(cell.G_o, [0.0, 9.81, 0.0], rtol=1e-14)
    assert np.allclose(cell.grasp_offsets, [[-0.25, 0.0], [0.25, 0.0]])


# ---------------------------------------------------------------- PlanarArm errors
def _arm_text(lengths=(1.0, 1.0, 0.5), masses=(1.0, 1.0, 1.0), **kwargs) -> str:
    return planar_arm_urdf("test_arm", lengths, masses, **kwargs)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_generated_arm_loads(tmp_path):
    """The control case: an unmodified generated arm is accepted."""
    arm = PlanarArm(_write(tmp_path, "ok.urdf", _arm_text()), base_pose=(0.1, 0.2, 0.0))
    assert arm.reach == pytest.approx((0.0, 2.0))
    assert arm.chain[0] == pytest.approx((0.1, 0.2, 0.0))


def test_a_file_read_again_gives_its_model_and_an_edited_file_its_new_one(tmp_path):
    path = _write(tmp_path, "arm.urdf", planar_arm_urdf("arm", (1.0, 1.0, 0.5), (1.0, 1.0, 1.0)))
    first = PlanarArm(path)
    first.model.inertias[1].mass = 99.0  # a model is the arm's own: the next read is not hit
    again = PlanarArm(path)
    assert again.model.inertias[1].mass == pytest.approx(1.0)
    # the same length of text, another mass, perhaps within the file clock's tick: read anew
    path.write_text(planar_arm_urdf("arm", (1.0, 1.0, 0.5), (2.0, 1.0, 1.0)))
    assert PlanarArm(path).model.inertias[1].mass == pytest.approx(2.0)
    assert _read_urdf(path) == pin.buildModelFromUrdf(str(path))  # as Pinocchio reads it
    path.write_text('<?xml version="1.0"?>\n<robot name="x"><link name="a">')  # broken now
    with pytest.raises(ModelError, match=r"malformed XML"):
        PlanarArm(path)


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.urdf"
    with pytest.raises(ModelError, match=r"nowhere\.urdf"):
        PlanarArm(path)


def test_malformed_xml(tmp_path):
    path = _write(tmp_path, "broken.urdf", '<?xml version="1.0"?>\n<robot name="x"><link name="a">')
    with pytest.raises(ModelError, match=r"broken\.urdf"):
        PlanarArm(path)


def test_prismatic_joint(tmp_path):
    text = _arm_text().replace(
        '<joint name="joint2" type="revolute">', '<joint name="joint2" type="prismatic">'
    )
    assert "prismatic" in text
    path = _write(tmp_path, "prismatic.urdf", text)
    with pytest.raises(ModelError, match="joint2") as info:
        PlanarArm(path)
    assert "prismatic.urdf" in str(info.value)


def test_joint_not_about_z(tmp_path):
    text = _arm_text()
    marker = '<joint name="joint3" type="revolute">'
    head, tail = text.split(marker)
    tail = tail.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 1 0"/>', 1)
    assert '<axis xyz="0 1 0"/>' in tail
    path = _write(tmp_path, "tilted_axis.urdf", head + marker + tail)
    with pytest.raises(ModelError, match="joint3"):
        PlanarArm(path)


def test_placement_out_of_plane(tmp_path):
    text = _arm_text().replace(
        '<origin xyz="1 0 0" rpy="0 0 0"/>', '<origin xyz="1 0 0" rpy="0.3 0 0"/>', 1
    )
    assert 'rpy="0.3 0 0"' in text
    path = _write(tmp_path, "tilted.urdf", text)
    with pytest.raises(ModelError, match="tilts the z axis") as info:
        PlanarArm(path)
    assert "tilted.urdf" in str(info.value)


@pytest.mark.parametrize("n_joints", [2, 4])
def test_wrong_number_of_joints(tmp_path, n_joints):
    path = _write(tmp_path, f"arm{n_joints}.urdf", _arm_text((1.0,) * n_joints, (1.0,) * n_joints))
    with pytest.raises(ModelError, match=f"found {n_joints} joint") as info:
        PlanarArm(path)
    assert f"arm{n_joints}.urdf" in str(info.value)


def test_missing_end_effector_frame_lists_frames(tmp_path):
    path = _write(tmp_path, "tool.urdf", _arm_text())
    with pytest.raises(ModelError, match="tool0") as info:
        PlanarArm(path, ee_frame="tool0")
    message = str(info.value)
    assert "end_effector" in message and "link3" in message  # the frames that do exist


def test_end_effector_on_wrong_link(tmp_path):
    path = _write(tmp_path, "short.urdf", _arm_text())
    with pytest.raises(ModelError, match="link2"):
        PlanarArm(path, ee_frame="link2")


def test_bad_elbow(tmp_path):
    path = _write(tmp_path, "elbow.urdf", _arm_text())
    with pytest.raises(ModelError, match="elbow"):
        PlanarArm(path, elbow=0)
