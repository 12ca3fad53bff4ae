"""Robot sub-chains as arms of the cell, against the unreduced robots (independent reference).

The reference is each robot's URDF loaded again, unreduced, appended to an empty model at
the arm's root placement with the cell's gravity ``(0, -9.81, 0)`` (``appendModel`` keeps
Pinocchio's -z), its locked joints at their lock values and at rest. The reduced side is the
cooperative cell's own model (both arms appended, names prefixed): what the plant, the
controllers and the IK use. Acceptance of issue 16: forward kinematics of the end-effector
frame (1e-12), planar Jacobian (1e-12), 3x3 mass matrix (1e-12), nonlinear effects (1e-10).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qbss_pin.errors import JointLimitError, MountError, SubchainError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.mount import StandingMount, standing_root_placement
from qbss_pin.model.planar_arm import wrap_centre
from qbss_pin.model.rigid_object import RigidObject
from qbss_pin.model.robot_loading import load_robot
from qbss_pin.model.subchain import Subchain
from qbss_pin.model.subchain_arm import SubchainArm

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
ROWS = [0, 1, 5]
N = 10
UR_LOCK = {"wrist_2_joint": math.pi / 2}


def _arm(name: str, x: float, facing: str, elbow: int) -> SubchainArm:
    lock = UR_LOCK if name == "ur5" else None
    return SubchainArm(name, StandingMount(x, 0.2, facing), lock=lock, elbow=elbow)


@pytest.fixture(scope="module")
def cells() -> dict[str, CooperativeCell]:
    """A UR5 left and a Panda right, and the other way round: both robots, both facings."""
    box = RigidObject.box(1.0, (0.3, 0.05, 0.05))
    grasp = ((-0.15, 0.0), (0.15, 0.0))
    down = -math.pi / 2  # the Panda's hand points down, the UR5's flange at the box
    return {
        "ur5-panda": CooperativeCell.from_arms(
            (_arm("ur5", -0.6, "+x", -1), _arm("panda", 0.55, "-x", 1)), box, grasp, (0.0, down)
        ),
        "panda-ur5": CooperativeCell.from_arms(
            (_arm("panda", -0.55, "+x", -1), _arm("ur5", 0.6, "-x", 1)),
            box,
            grasp,
            (down, math.pi),
        ),
    }


def _reference(arm: SubchainArm) -> tuple[pin.Model, pin.Data]:
    urdf = pin.buildModelFromUrdf(str(arm.urdf_path))
    model = pin.appendModel(pin.Model(), urdf, 0, arm.root_placement)
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0]), np.zeros(3))
    return model, model.createData()


def _cases(cell: CooperativeCell, i: int, rng: np.random.Generator):
    """Random kept angles (and rates) of arm ``i`` within limits; the other arm at rest."""
    arm = cell.arms[i]
    sub = arm.subchain
    for _ in range(N):
        q = np.zeros(6)
        qd = np.zeros(6)
        q[3 * i : 3 * i + 3] = sub.random_configuration(rng)
        qd[3 * i : 3 * i + 3] = rng.uniform(-2.0, 2.0, 3)
        v_full = np.zeros(sub.robot.model.nv)
        v_full[sub.full_v_indices] = qd[3 * i : 3 * i + 3]
        yield q, qd, sub.full_configuration(q[3 * i : 3 * i + 3]), v_full


@pytest.mark.parametrize("key", ["ur5-panda", "panda-ur5"])
@pytest.mark.parametrize("i", [0, 1])
def test_against_the_unreduced_robot(cells, key: str, i: int) -> None:
    cell = cells[key]
    arm = cell.arms[i]
    model, data = _reference(arm)
    ee = model.getFrameId(arm.subchain.ee_frame, pin.FrameType.BODY)
    kept = arm.subchain.full_v_indices
    block = slice(3 * i, 3 * i + 3)
    cdata = cell.model.createData()
    cell_ee = cell.model.getFrameId(f"arm{i + 1}_{arm.subchain.ee_frame}", pin.FrameType.BODY)
    rng = np.random.default_rng(16 + i)
    for q, qd, q_full, v_full in _cases(cell, i, rng):
        # (a) forward kinematics of the end-effector frame
        pin.framesForwardKinematics(cell.model, cdata, q)
        pin.framesForwardKinematics(model, data, q_full)
        np.testing.assert_allclose(
            cdata.oMf[cell_ee].homogeneous, data.oMf[ee].homogeneous, rtol=0, atol=1e-12
        )
        # (b) the planar Jacobian: the in-plane rows, restricted to the kept joints
        J_ref = pin.computeFrameJacobian(model, data, q_full, ee, LWA)[ROWS][:, kept]
        np.testing.assert_allclose(cell.planar_jacobians(q)[i], J_ref, rtol=0, atol=1e-12)
        # (c) the 3x3 mass matrix: the kept rows and columns of the unreduced crba
        M = pin.crba(cell.model, cdata, q)[block, block]
        np.testing.assert_allclose(M, pin.crba(model, data, q_full)[np.ix_(kept, kept)], atol=1e-12)
        # (d) nonlinear effects with the locked joints at rest
        h = pin.nonLinearEffects(cell.model, cdata, q, qd)[block]
        h_ref = pin.nonLinearEffects(model, data, q_full, v_full)[kept]
        np.testing.assert_allclose(h, h_ref, rtol=0, atol=1e-10)
    # gravity is in the plane: it loads the joints, and the reference agrees
    g = pin.computeGeneralizedGravity(cell.model, cdata, q)[block]
    assert np.abs(g).max() > 1.0
    np.testing.assert_allclose(
        g, pin.computeGeneralizedGravity(model, data, q_full)[kept], rtol=0, atol=1e-10
    )


@pytest.mark.parametrize("key", ["ur5-panda", "panda-ur5"])
@pytest.mark.parametrize("i", [0, 1])
def test_the_planar_frame_and_the_plane(cells, key: str, i: int) -> None:
    """The weld frame: at the end effector's origin, in z = 0, its z axis the plane normal;
    the out-of-plane rows of the frame Jacobian are zero (the chain moves in the plane)."""
    cell = cells[key]
    fid = cell.ee_frame_ids[i]
    data = cell.model.createData()
    rng = np.random.default_rng(3)
    for q, _, _, _ in _cases(cell, i, rng):
        pin.computeJointJacobians(cell.model, data, q)
        pin.updateFramePlacements(cell.model, data)
        oMf = data.oMf[fid]
        assert abs(oMf.translation[2]) < 1e-12
        np.testing.assert_allclose(oMf.rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
        J = pin.getFrameJacobian(cell.model, data, fid, LWA)
        np.testing.assert_allclose(J[[2, 3, 4]], 0.0, atol=1e-12)


def test_joint_signs_follow_the_mount(cells) -> None:
    """UR5: all three axes along root y; facing +x puts it on cell -z (signs -1). Panda:
    joints 4 and 6 antiparallel to joint 2 (not refused: they turn the other way)."""
    ur5_left, panda_right = cells["ur5-panda"].arms
    panda_left, ur5_right = cells["panda-ur5"].arms
    assert ur5_left.signs == (-1, -1, -1) and ur5_right.signs == (1, 1, 1)
    assert panda_left.signs == (-1, 1, 1) and panda_right.signs == (1, -1, -1)
    # in-plane links with offsets in both directions (the Panda's 0.0825 m, the UR wrist)
    _, t2, t3, ee = panda_left.chain
    assert math.hypot(*t2[:2]) == pytest.approx(math.hypot(0.316, 0.0825))
    assert math.hypot(*t3[:2]) == pytest.approx(math.hypot(0.384, 0.0825))
    assert math.atan2(t2[1], t2[0]) == pytest.approx(1.315421, abs=1e-6)
    assert math.atan2(t3[1], t3[0]) == pytest.approx(1.782423, abs=1e-6)
    assert ur5_left.ee_axis == "z" and ee[2] == pytest.approx(-math.pi / 2, abs=1e-9)


@pytest.mark.parametrize("key", ["ur5-panda", "panda-ur5"])
@pytest.mark.parametrize("i", [0, 1])
def test_closed_form_ik_inverts_pinocchio(cells, key: str, i: int) -> None:
    """IK of the planar frame's pose (from Pinocchio) gives back the angles, on the elbow
    branch of the angles (the sign of sin of the in-plane angle from link 1 to link 2), each
    in its wrap window (inside the limits)."""
    cell = cells[key]
    arm = cell.arms[i]
    data = cell.model.createData()
    rng = np.random.default_rng(7)
    branch_before = arm.elbow
    try:
        for q, _, _, _ in _cases(cell, i, rng):
            qi = q[3 * i : 3 * i + 3]
            pin.framesForwardKinematics(cell.model, data, q)
            oMf = data.oMf[cell.ee_frame_ids[i]]
            pose = (*oMf.translation[:2], math.atan2(oMf.rotation[1, 0], oMf.rotation[0, 0]))
            _, t2, t3, _ = arm.chain
            beta = math.atan2(t3[1], t3[0]) - math.atan2(t2[1], t2[0]) + arm.signs[1] * qi[1]
            arm.elbow = 1 if math.sin(beta) > 0 else -1
            back = arm.ik(pose)
            np.testing.assert_allclose(back, qi, rtol=0, atol=1e-10)
            arm.check_limits(back)
    finally:
        arm.elbow = branch_before


def test_compiled_ik_closes_the_chain_within_limits(cells) -> None:
    """The cell's compiled IK (signs and wrap centres in its table) at object poses near
    the shipped path: closure to rounding, every angle within its joint's limits."""
    cell = cells["ur5-panda"]
    rng = np.random.default_rng(5)
    for _ in range(40):
        x = np.array([rng.uniform(-0.08, 0.08), rng.uniform(0.6, 0.7), rng.uniform(-0.15, 0.15)])
        q = cell.ik(x)
        assert cell.closure_residual(q, x) < 1e-12
        for i, arm in enumerate(cell.arms):
            assert arm.limit_violation(q[3 * i : 3 * i + 3]) is None
    np.testing.assert_array_equal(cell._ik_table[:, 20:23], [[-1, -1, -1], [1, -1, -1]])


