"""The hot-path code of issue 8 against independent references.

Every compiled kernel, buffered path and analytic derivative that replaced a NumPy
formulation is checked here against that formulation (written out again in this file) or
against finite differences of the engine's own right-hand side.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from qbss_pin.approximation.qbss import QBSSBasis
from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.adaptive_controller import INPUT_MATRIX, lyapunov_solution
from qbss_pin.control.pd_controller import TaskSpacePID
from qbss_pin.control.trajectories import Lemniscate
from qbss_pin.model.kernels import (
    closed_chain_velocity_block,
    closed_chain_velocity_into,
    condition_numbers,
    internal_force,
    velocity_buffers,
)
from qbss_pin.plant.cooperative_plant import CURRENT, N_STATES, TWIST, CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.kernels import (
    current_sensitivity,
    plant_mechanics_block,
    plant_mechanics_into,
    plant_state_rate,
    plant_state_rate_block,
)
from qbss_pin.plant.measurements import SensorNoise
from qbss_pin.simulation.kernels.stepping import axpy, rk4_combine, state_extremes
from qbss_pin.simulation.loop import _Loop
from qbss_pin.simulation.options import SimulationOptions
from qbss_pin.simulation.sampled import _rk4_plant, _sample_map
from qbss_pin.studies.builders import build_cell, build_controller, build_plant, initial_plant_state
from qbss_pin.studies.scenario import load_scenario

CONTROLLERS = ("full", "observer", "full-filtered")
RNG = np.random.default_rng(8)


@cache
def paper():
    scenario = load_scenario("paper")
    cell = build_cell(scenario)
    return scenario, cell, build_plant(scenario, cell)


def loop_state(plant: CooperativePlant, controller, seed: int = 0) -> np.ndarray:
    """A state off the rest point: moving object, perturbed currents and controller."""
    rng = np.random.default_rng(seed)
    scenario, _, _ = paper()
    y0 = initial_plant_state(scenario, plant)
    z0 = controller.initial_state(plant.measure(0.0, y0, plant.mechanics(0.0, y0)))
    Y = np.concatenate([y0, z0])
    Y[TWIST] = rng.normal(scale=[0.2, 0.2, 0.3])
    Y[CURRENT] += rng.normal(scale=0.3, size=6)
    Y[N_STATES:] += rng.normal(scale=0.01, size=len(z0))
    return Y


def controllers(cell):
    scenario, _, _ = paper()
    out = [build_controller(name, scenario, cell) for name in CONTROLLERS]
    out.append(TaskSpacePID(cell, Lemniscate(), k_internal=100.0))
    return out


# ---------------------------------------------------------------------- structured Jacobian
@pytest.mark.parametrize("voltage_limit", [None, 3.0])
@pytest.mark.parametrize("index", range(4))
def test_jacobian_plant_columns_match_central_differences_of_rhs(index, voltage_limit):
    """The analytic current columns and the differenced pose/twist columns of _Loop.jacobian."""
    scenario, cell, _ = paper()
    plant = CooperativePlant(cell, build_plant(scenario, cell).disturbance, voltage_limit)
    controller = controllers(cell)[index]
    loop = _Loop(plant, controller, SimulationOptions())
    Y = loop_state(plant, controller, seed=index)
    t = 1.3
    J = loop.jacobian(t, Y)
    fd = np.empty((len(Y), N_STATES))
    for k in range(N_STATES):
        h = 1e-6 * max(abs(Y[k]), 1e-2)
        Yp, Ym = Y.copy(), Y.copy()
        Yp[k] += h
        Ym[k] -= h
        fd[:, k] = (loop.rhs(t, Yp) - loop.rhs(t, Ym)) / (2 * h)
    currents = J[:, CURRENT]
    scale = np.abs(fd[:, CURRENT]).max()
    np.testing.assert_allclose(currents, fd[:, CURRENT], rtol=0, atol=1e-6 * scale)
    # the forward-differenced pose and twist columns (as before): first-order accurate
    scale = np.abs(fd[:, :6]).max()
    np.testing.assert_allclose(J[:, :6], fd[:, :6], rtol=0, atol=1e-4 * scale)
    if voltage_limit is not None:  # the test state saturates some voltages
        _, _, v_cmd, _, _ = loop.evaluate(t, Y[:N_STATES], Y[N_STATES:])
        assert np.any(np.abs(v_cmd) >= voltage_limit)


def test_current_sensitivity_is_the_derivative_of_the_mechanics():
    """xdd_o and F_I are linear in the currents: differences of mechanics give them exactly."""
    plant = paper()[2]
    for seed in range(5):
        rng = np.random.default_rng(seed)
        x = np.array([rng.uniform(-0.3, 0.3), rng.uniform(1.5, 1.8), rng.uniform(-0.2, 0.2)])
        y = np.concatenate([x, rng.normal(scale=0.3, size=3), rng.normal(scale=3.0, size=6)])
        dxdd, dFI = plant.current_sensitivity(y)
        base = plant.mechanics(0.7, y)
        for k in range(6):
            yk = y.copy()
            yk[6 + k] += 1.0
            moved = plant.mechanics(0.7, yk)
            np.testing.assert_allclose(
                dxdd[:, k], moved.xdd_o - base.xdd_o, rtol=1e-9, atol=1e-9 * np.abs(dxdd).max()
            )
            fd_FI = internal_force(moved.rho, moved.F) - internal_force(base.rho, base.F)
            np.testing.assert_allclose(dFI[:, k], fd_FI, rtol=1e-8, atol=1e-8 * np.abs(dFI).max())
    assert current_sensitivity.__doc__


# ---------------------------------------------------------------------- buffered mechanics
def test_loop_readings_equal_mechanics_and_measure():
    """The scratch-buffer path of the right-hand side gives the public path's numbers."""
    scenario, cell, _ = paper()
    noisy = CooperativePlant(
        cell, build_plant(scenario, cell).disturbance, sensor_noise=SensorNoise(1e-4, 1e-3, 0.1)
    )
    for plant in (paper()[2], noisy):
        controller = controllers(cell)[0]
        for seed in range(3):
            y = loop_state(plant, controller, seed)[:N_STATES]
            mech, meas = plant._loop_readings(0.42, y)
            mech, meas = mech._asdict(), {k: np.copy(v) for k, v in meas._asdict().items()}
            ref = plant.mechanics(0.42, y)
            for key, value in ref._asdict().items():
                np.testing.assert_array_equal(mech[key], value, err_msg=key)
            for key, value in plant.measure(0.42, y, ref)._asdict().items():
                np.testing.assert_array_equal(meas[key], value, err_msg=key)


