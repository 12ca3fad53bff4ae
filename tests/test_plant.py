"""The electrically driven plant: motor electrics, initial state, power balance, sensors.

References written here, independent of the package: a fine RK4 of the blocked-rotor
circuit against its analytic first-order solution; the motor model of one joint
(:meth:`DCMotor.current_rate`) against the vectorised plant; the statics of the holding
state; the power balance of motors and mechanics, with ``dE/dt`` taken as a central finite
difference (Richardson-extrapolated) of :meth:`CooperativeCell.mechanical_energy` along the
plant's own flow integrated by an RK4 written here; reproducibility and statistics of the
sensor noise; voltage saturation and parameter validation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbss_pin.control.pd_controller import TaskSpacePID
from qbss_pin.control.trajectories import Lemniscate
from qbss_pin.errors import ParameterError, UnreachablePoseError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.kernels import internal_force
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.resources import urdf_path
from qbss_pin.model.rigid_object import RigidObject
from qbss_pin.plant.cooperative_plant import CURRENT, POSE, TWIST, CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.measurements import SensorNoise
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.options import SimulationOptions

POWER_REL_TOL = 1e-6  # acceptance: |residual| / |v . I|


@pytest.fixture(scope="module")
def cell() -> CooperativeCell:
    return CooperativeCell.default()


@pytest.fixture(scope="module")
def x_start() -> np.ndarray:
    """The default scenario's initial object pose (DESIGN section 4)."""
    return Lemniscate().evaluate(0.0)[0] + np.array([0.05, -0.05, 0.0])