def test_wrap_centres() -> None:
    """(-pi, pi] for limits of +-2 pi and wider, the middle for narrower ones."""
    assert wrap_centre(-2 * math.pi, 2 * math.pi) == 0.0
    assert wrap_centre(-math.inf, math.inf) == 0.0
    assert wrap_centre(0.0, 7.0) == pytest.approx(math.pi)
    assert wrap_centre(-3.0718, -0.0698) == pytest.approx(-1.5708)
    default = CooperativeCell.default()
    np.testing.assert_array_equal(default._ik_table[:, 20:], [[1, 1, 1, 0, 0, 0]] * 2)


def test_the_pandas_other_elbow_branch_is_outside_joint_4s_limits(cells) -> None:
    panda = cells["ur5-panda"].arms[1]
    assert panda.elbow == 1
    x = np.array([0.0, 0.65, 0.0])
    pose = tuple(cells["ur5-panda"].grasp_poses(x)[1])
    panda.check_limits(panda.ik(pose))
    panda.elbow = -1
    try:
        with pytest.raises(JointLimitError, match=r"'panda_joint4' at .*\[-3.0718, -0.0698\]"):
            panda.check_limits(panda.ik(pose), arm_label=2)
    finally:
        panda.elbow = 1


def test_the_batch_limit_check_agrees_with_the_one_pose_check(cells) -> None:
    panda = cells["ur5-panda"].arms[1]  # finite limits on every kept joint
    rng = np.random.default_rng(11)
    span = panda.upper - panda.lower
    q = panda.lower + span * rng.uniform(-0.1, 1.1, size=(400, 3))
    q[:30] = np.where(rng.random((30, 3)) < 0.5, panda.lower, panda.upper)  # on a limit
    q[30:40] = panda.upper + 5e-10  # within the tolerance
    q[40:50] = panda.lower - 2e-9  # beyond it
    expected = [panda.limit_violation(row) is None for row in q]
    np.testing.assert_array_equal(panda.within_limits(q), expected)
    assert 0 < sum(expected) < len(q)