def test_velocity_kernel_against_numpy():
    """J, J^-1, A = J_e^-1 J_o and qd = A xd_o against NumPy on Pinocchio's Jacobian."""
    _, cell, _ = paper()
    import pinocchio as pin

    from qbss_pin.model.cooperative_cell import _LWA

    for _ in range(20):
        x = np.array([RNG.uniform(-0.3, 0.3), RNG.uniform(1.5, 1.8), RNG.uniform(-0.2, 0.2)])
        xd = RNG.normal(size=3)
        q = cell.ik(x)
        pin.computeJointJacobians(cell.model, cell.data, q)
        f1, f2 = cell.ee_frame_ids
        J1 = pin.getFrameJacobian(cell.model, cell.data, f1, _LWA)
        J2 = pin.getFrameJacobian(cell.model, cell.data, f2, _LWA)
        out = (np.empty((2, 3, 3)), np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), np.empty(6),
               np.empty((2, 2)))  # fmt: skip
        singular = closed_chain_velocity_into(J1, J2, float(x[2]), cell.grasp_offsets, xd, *out)
        J, J_inv, A, qd, rho = out
        assert singular == 0
        packed = velocity_buffers()  # the packed variant of the hot path: the same values
        state = np.concatenate([x, xd])  # the pose and twist, as the plant state starts
        assert closed_chain_velocity_block(J1, J2, state, cell.grasp_offsets, packed.block) == 0
        for view, array in zip(packed[1:], out, strict=True):
            np.testing.assert_array_equal(view, array)
        J_e = cell.jacobian_ee_in_world(q)
        np.testing.assert_array_equal(J[0], J_e[:3, :3])
        np.testing.assert_array_equal(J[1], J_e[3:, 3:])
        np.testing.assert_allclose(J_inv[0] @ J[0], np.eye(3), atol=1e-12)
        A_np = np.linalg.solve(J_e, cell.grasp_matrix(x))
        np.testing.assert_allclose(A.reshape(6, 3), A_np, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(qd, A_np @ xd, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rho, cell._rho(x[2]), rtol=0, atol=1e-15)


def test_packed_plant_kernels_equal_the_unpacked_ones_bitwise():
    """plant_state_rate_block and plant_mechanics_block (one block argument each) compute
    exactly what plant_state_rate and plant_mechanics_into compute from separate arrays."""
    _, cell, plant = paper()
    for seed in range(5):
        y = loop_state(plant, build_controller("full", *paper()[:2]), seed)[:N_STATES]
        q = cell.ik(y[:3])
        velocity = velocity_buffers()
        _, J_inv, A, qd, rho, M, h, b1, b2 = cell.chain_terms(q, float(y[2]), y[3:6], velocity)
        v, tau_d = RNG.normal(size=6), RNG.normal(size=6)
        consts, motors = plant._constants, plant._motor_table
        packed, unpacked = np.empty(12), np.empty(12)
        plant_state_rate_block(velocity.block, M, h, b1, b2, y, v, tau_d, consts, motors, packed)
        plant_state_rate(J_inv, A, qd, M, h, b1, b2, rho, y[3:6], y[6:12], v, tau_d, consts,
                         motors, unpacked)  # fmt: skip
        np.testing.assert_array_equal(packed, unpacked)
        block = np.empty(21)
        plant_mechanics_block(velocity.block, M, h, b1, b2, y, tau_d, consts, motors, block)
        outs = [np.empty(6), np.empty(3), np.empty(6), np.empty(6)]
        plant_mechanics_into(J_inv, A, qd, M, h, b1, b2, rho, float(y[5]), y[6:12], tau_d,
                             consts, motors, *outs)  # fmt: skip
        np.testing.assert_array_equal(block, np.concatenate(outs))


def test_singular_arm_is_named_by_the_velocity_kernel():
    J1 = np.zeros((6, 6))
    J2 = np.zeros((6, 6))
    J2[[0, 1, 5], 3:] = np.eye(3)
    out = [np.empty((2, 3, 3)), np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), np.empty(6)]
    singular = closed_chain_velocity_into(
        J1, J2, 0.0, np.zeros((2, 2)), np.ones(3), *out, np.empty((2, 2))
    )
    assert singular == 1
    assert np.all(out[3][:3] == 0.0)


