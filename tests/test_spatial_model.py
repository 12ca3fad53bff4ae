"""The spatial cell's model layer against independent references (issue 27, item 6).

- FK, frame Jacobians and mass matrices against the unmodified Pinocchio model of each robot;
- Jacobians against finite differences of the forward kinematics;
- the grasp matrix against Pinocchio's own force transport, and the projector's properties;
- closed-chain forward dynamics against ``pinocchio.constraintDynamics`` on a second model
  (:mod:`~qbss_pin.model.spatial_full_model`: both arms plus the object on a free-flyer joint,
  two CONTACT_6D welds, nothing eliminated by hand), UR5 and Panda pairs;
- energy conservation of the unactuated, undamped chain; skew symmetry of ``Mdot_c - 2 C_c``;
- the planar cell as the special case: the shipped planar arms in a vertical plane.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qbss_pin.errors import ModelError, ParameterError, UnreachablePoseError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.resources import urdf_path
from qbss_pin.model.robot_loading import frame_id
from qbss_pin.model.robot_registry import robot_files
from qbss_pin.model.spatial_arm import SpatialArm
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.model.spatial_full_model import WeldedSpatialModel
from qbss_pin.model.spatial_object import SpatialObject

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_RZ_PI = pin.utils.rotate("z", math.pi)


def _ur5_pair(motors: bool = True) -> tuple[SpatialCell, pin.SE3]:
    home = [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]
    arms = (
        SpatialArm("ur5", np.array([0.0, -0.45, 0.0]), home=home),
        SpatialArm("ur5", pin.SE3(_RZ_PI, np.array([0.0, 0.45, 0.0])), home=home),
    )
    turn = pin.utils.rotate("x", math.pi / 2)
    grasps = (
        pin.SE3(turn, np.array([0.0, -0.1, 0.0])),
        pin.SE3(turn.T, np.array([0.0, 0.1, 0.0])),
    )
    box = SpatialObject(
        mass=1.2,
        inertia=((0.006, 0.0004, -0.0002), (0.0004, 0.004, 0.0003), (-0.0002, 0.0003, 0.005)),
        size=(0.1, 0.2, 0.1),
    )  # a full inertia tensor, not principal axes
    cell = SpatialCell(arms, box, grasps, motors=DCMotor() if motors else None)
    return cell, pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.4]))


def _panda_pair(motors: bool = True) -> tuple[SpatialCell, pin.SE3]:
    """Two Pandas facing each other across y; the grasps are where their home poses put the tcp."""
    arms = (
        SpatialArm(
            "panda", pin.SE3(pin.utils.rotate("z", math.pi / 2), np.array([0.0, -0.73, 0.0]))
        ),
        SpatialArm(
            "panda", pin.SE3(pin.utils.rotate("z", -math.pi / 2), np.array([0.0, 0.73, 0.0]))
        ),
    )
    tcp = [arm.end_effector_placement(arm.home) for arm in arms]
    nominal = pin.SE3(np.eye(3), 0.5 * (tcp[0].translation + tcp[1].translation))
    grasps = (nominal.actInv(tcp[0]), nominal.actInv(tcp[1]))
    cell = SpatialCell(arms, SpatialObject.box(1.5, (0.15, 0.24, 0.15)), grasps,
                       motors=DCMotor() if motors else None)  # fmt: skip
    return cell, nominal


@pytest.fixture(scope="module")
def ur5_pair() -> tuple[SpatialCell, pin.SE3]:
    return _ur5_pair()


@pytest.fixture(scope="module")
def panda_pair() -> tuple[SpatialCell, pin.SE3]:
    return _panda_pair()


def _perturbed(pose: pin.SE3, rng: np.random.Generator, scale: float = 1.0) -> pin.SE3:
    delta = np.concatenate([rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.2, 0.2, 3)]) * scale
    return pin.SE3(pin.exp3(delta[3:]) @ pose.rotation, pose.translation + delta[:3])


def _random_state(cell: SpatialCell, nominal: pin.SE3, q_nominal: np.ndarray, rng):
    """A consistent random state: pose, q (IK), twist, qd (with self-motion if redundant)."""
    pose = _perturbed(nominal, rng)
    q = cell.ik(pose, seed=q_nominal)
    V = rng.normal(0.0, 0.3, 6)
    qd = cell.joint_velocities(q, pose, V)
    N = cell.self_motion_basis(q)
    if N.shape[1]:
        qd = qd + N @ rng.normal(0.0, 0.5, N.shape[1])
    return pose, q, V, qd


@pytest.mark.parametrize("pair", ["ur5_pair", "panda_pair"])
def test_forward_dynamics_matches_constraint_dynamics(pair, request):
    cell, nominal = request.getfixturevalue(pair)
    welded = WeldedSpatialModel(cell)
    rng = np.random.default_rng(27)
    q0 = cell.ik(nominal)
    worst = 0.0
    for _ in range(30):
        pose, q, V, qd = _random_state(cell, nominal, q0, rng)
        assert cell.closure_residual(q, pose) < 1e-10
        tau = cell.holding_torques(pose, q) + rng.normal(0.0, 3.0, cell.nq)
        tau_d = rng.normal(0.0, 0.5, cell.nq)
        ours = cell.forward_dynamics(pose, V, tau, q, qd=qd, tau_d=tau_d)
        Vdot, F, qdd = welded.forward_dynamics(pose, V, tau - tau_d, q, qd)
        assert welded.constraint_residuals(pose, q).max() < 1e-10
        for a, b in ((ours.twist_dot, Vdot), (ours.F, F), (ours.qdd, qdd)):
            worst = max(worst, float(np.abs(a - b).max() / max(1.0, np.abs(b).max())))
    assert worst < 1e-8, worst


# ---------------------------------------------------------------------- arm models
@pytest.mark.parametrize("pair", ["ur5_pair", "panda_pair"])
def test_kinematics_and_mass_matrix_match_unmodified_model(pair, request):
    cell, _ = request.getfixturevalue(pair)
    rng = np.random.default_rng(1)
    for i, arm in enumerate(cell.arms):
        raw = pin.buildModelFromUrdf(str(robot_files(arm.robot_name).urdf))
        raw_data = raw.createData()
        fid = frame_id(raw, arm.ee_frame)
        idx = [raw.joints[raw.getJointId(name)].idx_q for name in arm.joint_names]
        B = arm.base_placement
        for _ in range(10):
            q = np.concatenate([rng.uniform(a.lower, a.upper) for a in cell.arms])
            q_raw = arm.locked_configuration.copy()
            q_raw[idx] = q[cell.arm_slices[i]]
            pin.framesForwardKinematics(raw, raw_data, q_raw)
            expected = B * raw_data.oMf[fid]
            got = cell.end_effector_placements(q)[i]
            assert np.allclose(got.homogeneous, expected.homogeneous, atol=1e-12)
            J_raw = pin.computeFrameJacobian(raw, raw_data, q_raw, fid, _LWA)[:, idx]
            J_raw = np.vstack([B.rotation @ J_raw[:3], B.rotation @ J_raw[3:]])
            assert np.allclose(cell.arm_jacobians(q)[i], J_raw, atol=1e-12)
            M_raw = pin.crba(raw, raw_data, q_raw)[np.ix_(idx, idx)]
            M = pin.crba(cell.model, cell.data, q)
            s = cell.arm_slices[i]
            assert np.allclose(M[s, s], M_raw, atol=1e-12)
            assert np.abs(M[s, cell.arm_slices[1 - i]]).max() == 0.0  # the arms do not couple
            # the arm's own reference kinematics (its root frame, base applied) agree too
            assert np.allclose(arm.end_effector_placement(q[s]).homogeneous,
                               expected.homogeneous, atol=1e-12)  # fmt: skip
            assert np.allclose(arm.jacobian_in_world(q[s]), J_raw, atol=1e-12)
            # gravity: these bases turn about z only, so world -z is the raw model's -z
            G_raw = pin.computeGeneralizedGravity(raw, raw_data, q_raw)[idx]
            G = pin.computeGeneralizedGravity(cell.model, cell.data, q)[s]
            assert np.allclose(G, G_raw, atol=1e-10)


def test_a_tilted_base_turns_gravity_into_the_arm_frame():
    """A UR5 mounted on a wall (base turned about x): its own model's gravity is R^T (0, 0, -g)."""
    tilt = pin.SE3(
        pin.utils.rotate("x", 1.1) @ pin.utils.rotate("z", 0.4), np.array([0.1, 0.2, 0.3])
    )
    arm = SpatialArm("ur5", tilt.homogeneous)
    other = SpatialArm("ur5", np.array([1.0, 0.0, 0.0]))
    cell = SpatialCell((arm, other), SpatialObject(), (np.zeros(3), np.zeros(3)))
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(cell.lower, cell.upper)
        G_own = pin.computeGeneralizedGravity(arm.model, arm.data, q[:6])
        G_cell = pin.computeGeneralizedGravity(cell.model, cell.data, q)[:6]
        assert np.allclose(G_own, G_cell, atol=1e-10)
        # and by hand: minus the Jacobian transposes of each link's weight at its centre of mass
        data = cell.model.createData()
        pin.centerOfMass(cell.model, data, q)
        pin.computeJointJacobians(cell.model, data, q)
        expected = np.zeros(cell.nq)
        for j in range(1, cell.model.njoints):
            inertia = cell.model.inertias[j]
            J_com = pin.getJointJacobian(
                cell.model, data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            c_world = data.oMi[j].rotation @ inertia.lever
            J_lin = J_com[:3] - pin.skew(c_world) @ J_com[3:]
            expected -= J_lin.T @ (inertia.mass * np.array([0.0, 0.0, -9.81]))
        assert np.allclose(G_cell, expected[:6], atol=1e-9)


def test_jacobians_match_finite_differences(panda_pair):
    cell, _ = panda_pair
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(5):
        q = np.concatenate([rng.uniform(a.lower + 0.1, a.upper - 0.1) for a in cell.arms])
        qd = rng.normal(size=cell.nq)
        plus, minus = (
            cell.end_effector_placements(q + h * qd),
            cell.end_effector_placements(q - h * qd),
        )
        J = cell.jacobian_ee_in_world(q)
        for i in range(2):
            v = (plus[i].translation - minus[i].translation) / (2 * h)
            w = pin.log3(plus[i].rotation @ minus[i].rotation.T) / (2 * h)
            assert np.allclose(J[6 * i : 6 * i + 6] @ qd, np.concatenate([v, w]), atol=1e-7)


# ---------------------------------------------------------------------- grasp matrix
def test_grasp_matrix_transports_wrenches_and_projector_properties(ur5_pair):
    cell, nominal = ur5_pair
    rng = np.random.default_rng(3)
    for _ in range(5):
        pose = _perturbed(nominal, rng, scale=5.0)
        G = cell.grasp_matrix(pose)
        assert G.shape == (6, 12)
        F = rng.normal(size=12)
        # Pinocchio's force transport: wrench at the grasp point, world axes -> object origin
        expected = np.zeros(6)
        for i, (rho, grasp) in enumerate(zip(cell.grasp_points(pose), cell.grasp_placements(pose),
                                             strict=True)):  # fmt: skip
            at_point = pin.Force(F[6 * i : 6 * i + 3], F[6 * i + 3 : 6 * i + 6])
            shift = pin.SE3(np.eye(3), grasp.translation - pose.translation)
            assert np.allclose(shift.translation, rho)
            expected += shift.act(at_point).vector
        assert np.allclose(G @ F, expected, atol=1e-12)
        G_pinv = cell.grasp_matrix_pinv(pose)
        assert np.allclose(G @ G_pinv, np.eye(6), atol=1e-12)
        P = cell.internal_wrench_projector(pose)
        assert np.allclose(P @ P, P, atol=1e-12) and np.allclose(P, P.T, atol=1e-12)
        assert np.linalg.matrix_rank(P, tol=1e-9) == 6
        assert np.allclose(G @ P, 0.0, atol=1e-12)
        # a squeeze (equal and opposite forces along the line of the grasps) is all internal
        rhos = cell.grasp_points(pose)
        axis = (rhos[1] - rhos[0]) / np.linalg.norm(rhos[1] - rhos[0])
        squeeze = np.concatenate([axis, np.zeros(3), -axis, np.zeros(3)])
        assert np.allclose(cell.internal_wrench(pose, squeeze), squeeze, atol=1e-12)


def test_holding_torques_hold_the_object_without_internal_wrench(panda_pair):
    cell, nominal = panda_pair
    q = cell.ik(nominal)
    result = cell.forward_dynamics(nominal, np.zeros(6), cell.holding_torques(nominal, q), q)
    assert np.abs(result.twist_dot).max() < 1e-9 and np.abs(result.qdd).max() < 1e-8
    assert np.abs(cell.internal_wrench(nominal, result.F)).max() < 1e-8
    assert np.allclose(cell.grasp_matrix(nominal) @ result.F,
                       cell.rigid_object.gravity_wrench(cell.gravity), atol=1e-9)  # fmt: skip


# ---------------------------------------------------------------------- energy, skew symmetry
def _object_state(cell: SpatialCell, q, qd):
    pose = cell.object_pose(q)
    J1 = cell.arm_jacobians(q)[0]
    V_e1 = J1 @ qd[cell.arm_slices[0]]
    J_o1 = cell.grasp_jacobian(pose)[:6]
    return pose, np.linalg.solve(J_o1, V_e1)


@pytest.mark.parametrize("builder", [_ur5_pair, _panda_pair])
def test_unactuated_undamped_chain_conserves_energy(builder):
    cell, nominal = builder(motors=False)
    rng = np.random.default_rng(4)
    q = cell.ik(nominal)
    V0 = rng.normal(0.0, 0.3, 6)
    qd = cell.joint_velocities(q, nominal, V0)
    N = cell.self_motion_basis(q)
    if N.shape[1]:
        qd = qd + N @ rng.normal(0.0, 0.3, N.shape[1])
    tau = np.zeros(cell.nq)

    def rate(state):
        q, qd = state[: cell.nq], state[cell.nq :]
        pose, V = _object_state(cell, q, qd)
        return np.concatenate([qd, cell.forward_dynamics(pose, V, tau, q, qd=qd).qdd])

    state = np.concatenate([q, qd])
    pose, V = _object_state(cell, q, qd)
    E0 = cell.mechanical_energy(q, qd, pose, V)
    kinetic0 = E0 - cell.mechanical_energy(q, np.zeros(cell.nq), pose, np.zeros(6))
    dt = 2e-3
    for _ in range(50):  # 0.1 s, RK4
        k1 = rate(state)
        k2 = rate(state + 0.5 * dt * k1)
        k3 = rate(state + 0.5 * dt * k2)
        k4 = rate(state + dt * k3)
        state = state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    q, qd = state[: cell.nq], state[cell.nq :]
    pose, V = _object_state(cell, q, qd)
    assert cell.closure_residual(q, pose) < 1e-7
    drift = abs(cell.mechanical_energy(q, qd, pose, V) - E0) / kinetic0
    assert drift < 1e-6, drift
    # with gravity switched on the energy moved between kinetic and potential: the test
    # would fail if the object's weight or the arms' were missing from either side
    assert abs(cell.mechanical_energy(q, np.zeros(cell.nq), pose, np.zeros(6))
               - (E0 - kinetic0)) > 1e-4  # fmt: skip


@pytest.mark.parametrize("builder", [_ur5_pair, _panda_pair])
def test_mdot_minus_two_c_is_skew_symmetric(builder):
    """``Mdot_c`` by central differences along the motion (with the Panda's self-motion)."""
    cell, nominal = builder(motors=False)
    rng = np.random.default_rng(5)
    q0 = cell.ik(nominal)
    h = 1e-5
    for _ in range(5):
        pose, q, V, qd = _random_state(cell, nominal, q0, rng)
        dyn = cell.object_space_dynamics(pose, V, q, qd)
        M_plus = cell.object_space_dynamics(cell.object_pose(q + h * qd), V, q + h * qd, qd).M_c
        M_minus = cell.object_space_dynamics(cell.object_pose(q - h * qd), V, q - h * qd, qd).M_c
        Mdot = (M_plus - M_minus) / (2 * h)
        N = Mdot - 2 * dyn.C_c
        assert np.abs(N + N.T).max() < 1e-6 * np.abs(Mdot).max()
        assert np.abs(N).max() > 1e-3 * np.abs(Mdot).max()  # not trivially zero
        if cell.nq == 12:  # 6-joint arms have no self-motion
            assert np.allclose(dyn.h_N, 0.0, atol=1e-10)
        else:
            assert np.abs(dyn.h_N).max() > 1e-3


# ---------------------------------------------------------------------- the planar case
#: The planar cell's plane (x right, y up, z out) in the spatial world (z up): x -> x,
#: y -> z, z -> -y. The planar twist (xdot, ydot, omega) is (v_x, v_z, -w_y) here.
_PLANE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_D = np.diag([1.0, 1.0, -1.0])


def _planar_and_spatial():
    planar = CooperativeCell.default(motors=True)
    x0 = np.array([0.0, 1.65, 0.0])
    q0 = planar.ik(x0)
    in_plane = pin.SE3(_PLANE, np.zeros(3))
    arms = tuple(
        SpatialArm(urdf_path(name), in_plane * arm.root_placement, ee_frame="end_effector",
                   home=q0[3 * i : 3 * i + 3])
        for i, (name, arm) in enumerate(zip(("arm_left", "arm_right"), planar.arms, strict=True))
    )  # fmt: skip
    obj = planar.rigid_object
    a, b, c = obj.size
    box = SpatialObject(
        mass=obj.mass,
        inertia=((obj.mass * (b * b + c * c) / 12.0, 0.0, 0.0),
                 (0.0, obj.mass * (a * a + c * c) / 12.0, 0.0), (0.0, 0.0, obj.inertia)),
        size=obj.size,
    )  # fmt: skip
    grasps = tuple(
        pin.SE3(pin.utils.rotate("z", psi), np.array([r[0], r[1], 0.0]))
        for r, psi in zip(planar.grasp_offsets, planar.grasp_angles, strict=True)
    )
    spatial = SpatialCell(arms, box, grasps, motors=DCMotor(), gravity=planar.gravity,
                          task_axes=(0, 2, 4))  # fmt: skip
    return planar, spatial, in_plane


def _spatial_pose(in_plane: pin.SE3, x: np.ndarray) -> pin.SE3:
    return in_plane * pin.SE3(pin.utils.rotate("z", x[2]), np.array([x[0], x[1], 0.0]))


def test_planar_cell_is_the_special_case():
    planar, spatial, in_plane = _planar_and_spatial()
    D2 = np.kron(np.eye(2), _D)
    rng = np.random.default_rng(6)
    for _ in range(10):
        x = np.array([0.0, 1.65, 0.0]) + rng.uniform([-0.3, -0.15, -0.3], [0.3, 0.15, 0.3])
        xd = rng.normal(0.0, 0.5, 3)
        q = planar.ik(x)
        pose = _spatial_pose(in_plane, x)
        assert spatial.closure_residual(q, pose) < 1e-12
        assert np.allclose(spatial.ik(pose, seed=q), q, atol=1e-9)
        V = _D @ xd
        ours = spatial.object_space_dynamics(pose, V, q)
        M_c, C_c, G_c = planar.object_space_dynamics(x, xd, q)
        assert np.allclose(_D @ ours.M_c @ _D, M_c, rtol=1e-10, atol=1e-10)
        assert np.allclose(_D @ ours.C_c @ _D, C_c, rtol=1e-10, atol=1e-10)
        assert np.allclose(_D @ ours.G_c, G_c, rtol=1e-10, atol=1e-10)
        assert np.allclose(D2 @ spatial.grasp_jacobian(pose) @ _D, planar.grasp_matrix(x))
        P = spatial.internal_wrench_projector(pose)
        assert np.allclose(D2 @ P @ D2, planar.internal_force_projector(x), atol=1e-12)
        assert np.allclose(D2 @ spatial.jacobian_ee_in_world(q), planar.jacobian_ee_in_world(q),
                           atol=1e-12)  # fmt: skip
        tau = planar.holding_torques(x, q) + rng.normal(0.0, 5.0, 6)
        xdd, F = planar.forward_dynamics(x, xd, tau, q=q)
        result = spatial.forward_dynamics(pose, V, tau, q)
        assert np.allclose(_D @ result.twist_dot, xdd, rtol=1e-9, atol=1e-9)
        assert np.allclose(D2 @ result.F, F, rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------- IK and bad input
def test_ik_is_deterministic_within_limits_and_reports_the_arm(panda_pair):
    cell, nominal = panda_pair
    q = cell.ik(nominal)
    assert np.array_equal(q, cell.ik(nominal))
    assert np.all(q >= cell.lower) and np.all(q <= cell.upper)
    assert cell.closure_residual(q, nominal) < 1e-12
    far = pin.SE3(np.eye(3), np.array([0.0, 0.0, 3.0]))
    with pytest.raises(UnreachablePoseError) as info:
        cell.ik(far)
    assert info.value.arm == 1 and info.value.shortfall > 0.5


def test_bad_input_is_refused_with_a_clear_error():
    with pytest.raises(ParameterError, match="symmetric"):
        SpatialObject(1.0, ((0.01, 0.001, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.01)))
    with pytest.raises(ParameterError, match="triangle"):
        SpatialObject(1.0, ((0.01, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.05)))
    planar_arm = SpatialArm(urdf_path("arm_left"), ee_frame="end_effector")
    with pytest.raises(ModelError, match="at least 6"):
        SpatialCell((planar_arm, planar_arm), SpatialObject(), (np.zeros(3), np.zeros(3)))
    with pytest.raises(ModelError, match="outside task_axes"):
        SpatialCell((planar_arm, planar_arm), SpatialObject(), (np.zeros(3), np.zeros(3)),
                    task_axes=(0, 1, 3))  # fmt: skip
    with pytest.raises(ParameterError, match="task_axes"):
        SpatialCell((planar_arm, planar_arm), SpatialObject(), (np.zeros(3), np.zeros(3)),
                    task_axes=(0, 0, 7))  # fmt: skip
    with pytest.raises(ModelError, match="not found"):
        SpatialArm("ur5", ee_frame="no_such_frame")


# ---------------------------------------------------------------------- the shared protocol
def test_both_cells_satisfy_the_cell_protocol(ur5_pair):
    from qbss_pin.model.cell_protocol import CellModel

    planar, spatial_planar, in_plane = _planar_and_spatial()
    cell, _ = ur5_pair
    for c, k, n in ((planar, 3, 6), (spatial_planar, 3, 6), (cell, 6, 12)):
        assert isinstance(c, CellModel)
        assert (c.n_task, c.nq, sum(c.arm_sizes)) == (k, n, n)
    # planar aliases: the same numbers under the shared names
    x = np.array([0.1, 1.6, 0.2])
    assert np.array_equal(planar.grasp_jacobian(x), planar.grasp_matrix(x))
    assert np.array_equal(planar.internal_wrench_projector(x), planar.internal_force_projector(x))
    assert np.array_equal(planar.grasp_matrix_pinv(x), planar.grasp_matrix_transpose_pinv(x))
    # the error maps agree in the plane: planar e = D e_spatial on (v_x, v_z, w_y)
    x_d = np.array([-0.05, 1.7, -0.4])
    e_planar = planar.pose_error(x, x_d)
    e_spatial = spatial_planar.pose_error(_spatial_pose(in_plane, x), _spatial_pose(in_plane, x_d))
    assert np.allclose(_D @ e_spatial, e_planar, atol=1e-12)


def test_the_rotation_error_is_the_log_map_and_its_rate_the_angular_velocity_difference(ur5_pair):
    cell, nominal = ur5_pair
    rng = np.random.default_rng(8)
    for _ in range(5):
        axis_angle = rng.normal(0.0, 0.5, 3)
        pose_d = _perturbed(nominal, rng, scale=3.0)
        pose = pin.SE3(pin.exp3(axis_angle) @ pose_d.rotation, pose_d.translation + 0.1)
        e = cell.pose_error(pose, pose_d)
        assert np.allclose(e[:3], 0.1) and np.allclose(e[3:], axis_angle, atol=1e-12)
        assert np.allclose(cell.pose_error(pose_d, pose_d), 0.0, atol=1e-15)
        # at zero error, d e / dt = (v - v_d, w - w_d) for twists applied in world axes
        w, h = rng.normal(size=3), 1e-6
        moved = pin.SE3(pin.exp3(h * w) @ pose_d.rotation, pose_d.translation)
        assert np.allclose(cell.pose_error(moved, pose_d)[3:] / h, w, atol=1e-6)


def test_dynamically_consistent_null_space_torques_move_neither_object_nor_grasp_wrenches(
    panda_pair,
):
    """Torques ``(I - Jbar_e J_e)^T tau_0`` only move the Panda pair's self-motion (section 3)."""
    cell, nominal = panda_pair
    welded = WeldedSpatialModel(cell)
    rng = np.random.default_rng(9)
    pose, q, V, qd = _random_state(cell, nominal, cell.ik(nominal), rng)
    M = pin.crba(cell.model, cell.data, q) + np.diag(cell.reflected_inertia)
    J_e = cell.jacobian_ee_in_world(q)
    M_inv = np.linalg.inv(M)
    J_bar = M_inv @ J_e.T @ np.linalg.inv(J_e @ M_inv @ J_e.T)
    tau = cell.holding_torques(pose, q)
    tau_N = (np.eye(cell.nq) - J_bar @ J_e).T @ rng.normal(0.0, 5.0, cell.nq)
    base = welded.forward_dynamics(pose, V, tau, q, qd)
    pushed = welded.forward_dynamics(pose, V, tau + tau_N, q, qd)
    assert np.allclose(pushed.twist_dot, base.twist_dot, atol=1e-9)
    assert np.allclose(pushed.F, base.F, atol=1e-8)
    assert np.abs(pushed.qdd - base.qdd).max() > 1e-2  # the self-motion did respond
    ours = cell.forward_dynamics(pose, V, tau + tau_N, q, qd=qd)
    assert np.allclose(ours.qdd, pushed.qdd, atol=1e-8)


def test_the_voltage_map_puts_u_on_the_object_and_the_posture_projector_spares_it(panda_pair):
    """(17) through the closed chain: the object-space wrench of ``J_e^T (F_Ic + G^+ u)`` is u."""
    cell, nominal = panda_pair
    rng = np.random.default_rng(10)
    pose, q, _, _ = _random_state(cell, nominal, cell.ik(nominal), rng)
    u = rng.normal(size=6)
    F_Ic = cell.internal_wrench(pose, rng.normal(size=12))  # an internal command
    v = cell.task_space_voltages(q, pose, u, F_Ic)
    assert np.allclose(cell.object_wrench_of_torques(q, v, pose), u, atol=1e-10)
    N = cell.null_space_projector(q)
    assert np.allclose(N @ N, N, atol=1e-12) and np.linalg.matrix_rank(N, tol=1e-9) == 2
    assert np.allclose(cell.jacobian_ee_in_world(q) @ N, 0.0, atol=1e-12)
    ur5, ur5_nominal = _ur5_pair(motors=False)
    assert np.allclose(ur5.null_space_projector(ur5.ik(ur5_nominal)), 0.0, atol=1e-10)
    with pytest.raises(ParameterError, match="u must have shape"):
        cell.task_space_voltages(q, pose, np.zeros(3), F_Ic)


def test_the_shared_voltage_map_and_twist_error_agree_with_each_cells_own(ur5_pair):
    """Protocol step 1: ``voltage_map`` takes a pose on both cells; planar numbers unchanged."""
    planar, spatial_planar, in_plane = _planar_and_spatial()
    rng = np.random.default_rng(11)
    x = np.array([0.05, 1.62, 0.15])
    q = planar.ik(x)
    u, F_Ic = rng.normal(size=3), planar.internal_force(x, rng.normal(size=6))
    v = planar.voltage_map(q, x, u, F_Ic)
    assert np.array_equal(v, planar.task_space_voltages(q, x[2], u, F_Ic))
    assert np.array_equal(v, planar.task_space_voltages_from_jacobians(
        planar.planar_jacobians(q), x[2], u, F_Ic))  # fmt: skip
    # the same voltages from the spatial cell of the same arms (planar u = D u_spatial)
    D2 = np.kron(np.eye(2), _D)
    pose = _spatial_pose(in_plane, x)
    assert np.allclose(spatial_planar.voltage_map(q, pose, _D @ u, D2 @ F_Ic), v, atol=1e-12)
    assert np.array_equal(planar.internal_wrench(x, F_Ic), planar.internal_force(x, F_Ic))
    xd, xd_d = rng.normal(size=3), rng.normal(size=3)
    assert np.array_equal(planar.twist_error(xd, xd_d), xd - xd_d)
    assert np.allclose(_D @ spatial_planar.twist_error(_D @ xd, _D @ xd_d), xd - xd_d)
    cell, nominal = ur5_pair
    q6 = cell.ik(nominal)
    u6, F6 = rng.normal(size=6), cell.internal_wrench(nominal, rng.normal(size=12))
    assert np.array_equal(cell.voltage_map(q6, nominal, u6, F6),
                          cell.task_space_voltages(q6, nominal, u6, F6))  # fmt: skip
    V, V_d = rng.normal(size=6), rng.normal(size=6)
    assert np.array_equal(cell.twist_error(V, V_d), V - V_d)
    with pytest.raises(ParameterError, match="twist"):
        cell.twist_error(V[:3], V_d)