def test_standing_mount() -> None:
    """Root z along cell +y, the common axis on the plane normal, the ee in z = 0."""
    robot = load_robot("ur5")
    sub = Subchain(robot, lock=UR_LOCK)
    for facing in ("+x", "-x"):
        placement = standing_root_placement(sub, StandingMount(0.7, 0.5, facing))
        R = placement.rotation
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
        np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], atol=1e-15)
        axis = R @ sub.axis_check.axis
        np.testing.assert_allclose(np.abs(axis), [0.0, 0.0, 1.0], atol=1e-15)
        np.testing.assert_allclose(placement.translation[:2], [0.7, 0.5], atol=0)
        arm = SubchainArm(robot, StandingMount(0.7, 0.5, facing), lock=UR_LOCK)
        x1 = arm.chain[0][0]
        ee_x = arm.chain[0][0] + arm.chain[1][0] + arm.chain[2][0] + arm.chain[3][0]
        assert np.sign(ee_x - x1) == (1 if facing == "+x" else -1)
    # the tool flange is 0.10915 m along root +y with wrist_2 at pi/2: shifted back
    assert placement.translation[2] == pytest.approx(-0.10915, abs=1e-5)


def test_a_vertical_common_axis_cannot_stand() -> None:
    sub = Subchain(load_robot("xarm7"), ("joint3", "joint5", "joint7"), ee_frame="link_eef")
    with pytest.raises(MountError, match=r"90 deg out of the horizontal plane"):
        standing_root_placement(sub, StandingMount())
    with pytest.raises(MountError, match="facing = 'up' is invalid"):
        StandingMount(0.0, 0.0, "up")


