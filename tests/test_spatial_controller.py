"""The ``full`` law on six task axes (issue 27, step 4 of the design, first part).

- the law against its pieces: per-axis Lyapunov weights equal to the planar controller's,
  the voltage map (17) putting exactly ``u`` on the object through the closed chain and an
  internal ``F_Ic`` none, the adaptation (19) as ``Gamma^-1 Z r^T``;
- the posture term of a redundant arm: in the null space of each arm's Jacobian, and its leak
  into the object wrench measured against the task wrench;
- a short closed-loop run on the UR5 pair (RK4, the spatial plant): the pose error falls.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import qbss_pin as qp
from qbss_pin.control.spatial_adaptive_controller import (
    SpatialFilteredErrorController,
    SpatialFullStateController,
    SpatialObserverController,
)
from qbss_pin.control.spatial_trajectories import ConstantPlacement
from qbss_pin.errors import ParameterError
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.spatial_plant import SpatialPlant

_REGRESSOR = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)


def _setup(name: str, cls=SpatialFullStateController, **kwargs):
    described = load_spatial_cell_description(name)
    cell = described.build()
    plant = SpatialPlant(cell, voltage_limit=48.0)
    path = ConstantPlacement(described.nominal_pose)
    controller = cls(cell, path, _REGRESSOR, **kwargs)
    return described, cell, plant, controller


def _measure(plant: SpatialPlant, y: np.ndarray):
    return plant.measure(0.0, y, plant.mechanics(0.0, y))


def test_the_law_is_the_planar_law_per_axis_and_the_voltage_map_puts_u_on_the_object():
    gains = qp.ControlGains(k_v=15.0, mu=10.0)
    described, cell, plant, ctl = _setup(
        "panda-pair-spatial", gains=gains, rotation_gains=qp.ControlGains(k_v=16.0, mu=8.0),
        adaptation_gain=1e3,
    )  # fmt: skip
    planar = qp.FullStateController(
        qp.build_cell(qp.load_scenario("paper")),
        qp.build_trajectory(qp.load_scenario("paper")),
        qp.build_regressor(qp.load_scenario("paper")),
        gains=gains,
    )
    assert np.allclose(ctl.error_weights[:3], planar.EB[0, 0])
    assert np.allclose(ctl.rate_weights[:3], planar.EB[3, 0])
    assert np.allclose(ctl.K_p[:3], gains.K_p) and np.allclose(ctl.K_v[3:], 21.0)
    rng = np.random.default_rng(1)
    offset = pin.SE3(pin.exp3(rng.normal(0, 0.05, 3)), rng.normal(0, 0.01, 3))
    y = plant.initial_state(described.nominal_pose * offset, twist=rng.normal(0, 0.1, 6))
    meas = _measure(plant, y)
    z = rng.normal(0.0, 0.1, ctl.n_states)
    law = ctl.law(0.3, z, meas)
    pose = plant.pose(y)
    # (17): the object-space wrench of the voltages is u (the F_Ic part is internal)
    assert np.allclose(cell.object_wrench_of_torques(meas.q, law["v"], pose), law["u"], atol=1e-9)
    # (11) and (19) against their definitions
    Z = ctl.regressor_values(0.3, law["e"], law["e_dot"])
    W = z.reshape(ctl.n_z, 6)
    assert np.allclose(law["sigma_hat"], W.T @ Z)
    assert np.allclose(law["u"], -ctl.K_v * law["e_dot"] - ctl.K_p * law["e"] - W.T @ Z)
    r = ctl.error_weights * law["e"] + ctl.rate_weights * law["e_dot"]
    assert np.allclose(law["W_dot"], (1e3 * np.outer(Z, r)).reshape(-1))
    assert np.allclose(law["e"], cell.pose_error(pose, described.nominal_pose))


def test_the_filtered_and_observer_laws_are_68_and_69_per_axis():
    gains, rot = qp.ControlGains(k_v=15.0, mu=10.0), qp.ControlGains(k_v=16.0, mu=8.0)
    described, cell, plant, filtered = _setup(
        "ur5-pair-spatial", SpatialFilteredErrorController, gains=gains, rotation_gains=rot,
        adaptation_gain=1e3,
    )  # fmt: skip
    rng = np.random.default_rng(2)
    offset = pin.SE3(pin.exp3(rng.normal(0, 0.05, 3)), rng.normal(0, 0.01, 3))
    y = plant.initial_state(described.nominal_pose * offset, twist=rng.normal(0, 0.1, 6))
    meas = _measure(plant, y)
    law = filtered.law(0.4, np.zeros(filtered.n_states), meas)
    Z = filtered.regressor_values(0.4, law["e"], law["e_dot"])
    mu = np.array([10.0] * 3 + [8.0] * 3)
    assert np.allclose(law["W_dot"], (1e3 * np.outer(Z, law["e_dot"] + mu * law["e"])).ravel())
    observer = SpatialObserverController(cell, filtered.trajectory, _REGRESSOR, gains=gains,
                                         rotation_gains=rot, adaptation_gain=1e3)  # fmt: skip
    z0 = observer.initial_state(meas)
    assert observer.n_states == 12 + 66 * 6
    assert np.allclose(observer.law(0.0, z0, meas)["sigma_hat"], 0.0, atol=1e-12)  # W_hat(0) = 0
    z = z0 + np.concatenate([rng.normal(0, 1e-3, 6), rng.normal(0, 1e-2, 6),
                             rng.normal(0, 1e-3, 396)])  # fmt: skip
    t = 0.4
    out = observer.law(t, z, meas)
    e, e_hat = out["e"], z[:6]
    x_tilde = e - e_hat
    assert np.allclose(out["e_hat_dot"], z[6:12] + observer.L_v * x_tilde)  # (37)
    assert np.allclose(out["dz"][6:12], observer.L_p * x_tilde)
    # (68)-(69): d/dt (Gamma^-1 Z R^T + W_2) = Gamma^-1 Z (R_dot + mu R)^T for any R_dot
    R = e + x_tilde
    e_dot = cell.twist_error(meas.twist, np.zeros(6))
    R_dot = 2.0 * e_dot - out["e_hat_dot"]
    Z, Z_dot = observer._regressor_and_rate(t, e, out["e_hat_dot"])
    W2_dot = out["dz"][12:].reshape(66, 6)
    dW = 1e3 * (np.outer(Z_dot, R) + np.outer(Z, R_dot)) + W2_dot
    assert np.allclose(dW, 1e3 * np.outer(Z, R_dot + mu * R))
    W = 1e3 * np.outer(Z, R) + z[12:].reshape(66, 6)
    assert np.allclose(out["sigma_hat"], W.T @ Z)
    assert np.allclose(out["u"], -observer.K_v * out["e_hat_dot"] - observer.K_p * e_hat - W.T @ Z)


def test_the_posture_term_stays_in_each_arms_null_space_and_its_leak_is_measured():
    described, cell, plant, ctl = _setup(
        "panda-pair-spatial", posture_gain=5.0, posture_damping=1.0
    )
    y = plant.initial_state(described.nominal_pose, self_motion=[0.3, -0.2])
    y[plant.SELF_MOTION_RATE] = [0.5, -0.4]
    meas = _measure(plant, y)
    v0 = ctl.posture_voltages(meas)
    assert np.abs(v0).max() > 0.1  # it acts [V]
    for J, s in zip(meas.J, cell.arm_slices, strict=True):
        assert np.linalg.norm(np.linalg.pinv(J.T) @ v0[s]) < 1e-10  # J^+T N^T = 0
    # the kinematic projector leaks into the object wrench (section 5): measured against task
    # voltages of the same norm, ||J_o^T Jbar_e^T v_0|| / ||J_o^T Jbar_e^T v_task||: 0.024 here,
    # up to 0.09 at random self-motions (above the "few per cent" of the design, section 5)
    pose = plant.pose(y)
    leak = np.linalg.norm(cell.object_wrench_of_torques(meas.q, v0, pose))
    v_task = cell.voltage_map(
        meas.q, pose, np.array([1.0, -1.0, 0.5, 0.2, -0.3, 0.1]), np.zeros(12)
    )
    v_task *= np.linalg.norm(v0) / np.linalg.norm(v_task)
    task = np.linalg.norm(cell.object_wrench_of_torques(meas.q, v_task, pose))
    assert 1e-4 < leak / task < 0.15
    _, ur5, _, none = _setup("ur5-pair-spatial", posture_gain=5.0)
    y = SpatialPlant(ur5).initial_state(load_spatial_cell_description("ur5-pair-spatial")
                                        .nominal_pose)  # fmt: skip
    assert np.allclose(none.posture_voltages(_measure(SpatialPlant(ur5), y)), 0.0, atol=1e-9)


@pytest.mark.parametrize(
    "cls", [SpatialFullStateController, SpatialFilteredErrorController, SpatialObserverController]
)
def test_a_short_closed_loop_run_reduces_the_pose_error(cls):
    # the ur5-pair scenario's gains; K_I small enough for explicit steps of 2 ms (the
    # continuous internal-force loop with K_I = 100 is stiff: the engine's BDF takes it)
    with pytest.warns(qp.GainConditionWarning):
        gains = qp.ControlGains(k_v=45.0, mu=80.0, k_internal=0.3)
    described, cell, plant, ctl = _setup("ur5-pair-spatial", cls, gains=gains, adaptation_gain=0.0)
    offset = pin.SE3(pin.exp3(np.array([0.0, 0.03, 0.03])), np.array([0.01, -0.01, 0.01]))
    y = plant.initial_state(described.nominal_pose * offset)
    n = plant.n_states

    def rate(Y: np.ndarray, t: float) -> np.ndarray:
        y, z = Y[:n], Y[n:]
        mech = plant.mechanics(t, y)
        v, dz = ctl.evaluate(t, z, plant.measure(t, y, mech))
        v = plant.drive_voltages(plant.saturate(v), mech.qd)
        dy = np.concatenate([plant.pose_rate(y), mech.twist_dot,
                             plant.current_derivative(y, mech.qd, v)])  # fmt: skip
        return np.concatenate([dy, dz])

    def error(Y: np.ndarray) -> np.ndarray:
        return cell.pose_error(plant.pose(Y[:n]), described.nominal_pose)

    Y = np.concatenate([y, ctl.initial_state(_measure(plant, y))])
    e0 = error(Y)
    h, t = 2e-3, 0.0  # [s]
    for _ in range(60):
        k1 = rate(Y, t)
        k2 = rate(Y + 0.5 * h * k1, t + 0.5 * h)
        k3 = rate(Y + 0.5 * h * k2, t + 0.5 * h)
        k4 = rate(Y + h * k3, t + h)
        Y = Y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    e = error(Y)
    assert np.linalg.norm(e[:3]) < 0.8 * np.linalg.norm(e0[:3])  # [m], in 0.12 s
    assert np.linalg.norm(e[3:]) < 0.4 * np.linalg.norm(e0[3:])  # [rad]


def test_bad_input_is_refused():
    described = load_spatial_cell_description("ur5-pair-spatial")
    cell = described.build()
    path = ConstantPlacement(described.nominal_pose)
    with pytest.raises(ParameterError, match="SpatialCell"):
        SpatialFullStateController(qp.build_cell(qp.load_scenario("paper")), path, _REGRESSOR)
    with pytest.raises(ParameterError, match="internal"):
        SpatialFullStateController(cell, path, _REGRESSOR, F_Id=np.ones(12))
    with pytest.raises(ParameterError, match="adaptation_gain"):
        SpatialFullStateController(cell, path, _REGRESSOR, adaptation_gain=np.ones(5))
    squeeze = np.zeros(12)
    squeeze[1], squeeze[7] = 5.0, -5.0  # equal and opposite along the grasp line (y) [N]
    SpatialFullStateController(cell, path, _REGRESSOR, F_Id=squeeze)  # internal: accepted
