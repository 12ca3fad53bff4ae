"""Spatial cell files and the shipped spatial cells (issue 27, step 2 of the design).

- the cell files: every key read, bad input refused with the file and key named, per-joint
  motor overrides;
- the shipped ``ur5-pair-spatial`` and ``panda-pair-spatial``: the design's path (the
  lemniscate (85) in a tilted plane with +-15 deg turns on two axes) inside both workspaces
  with margin, checked by the closed-chain IK along the sampled path (continuation,
  deterministic branch, within the joint limits, away from singularities, and the same path
  10 % larger still reached); closed-chain forward dynamics against
  ``pinocchio.constraintDynamics`` at 30 random states of each (acceptance of issue 27);
- the spatial lemniscate's twist and its rate against finite differences of its pose.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest

from qbss_pin.control.spatial_trajectories import SpatialLemniscate
from qbss_pin.errors import CellDescriptionError, ParameterError, WorkspaceError
from qbss_pin.model.spatial_arm import placement_pose, pose_placement
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.model.spatial_cell_description import (
    load_spatial_cell_description,
    shipped_spatial_cells,
    spatial_cell_description_from_text,
)
from qbss_pin.model.spatial_full_model import WeldedSpatialModel
from qbss_pin.studies.spatial_workspace_check import BranchChangeWarning, check_spatial_path

SHIPPED = ("panda-pair-spatial", "ur5-pair-spatial")
#: The design's path: amplitudes [m], plane tilt about x [rad], turns [rad].
AMPLITUDE, TILT, TURN = 0.15, 0.5, math.radians(15.0)


def _design_path(described, scale: float = 1.0) -> SpatialLemniscate:
    nominal = described.nominal_pose
    return SpatialLemniscate(
        center=tuple(nominal.translation),
        amplitude=(scale * AMPLITUDE, scale * AMPLITUDE),
        plane_rotation=(TILT, 0.0, 0.0),
        rotation=nominal.rotation,
        angles=(scale * TURN, scale * TURN),
    )


@pytest.fixture(scope="module", params=SHIPPED)
def shipped(request):
    described = load_spatial_cell_description(request.param)
    return described, described.build()


def test_the_shipped_spatial_cells_are_listed_and_described(shipped):
    assert shipped_spatial_cells() == list(SHIPPED)
    described, cell = shipped
    assert isinstance(cell, SpatialCell) and cell.n_task == 6
    assert 2.0 <= described.rigid_object.mass <= 5.0  # a few kg
    assert 0.1 <= max(described.rigid_object.size) <= 0.5  # a few tenths of a metre
    assert cell.motors is not None and len(cell.motors) == cell.nq  # a motor on every joint
    q = cell.ik(described.nominal_pose)
    assert cell.closure_residual(q, described.nominal_pose) < 1e-12
    assert np.allclose(q, np.concatenate([a.home for a in cell.arms]), atol=0.01)  # home = branch
    redundant = [n > 6 for n in cell.arm_sizes]
    assert [j is not None for j in cell.self_motion_joints] == redundant


def test_the_design_path_is_inside_both_workspaces_with_margin(shipped):
    described, cell = shipped
    period = 2.0 * math.pi
    check = check_spatial_path(cell, _design_path(described), horizon=period, step=0.05)
    assert check.samples == 127
    assert check.max_condition_number < 20.0  # away from singularities
    assert check.min_limit_margin > 0.3  # [rad] inside every joint's limits
    assert check.max_joint_step < 0.1  # continuation: no branch change
    assert check.max_closure < 1e-10
    # deterministic: the same solutions again
    again = check_spatial_path(cell, _design_path(described), horizon=0.5, step=0.05)
    assert np.array_equal(again.joints, check.joints[: again.samples])
    # the same path 10 % larger (amplitudes and turns) is still reached within the limits
    larger = check_spatial_path(cell, _design_path(described, 1.1), horizon=period, step=0.1)
    assert larger.min_limit_margin > 0.0 and larger.max_condition_number < 25.0


def test_a_path_out_of_reach_names_the_time_and_the_arm():
    described = load_spatial_cell_description("ur5-pair-spatial")
    cell = described.build(motors=False)
    far = SpatialLemniscate(center=(0.0, 0.0, 0.45), amplitude=(0.0, 2.0))  # starts inside
    with pytest.raises(WorkspaceError, match="leaves arm") as info, warnings.catch_warnings():
        warnings.simplefilter("ignore", BranchChangeWarning)  # the last samples before it
        check_spatial_path(cell, far, horizon=1.0, step=0.1)
    assert info.value.arm in (1, 2) and info.value.time > 0.0


def test_the_path_check_refuses_a_bad_seed_or_jump_limit_and_takes_the_homes_as_seed():
    described = load_spatial_cell_description("ur5-pair-spatial")
    cell = described.build(motors=False)
    path = _design_path(described)
    for seed in ([0.0] * (cell.nq - 1), [math.nan] * cell.nq):
        with pytest.raises(ParameterError, match=rf"seed must be {cell.nq} finite"):
            check_spatial_path(cell, path, horizon=0.1, step=0.1, seed=seed)
    for limit in (math.nan, -math.inf, 0.0):
        with pytest.raises(ParameterError, match="jump_limit"):
            check_spatial_path(cell, path, horizon=0.1, step=0.1, jump_limit=limit)
    homes = np.concatenate([a.home for a in cell.arms])
    seeded = check_spatial_path(cell, path, horizon=0.2, step=0.1, seed=homes)
    default = check_spatial_path(cell, path, horizon=0.2, step=0.1, jump_limit=math.inf)
    assert np.allclose(seeded.joints, default.joints, atol=1e-9)


def test_closed_chain_dynamics_match_constraint_dynamics_at_30_random_states(shipped):
    """Acceptance of issue 27: agreement to 1e-8 at 30 random states of each shipped cell."""
    described, cell = shipped
    welded = WeldedSpatialModel(cell)
    rng = np.random.default_rng(2727)
    nominal = described.nominal_pose
    q0 = cell.ik(nominal)
    worst = 0.0
    for _ in range(30):
        delta = np.concatenate([rng.uniform(-0.1, 0.1, 3), rng.uniform(-0.25, 0.25, 3)])
        pose = pin.SE3(pin.exp3(delta[3:]) @ nominal.rotation, nominal.translation + delta[:3])
        q = cell.ik(pose, seed=q0)
        V = rng.normal(0.0, 0.3, 6)
        qd = cell.joint_velocities(q, pose, V)
        N = cell.self_motion_basis(q)
        if N.shape[1]:
            qd = qd + N @ rng.normal(0.0, 0.5, N.shape[1])
        tau = cell.holding_torques(pose, q) + rng.normal(0.0, 3.0, cell.nq)
        ours = cell.forward_dynamics(pose, V, tau, q, qd=qd)
        theirs = welded.forward_dynamics(pose, V, tau, q, qd)
        for a, b in zip(ours, theirs, strict=True):
            worst = max(worst, float(np.abs(a - b).max() / max(1.0, np.abs(b).max())))
    assert worst < 1e-8, worst


# ---------------------------------------------------------------------- the cell file
_TEXT = """
name = "t"
[arm1]
robot = "ur5"
base = { xyz = [0.0, -0.6, 0.0], rpy = [0.0, 0.0, 1.5707963267948966] }
grasp = { xyz = [0.0, -0.15, 0.0], rpy = [-1.5707963267948966, 0.0, 0.0] }
home = [-0.3014, -1.5886, 2.0052, -3.5582, -1.2694, 0.0]
[arm1.motors.wrist_3_joint]
gear_ratio = 0.02
[arm2]
robot = "ur5"
base = { xyz = [0.0, 0.6, 0.0], rpy = [0.0, 0.0, -1.5707963267948966] }
grasp = { xyz = [0.0, 0.15, 0.0], rpy = [-1.5707963267948966, 0.0, 3.141592653589793] }
home = [-0.3014, -1.5886, 2.0052, -3.5582, -1.2694, 0.0]
[object]
mass = 2.0
size = [0.2, 0.3, 0.15]
inertia = [[0.02, 0.001, 0.0], [0.001, 0.01, 0.0], [0.0, 0.0, 0.02]]
pose = { xyz = [0.0, 0.0, 0.45] }
[motors]
gear_ratio = 0.01
"""


def test_a_cell_file_reads_every_key_and_overrides_one_joints_motor():
    described = spatial_cell_description_from_text(_TEXT, "t.toml")
    cell = described.build()
    gears = [m.gear_ratio for m in cell.motors]
    assert gears == [0.01] * 5 + [0.02] + [0.01] * 6  # arm 1's wrist_3_joint only
    assert np.allclose(cell.rigid_object.inertia_matrix()[0, 1], 0.001)
    assert np.allclose(cell.arms[0].base_placement.translation, [0.0, -0.6, 0.0])
    R = cell.grasps[1].rotation
    assert np.allclose(R[:, 2], [0.0, -1.0, 0.0], atol=1e-12)  # arm 2's flange z along -y
    assert cell.closure_residual(cell.ik(described.nominal_pose), described.nominal_pose) < 1e-12


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (("[object]", "[objects]"), r"unknown section \[objects\]"),
        (('robot = "ur5"\nbase', 'robot = "ur5"\ncolour = 1\nbase'), "unknown key 'colour'"),
        (("xyz = [0.0, -0.6, 0.0]", "xyz = [0.0, -0.6]"), r"arm1.base.xyz .* list of 3"),
        (("rpy = [-1.57", "ryp = [-1.57"), "unknown key 'ryp' in arm1.grasp"),
        (("mass = 2.0", "mass = -2.0"), "object.mass .* must be > 0"),
        (("[0.001, 0.01, 0.0]", "[0.002, 0.01, 0.0]"), "symmetric"),
        (("[arm1.motors.wrist_3_joint]", "[arm1.motors.wrist_9_joint]"), "wrist_9_joint: no such"),
        (("gear_ratio = 0.02", "gearing = 0.02"), "unknown key 'gearing'"),
    ],
)
def test_bad_cell_files_name_the_file_and_the_key(change, match):
    text = _TEXT.replace(*change, 1)
    assert text != _TEXT
    with pytest.raises(CellDescriptionError, match=match) as info:
        spatial_cell_description_from_text(text, "t.toml").build()
    assert "t.toml" in str(info.value)


def test_an_unknown_spatial_cell_lists_the_shipped_ones():
    with pytest.raises(CellDescriptionError, match="ur5-pair-spatial"):
        load_spatial_cell_description("no-such-cell")


# ---------------------------------------------------------------------- the path
def test_the_spatial_lemniscate_derivatives_match_finite_differences():
    path = SpatialLemniscate(center=(0.1, -0.2, 0.5), amplitude=(0.15, 0.1),
                             plane_rotation=(0.5, 0.2, 0.3), rotation=(0.1, -0.2, 0.4))  # fmt: skip
    h = 1e-5
    for t in (0.0, 0.7, 2.3, 4.1):
        pose, V, Vdot = path.evaluate(t)
        before, after = path.placement(t - h), path.placement(t + h)
        v_fd = (after.translation - before.translation) / (2 * h)
        w_fd = pin.log3(after.rotation @ before.rotation.T) / (2 * h)  # world axes
        assert np.allclose(V, np.concatenate([v_fd, w_fd]), atol=1e-8)
        V_fd = (path.evaluate(t + h)[1] - path.evaluate(t - h)[1]) / (2 * h)
        assert np.allclose(Vdot, V_fd, atol=1e-7)
        assert np.allclose(pose_placement(pose).homogeneous, path.placement(t).homogeneous)
        assert np.allclose(placement_pose(path.placement(t))[:3], pose[:3])
    # the path (85) in the plane: the plane's normal component stays at the centre's
    normal = pin.rpy.rpyToMatrix(0.5, 0.2, 0.3)[:, 2]
    for t in np.linspace(0.0, 6.0, 7):
        assert abs(normal @ (path.evaluate(t)[0][:3] - np.array([0.1, -0.2, 0.5]))) < 1e-12
    # the turns reach +-alpha about the two axes
    angles = [pin.rpy.matrixToRpy(path.placement(t).rotation) for t in np.linspace(0, 6.3, 400)]
    assert max(abs(a[0] - 0.1) for a in angles) > 0.2  # about R_0 e_x (15 deg = 0.26 rad)
    with pytest.raises(ParameterError, match="amplitude"):
        SpatialLemniscate(amplitude=(0.1, math.inf))
    with pytest.raises(ParameterError, match="rotation matrix"):
        SpatialLemniscate(rotation=np.ones((3, 3)))


def test_the_cell_file_meshes_key_reaches_the_viewer(tmp_path):
    """``meshes`` of an arm table is what the viewer draws (``display_geometry``)."""
    from qbss_pin.model.spatial_cell_description import (
        load_spatial_cell_description,
        shipped_spatial_cells_directory,
    )

    text = (shipped_spatial_cells_directory() / "ur5-pair-spatial.toml").read_text()
    assert text.count('meshes = "collision"') == 2
    path = tmp_path / "visual.toml"
    path.write_text(text.replace('meshes = "collision"', 'meshes = "visual"', 1))
    arms = load_spatial_cell_description(path).build().arms
    assert [arm.display_geometry for arm in arms] == ["visual", "collision"]