def _pitch_robot(path, offsets) -> str:
    """A URDF of three revolute joints about y (a standing pitch chain) and a tool frame.

    ``offsets``: the origins (x, y, z) of joints 2 and 3 and of the tool in their parents.
    """

    def link(name: str) -> str:
        return (
            f'<link name="{name}"><inertial><mass value="1.0"/><origin xyz="0.05 0 0"/>'
            '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
            "</link>"
        )

    def joint(name: str, parent: str, child: str, xyz, kind: str = "revolute") -> str:
        axis = '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="2"/>'
        return (
            f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}"/>{axis if kind == "revolute" else ""}'
            "</joint>"
        )

    body = "".join(link(n) for n in ("base", "l1", "l2", "l3", "tool"))
    body += joint("j1", "base", "l1", (0.0, 0.0, 0.3))
    body += joint("j2", "l1", "l2", offsets[0])
    body += joint("j3", "l2", "l3", offsets[1])
    body += joint("tool_joint", "l3", "tool", offsets[2], kind="fixed")
    path.write_text(f'<robot name="pitch">{body}</robot>')
    return str(path)


def test_a_urdf_given_by_path(tmp_path) -> None:
    """Any robot's URDF: offsets along the axis (y) only move the picture, not the chain."""
    urdf = _pitch_robot(tmp_path / "pitch.urdf", [(0.4, 0.1, 0.0), (0.3, -0.05, 0.0), (0.1, 0, 0)])
    arm = SubchainArm(urdf, StandingMount(0.0, 0.0, "+x"), ("j1", "j2", "j3"), ee_frame="tool")
    lengths = [math.hypot(*p[:2]) for p in arm.chain[1:]]
    np.testing.assert_allclose(lengths, [0.4, 0.3, 0.1], atol=1e-12)
    assert arm.chain[0][1] == pytest.approx(0.3)
    assert arm.axis_offsets[1] - arm.axis_offsets[0] == pytest.approx(-0.1)


def test_a_degenerate_chain_is_refused(tmp_path) -> None:
    """Joint 2 on joint 1's axis (only an offset along it): an in-plane link of length 0."""
    urdf = _pitch_robot(tmp_path / "coaxial.urdf", [(0.0, 0.1, 0.0), (0.3, 0, 0), (0.1, 0, 0)])
    with pytest.raises(SubchainError, match="in-plane link of length 0"):
        SubchainArm(urdf, StandingMount(0.0, 0.0, "+x"), ("j1", "j2", "j3"), ee_frame="tool")


def test_arm_models_give_the_mounted_models(cells) -> None:
    """The arm's root-frame model with its rotated gravity, appended at the root placement,
    is the mounted one: same planar frame, same gravity torques (the cell's way)."""
    arm = cells["ur5-panda"].arms[1]
    mounted = pin.appendModel(pin.Model(), arm.model, 0, arm.root_placement)
    mounted.gravity = pin.Motion(np.array([0.0, -9.81, 0.0]), np.zeros(3))
    fid = mounted.getFrameId(arm.ee_frame)
    d1, d2 = mounted.createData(), arm.model.createData()
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = arm.subchain.random_configuration(rng)
        pin.framesForwardKinematics(mounted, d1, q)
        pin.framesForwardKinematics(arm.model, d2, q)
        np.testing.assert_allclose(
            d1.oMf[fid].homogeneous,
            (arm.root_placement * d2.oMf[arm.ee_frame_id]).homogeneous,
            atol=1e-14,
        )
        np.testing.assert_allclose(
            pin.computeGeneralizedGravity(mounted, d1, q),
            pin.computeGeneralizedGravity(arm.model, d2, q),
            atol=1e-12,
        )


def test_display_models_carry_the_robots_meshes(cells) -> None:
    """The viewer's models: the reduced geometry, locked links drawn at their locked values,
    placed as the unreduced robot's meshes (loaded again, mounted, locks applied)."""
    arm = cells["ur5-panda"].arms[0]
    model, geometry = arm.display_models("collision")
    assert model.nq == 3 and len(geometry.geometryObjects) == 8
    robot = load_robot("ur5", ("collision",))
    full, full_geometry = pin.appendModel(
        pin.Model(), robot.model, pin.GeometryModel(), robot.geometry["collision"], 0,
        arm.root_placement,
    )  # fmt: skip
    q = np.array([-1.5, 1.6, 0.3])
    data, gdata = model.createData(), pin.GeometryData(geometry)
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, geometry, gdata)
    fdata, fgdata = full.createData(), pin.GeometryData(full_geometry)
    pin.forwardKinematics(full, fdata, arm.subchain.full_configuration(q))
    pin.updateGeometryPlacements(full, fdata, full_geometry, fgdata)
    reference = {o.name: fgdata.oMg[k] for k, o in enumerate(full_geometry.geometryObjects)}
    for k, obj in enumerate(geometry.geometryObjects):
        np.testing.assert_allclose(
            gdata.oMg[k].homogeneous, reference[obj.name].homogeneous, atol=1e-12
        )
