"""The sampled-data internal-force law (docs/digital-control.md): its design on the one-sample
model, its compiled form, and what it does to the internal force at a robot's rate."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import qbss_pin as qp
from qbss_pin.control.internal_force import one_sample_internal_force_matrix
from qbss_pin.errors import ParameterError
from qbss_pin.simulation.options import CompiledLawWarning


def _iterate_channel(a, k_p, k_i, k_ii, T, delay, f0, steps):
    """The one-sample model written as its difference equations, independently of the matrix."""
    f, x1, x2 = f0, 0.0, 0.0
    in_flight = [0.0] * delay  # commands computed, not yet applied (oldest first)
    out = [f]
    for _ in range(steps):
        e = -f
        c = k_p * e + x1
        if delay:
            applied = in_flight.pop(0)
            in_flight.append(c)
        else:
            applied = c
        f = a * f + (1.0 - a) * applied
        x1, x2 = x1 + T * (k_i * e + x2), x2 + T * k_ii * e
        out.append(f)
    return np.array(out)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_one_sample_matrix_is_the_difference_equations(delay):
    a, T = 0.7, 1e-3
    k_p, k_i, k_ii = 0.4, 60.0, 5000.0
    M = one_sample_internal_force_matrix(a, k_p, k_i, k_ii, T, delay)
    x = np.zeros(3 + delay)
    x[0] = 1.0
    history = [1.0]
    for _ in range(40):
        x = M @ x
        history.append(x[0])
    np.testing.assert_allclose(history, _iterate_channel(a, k_p, k_i, k_ii, T, delay, 1.0, 40))


@pytest.mark.parametrize(("rate", "delay"), [(1000.0, 0), (1000.0, 1), (500.0, 1)])
def test_design_places_the_nominal_poles(rate, delay):
    motor = qp.DCMotor()
    law = qp.DigitalInternalForceLaw.design(motor, rate, delay)
    a, b, T = law.channel(motor, rate)
    assert a == pytest.approx(math.exp(-motor.resistance / (rate * motor.inductance)))
    M = one_sample_internal_force_matrix(a, b * law.k_p, b * law.k_i, b * law.k_ii, T, delay)
    p = (2.0 + a) / 4.0  # with one sample of delay the trace fixes the equal poles here
    np.testing.assert_allclose(np.poly(M), np.poly(np.full(3 + delay, p)), atol=1e-12)
    assert law.nominal_spectral_radius(motor, rate, delay) == pytest.approx(p, rel=2e-2)
    assert (law.rate, law.delay) == (rate, delay)


def test_design_with_two_samples_of_delay_is_stable_and_bad_inputs_are_refused():
    motor = qp.DCMotor()
    law = qp.DigitalInternalForceLaw.design(motor, 1000.0, 2)
    assert law.nominal_spectral_radius(motor, 1000.0, 2) < 0.9
    with pytest.raises(ParameterError, match="delay"):
        qp.DigitalInternalForceLaw.design(motor, 1000.0, -1)
    with pytest.raises(ParameterError, match="pole"):
        qp.DigitalInternalForceLaw.design(motor, 1000.0, 0, pole=1.5)
    with pytest.raises(ParameterError, match="k_i"):
        qp.DigitalInternalForceLaw(0.1, -1.0, 0.0)


def test_command_and_anti_windup():
    law = qp.DigitalInternalForceLaw(0.5, 10.0, 100.0, voltage_limit=24.0)
    F_I, F_Id = np.arange(6.0), np.zeros(6)
    x = np.concatenate([np.full(6, 0.25), np.full(6, -1.0)])
    F_Ic, dx = np.empty(6), np.empty(12)
    cell = qp.CooperativeCell.default()
    phi = 0.3
    law.command(F_I, F_Id, x, F_Ic, dx, phi, cell.grasp_offsets)
    e = cell.internal_force_projector([0.0, 1.6, phi]) @ (F_Id - F_I)  # the internal part
    np.testing.assert_allclose(F_Ic, 0.5 * e + 0.25, atol=1e-12)
    np.testing.assert_allclose(dx[:6], 10.0 * e - 1.0, atol=1e-12)
    np.testing.assert_allclose(dx[6:], 100.0 * e, atol=1e-12)
    # an external measured component (noise, bias) does not reach the integrators
    J_o = cell.grasp_matrix([0.0, 1.6, phi])
    push = J_o @ np.linalg.solve(J_o.T @ J_o, [1.0, -2.0, 0.5])  # pinv(J_o^T) w: external
    law.command(F_I + push, F_Id, x, F_Ic, dx, phi, cell.grasp_offsets)
    np.testing.assert_allclose(dx[6:], 100.0 * e, atol=1e-12)
    law.hold_if_saturated(np.array([0, 0, 23.9, 0, 0, 0.0]), dx)
    assert np.any(dx != 0)
    law.hold_if_saturated(np.array([0, 0, -24.0, 0, 0, 0.0]), dx)
    np.testing.assert_array_equal(dx, 0.0)


def test_scenario_keys_are_checked():
    paper = qp.load_scenario("paper")
    with pytest.raises(qp.ScenarioError, match=r"needs simulation\.mode = 'sampled'"):
        qp.with_values(paper, {"gains.internal_force_law": "digital"})
    sampled = qp.load_scenario("paper-sampled-1khz")
    with pytest.raises(qp.ScenarioError, match="all three"):
        qp.with_values(sampled, {"gains.internal_force_kp": 0.1})


def _digital(horizon: float) -> qp.Scenario:
    return qp.with_values(
        qp.load_scenario("paper-sampled-1khz"),
        {"gains.internal_force_law": "digital", "simulation.horizon": horizon},
    )


@pytest.mark.parametrize("name", ["full", "observer", "full-filtered"])
def test_compiled_digital_law_equals_the_general_path_bitwise(name):
    scenario = _digital(0.3)
    cell = qp.build_cell(scenario)
    fast = qp.build_controller(name, scenario, cell)
    slow = qp.build_controller(name, scenario, cell)
    assert fast._loop_law() is not None
    slow._loop_law = lambda: None  # the general path, through evaluate()
    with warnings.catch_warnings():
        warnings.simplefilter("error", CompiledLawWarning)
        a = qp.simulate_scenario(scenario, fast)
        b = qp.simulate_scenario(scenario, slow)
    np.testing.assert_array_equal(a.F_I, b.F_I)
    np.testing.assert_array_equal(a.controller_states, b.controller_states)
    np.testing.assert_array_equal(a.voltages, b.voltages)


def test_digital_law_holds_the_object_where_18_cannot():
    """At 1 kHz the paper's (18) is stable only for K_I < 0.373, with newtons of error."""
    digital = qp.simulate_scenario(_digital(3.0), "full-filtered")
    paper = qp.simulate_scenario(
        qp.with_values(_digital(3.0), {"gains.internal_force_law": "paper"}), "full-filtered"
    )
    d, p = qp.run_metrics(digital), qp.run_metrics(paper)
    assert digital.completed and paper.completed
    assert d["rms_internal_force_error_after_1s_N"] < 0.05, d
    assert p["rms_internal_force_error_after_1s_N"] > 2.0, p
    assert d["rms_position_error_last_half_m"] < 1.25 * p["rms_position_error_last_half_m"]