def reachable_poses(cell: CooperativeCell, n: int, seed: int) -> list[np.ndarray]:
    """n well-conditioned object poses around the lemniscate."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        x = np.array([rng.uniform(-0.5, 0.5), rng.uniform(1.4, 1.9), rng.uniform(-0.3, 0.3)])
        try:
            q = cell.ik(x)
        except UnreachablePoseError:
            continue
        if cell.jacobian_condition_numbers(q).max() < 1e3:
            out.append(x)
    return out


def rk4_plant(plant: CooperativePlant, t: float, y: np.ndarray, v: np.ndarray, h: float):
    """One RK4 step of the plant with the voltages ``v`` held (``h`` may be negative)."""

    def f(s, w):
        return plant.derivatives(s, w, v)[0]

    k1 = f(t, y)
    k2 = f(t + 0.5 * h, y + 0.5 * h * k1)
    k3 = f(t + 0.5 * h, y + 0.5 * h * k2)
    k4 = f(t + h, y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# ---------------------------------------------------------------------- blocked rotor


@pytest.mark.parametrize(
    "motor", [DCMotor(), DCMotor(resistance=2.5, inductance=1.2e-2, back_emf_constant=0.1)]
)
@pytest.mark.parametrize("voltage", [12.0, -5.0])
def test_blocked_rotor_step_matches_first_order_solution(motor: DCMotor, voltage: float):
    R, L = motor.resistance, motor.inductance
    time_constant = L / R
    if motor == DCMotor():
        assert time_constant == pytest.approx(4.8e-3 / 1.6, rel=1e-14)  # 3 ms (DESIGN 3)

    def analytic(t):
        return voltage / R * (1.0 - math.exp(-R * t / L))

    def rate(current):
        return motor.current_rate(current, voltage, joint_rate=0.0)

    # initial slope v / L: the tangent at 0 reaches the final value v / R after L / R
    assert rate(0.0) == pytest.approx(voltage / L, rel=1e-14)
    assert rate(voltage / R) == pytest.approx(0.0, abs=1e-12 * abs(voltage) / L)

    h = time_constant / 1000.0
    current, t, worst = 0.0, 0.0, 0.0
    for step in range(1, 8001):  # 8 time constants
        k1 = rate(current)
        k2 = rate(current + 0.5 * h * k1)
        k3 = rate(current + 0.5 * h * k2)
        k4 = rate(current + h * k3)
        current += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t = step * h
        worst = max(worst, abs(current - analytic(t)))
        if step % 250 == 0:
            assert motor.blocked_rotor_current(voltage, t) == pytest.approx(
                analytic(t), rel=1e-12, abs=1e-15
            )
    assert worst < 1e-10 * abs(voltage) / R
    # time constant: 1 - 1/e of the final value after L / R; final value v / R
    assert motor.blocked_rotor_current(voltage, time_constant) == pytest.approx(
        (1.0 - math.exp(-1.0)) * voltage / R, rel=1e-12
    )
    assert motor.blocked_rotor_current(voltage, 0.0) == 0.0
    assert motor.blocked_rotor_current(voltage, 60.0 * time_constant) == pytest.approx(
        voltage / R, rel=1e-14
    )
    assert current == pytest.approx(voltage / R, rel=2.0 * math.exp(-8.0))


def test_plant_current_derivative_equals_motor_model_per_joint():
    """Six different motors, so a vectorisation or ordering error cannot hide."""
    motors = [
        DCMotor(
            resistance=1.0 + 0.3 * j,
            inductance=(2.0 + j) * 1e-3,
            back_emf_constant=0.1 + 0.05 * j,
            torque_constant=0.2 + 0.02 * j,
            gear_ratio=0.01 * (1 + j % 3),
        )
        for j in range(6)
    ]
    cell = CooperativeCell(
        arm_urdfs=(urdf_path("arm_left"), urdf_path("arm_right")),
        base_poses=((-0.7, 0.5, 0.0), (0.7, 0.5, 0.0)),
        rigid_object=RigidObject.box(1.0, (0.5, 0.1, 0.05)),
        motors=motors,
    )
    plant = CooperativePlant(cell, PaperDisturbance())
    rng = np.random.default_rng(11)
    for x in reachable_poses(cell, 20, seed=5):
        y = np.concatenate([x, rng.uniform(-0.5, 0.5, 3), rng.uniform(-5.0, 5.0, 6)])
        v = rng.uniform(-30.0, 30.0, 6)
        t = float(rng.uniform(0.0, 10.0))
        mech = plant.mechanics(t, y)
        qd = cell.joint_velocities(x, y[TWIST])
        np.testing.assert_allclose(mech.qd, qd, rtol=1e-12, atol=1e-12)
        expected = np.array([motors[j].current_rate(y[CURRENT][j], v[j], qd[j]) for j in range(6)])
        scale = np.abs(expected).max()
        np.testing.assert_allclose(
            plant.current_derivative(y, qd, v), expected, rtol=1e-12, atol=1e-12 * scale
        )
        dy, _ = plant.derivatives(t, y, v)
        np.testing.assert_allclose(dy[CURRENT], expected, rtol=1e-12, atol=1e-12 * scale)
        np.testing.assert_array_equal(dy[POSE], y[TWIST])
        # the fused hot path of the sampled-data loop is the same function
        fused = plant.state_derivative(t, y, v)
        np.testing.assert_allclose(fused, dy, rtol=1e-10, atol=1e-10 * np.abs(dy).max())


# ---------------------------------------------------------------------- initial state


def test_initial_state_is_at_rest_with_holding_currents(cell, x_start):
    plant = CooperativePlant(cell)  # no disturbance
    poses = [x_start, *reachable_poses(cell, 5, seed=2)]
    for x in poses:
        y0 = plant.initial_state(x)
        assert y0.shape == (12,)
        np.testing.assert_array_equal(y0[POSE], x)
        np.testing.assert_array_equal(y0[TWIST], np.zeros(3))
        np.testing.assert_allclose(
            y0[CURRENT], cell.holding_torques(x) / plant.torque_per_ampere, rtol=1e-14
        )
        v_hold = plant.resistance * y0[CURRENT]
        for t in (0.0, 1.7):
            mech = plant.mechanics(t, y0)
            np.testing.assert_array_equal(mech.qd, np.zeros(6))
            assert np.abs(mech.xdd_o).max() < 1e-9, mech.xdd_o
            F_I = plant.measure(t, y0, mech).F_I
            assert np.abs(F_I).max() < 1e-9 * max(1.0, np.abs(mech.F).max()), F_I
            # the object's weight is carried: J_o^T F = G_o
            J_o = cell.grasp_matrix(x)
            np.testing.assert_allclose(J_o.T @ mech.F, cell.G_o, atol=1e-9)
            dI = plant.current_derivative(y0, mech.qd, v_hold)
            assert np.abs(dI).max() < 1e-9, dI
            dy, _ = plant.derivatives(t, y0, v_hold)
            assert np.abs(dy).max() < 1e-9, dy


# ---------------------------------------------------------------------- power balance


@pytest.fixture(scope="module")
def power_states(cell, x_start):
    """(plant, [(t, y, v)]): 25 states of a 1 s PID run and 10 random states."""
    plant = CooperativePlant(cell, PaperDisturbance())
    traj = Lemniscate()
    run = simulate(
        plant,
        TaskSpacePID(cell, traj, k_internal=10.0),
        plant.initial_state(x_start),
        SimulationOptions(t_final=1.0),
    )
    assert run.completed
    states = []
    for i in np.linspace(0, len(run) - 1, 25).round().astype(int):
        y = np.concatenate([run.x_o[i], run.xd_o[i], run.currents[i]])
        states.append((float(run.t[i]), y, run.voltages[i].copy()))
    rng = np.random.default_rng(3)
    for x in reachable_poses(cell, 10, seed=9):
        currents = plant.holding_currents(x) + rng.normal(0.0, 2.0, 6)
        y = np.concatenate([x, rng.uniform(-0.4, 0.4, 3), currents])
        states.append((float(rng.uniform(0.0, 20.0)), y, rng.uniform(-25.0, 25.0, 6)))
    return plant, states


def test_electrical_power_balance(power_states):
    """v . I = R I^2 + L I . dI/dt + K_e qd . I, from the motor model written per joint."""
    plant, states = power_states
    cell = plant.cell
    motors = cell.motors
    worst = 0.0
    for t, y, v in states:
        current = y[CURRENT]
        qd = cell.joint_velocities(y[POSE], y[TWIST])
        dI = np.array([motors[j].current_rate(current[j], v[j], qd[j]) for j in range(6)])
        R = np.array([m.resistance for m in motors])
        L = np.array([m.inductance for m in motors])
        K_e = np.array([m.back_emf_constant / m.gear_ratio for m in motors])
        electrical_in = float(v @ current)
        resistive = float(R @ current**2)
        magnetic = float((L * current) @ dI)
        emf = float((K_e * qd) @ current)
        residual = electrical_in - resistive - magnetic - emf
        worst = max(worst, abs(residual) / abs(electrical_in))
        p = plant.power_terms(t, y, v)
        for name, mine in (
            ("electrical_in", electrical_in),
            ("resistive", resistive),
            ("magnetic_rate", magnetic),
            ("electromechanical", emf),
        ):
            assert p[name] == pytest.approx(mine, rel=1e-10, abs=1e-10 * abs(electrical_in))
        plant_residual = (
            p["electrical_in"] - p["resistive"] - p["magnetic_rate"] - p["electromechanical"]
        )
        assert abs(plant_residual) <= 1e-12 * max(abs(p["electrical_in"]), p["resistive"])
    assert worst < 1e-12


def test_mechanical_power_balance_with_energy_rate_along_the_flow(power_states):
    """tau . qd = dE/dt + qd^T B qd + tau_d . qd, dE/dt by finite differences of E(y(t)).

    ``E`` is :meth:`CooperativeCell.mechanical_energy` (arms, rotors, object: kinetic plus
    potential) at states reached by RK4 steps of +-h of the plant under the held voltage. A
    plain central difference with h = 1e-5 s leaves an O(h^2) error of up to 1.6e-5 of
    |v . I| on these states; Richardson extrapolation of h = 2e-5 and 1e-5 s removes it
    (O(h^4)) and leaves about 1e-8.
    """
    plant, states = power_states
    cell = plant.cell

    def energy(y):
        return cell.mechanical_energy(y[POSE], y[TWIST])

    def central(t, y, v, h):
        return (energy(rk4_plant(plant, t, y, v, h)) - energy(rk4_plant(plant, t, y, v, -h))) / (
            2.0 * h
        )

    h = 2e-5
    worst, details = 0.0, []
    for t, y, v in states:
        p = plant.power_terms(t, y, v)
        dE = (4.0 * central(t, y, v, h / 2.0) - central(t, y, v, h)) / 3.0
        residual = p["mechanical_in"] - dE - p["damping"] - p["disturbance"]
        relative = abs(residual) / abs(p["electrical_in"])
        worst = max(worst, relative)
        details.append((t, p["electrical_in"], residual))
        # the independent quantities behind power_terms
        mech = plant.mechanics(t, y)
        assert p["mechanical_in"] == pytest.approx(
            float((plant.torque_per_ampere * y[CURRENT]) @ mech.qd), rel=1e-12, abs=1e-12
        )
        assert p["damping"] == pytest.approx(
            float(mech.qd @ (cell.reflected_damping * mech.qd)), rel=1e-12, abs=1e-15
        )
        assert p["disturbance"] == pytest.approx(
            float(PaperDisturbance()(t) @ mech.qd), rel=1e-12, abs=1e-15
        )
    assert len(states) >= 20
    assert worst < POWER_REL_TOL, max(details, key=lambda d: abs(d[2] / d[1]))


def test_back_emf_power_equals_mechanical_power_when_kb_equals_km(power_states):
    plant, states = power_states
    motor = DCMotor()
    assert motor.back_emf_constant == motor.torque_constant  # DESIGN section 3 defaults
    np.testing.assert_array_equal(plant.back_emf, plant.torque_per_ampere)
    for t, y, v in states:
        p = plant.power_terms(t, y, v)
        scale = max(abs(p["mechanical_in"]), abs(p["electrical_in"]))
        assert p["electromechanical"] == pytest.approx(p["mechanical_in"], abs=1e-12 * scale)


# ---------------------------------------------------------------------- sensor noise

NOISE = {"joint_angle_std": 1e-3, "twist_std": 1e-2, "force_std": 0.5, "rate": 500.0}


def _noisy_readings(cell, y, seed, times):
    plant = CooperativePlant(cell, sensor_noise=SensorNoise(**NOISE, seed=seed))
    mech = plant.mechanics(0.0, y)
    readings = [plant.measure(t, y, mech) for t in times]
    return mech, {
        name: np.array([getattr(m, name) for m in readings]) for name in ("x_o", "xd_o", "q", "F_I")
    }


@pytest.fixture(scope="module")
def noise_state(cell, x_start):
    plant = CooperativePlant(cell)
    return plant.initial_state(x_start, xd_o=np.array([0.1, -0.05, 0.2]))


def test_sensor_noise_is_reproducible_with_its_seed(cell, noise_state):
    rate = NOISE["rate"]
    times = (np.arange(300) + 0.5) / rate
    _, a = _noisy_readings(cell, noise_state, 4, times)
    _, b = _noisy_readings(cell, noise_state, 4, times)
    _, c = _noisy_readings(cell, noise_state, 5, times)
    # the same noise whatever order the times are asked in (an ODE solver steps back)
    _, d = _noisy_readings(cell, noise_state, 4, times[::-1])
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])
        np.testing.assert_array_equal(a[name], d[name][::-1])
        assert not np.allclose(a[name], c[name]), name


def test_sensor_noise_is_piecewise_constant_at_its_rate(cell, noise_state):
    rate = NOISE["rate"]
    k = np.arange(200)
    _, early = _noisy_readings(cell, noise_state, 1, (k + 0.01) / rate)
    _, late = _noisy_readings(cell, noise_state, 1, (k + 0.99) / rate)
    for name in early:
        np.testing.assert_array_equal(early[name], late[name])
        # a new sample on every interval
        assert np.all(np.any(np.diff(early[name], axis=0) != 0.0, axis=1)), name


def test_sensor_noise_statistics(cell, noise_state):
    n = 3000
    times = (np.arange(n) + 0.5) / NOISE["rate"]
    mech, r = _noisy_readings(cell, noise_state, 21, times)
    true_F_I = internal_force(mech.rho, mech.F)
    for name, truth, std in (
        ("q", mech.q, NOISE["joint_angle_std"]),
        ("xd_o", noise_state[TWIST], NOISE["twist_std"]),
        ("F_I", true_F_I, NOISE["force_std"]),
    ):
        noise = r[name] - truth
        assert np.all(np.abs(noise.mean(axis=0)) < 5.0 * std / math.sqrt(n)), name
        np.testing.assert_allclose(noise.std(axis=0), std, rtol=0.1, err_msg=name)
    # the measured pose is the forward kinematics of the noisy encoders (through arm 1)
    x_err = r["x_o"] - noise_state[POSE]
    assert 1e-4 < np.abs(x_err).max() < 2e-2
    assert np.all(np.abs(x_err.mean(axis=0)) < 1e-3)


def test_no_noise_gives_exact_measurements(cell, noise_state):
    plant = CooperativePlant(cell)
    assert not plant.sensor_noise.enabled
    for t in (0.0, 0.0123, 5.0):
        mech = plant.mechanics(t, noise_state)
        meas = plant.measure(t, noise_state, mech)
        assert meas.t == t
        np.testing.assert_array_equal(meas.x_o, noise_state[POSE])
        np.testing.assert_array_equal(meas.xd_o, noise_state[TWIST])
        np.testing.assert_array_equal(meas.currents, noise_state[CURRENT])
        np.testing.assert_array_equal(meas.q, mech.q)
        np.testing.assert_array_equal(meas.qd, mech.qd)
        np.testing.assert_array_equal(meas.F_I, internal_force(mech.rho, mech.F))
        np.testing.assert_allclose(cell.object_pose(meas.q), noise_state[POSE], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"joint_angle_std": -1e-3}, "joint_angle_std"),
        ({"twist_std": -0.1}, "twist_std"),
        ({"force_std": math.nan}, "force_std"),
        ({"force_std": math.inf}, "force_std"),
        ({"rate": 0.0}, "rate"),
        ({"rate": -100.0}, "rate"),
        ({"rate": math.inf}, "rate"),
    ],
)
def test_sensor_noise_validation_names_the_field(kwargs, field):
    with pytest.raises(ParameterError, match=rf"SensorNoise\.{field}\b"):
        SensorNoise(**kwargs)


# ---------------------------------------------------------------------- saturation


def test_voltage_saturation_clips_at_the_limit(cell):
    plant = CooperativePlant(cell, voltage_limit=40.0)
    v = np.array([50.0, -50.0, 39.9, -39.9, 0.0, 40.0])
    np.testing.assert_array_equal(plant.saturate(v), [40.0, -40.0, 39.9, -39.9, 0.0, 40.0])
    unlimited = CooperativePlant(cell)
    big = np.array([1e4, -1e4, 3.0, 0.0, -2.0, 7.0])
    np.testing.assert_array_equal(unlimited.saturate(big), big)


def test_applied_voltages_are_the_saturated_commands(cell, x_start):
    limit = 6.0
    plant = CooperativePlant(cell, PaperDisturbance(), voltage_limit=limit)
    run = simulate(
        plant,
        TaskSpacePID(cell, Lemniscate(), k_internal=0.3),
        plant.initial_state(x_start),
        SimulationOptions(t_final=0.05, mode="sampled", rate=1000.0, output_rate=1000.0),
    )
    assert np.abs(run.voltage_commands).max() > limit  # the limit is active
    assert np.abs(run.voltages).max() <= limit
    np.testing.assert_array_equal(run.voltages, np.clip(run.voltage_commands, -limit, limit))


@pytest.mark.parametrize("limit", [-1.0, 0.0, math.nan, math.inf])
def test_invalid_voltage_limit_raises(cell, limit):
    with pytest.raises(ParameterError, match="voltage_limit"):
        CooperativePlant(cell, voltage_limit=limit)


def test_cell_without_motors_raises():
    with pytest.raises(ParameterError, match="motors"):
        CooperativePlant(CooperativeCell.default(motors=False))


def test_disturbance_values_are_read_only_and_a_users_array_is_copied(cell):
    """The plant keeps tau_d read-only; a user's disturbance array is copied, so it stays
    writable and later changes to it do not leak into the kept value."""
    held = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])

    def user(t: float) -> np.ndarray:
        return held  # the same array on every call

    plant = CooperativePlant(cell, user)
    tau_d = plant.disturbance_at(0.5)
    np.testing.assert_array_equal(tau_d, held)
    assert tau_d is not held and held.flags.writeable and not tau_d.flags.writeable
    held[0] = 9.0
    assert plant.disturbance_at(0.5)[0] == 0.1  # the kept value, not the caller's array
    assert plant.disturbance_at(0.6)[0] == 9.0  # a new time asks the disturbance again

    paper = CooperativePlant(cell, PaperDisturbance(2.0))
    t = 1.3
    expected = 2.0 * np.array(
        [0.4 * math.cos(2 * t), 0.1 * math.sin(t) + math.cos(2 * t), 0.2 * math.sin(t)] * 2
    )  # (84)
    value = paper.disturbance_at(t)
    np.testing.assert_allclose(value, expected, rtol=1e-15)
    assert not value.flags.writeable
    assert PaperDisturbance(2.0)(t) is not PaperDisturbance(2.0)(t)  # fresh arrays: no copy
