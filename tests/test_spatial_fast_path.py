"""The spatial plant's compiled evaluation against its Python formulation (issue 27, "Speed").

- the kernels' kinematics (frame Jacobians and ``Jdot qd``) against Pinocchio's;
- ``mechanics`` and ``derivatives`` through the kernels against the Python path
  (:meth:`SpatialPlant._reference_mechanics`, the cell's ``_state_dynamics``) at 30 random
  states of both shipped cells, to 1e-10 relative, and the measurements;
- states the kernels leave to the Python path (a far warm start, an unreachable pose) give
  the same answer or the same error;
- a 0.1 s sampled run of ``ur5-pair-spatial`` (observer) gives the same object poses as the
  same run on the Python path, to 1e-9 m.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from test_spatial_model import _planar_and_spatial

import qbss_pin.model.spatial_cell as spatial_cell_module
import qbss_pin.plant.spatial_plant as spatial_plant_module
from qbss_pin.errors import SingularConfigurationError, UnreachablePoseError
from qbss_pin.model import spatial_kernels as sk
from qbss_pin.model.grasp import grasp_jacobian
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.model.spatial_fast_path import chain_table, inertia_table, spatial_fast_path
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.studies.study import simulate_scenario

SHIPPED = ("ur5-pair-spatial", "panda-pair-spatial")
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.fixture(scope="module", params=SHIPPED)
def plants(request):
    """A plant on the compiled path, one on the Python path, of the same cell; the nominal pose."""
    described = load_spatial_cell_description(request.param)
    cell = described.build()
    fast = SpatialPlant(cell, PaperDisturbance(1.0, arm_joints=cell.arm_sizes), voltage_limit=48.0)
    slow = SpatialPlant(cell, PaperDisturbance(1.0, arm_joints=cell.arm_sizes), voltage_limit=48.0)
    slow._fast = None
    assert fast._fast is not None
    return fast, slow, described.nominal_pose


def _random_state(plant: SpatialPlant, nominal: pin.SE3, rng: np.random.Generator) -> np.ndarray:
    delta = np.concatenate([rng.uniform(-0.08, 0.08, 3), rng.uniform(-0.2, 0.2, 3)])
    pose = pin.SE3(pin.exp3(delta[3:]) @ nominal.rotation, nominal.translation + delta[:3])
    y = plant.initial_state(pose, twist=rng.normal(0.0, 0.3, 6))
    r = plant.n_self_motion
    y[plant.SELF_MOTION] += rng.uniform(-0.05, 0.05, r)
    y[plant.SELF_MOTION_RATE] = rng.normal(0.0, 0.5, r)
    y[plant.CURRENT] += rng.normal(0.0, 0.3, plant.cell.nq)  # [A]: not holding currents
    y[:3] += rng.normal(0.0, 1e-4, 3)  # off the initial pose: the IK takes Newton steps
    return y


def _close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-10) -> bool:
    return bool(np.abs(np.asarray(a) - np.asarray(b)).max() <= rtol * max(1.0, np.abs(b).max()))


def test_the_fast_path_covers_cells_on_six_axes_only(plants):
    fast, _, _ = plants
    assert spatial_fast_path(fast.cell) is not None
    _, in_plane_cell, _ = _planar_and_spatial()  # three task axes: the Python path
    assert spatial_fast_path(in_plane_cell) is None


def test_the_kernels_kinematics_match_pinocchio(plants):
    fast, _, nominal = plants
    cell, path = fast.cell, fast._fast
    rng = np.random.default_rng(5)
    for _ in range(5):
        y = _random_state(fast, nominal, rng)
        assert path.joint_state(y, fast._q_last) == sk.OK
        q, qd = path.q, path.qd
        pin.computeJointJacobians(cell.model, cell.data, q)
        pin.computeJointJacobiansTimeVariation(cell.model, cell.data, q, qd)
        J = path.work[sk.J_AT : sk.J_AT + 84].reshape(2, 6, 7)
        for i, (fid, s) in enumerate(zip(cell.ee_frame_ids, cell.arm_slices, strict=True)):
            J_ref = pin.getFrameJacobian(cell.model, cell.data, fid, _LWA)[:, s]
            Jdot = pin.getFrameJacobianTimeVariation(cell.model, cell.data, fid, _LWA)[:, s]
            assert np.allclose(J[i, :, : s.stop - s.start], J_ref, rtol=0.0, atol=1e-13)
            drift = path.work[sk.JDQD_AT + 6 * i : sk.JDQD_AT + 6 * i + 6]
            assert np.allclose(drift, Jdot @ qd[s], rtol=0.0, atol=1e-12)
        assert cell.closure_residual(q, fast.pose(y)) < 1e-11


def test_the_chain_kinematics_of_unaligned_axes_match_pinocchio():
    rng = np.random.default_rng(9)
    model = pin.Model()
    parent = 0
    for j in range(7):  # a serial chain of revolute joints about random axes
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        joint = pin.JointModelRevoluteUnaligned(axis) if j % 2 else pin.JointModelRY()
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(0.0, 0.3, 3))
        parent = model.addJoint(parent, joint, placement, f"j{j}")
    tip = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(0.0, 0.1, 3))
    fid = model.addFrame(pin.Frame("tip", parent, 0, tip, pin.FrameType.OP_FRAME))
    data = model.createData()
    chain = chain_table(model)
    frame = np.concatenate([tip.rotation.reshape(-1), tip.translation])
    R, p = np.empty((3, 3)), np.empty(3)
    axes, origins, J = np.empty((7, 3)), np.empty((7, 3)), np.empty((6, 7))
    rotations = np.empty((7, 3, 3))
    for _ in range(5):
        q, qd = rng.uniform(-3.0, 3.0, 7), rng.normal(0.0, 1.0, 7)
        sk.chain_kinematics(q, 0, 7, chain, frame, R, p, axes, origins, J, rotations)
        pin.computeJointJacobians(model, data, q)
        oMf = pin.updateFramePlacement(model, data, fid)
        assert np.allclose(R, oMf.rotation, atol=1e-14) and np.allclose(
            p, oMf.translation, atol=1e-14
        )
        assert np.allclose(J, pin.getFrameJacobian(model, data, fid, _LWA), atol=1e-13)
        pin.computeJointJacobiansTimeVariation(model, data, q, qd)
        drift = np.empty(6)
        sk._classical_drift(qd, 0, 7, p, axes, origins, drift)
        Jdot = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)
        assert np.allclose(drift, Jdot @ qd, atol=1e-12)


def _random_chain(rng: np.random.Generator) -> pin.Model:
    """Seven revolute joints about random axes, random bodies, gravity along -z."""
    model = pin.Model()
    parent = 0
    for j in range(7):
        axis = rng.normal(size=3)
        joint = pin.JointModelRevoluteUnaligned(axis / np.linalg.norm(axis))
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(0.0, 0.3, 3))
        parent = model.addJoint(parent, joint, placement, f"j{j}")
        body = pin.Inertia.Random()
        model.appendBodyToJoint(parent, body, pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, 0.0, -9.81])
    model.armature = rng.uniform(0.0, 0.1, 7)
    return model


def test_the_kernels_inertia_and_bias_match_crba_and_nonlinear_effects(plants):
    rng = np.random.default_rng(12)
    cell = plants[0].cell
    models = [(cell.model, cell.arm_slices, cell.ee_frame_ids), *(
        (m, (slice(0, 7),), (m.addFrame(pin.Frame("tip", 7, 0, pin.SE3.Identity(),
                                                  pin.FrameType.OP_FRAME)),))
        for m in (_random_chain(rng) for _ in range(2))
    )]  # fmt: skip
    for model, slices, frames in models:
        data = model.createData()
        chain, inertias = chain_table(model), inertia_table(model)
        R, p = np.empty((3, 3)), np.empty(3)
        axes, origins, J = np.empty((7, 3)), np.empty((7, 3)), np.empty((6, 7))
        rotations = np.empty((7, 3, 3))
        for _ in range(3):
            q, qd = rng.uniform(-3.0, 3.0, model.nq), rng.normal(0.0, 1.0, model.nq)
            M_ref = pin.crba(model, data, q)
            nle_ref = pin.nonLinearEffects(model, data, q, qd)
            for s, fid in zip(slices, frames, strict=True):
                n = s.stop - s.start
                frame = np.concatenate([model.frames[fid].placement.rotation.reshape(-1),
                                        model.frames[fid].placement.translation])  # fmt: skip
                sk.chain_kinematics(q, s.start, n, chain, frame, R, p, axes, origins, J, rotations)
                M, nle = np.empty((n, n)), np.empty(n)
                sk.arm_inertia_and_bias(qd, s.start, n, axes, origins, rotations, inertias,
                                        -float(model.gravity.linear[2]), M, nle)  # fmt: skip
                assert np.allclose(M, M_ref[s, s], rtol=0.0, atol=1e-12 * np.abs(M_ref).max())
                assert np.allclose(nle, nle_ref[s], rtol=0.0, atol=1e-11 * np.abs(nle_ref).max())


def test_compiled_mechanics_and_derivatives_agree_with_the_python_formulation(plants):
    fast, slow, nominal = plants
    rng = np.random.default_rng(11)
    compiled = 0
    for _ in range(30):
        y = _random_state(fast, nominal, rng)
        t = float(rng.uniform(0.0, 10.0))
        v = rng.normal(0.0, 5.0, fast.cell.nq)  # [V]
        seed = fast._q_last.copy()
        dy, mech = fast.derivatives(t, y, v)
        compiled += mech is fast._fast_mech
        slow._q_last = seed  # the same warm start
        ref = slow._reference_mechanics(t, y)
        dy_ref, _ = slow.derivatives(t, y, v)
        assert _close(mech.q, ref.q, 1e-10)
        for got, want in zip(mech[1:], ref[1:], strict=True):
            assert _close(got, want), (got, want)
        assert _close(mech.pose.homogeneous, ref.pose.homogeneous, 1e-14)
        assert _close(dy, dy_ref)
        meas, meas_ref = fast.measure(t, y, mech), slow.measure(t, y, ref)
        assert _close(meas.pose, meas_ref.pose, 1e-14)
        for got, want in zip(meas.J, meas_ref.J, strict=True):
            assert _close(got, want)
        assert _close(meas.F_I, meas_ref.F_I) and _close(meas.qd, meas_ref.qd)
    assert compiled == 30  # every state went through the kernels


def test_measure_and_joint_state_after_other_evaluations(plants):
    fast, slow, nominal = plants
    rng = np.random.default_rng(2)
    y1, y2 = _random_state(fast, nominal, rng), _random_state(fast, nominal, rng)
    mech1 = fast.mechanics(0.0, y1)
    pose, q, qd = fast.joint_state(y2)  # the kernels' buffers now hold y2
    slow._q_last = q.copy()
    pose_ref, q_ref, qd_ref = slow.joint_state(y2)
    assert _close(q, q_ref) and _close(qd, qd_ref)
    assert _close(pose.homogeneous, pose_ref.homogeneous, 1e-14)
    meas, meas_ref = fast.measure(0.0, y1, mech1), slow.measure(0.0, y1, mech1)
    assert _close(meas.pose, meas_ref.pose, 1e-14) and _close(meas.pose, y1[:7], 1e-14)
    for got, want in zip(meas.J, meas_ref.J, strict=True):
        assert np.array_equal(got, want)


def test_states_the_kernels_leave_get_the_python_paths_answer_or_error(plants):
    fast, slow, nominal = plants
    cell = fast.cell
    y = fast.initial_state(nominal)
    homes = np.concatenate([a.home for a in cell.arms])
    far = homes + 0.6  # a warm start the Newton steps do not take: arm_ik's iteration does
    fast._q_last, slow._q_last = far.copy(), far.copy()
    assert fast._fast.joint_state(y, far) != sk.OK
    mech, ref = fast.mechanics(0.0, y), slow.mechanics(0.0, y)
    assert mech is not fast._fast_mech
    assert np.array_equal(mech.q, ref.q) and np.array_equal(mech.twist_dot, ref.twist_dot)
    away = y.copy()
    away[:3] += np.array([0.0, 0.0, 3.0])  # 3 m up: out of both arms' reach
    for plant in (fast, slow):
        with pytest.raises(UnreachablePoseError, match="arm 1"):
            plant.mechanics(0.0, away)


def test_a_jacobian_the_kernels_find_near_singular_goes_to_the_python_paths_check(
    plants, monkeypatch
):
    fast, slow, nominal = plants
    y = fast.initial_state(nominal)
    seed = fast._q_last.copy()
    parameters = fast._fast.parameters.copy()
    parameters[sk.SINGULAR_COND] = 1.0  # every Jacobian "may be singular" to the kernels
    monkeypatch.setattr(fast._fast, "parameters", parameters)
    assert fast._fast.joint_state(y, seed) == sk.SINGULAR
    fast._q_last, slow._q_last = seed.copy(), seed.copy()
    mech, ref = fast.mechanics(0.0, y), slow.mechanics(0.0, y)
    assert mech is not fast._fast_mech  # the Python path's answer: its test passes
    assert np.array_equal(mech.q, ref.q) and np.array_equal(mech.F, ref.F)
    monkeypatch.setattr(spatial_cell_module, "_SINGULAR_CONDITION", 1.0)  # and now fails
    for plant in (fast, slow):
        with pytest.raises(SingularConfigurationError, match="arm 1"):
            plant.mechanics(0.0, y)
        with pytest.raises(SingularConfigurationError, match="arm 1"):
            plant.joint_state(y)


def test_the_state_just_evaluated_gives_its_result_again_bit_for_bit(plants):
    fast, _, nominal = plants
    y = _random_state(fast, nominal, np.random.default_rng(8))
    first = fast.mechanics(0.5, y)
    assert fast.mechanics(0.5, y) is first  # reused: the loop's evaluation and its RK4 stage
    fast._fast_mech = None  # evaluated again, from the solution of the first
    again = fast.mechanics(0.5, y)
    assert again is not first
    for got, want in zip(again[1:], first[1:], strict=True):
        assert np.array_equal(got, want)
    moved = y.copy()
    moved[7] += 1e-3
    assert fast.mechanics(0.5, moved).twist_dot[0] != first.twist_dot[0]
    assert fast.mechanics(0.6, moved) is not fast.mechanics(0.5, moved)  # another time


def test_the_grasp_jacobian_kept_for_the_last_rotation_is_that_rotations(plants):
    cell = plants[0].cell
    rng = np.random.default_rng(4)
    poses = [pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3)) for _ in range(3)]
    for pose in (*poses, poses[0], poses[0], poses[2]):
        J_o = cell.grasp_jacobian(pose)
        assert np.array_equal(J_o, grasp_jacobian(cell.grasp_points(pose)))
        J_o[:] = 0.0  # the caller's copy
    assert np.array_equal(cell.grasp_jacobian(poses[2].homogeneous),
                          grasp_jacobian(cell.grasp_points(poses[2])))  # fmt: skip


def _object_poses(monkeypatch, compiled: bool) -> np.ndarray:
    with monkeypatch.context() as patch:
        if not compiled:
            patch.setattr(spatial_plant_module, "spatial_fast_path", lambda cell, at: None)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = simulate_scenario("ur5-pair-spatial", "observer", horizon=0.1,
                                       progress=False)  # fmt: skip
    assert result.completed
    return np.asarray(result.x_o)


def test_a_sampled_run_gives_the_python_paths_object_poses(monkeypatch):
    compiled = _object_poses(monkeypatch, True)
    python = _object_poses(monkeypatch, False)
    assert compiled.shape == python.shape and len(compiled) > 10
    assert np.abs(compiled[:, :3] - python[:, :3]).max() < 1e-9  # [m]
    assert np.abs(compiled[:, 3:] - python[:, 3:]).max() < 1e-9  # quaternion
