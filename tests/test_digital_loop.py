"""A realistic digital loop: computation delay, force-sensor bias, encoder counts, current limits.

Each effect is checked against an expectation that does not come from the code under test:
the delayed voltages are the undelayed run's, shifted by exactly ``d`` samples; the delay's
queue adds only zero eigenvalues to the one-sample map of an open loop; a bias shows up
exactly in ``Measurements.F_I``; quantised angles are whole counts within half a count; a
current-limited drive keeps every current within its limit. The defaults change nothing.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from qbss_pin.control.controller import Controller
from qbss_pin.errors import ParameterError, SimulationError
from qbss_pin.model.cell_description import load_cell
from qbss_pin.model.motor import DCMotor
from qbss_pin.plant.cooperative_plant import CURRENT, CooperativePlant
from qbss_pin.plant.measurements import SensorNoise
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.loop import _Loop
from qbss_pin.simulation.options import SampledDataWarning, SensorNoiseWarning, SimulationOptions
from qbss_pin.simulation.sampled import one_sample_jacobian, sampled_loop_spectral_radius
from qbss_pin.studies.builders import (
    build_cell,
    build_controller,
    build_plant,
    initial_plant_state,
    simulation_options,
)
from qbss_pin.studies.scenario import (
    ScenarioError,
    load_scenario,
    scenario_from_text,
    scenario_to_toml,
    with_values,
)

RATE = 1000.0  # [Hz]


class OpenLoop(Controller):
    """Voltages of time alone (no feedback): ``v(t) = v_0 + 0.5 sin(2 pi 7 t + k)`` [V]."""

    name = "open-loop"
    n_states = 0

    def __init__(self, v0):
        self.v0 = np.asarray(v0, dtype=float)

    def evaluate(self, t, z, meas):
        return self.v0 + 0.5 * np.sin(2.0 * math.pi * 7.0 * t + np.arange(6)), np.zeros(0)


#: ``paper-sampled-1khz`` as it was before the digital internal-force law: the paper's (18) with
#: K_I = 0.3, no delay, the observer's adaptation gain 3000.
PROPORTIONAL = {
    "gains.internal_force_law": "paper",
    "gains.k_internal": 0.3,
    "simulation.delay_samples": 0,
    "adaptation.learning_rate.observer": 1.0 / 3000.0,
}


def paper_plant(**noise):
    scenario = load_scenario("paper")
    cell = build_cell(scenario)
    plant = CooperativePlant(cell, build_plant(scenario, cell).disturbance,
                             sensor_noise=SensorNoise(**noise) if noise else None)  # fmt: skip
    return scenario, cell, plant


def sampled(t_final, delay=0):
    return SimulationOptions(t_final=t_final, mode="sampled", rate=RATE, output_rate=RATE,
                             delay_samples=delay)  # fmt: skip


# ---------------------------------------------------------------------- computation delay
@pytest.mark.parametrize("delay", [1, 3])
def test_a_delay_of_d_samples_shifts_the_applied_voltages_by_exactly_d_samples(delay):
    scenario, _, plant = paper_plant()
    y0 = initial_plant_state(scenario, plant)
    hold = plant.holding_voltages(y0)
    np.testing.assert_allclose(hold, plant.resistance * y0[CURRENT], rtol=1e-15)  # at rest
    controller = OpenLoop(hold)
    undelayed = simulate(plant, controller, y0, sampled(0.03))
    delayed = simulate(plant, controller, y0, sampled(0.03, delay))
    assert len(delayed) == len(undelayed) == 31
    # the controller computes the same voltages (they depend on time alone) ...
    np.testing.assert_array_equal(delayed.voltage_commands, undelayed.voltage_commands)
    # ... and the motors get them d samples later, the holding voltages before
    np.testing.assert_array_equal(delayed.voltages[delay:], undelayed.voltages[:-delay])
    np.testing.assert_array_equal(delayed.voltages[:delay], np.tile(hold, (delay, 1)))
    # the plant moved under the other voltages: the currents differ from the first period on
    np.testing.assert_array_equal(delayed.currents[0], undelayed.currents[0])
    assert np.all(delayed.currents[1:] != undelayed.currents[1:])
    assert delayed.metadata["options"]["delay_samples"] == delay


def test_a_delayed_sampled_run_is_bitwise_the_same_with_and_without_the_compiled_law(monkeypatch):
    # K_I = 0.1: stable with one sample of delay at 1 kHz (0.3 is not, see below)
    scenario = with_values(load_scenario("paper-sampled-1khz"), {"gains.k_internal": 0.1})
    cell = build_cell(scenario)
    plant = build_plant(scenario, cell)
    controller = build_controller("observer", scenario, cell)
    y0 = initial_plant_state(scenario, plant)
    options = dataclasses.replace(simulation_options(scenario), t_final=0.05)
    options = dataclasses.replace(options, delay_samples=1)
    assert _Loop(plant, controller, options)._law is not None
    compiled = simulate(plant, controller, y0, options)
    monkeypatch.setattr(_Loop, "_compiled_law", staticmethod(lambda plant, controller: None))
    general = simulate(plant, controller, y0, options)
    for name in ("x_o", "currents", "voltages", "voltage_commands", "F_I"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(general, name))
    np.testing.assert_array_equal(compiled.controller_states, general.controller_states)


def test_the_delay_queue_adds_only_zero_eigenvalues_to_an_open_loop_map():
    """With no feedback the queue feeds the plant but nothing feeds back: block triangular."""
    scenario, _, plant = paper_plant()
    y0 = initial_plant_state(scenario, plant)
    controller = OpenLoop(plant.holding_voltages(y0))
    Phi0 = one_sample_jacobian(plant, controller, y0, RATE)
    Phi2 = one_sample_jacobian(plant, controller, y0, RATE, delay_samples=2)
    assert Phi0.shape == (12, 12) and Phi2.shape == (24, 24)
    np.testing.assert_allclose(Phi2[:12, :12], Phi0, rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(Phi2[18:, :], 0.0)  # u_2 <- v_k: v does not depend on X
    np.testing.assert_allclose(Phi2[12:18, 18:24], np.eye(6), rtol=1e-6)  # u_1 <- u_2
    eig0 = np.sort(np.abs(np.linalg.eigvals(Phi0)))
    eig2 = np.sort(np.abs(np.linalg.eigvals(Phi2)))
    np.testing.assert_allclose(eig2[:12], 0.0, atol=1e-6)
    np.testing.assert_allclose(eig2[12:], eig0, rtol=1e-6)
    # the oldest held voltages drive the currents over the period, about as a blocked rotor's
    # I(T) = (v / R) (1 - exp(-R T / L)) (the reflected rotor inertia barely moves in 1 ms)
    blocked = -np.expm1(-plant.resistance * (1.0 / RATE) / plant.inductance) / plant.resistance
    np.testing.assert_allclose(np.diag(Phi2[CURRENT, 12:18]), blocked, rtol=0.2)


def test_one_sample_of_delay_destabilises_a_gain_the_undelayed_loop_holds():
    """K_I = 0.3 at 1 kHz: stable without delay (the tool's limit is 0.37), not with one.

    A proportional law on an algebraic loop, ``f_(k+1) = f_k - g f_(k-1)`` roughly with a gain
    per period ``g = K_I (K_m / r) / R (1 - exp(-R T / L)) = 1.4``: without delay the loop is
    stable for ``g < 2``, with one sample for ``g < 1``. The prediction is checked on runs.
    """
    scenario = with_values(
        load_scenario("paper-sampled-1khz"), {**PROPORTIONAL, "simulation.horizon": 0.3}
    )
    cell = build_cell(scenario)
    plant = build_plant(scenario, cell)
    controller = build_controller("observer", scenario, cell)
    y0 = initial_plant_state(scenario, plant)
    z0 = controller.initial_state(plant.measure(0.0, y0, plant.mechanics(0.0, y0)))
    Y0 = np.concatenate([y0, z0])
    assert sampled_loop_spectral_radius(plant, controller, Y0, RATE) < 1.0 + 1e-9  # neutral weights
    radius = sampled_loop_spectral_radius(plant, controller, Y0, RATE, delay_samples=1)
    assert radius > 1.05
    stable = simulate(plant, controller, y0, simulation_options(scenario))
    assert stable.completed  # (its internal force is poor: the 118 N peaks)
    options = dataclasses.replace(simulation_options(scenario), delay_samples=1)
    with pytest.warns(SampledDataWarning, match="with 1 sample"):
        with pytest.raises(SimulationError) as failure:
            simulate(plant, controller, y0, options)
    unstable = failure.value.result
    n = len(unstable)
    assert np.max(np.abs(unstable.F_I)) > 10.0 * np.max(np.abs(stable.F_I[:n]))


def test_a_delay_needs_sampled_mode_and_a_whole_number_of_samples():
    with pytest.raises(ParameterError, match=r"delay_samples = 1.*mode='sampled'"):
        SimulationOptions(delay_samples=1)
    with pytest.raises(ParameterError, match="integer >= 0"):
        SimulationOptions(mode="sampled", rate=1000.0, delay_samples=-1)
    with pytest.raises(ParameterError, match="integer >= 0"):
        SimulationOptions(mode="sampled", rate=1000.0, delay_samples=1.5)
    with pytest.raises(ScenarioError, match=r"simulation.delay_samples = 2 is set but"):
        with_values(load_scenario("paper"), {"simulation.delay_samples": 2})
    with pytest.raises(ScenarioError, match="must be an integer"):
        with_values(load_scenario("paper-sampled-1khz"), {"simulation.delay_samples": 0.5})
    s = with_values(load_scenario("paper-sampled-1khz"), {"simulation.delay_samples": 2})
    assert simulation_options(s).delay_samples == 2


# ---------------------------------------------------------------------- force-sensor bias
def test_a_force_bias_shows_up_exactly_in_the_internal_force_reading():
    bias = (0.5, -0.25, 0.125, 1.0, 2.0, -0.0625)  # [N, N, N m]
    scenario, _, exact = paper_plant()
    _, _, biased = paper_plant(force_bias=bias)
    _, _, uniform = paper_plant(force_bias=0.3)
    y = initial_plant_state(scenario, exact)
    y[CURRENT] += np.array([0.1, -0.2, 0.05, 0.0, 0.3, -0.1])  # a nonzero internal force
    truth = exact.measure(0.01, y, exact.mechanics(0.01, y))
    reading = biased.measure(0.01, y, biased.mechanics(0.01, y))
    assert np.max(np.abs(truth.F_I)) > 0.5  # [N]
    np.testing.assert_array_equal(reading.F_I, truth.F_I + np.array(bias))
    for name in ("x_o", "xd_o", "q", "qd", "currents", "J"):  # nothing else moves
        np.testing.assert_array_equal(getattr(reading, name), getattr(truth, name))
    np.testing.assert_array_equal(
        uniform.measure(0.01, y, uniform.mechanics(0.01, y)).F_I, truth.F_I + 0.3
    )
    # with noise: the noisy reading plus the bias (same seed, same noise)
    noisy = paper_plant(force_std=0.1, seed=3)[2]
    noisy_biased = paper_plant(force_std=0.1, seed=3, force_bias=bias)[2]
    a = noisy.measure(0.01, y, noisy.mechanics(0.01, y)).F_I
    b = noisy_biased.measure(0.01, y, noisy_biased.mechanics(0.01, y)).F_I
    np.testing.assert_array_equal(b, a + np.array(bias))


def test_a_force_bias_is_one_number_or_six():
    with pytest.raises(ParameterError, match="one finite number or six"):
        SensorNoise(force_bias=(1.0, 2.0))
    with pytest.raises(ParameterError, match="one finite number or six"):
        SensorNoise(force_bias=math.inf)
    assert SensorNoise(force_bias=[1, 2, 3, 4, 5, 6]).force_bias == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    paper = load_scenario("paper-sampled-1khz")
    six = with_values(paper, {"plant.noise.force_bias": [0.1, 0.2, 0.0, 0.0, 0.0, 0.01]})
    assert six.plant.noise.force_bias == (0.1, 0.2, 0.0, 0.0, 0.0, 0.01)
    assert build_plant(six, build_cell(six)).sensor_noise.force_bias_vector[1] == 0.2
    one = with_values(paper, {"plant.noise.force_bias": 0.2})
    assert one.plant.noise.force_bias == 0.2
    assert scenario_from_text(scenario_to_toml(six)) == dataclasses.replace(six, name=six.name)
    with pytest.raises(ScenarioError, match=r"force_bias.*list of 6 numbers"):
        with_values(paper, {"plant.noise.force_bias": [0.1, 0.2]})


# ---------------------------------------------------------------------- encoder counts
def test_quantised_encoders_read_whole_counts_within_half_a_count():
    counts = 4096  # per joint revolution
    delta = 2.0 * math.pi / counts
    scenario, cell, exact = paper_plant()
    _, _, coarse = paper_plant(encoder_counts_per_rev=counts)
    y = initial_plant_state(scenario, exact)
    truth = exact.measure(0.0, y, exact.mechanics(0.0, y))
    reading = coarse.measure(0.0, y, coarse.mechanics(0.0, y))
    n = reading.q / delta
    np.testing.assert_allclose(n, np.round(n), rtol=0, atol=1e-9)  # whole counts
    assert np.all(np.abs(reading.q - truth.q) <= 0.5 * delta + 1e-15)
    assert np.any(reading.q != truth.q)
    # the measured pose and Jacobians are the kinematics of the encoder readings
    np.testing.assert_allclose(reading.x_o, cell.object_pose(reading.q), rtol=0, atol=1e-15)
    np.testing.assert_allclose(reading.J, cell.planar_jacobians(reading.q), rtol=0, atol=1e-15)
    assert np.max(np.abs(reading.x_o - truth.x_o)) < 3.0 * delta  # arms ~3 m: a few counts
    np.testing.assert_array_equal(reading.F_I, truth.F_I)
    # with noise, the noisy angles are quantised (the count is the last step)
    both = paper_plant(joint_angle_std=1e-3, encoder_counts_per_rev=counts, seed=1)[2]
    noisy = paper_plant(joint_angle_std=1e-3, seed=1)[2]
    qn = noisy.measure(0.0, y, noisy.mechanics(0.0, y)).q
    np.testing.assert_array_equal(both.measure(0.0, y, both.mechanics(0.0, y)).q,
                                  np.round(qn / delta) * delta)  # fmt: skip


def test_encoder_counts_are_a_whole_number_and_keep_the_compiled_path_aside():
    with pytest.raises(ParameterError, match="integer >= 0"):
        SensorNoise(encoder_counts_per_rev=-4)
    with pytest.raises(ParameterError, match="integer >= 0"):
        SensorNoise(encoder_counts_per_rev=100.0)
    with pytest.raises(ScenarioError, match="must be an integer"):
        with_values(load_scenario("paper"), {"plant.noise.encoder_counts_per_rev": 1.5})
    s = with_values(load_scenario("paper"), {"plant.noise.encoder_counts_per_rev": 8192})
    plant = build_plant(s, build_cell(s))
    assert plant.sensor_noise.encoder_resolution == 2.0 * math.pi / 8192
    controller = build_controller("observer", s, plant.cell)
    assert _Loop(plant, controller, SimulationOptions())._law is None  # not the true state
    biased = paper_plant(force_bias=0.1)[2]
    assert _Loop(biased, controller, SimulationOptions())._law is None
    assert not SensorNoise(force_bias=0.1).random and SensorNoise(force_bias=0.1).enabled


# ---------------------------------------------------------------------- current limits
def limited_cell(tmp_path: Path, limit: float):
    """The default cell from a cell file with ``[motors] current_limit``."""
    from qbss_pin.model.resources import urdf_path

    text = (Path(__file__).parents[1] / "qbss_pin/model/cells/default.toml").read_text()
    text = text.replace('"arm_left.urdf"', json_path(urdf_path("arm_left")))
    text = text.replace('"arm_right.urdf"', json_path(urdf_path("arm_right")))
    path = tmp_path / "limited.toml"
    path.write_text(text + f"\n[motors]\ncurrent_limit = {limit}\n")
    return load_cell(path)


def json_path(path) -> str:
    import json

    return json.dumps(str(path))


def test_a_drive_clips_its_voltage_to_the_band_of_the_current_limit():
    motor = DCMotor(current_limit=2.0)  # R = 1.6 ohm, K_e = 26 V s/rad
    assert motor.drive_voltage(10.0, 0.0) == pytest.approx(3.2)
    assert motor.drive_voltage(-10.0, 0.1) == pytest.approx(2.6 - 3.2)
    assert motor.drive_voltage(1.0, 0.0) == 1.0
    assert DCMotor().drive_voltage(100.0, 5.0) == 100.0
    with pytest.raises(ParameterError, match="current_limit"):
        DCMotor(current_limit=0.0)
    # blocked rotor under a large step: the current rises to the limit and stops there,
    # I(t) = I_max (1 - exp(-R t / L)) (the drive applies R I_max)
    v = motor.drive_voltage(50.0, 0.0)
    t = 0.01
    assert motor.blocked_rotor_current(v, t) == pytest.approx(2.0 * -math.expm1(-1.6 * t / 4.8e-3))


# three drives start at their limit: a torque source without back-EMF damping, whose frozen
# one-sample map has a slow growing mode (e-fold 33 ms) the pre-run check reports
@pytest.mark.filterwarnings("ignore::qbss_pin.simulation.options.SampledDataWarning")
@pytest.mark.parametrize("mode", ["sampled", "continuous"])
def test_the_currents_never_pass_the_motor_current_limit(tmp_path, mode):
    limit = 2.0  # [A]; the holding currents are up to 1.42 A, the first transient needs more
    scenario = load_scenario("paper-sampled-1khz" if mode == "sampled" else "paper")
    scenario = with_values(scenario, {"simulation.horizon": 0.3})
    options = dataclasses.replace(simulation_options(scenario), output_rate=1000.0)
    free_cell = build_cell(scenario)
    free = build_plant(scenario, free_cell)
    controller = build_controller("observer", scenario, free_cell)
    y0 = initial_plant_state(scenario, free)
    cell = limited_cell(tmp_path, limit)
    limited = build_plant(scenario, cell)
    np.testing.assert_array_equal(limited.current_limits, np.full(6, limit))
    assert _Loop(limited, controller, options)._law is None
    unlimited_run = simulate(free, controller, y0, options)
    assert np.max(np.abs(unlimited_run.currents)) > 1.5 * limit  # the limit matters here
    run = simulate(limited, controller, y0, options)
    assert run.completed
    # the ODE's current stays within the limit; RK4 between samples keeps it to rounding, the
    # stiff solver to its tolerance (rtol = 1e-6)
    slack = 1e-12 if mode == "sampled" else 10.0 * options.rtol
    assert np.max(np.abs(run.currents)) <= limit * (1.0 + slack)
    assert np.max(np.abs(run.currents)) > 0.9 * limit  # and it was reached
    # the recorded voltages are the drives': within the band of the limit at each joint rate
    emf = limited.back_emf * run.qd
    band = limited.resistance * limit
    assert np.all(run.voltages <= emf + band + 1e-12)
    assert np.all(run.voltages >= emf - band - 1e-12)


def test_the_supply_limit_applies_after_the_current_limit(tmp_path):
    plant = CooperativePlant(limited_cell(tmp_path, 5.0), voltage_limit=4.0)
    qd = np.array([1.0, -1.0, 0.0, 0.5, 0.0, 0.0])  # back-EMF 26 qd [V]
    v = plant.drive_voltages(np.array([4.0, -4.0, 4.0, -4.0, 0.0, 1.0]), qd)
    # band [26 qd - 8, 26 qd + 8], then the supply +-4 V
    np.testing.assert_allclose(v, [4.0, -4.0, 4.0, 4.0, 0.0, 1.0])


# ---------------------------------------------------------------------- defaults
def test_the_new_keys_default_to_todays_loop():
    s = load_scenario("paper")
    assert s.simulation.delay_samples == 0
    s = load_scenario("paper-sampled-1khz")  # one sample of delay, the other keys default
    assert s.plant.noise.force_bias == 0.0 and s.plant.noise.encoder_counts_per_rev == 0
    plant = build_plant(s, build_cell(s))
    assert not plant.sensor_noise.enabled and plant.current_limits is None
    assert DCMotor().current_limit is None
    v = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert plant.drive_voltages(v, np.ones(6)) is v  # untouched
    y0 = initial_plant_state(s, plant)
    mech = plant.mechanics(0.0, y0)
    meas = plant.measure(0.0, y0, mech)
    assert meas.q is mech.q and meas.F_I is not mech.F  # the exact readings, unchanged
    options = dataclasses.replace(simulation_options(s), t_final=0.01)
    assert _Loop(plant, build_controller("full", s, plant.cell), options)._law is not None


def test_a_bias_in_continuous_time_is_smooth_and_warns_of_no_noise():
    scenario, _, _ = paper_plant()
    biased = paper_plant(force_bias=0.2)[2]
    controller = build_controller("observer", scenario, biased.cell)
    y0 = initial_plant_state(scenario, biased)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SensorNoiseWarning)
        run = simulate(biased, controller, y0, SimulationOptions(t_final=0.02))
    assert run.completed and run.metadata["warnings"] == []


def test_the_queue_of_the_one_sample_map_has_the_delay_s_shape():
    scenario, _, plant = paper_plant()
    y0 = initial_plant_state(scenario, plant)
    controller = OpenLoop(plant.holding_voltages(y0))
    with pytest.raises(ParameterError, match=r"expected \(2, 6\)"):
        one_sample_jacobian(plant, controller, y0, RATE, delay_samples=2, held=np.zeros((1, 6)))
    held = np.tile(plant.holding_voltages(y0), (2, 1))
    Phi = one_sample_jacobian(plant, controller, y0, RATE, delay_samples=2, held=held)
    assert Phi.shape == (24, 24)