@pytest.mark.parametrize("rate", [1000.0, 500.0])
def test_predicted_gain_limit_agrees_with_short_runs(rate):
    """Acceptance (issue 26): the one-sample map's largest stable factor on the digital law's
    gains agrees within 20 % with bisection on short sampled runs, with one sample of delay."""
    from qbss_pin.studies.stability import (
        largest_stable_force_gain_scale,
        simulated_force_gain_scale_limit,
    )

    scenario = qp.load_scenario("paper-sampled-1khz")  # designed for each rate and the delay
    predicted = largest_stable_force_gain_scale(scenario, "full-filtered", rate, tol=0.02)
    simulated = simulated_force_gain_scale_limit(scenario, "full-filtered", rate, tol=0.05)
    assert 1.5 < predicted < 10.0  # the design has a gain margin
    assert abs(simulated / predicted - 1.0) <= 0.2, (predicted, simulated)


def test_stability_report_analyses_the_digital_law(tmp_path):
    from qbss_pin.studies.stability import digital_law_report, lowest_stable_rate

    scenario = qp.load_scenario("paper-sampled-1khz")
    report = digital_law_report(scenario, "full-filtered", 1000.0, 1)
    assert report["stable"] and report["designed_here"]
    assert report["nominal_spectral_radius"] == pytest.approx(0.68, abs=0.01)
    assert report["predicted_gain_scale_limit"] > 1.5
    low = report["lowest_stable_rate_hz"]
    assert 200.0 < low < 1000.0  # the 1 kHz design keeps working down to about half its rate
    # the 1 kHz gains, fixed, run at other rates: bounded above the predicted lowest rate,
    # divergent below it
    from qbss_pin.studies.stability import _sampled_scenario, _short_run

    fixed = _sampled_scenario(scenario, force_gain_scale=1.0)
    assert lowest_stable_rate(fixed, "full-filtered", tol=0.02) == pytest.approx(low, rel=0.03)
    for factor, decays in ((1.1, True), (0.9, False)):
        at = qp.with_values(fixed, {"simulation.rate": factor * low, "simulation.horizon": 0.5})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ok, _, result = _short_run(at, "full-filtered", 0.5)
        F = np.max(np.abs(result.F_I), axis=1)
        early = float(np.max(F[(result.t >= 0.1) & (result.t < 0.2)]))
        late = float(np.max(F[result.t >= result.t[-1] - 0.1]))
        assert (ok and late < 0.5 * early) == decays, (factor, ok, early, late)


def test_the_compiled_projector_is_the_cells():
    from qbss_pin.control.kernels import internal_force_projector_into

    cell = qp.CooperativeCell.default()
    P = np.empty((6, 6))
    rng = np.random.default_rng(3)
    for phi in rng.uniform(-math.pi, math.pi, 8):
        internal_force_projector_into(float(phi), np.ravel(cell.grasp_offsets), P)
        np.testing.assert_allclose(P, cell.internal_force_projector([0.0, 1.6, phi]), atol=1e-14)
    # grasp points off the object's axis: against J_o written out
    offsets = np.array([-0.3, 0.05, 0.2, -0.02])
    phi = 0.7
    internal_force_projector_into(phi, offsets, P)
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    J = np.vstack(
        [
            [[1.0, 0.0, -rho[1]], [0.0, 1.0, rho[0]], [0.0, 0.0, 1.0]]
            for rho in (R @ offsets[:2], R @ offsets[2:])
        ]
    )
    np.testing.assert_allclose(P, np.eye(6) - J @ np.linalg.solve(J.T @ J, J.T), atol=1e-14)
    np.testing.assert_allclose(P @ P, P, atol=1e-14)