# ---------------------------------------------------------------------- controller laws
def numpy_law(ctrl, t, z, meas):
    """The controllers' previous NumPy formulation: ``(v, dz, signals)``."""
    g = ctrl.gains
    x_d, xd_d, xdd_d = ctrl.trajectory.evaluate(t)
    F_Ic = g.k_internal * (ctrl.F_Id - meas.F_I) + ctrl.F_Id if hasattr(ctrl, "gains") else None
    if ctrl.name in ("full", "full-filtered"):
        e, e_dot = meas.x_o - x_d, meas.xd_o - xd_d
        Z, _ = ctrl.regressor.evaluate(t, e, e_dot)
        W = z.reshape(-1, 3)
        sigma_hat = W.T @ Z
        u = xdd_d - g.K_v * e_dot - g.K_p * e - sigma_hat
        if ctrl.name == "full":  # (19): x^T E B
            weighted = ctrl.EB[:3].T @ e + ctrl.EB[3:].T @ e_dot
        else:  # (68) with R = e
            weighted = e_dot + g.mu * e
        W_dot = ctrl.adaptation_gain[:, None] * (
            ctrl.adaptation_sign * np.outer(Z, weighted) - ctrl.kappa * W
        )
        dz, signals = W_dot.reshape(-1), {"u": u, "sigma_hat": sigma_hat}
    else:  # observer
        e = meas.x_o - x_d
        x_tilde = e - z[:3]
        e_hat_dot = z[3:6] + g.L_v * x_tilde
        R = e + x_tilde
        Z, Z_dot = ctrl.regressor.evaluate(t, e, e_hat_dot)
        gain, s = ctrl.adaptation_gain, ctrl.adaptation_sign
        W2 = z[6:].reshape(-1, 3)
        sigma_hat = s * float(gain @ (Z * Z)) * R + W2.T @ Z
        W = W2 if ctrl.kappa == 0.0 else s * np.outer(gain * Z, R) + W2
        position = e if ctrl.position_error == "measured" else z[:3]  # (36): K_p e_hat
        u = xdd_d - g.K_v * e_hat_dot - g.K_p * position - sigma_hat
        W2_dot = s * np.outer(gain * (g.mu * Z - Z_dot), R)
        if ctrl.kappa:
            W2_dot -= ctrl.kappa * gain[:, None] * W
        dz = np.concatenate([e_hat_dot, g.L_p * x_tilde, W2_dot.reshape(-1)])
        signals = {"u": u, "sigma_hat": sigma_hat, "velocity_estimate": e_hat_dot}
    v = ctrl.cell.task_space_voltages_from_jacobians(meas.J, meas.x_o[2], u, F_Ic)
    return v, dz, signals


