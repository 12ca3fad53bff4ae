"""The spatial plant against independent references (issue 27, step 3 of the design).

- its state derivative against ``pinocchio.constraintDynamics`` on the welded second model
  (:mod:`~qbss_pin.model.spatial_full_model`) with the motor torques ``K_t I`` and the
  disturbance (84) on every joint applied, for both shipped spatial cells (the Panda pair with
  self-motion states);
- the energy balance ``tau . qd = dE/dt + qd^T B qd + tau_d . qd`` with ``dE/dt`` by central
  differences along the state derivative, and the electrical balance of the motors;
- the planar case: a spatial plant of the planar URDF arms in a vertical plane gives the
  planar plant's state derivative;
- the disturbance pattern on every joint, the current sensitivity against finite
  differences, the measurements.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from test_spatial_model import _D, _planar_and_spatial, _spatial_pose

from qbss_pin.errors import ParameterError
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.model.spatial_full_model import WeldedSpatialModel
from qbss_pin.plant.cooperative_plant import CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.measurements import SensorNoise
from qbss_pin.plant.spatial_plant import SpatialPlant

SHIPPED = ("ur5-pair-spatial", "panda-pair-spatial")


@pytest.fixture(scope="module", params=SHIPPED)
def plant_and_pose(request):
    described = load_spatial_cell_description(request.param)
    cell = described.build()
    plant = SpatialPlant(cell, PaperDisturbance(1.0, arm_joints=cell.arm_sizes))
    return plant, described.nominal_pose


def _random_state(plant: SpatialPlant, nominal: pin.SE3, rng: np.random.Generator) -> np.ndarray:
    delta = np.concatenate([rng.uniform(-0.08, 0.08, 3), rng.uniform(-0.2, 0.2, 3)])
    pose = pin.SE3(pin.exp3(delta[3:]) @ nominal.rotation, nominal.translation + delta[:3])
    y = plant.initial_state(pose, twist=rng.normal(0.0, 0.3, 6))
    r = plant.n_self_motion
    y[plant.SELF_MOTION] += rng.uniform(-0.2, 0.2, r)
    y[plant.SELF_MOTION_RATE] = rng.normal(0.0, 0.5, r)
    y[plant.CURRENT] += rng.normal(0.0, 0.3, plant.cell.nq)  # [A]: not holding currents
    return y


def test_the_state_derivative_matches_constraint_dynamics_with_motor_torques(plant_and_pose):
    plant, nominal = plant_and_pose
    cell = plant.cell
    welded = WeldedSpatialModel(cell)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(10):
        y = _random_state(plant, nominal, rng)
        t = float(rng.uniform(0.0, 10.0))
        v = rng.normal(0.0, 5.0, cell.nq)  # [V]
        dy, mech = plant.derivatives(t, y, v)
        pose = plant.pose(y)
        assert cell.closure_residual(mech.q, pose) < 1e-10
        idx = plant.self_motion_indices
        assert np.array_equal(mech.q[idx], y[plant.SELF_MOTION])
        assert np.allclose(cell.jacobian_ee_in_world(mech.q) @ mech.qd,
                           cell.grasp_jacobian(pose) @ y[plant.TWIST], atol=1e-12)  # fmt: skip
        assert np.allclose(mech.qd[idx], y[plant.SELF_MOTION_RATE])
        tau = plant.torque_per_ampere * y[plant.CURRENT]
        tau_d = PaperDisturbance(1.0, arm_joints=cell.arm_sizes)(t)
        ref = welded.forward_dynamics(pose, y[plant.TWIST], tau - tau_d, mech.q, mech.qd)
        checks = (
            (dy[plant.TWIST], ref.twist_dot),
            (dy[plant.SELF_MOTION_RATE], ref.qdd[idx]),
            (mech.F, ref.F),
            (mech.qdd, ref.qdd),
        )
        for a, b in checks:
            if b.size == 0:  # no self-motion (6-joint arms)
                continue
            worst = max(worst, float(np.abs(a - b).max() / max(1.0, np.abs(b).max())))
        dI = (v - plant.resistance * y[plant.CURRENT] - plant.back_emf * mech.qd) / plant.inductance
        assert np.allclose(dy[plant.CURRENT], dI, rtol=1e-12, atol=1e-9)
        assert np.array_equal(dy[plant.POSE], y[plant.TWIST][:3])
        assert np.array_equal(dy[plant.SELF_MOTION], y[plant.SELF_MOTION_RATE])
    assert worst < 1e-8, worst


def test_the_quaternion_rate_is_the_angular_velocity_in_world_axes(plant_and_pose):
    plant, nominal = plant_and_pose
    y = _random_state(plant, nominal, np.random.default_rng(4))
    h = 1e-6
    rate = plant.pose_rate(y)
    quat = y[3:7] + h * rate[3:]
    R_next = pin.Quaternion(quat[3], *quat[:3]).normalized().toRotationMatrix()
    w = pin.log3(R_next @ plant.pose(y).rotation.T) / h  # world axes
    assert np.allclose(w, y[plant.TWIST][3:], atol=1e-6)
    assert abs(rate[3:] @ y[3:7]) < 1e-12  # the unit norm is kept


def test_the_energy_balance_holds_with_motors_damping_and_disturbance(plant_and_pose):
    plant, nominal = plant_and_pose
    rng = np.random.default_rng(5)
    for _ in range(3):
        y = _random_state(plant, nominal, rng)
        t = float(rng.uniform(0.0, 5.0))
        v = rng.normal(0.0, 5.0, plant.cell.nq)
        dy, _ = plant.derivatives(t, y, v)
        terms = plant.power_terms(t, y, v)
        h = 1e-5
        E_plus = plant.mechanical_energy(y + h * dy)
        E_minus = plant.mechanical_energy(y - h * dy)
        dE = (E_plus - E_minus) / (2.0 * h)
        balance = terms["mechanical_in"] - terms["damping"] - terms["disturbance"]
        scale = max(1.0, abs(terms["mechanical_in"]), abs(terms["damping"]))
        assert abs(dE - balance) < 1e-5 * scale, (dE, balance)
        # the motors: v . I = I^T R I + I^T L dI/dt + K_e qd . I
        electrical = terms["resistive"] + terms["magnetic_rate"] + terms["electromechanical"]
        assert math.isclose(terms["electrical_in"], electrical, rel_tol=1e-9, abs_tol=1e-9)
        assert math.isclose(terms["electromechanical"], terms["mechanical_in"], rel_tol=1e-12)


def test_holding_currents_hold_the_object_at_rest_without_internal_wrench(plant_and_pose):
    plant, nominal = plant_and_pose
    y = plant.initial_state(nominal)
    quiet = SpatialPlant(plant.cell)
    dy, mech = quiet.derivatives(0.0, y, quiet.holding_voltages(y))
    assert np.abs(dy).max() < 1e-9
    assert np.abs(mech.F_I).max() < 1e-9
    assert np.abs(mech.F).max() > 1.0  # the arms do carry the box [N]


def test_the_planar_special_case_gives_the_planar_plants_state_derivative():
    planar, spatial, in_plane = _planar_and_spatial()
    planar_plant = CooperativePlant(planar, PaperDisturbance(1.0))
    spatial_plant = SpatialPlant(spatial, PaperDisturbance(1.0))  # (84) on 3 + 3 joints
    assert spatial_plant.n_states == 7 + 3 + 6
    rng = np.random.default_rng(6)
    for _ in range(5):
        x = np.array([0.0, 1.65, 0.0]) + rng.uniform([-0.3, -0.15, -0.3], [0.3, 0.15, 0.3])
        xd = rng.normal(0.0, 0.5, 3)
        currents = rng.normal(0.0, 2.0, 6)
        t = float(rng.uniform(0.0, 6.0))
        v = rng.normal(0.0, 8.0, 6)
        y_planar = planar_plant.initial_state(x, xd, currents)
        pose = _spatial_pose(in_plane, x)
        q0 = planar.ik(x)
        y = spatial_plant.initial_state(pose, _D @ xd, currents=currents)
        spatial_plant._q_last = q0  # the planar branch as the warm start
        dy_planar, mech_planar = planar_plant.derivatives(t, y_planar, v)
        dy, mech = spatial_plant.derivatives(t, y, v)
        assert np.allclose(mech.q, mech_planar.q, atol=1e-10)
        assert np.allclose(_D @ dy[spatial_plant.TWIST], dy_planar[3:6], rtol=1e-9, atol=1e-9)
        assert np.allclose(dy[spatial_plant.CURRENT], dy_planar[6:], rtol=1e-9, atol=1e-7)
        # the pose rate: p = (x, 0, y) and the rotation turns about -y at omega
        assert np.allclose(dy[:3], [xd[0], 0.0, xd[1]], atol=1e-15)
        h = 1e-7
        R_next = pin.Quaternion(*np.roll(y[3:7] + h * dy[3:7], 1)).normalized().toRotationMatrix()
        w = pin.log3(R_next @ pose.rotation.T) / h
        assert np.allclose(w, [0.0, -xd[2], 0.0], atol=1e-6)
        meas = spatial_plant.measure(t, y, mech)
        meas_planar = planar_plant.measure(t, y_planar, mech_planar)
        D2 = np.kron(np.eye(2), _D)
        assert np.allclose(D2 @ meas.F_I, meas_planar.F_I, rtol=1e-9, atol=1e-8)


def test_the_disturbance_repeats_84_along_every_chain():
    paper = PaperDisturbance(1.5)
    assert np.array_equal(PaperDisturbance(1.5, arm_joints=(3, 3))(0.7), paper(0.7))
    d = PaperDisturbance(1.5, arm_joints=(6, 7))(0.7)
    base = paper(0.7)[:3]
    assert d.shape == (13,)
    assert np.allclose(d[:6], np.tile(base, 2)) and np.allclose(d[6:12], np.tile(base, 2))
    assert np.isclose(d[12], base[0])  # the Panda's joint 7 gets d_1
    s = 1.5 * np.linspace(0.1, 1.0, 12)
    scaled = PaperDisturbance(tuple(s), arm_joints=(6, 6))(0.7)
    assert np.allclose(scaled, np.tile(base / 1.5, 4) * s)
    out = np.empty(13)
    PaperDisturbance(1.5, arm_joints=(6, 7)).write_into(0.7, out)
    assert np.array_equal(out, d)
    with pytest.raises(ParameterError, match="arm_joints"):
        PaperDisturbance(1.0, arm_joints=(6, 0))
    with pytest.raises(ParameterError, match=r"12 \(one per joint"):
        PaperDisturbance((1.0, 2.0), arm_joints=(6, 6))


def test_the_current_sensitivity_matches_finite_differences(plant_and_pose):
    plant, nominal = plant_and_pose
    y = _random_state(plant, nominal, np.random.default_rng(7))
    dV, dFI = plant.current_sensitivity(y)
    h = 1e-4
    for j in (0, plant.cell.nq - 1):
        up, down = y.copy(), y.copy()
        up[plant.CURRENT.start + j] += h
        down[plant.CURRENT.start + j] -= h
        m_up, m_down = plant.mechanics(0.0, up), plant.mechanics(0.0, down)
        assert np.allclose((m_up.twist_dot - m_down.twist_dot) / (2 * h), dV[:, j], atol=1e-6)
        assert np.allclose((m_up.F_I - m_down.F_I) / (2 * h), dFI[:, j], atol=1e-5)


def test_the_measurements_are_what_the_sensors_give(plant_and_pose):
    plant, nominal = plant_and_pose
    cell = plant.cell
    y = _random_state(plant, nominal, np.random.default_rng(8))
    mech = plant.mechanics(0.0, y)
    meas = plant.measure(0.0, y, mech)
    assert np.allclose(meas.pose, y[:7], atol=1e-10)  # the FK of the encoders
    assert np.array_equal(meas.F, mech.F) and np.allclose(meas.F_I, cell.internal_wrench(
        plant.pose(y), mech.F))  # fmt: skip
    J1, J2 = cell.arm_jacobians(mech.q)  # Pinocchio's; the plant's from its kernels' FK
    assert np.abs(meas.J[0] - J1).max() <= 1e-12 and np.abs(meas.J[1] - J2).max() <= 1e-12
    noisy = SpatialPlant(cell, sensor_noise=SensorNoise(joint_angle_std=1e-3, force_std=0.5))
    m = noisy.measure(0.0, y, mech)
    assert 0 < np.abs(m.q - mech.q).max() < 0.01 and np.abs(m.F - mech.F).max() > 0.01
    assert np.allclose(m.F_I, cell.internal_wrench(plant.pose(y), m.F))
    assert not np.allclose(m.pose[:3], y[:3], atol=1e-6)  # the FK of the noisy encoders
    with pytest.raises(ParameterError, match="one number"):
        SpatialPlant(cell, sensor_noise=SensorNoise(force_bias=(0.1,) * 6))
    with pytest.raises(ParameterError, match="SpatialCell"):
        SpatialPlant(object())  # type: ignore[arg-type]


def test_an_unforced_run_keeps_the_grasps_closed_and_its_energy_balance(plant_and_pose):
    """RK4 over 10 ms with zero voltages: closure to 1e-10, a unit quaternion, and
    ``E(T) - E(0) = int (tau . qd - qd^T B qd) dt`` (the motors brake the chain)."""
    plant, nominal = plant_and_pose
    quiet = SpatialPlant(plant.cell)
    y = _random_state(quiet, nominal, np.random.default_rng(9))
    v = np.zeros(plant.cell.nq)

    def rate(state: np.ndarray) -> np.ndarray:
        dy, mech = quiet.derivatives(0.0, state[:-1], v)
        power = mech.tau @ mech.qd - mech.qd @ (quiet.cell.reflected_damping * mech.qd)
        return np.concatenate([dy, [power]])

    Y = np.concatenate([y, [0.0]])
    E0 = quiet.mechanical_energy(y)
    h = 2.5e-4  # [s]: the currents' time constant L / R is 3 ms
    for _ in range(40):
        k1 = rate(Y)
        k2 = rate(Y + 0.5 * h * k1)
        k3 = rate(Y + 0.5 * h * k2)
        k4 = rate(Y + h * k3)
        Y = Y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        _, q, _ = quiet.joint_state(Y[:-1])
        assert quiet.cell.closure_residual(q, quiet.pose(Y[:-1])) < 1e-10
    assert abs(np.linalg.norm(Y[3:7]) - 1.0) < 1e-9
    change = quiet.mechanical_energy(Y[:-1]) - E0
    assert abs(change - Y[-1]) < 1e-5 * max(1.0, abs(Y[-1])), (change, Y[-1])
    assert abs(change) > 1e-3  # the run did exchange energy [J]