@pytest.mark.parametrize("basis_input", ["time", "phase", "error"])
@pytest.mark.parametrize("kappa", [0.0, 0.4])
@pytest.mark.parametrize("sign", [1, -1])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_compiled_laws_equal_the_numpy_formulation(name, sign, kappa, basis_input):
    scenario, cell, plant = paper()
    scenario = dataclasses.replace(
        scenario,
        adaptation=dataclasses.replace(scenario.adaptation, kappa=kappa),
        approximator=dataclasses.replace(scenario.approximator, basis_input=basis_input),
    )
    ctrl = build_controller(name, scenario, cell, adaptation_sign=sign)
    Y = loop_state(plant, ctrl, seed=3)
    Y[N_STATES:] = RNG.normal(scale=0.5, size=ctrl.n_states)
    t = 2.7
    meas = plant.measure(t, Y[:N_STATES], plant.mechanics(t, Y[:N_STATES]))
    z = Y[N_STATES:]
    v, dz = ctrl.evaluate(t, z, meas)
    v_ref, dz_ref, signals_ref = numpy_law(ctrl, t, z, meas)
    np.testing.assert_allclose(v, v_ref, rtol=1e-13, atol=1e-12 * np.abs(v_ref).max())
    np.testing.assert_allclose(dz, dz_ref, rtol=1e-13, atol=1e-12 * np.abs(dz_ref).max())
    signals = ctrl.signals(t, z, meas)
    for key, value in signals_ref.items():
        np.testing.assert_allclose(signals[key], value, rtol=1e-13, atol=1e-13, err_msg=key)


@pytest.mark.parametrize("name", ["full", "full-filtered"])
def test_law_parameters_follow_attribute_changes(name):
    scenario, cell, plant = paper()
    ctrl = build_controller(name, scenario, cell)
    Y = loop_state(plant, ctrl, seed=4)
    meas = plant.measure(1.0, Y[:N_STATES], plant.mechanics(1.0, Y[:N_STATES]))
    z = Y[N_STATES:]
    ctrl.kappa, ctrl.adaptation_sign = 0.3, -1
    ctrl.gains = dataclasses.replace(ctrl.gains, k_v=7.0, k_internal=3.0, mu=4.0)
    v, dz = ctrl.evaluate(1.0, z, meas)
    v_ref, dz_ref, _ = numpy_law(ctrl, 1.0, z, meas)
    np.testing.assert_allclose(v, v_ref, rtol=1e-13, atol=1e-12 * np.abs(v_ref).max())
    np.testing.assert_allclose(dz, dz_ref, rtol=1e-13, atol=1e-12 * np.abs(dz_ref).max())


def test_full_recomputes_its_lyapunov_solution_when_the_gains_change():
    scenario, cell, _ = paper()
    controller = build_controller("full", scenario, cell)
    gains = dataclasses.replace(controller.gains, k_v=7.0, gamma=30.0)
    controller.gains = gains
    E = lyapunov_solution(gains, controller.Q)
    np.testing.assert_array_equal(controller.E, E)
    # E solves (22) for the new error dynamics: A^T E + E A + Q = 0
    K_p, K_v = gains.K_p, gains.K_v
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-K_p * np.eye(3), -K_v * np.eye(3)]])
    np.testing.assert_allclose(A.T @ E + E @ A + np.eye(6), 0.0, atol=1e-10)
    # the law weights the error by (E B)^T of the new gains, as a controller built with them
    fresh = build_controller("full", scenario, cell)
    assert not np.allclose(fresh._weighting, controller._weighting)
    fresh.gains = gains
    np.testing.assert_array_equal(controller._weighting, fresh._weighting)
    np.testing.assert_array_equal(controller._weighting, (E @ INPUT_MATRIX).T)


def test_pid_law_equals_numpy_and_follows_gain_changes():
    _, cell, plant = paper()
    pid = TaskSpacePID(cell, Lemniscate(), kp=[1e3, 2e3, 3e3], kd=50.0, ki=[10.0, 0.0, 5.0])
    pid.kd = np.array([-5.0, 7.0, 1.0])  # set after construction (as a test device does)
    y = loop_state(plant, pid, seed=5)[:N_STATES]
    meas = plant.measure(0.9, y, plant.mechanics(0.9, y))
    z = RNG.normal(size=3)
    v, dz = pid.evaluate(0.9, z, meas)
    x_d, xd_d, xdd_d = Lemniscate().evaluate(0.9)
    error = x_d - meas.x_o
    u = xdd_d + pid.kp * error + pid.kd * (xd_d - meas.xd_o) + pid.ki * z
    F_Ic = pid.k_internal * (pid.F_Id - meas.F_I) + pid.F_Id
    v_ref = cell.task_space_voltages_from_jacobians(meas.J, meas.x_o[2], u, F_Ic)
    np.testing.assert_array_equal(dz, error)
    np.testing.assert_allclose(v, v_ref, rtol=1e-14, atol=1e-12 * np.abs(v_ref).max())


# ---------------------------------------------------------------------- regressor, basis
@pytest.mark.parametrize(
    "params", [{}, {"N": 5, "p": 2, "alpha": 0.1, "beta": 0.3, "q": 0.7}, {"N": 40, "q": 1.0}]
)
def test_scalar_qbss_path_equals_vectorised(params):
    basis = QBSSBasis(**params)
    for t in np.r_[np.linspace(0.0, 1.0, 41), -0.2, 1.4]:
        values, derivs = basis.values_and_derivatives(t)
        v1, d1 = basis.values_and_derivatives_at(float(t))
        np.testing.assert_allclose(v1, values, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(d1, derivs, rtol=1e-12, atol=1e-13 * np.abs(derivs).max())


class PlainBasis:
    """A basis without the scalar fast path (the regressor falls back to the vectorised one)."""

    name = "plain"

    def __init__(self, basis: QBSSBasis):
        self.n_terms = basis.n_terms
        self._basis = basis

    def values_and_derivatives(self, t):
        return self._basis.values_and_derivatives(t)


@pytest.mark.filterwarnings("ignore::qbss_pin.approximation.regressor.TimeScaleWarning")
@pytest.mark.parametrize("basis_input", ["time", "phase"])
def test_regressor_fast_path_equals_vectorised_basis(basis_input):
    fast = Regressor(QBSSBasis(), basis_input=basis_input, time_scale=20.0)
    plain = Regressor(PlainBasis(QBSSBasis()), basis_input=basis_input, time_scale=20.0)
    e = np.zeros(3)
    for t in (0.0, 3.3, 19.9, 25.0):
        Z, Z_dot = fast.evaluate(t, e, e)
        Z_ref, Z_dot_ref = plain.evaluate(t, e, e)
        np.testing.assert_allclose(Z, Z_ref, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(Z_dot, Z_dot_ref, rtol=1e-12, atol=1e-15)
        s, s_dot = fast.inputs(t, e, e)
        assert s.shape == (3,) and s_dot.shape == (3,)


# ---------------------------------------------------------------------- checks and recording
def test_condition_numbers_against_numpy():
    for k in range(500):
        J = RNG.normal(size=(2, 3, 3))
        if k % 2:
            U, S, Vt = np.linalg.svd(J[0])
            S[2] = S[0] * 10.0 ** -RNG.uniform(0, 6)
            J[0] = U @ np.diag(S) @ Vt
        expected = [np.linalg.cond(J[0]), np.linalg.cond(J[1])]
        np.testing.assert_allclose(condition_numbers(J), expected, rtol=1e-8)
    singular = np.stack([np.eye(3), np.diag([1.0, 1.0, 0.0])])
    assert condition_numbers(singular).tolist() == [1.0, np.inf]
    broken = np.stack([np.eye(3), np.eye(3)])
    broken[0, 1, 1] = np.nan  # a Jacobian of a state gone wrong is never well conditioned
    assert condition_numbers(broken).tolist() == [np.inf, 1.0]


def test_closure_residual_against_pose_formula():
    _, cell, _ = paper()
    for _ in range(20):
        x = np.array([RNG.uniform(-0.3, 0.3), RNG.uniform(1.5, 1.8), RNG.uniform(-0.2, 0.2)])
        q = cell.ik(x)
        dq = RNG.normal(scale=1e-4, size=6)
        ee = cell.end_effector_poses(q + dq)
        grasp = cell.grasp_poses(x)
        err = ee - grasp
        err[:, 2] = np.remainder(err[:, 2] + np.pi, 2 * np.pi) - np.pi
        expected = max(np.hypot(err[:, 0], err[:, 1]).max(), np.abs(err[:, 2]).max())
        assert cell.closure_residual(q + dq, x) == pytest.approx(expected, rel=1e-9)
        assert cell.closure_residual(q, x) < 1e-12


def test_state_extremes_against_numpy():
    for n in (12, 15, 111):
        Y = RNG.normal(scale=3.0, size=n)
        total, speed, omega, current, controller = state_extremes(Y)
        assert total == pytest.approx(Y.sum(), rel=1e-12)
        assert speed == pytest.approx(np.hypot(Y[3], Y[4]), rel=1e-15)
        assert omega == abs(Y[5])
        assert current == np.abs(Y[6:12]).max()
        assert controller == (np.abs(Y[12:]).max() if n > 12 else 0.0)
    Y[40] = np.nan
    assert not np.isfinite(state_extremes(Y)[0])


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize(
    ("saturated", "substeps", "noisy"), [(False, 1, False), (True, 3, False), (False, 1, True)]
)
def test_sample_map_reuses_the_first_stage_bitwise(name, saturated, substeps, noisy):
    """The sample map takes RK4's first stage from the controller's mechanics: the same
    next state, bit for bit, as RK4 evaluating every stage itself (also with saturated
    voltages, several RK4 steps per sample, and noisy sensors: the measurements are noisy,
    the mechanics they came from are not)."""
    scenario, cell, _ = paper()
    controller = build_controller(name, scenario, cell)
    noise = SensorNoise(joint_angle_std=1e-3, twist_std=1e-2, force_std=0.5) if noisy else None
    plant = CooperativePlant(cell, PaperDisturbance(), sensor_noise=noise)
    Y = loop_state(plant, controller, seed=3)
    t, period = 0.37, 1e-3
    y, z = Y[:N_STATES], Y[N_STATES:]
    if saturated:  # half the largest commanded voltage: some motors saturate
        limit = 0.5 * np.max(np.abs(_Loop(plant, controller, SimulationOptions()).evaluate(
            t, y, z)[2]))  # fmt: skip
        plant = CooperativePlant(cell, PaperDisturbance(), voltage_limit=limit, sensor_noise=noise)
    loop = _Loop(plant, controller, SimulationOptions(mode="sampled", rate=1000.0))
    _, _, v_cmd, v, dz = loop.evaluate(t, y, z)
    assert saturated == (not np.array_equal(v, v_cmd))
    y_next = _rk4_plant(plant, t, y.copy(), np.asarray(v, float), period / substeps, substeps)
    n = loop.n_rhs
    Y_next = _sample_map(loop, t, Y, period, substeps)
    np.testing.assert_array_equal(Y_next[:N_STATES], y_next)
    np.testing.assert_array_equal(Y_next[N_STATES:], z + period * dz)
    assert loop.n_rhs - n == 4 * substeps - 1  # one stage came from the measurements


def test_rk4_kernels_equal_numpy_bitwise():
    y, k1, k2, k3, k4 = RNG.normal(size=(5, 12))
    h = 2.5e-4
    np.testing.assert_array_equal(axpy(0.5 * h, k1, y), y + 0.5 * h * k1)
    np.testing.assert_array_equal(
        rk4_combine(y, h, k1, k2, k3, k4), y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    )


def test_sampled_and_continuous_runs_complete_with_the_fast_paths():
    """A short run of each mode records finite, closed-loop samples (smoke test)."""
    scenario, cell, plant = paper()
    from qbss_pin.simulation.engine import simulate

    y0 = initial_plant_state(scenario, plant)
    for options in (
        SimulationOptions(t_final=0.05),
        SimulationOptions(t_final=0.05, mode="sampled", rate=1000.0),
    ):
        ctrl = build_controller("observer", scenario, cell)
        if options.mode == "sampled":
            ctrl.gains = dataclasses.replace(ctrl.gains, k_internal=0.3)
        result = simulate(plant, ctrl, y0, options)
        assert result.completed
        assert np.all(np.isfinite(result.x_o)) and result.closure_residual.max() < 1e-12
        assert result.t[-1] == pytest.approx(0.05)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_evaluate_recorded_equals_evaluate_and_signals(name):
    """The one-evaluation path of the recording against the two separate calls."""
    from qbss_pin.control.controller import Controller

    scenario, cell, plant = paper()
    ctrl = build_controller(name, scenario, cell)
    Y = loop_state(plant, ctrl, seed=3)
    y, z = Y[:N_STATES], Y[N_STATES:]
    meas = plant.measure(0.37, y, plant.mechanics(0.37, y))
    v, dz, signals = ctrl.evaluate_recorded(0.37, z, meas)
    v_ref, dz_ref, signals_ref = Controller.evaluate_recorded(ctrl, 0.37, z, meas)
    np.testing.assert_array_equal(v, v_ref)
    np.testing.assert_array_equal(dz, dz_ref)
    assert signals.keys() == signals_ref.keys()
    for key in signals:
        np.testing.assert_array_equal(signals[key], signals_ref[key])


def test_jacobian_reuses_the_last_rhs_only_at_the_same_point():
    scenario, cell, plant = paper()
    ctrl = build_controller("full", scenario, cell)
    loop = _Loop(plant, ctrl, SimulationOptions(t_final=1.0))
    Y = loop_state(plant, ctrl, seed=4)
    f = loop.rhs(0.2, Y)
    np.testing.assert_array_equal(loop._rhs_at(0.2, Y), f)
    assert loop._rhs_at(0.2, Y) is not f  # a copy: the solver may keep the other
    other = Y.copy()
    other[0] += 1e-9
    n = loop.n_rhs
    loop._rhs_at(0.2, other)
    loop._rhs_at(0.3, other)
    assert loop.n_rhs == n + 2  # a new point or a new time is evaluated
    loop.rhs(0.2, Y)  # as BDF does: f at the point, Newton iterates, then the Jacobian there
    for k in range(3):
        loop.rhs(0.2, Y + 1e-6 * (k + 1))
    n = loop.n_rhs
    J_reused = loop.jacobian(0.2, Y)
    assert loop.n_rhs == n + 6  # the six pose and twist columns only: f0 was reused
    loop._recent_rhs.clear()
    np.testing.assert_array_equal(loop.jacobian(0.2, Y), J_reused)
    # only the first evaluation at a new time is kept (the Newton iterations repeat the time)
    loop.rhs(0.4, Y)
    loop.rhs(0.4, other)
    n = loop.n_rhs
    loop._rhs_at(0.4, Y)
    assert loop.n_rhs == n
    loop._rhs_at(0.4, other)
    assert loop.n_rhs == n + 1
