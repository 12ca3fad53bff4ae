"""The laws against the printed paper: (36) with ``K_p e_hat``, the exact sampled bound of (18),
the proof's gain conditions and an internal ``F_Id`` (docs/fidelity.md)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import qbss_pin as qp
from qbss_pin.errors import ParameterError


def _observer_at_offset_state(position_error: str):
    """An observer, its measurements and a state whose ``e_hat`` differs from ``e``."""
    scenario = qp.with_values(
        qp.load_scenario("paper"), {"gains.observer_position_error": position_error}
    )
    cell = qp.build_cell(scenario)
    controller = qp.build_controller("observer", scenario, cell)
    plant = qp.build_plant(scenario, cell)
    y0 = qp.initial_plant_state(scenario, plant)
    t = 0.37
    meas = plant.measure(t, y0, plant.mechanics(t, y0))
    z = controller.initial_state(meas).copy()
    z[:3] += [0.011, -0.023, 0.004]  # e_hat != e
    z[3:6] = [0.3, -0.1, 0.05]  # rho
    z[6:] += np.linspace(-1.0, 1.0, len(z) - 6)  # W_2
    return controller, meas, t, z


@pytest.mark.parametrize("position_error", ["estimate", "measured"])
def test_observer_control_law_36_feeds_back_the_estimate_as_printed(position_error):
    controller, meas, t, z = _observer_at_offset_state(position_error)
    g = controller.gains
    x_d, _, xdd_d = controller.trajectory.evaluate(t)
    e = meas.x_o - x_d
    e_hat, rho, W2 = z[:3], z[3:6], z[6:].reshape(-1, 3)
    x_tilde = e - e_hat  # (45)
    e_hat_dot = rho + g.L_v * x_tilde  # (37)
    R = e + x_tilde  # (69)
    Z, _ = controller.regressor.evaluate(t, e, e_hat_dot)
    W_hat = controller.adaptation_gain[:, None] * np.outer(Z, R) + W2
    sigma_hat = W_hat.T @ Z  # (15)
    position = e_hat if position_error == "estimate" else e
    expected = xdd_d - g.K_v * e_hat_dot - g.K_p * position - sigma_hat  # (36)
    other = e if position_error == "estimate" else e_hat
    u = controller.evaluate_recorded(t, z, meas)[2]["u"]
    np.testing.assert_allclose(u, expected, rtol=1e-10, atol=1e-9)
    # the two forms differ by K_p x_tilde, far above rounding here
    assert np.max(np.abs(u - (expected + g.K_p * (position - other)))) > 1.0
    assert controller.position_error == position_error


def test_observer_state_jacobian_matches_finite_differences_with_the_estimate():
    controller, meas, t, z = _observer_at_offset_state("estimate")
    dv, _ = controller.state_jacobian(t, z, meas)
    h = 1e-6
    for k in range(6):  # e_hat and rho, where K_p e_hat enters
        zp, zm = z.copy(), z.copy()
        zp[k] += h
        zm[k] -= h
        fd = (controller.evaluate(t, zp, meas)[0] - controller.evaluate(t, zm, meas)[0]) / (2 * h)
        np.testing.assert_allclose(dv[:, k], fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))


def test_observer_position_error_is_validated():
    scenario = qp.load_scenario("paper")
    with pytest.raises(qp.ScenarioError, match="observer_position_error"):
        qp.with_values(scenario, {"gains.observer_position_error": "both"})
    cell = qp.build_cell(scenario)
    with pytest.raises(ParameterError, match="position_error = 'both'"):
        qp.ObserverController(
            cell,
            qp.build_trajectory(scenario),
            qp.build_regressor(scenario),
            position_error="both",
        )


def test_exact_sampled_bound_of_law_18():
    motor = qp.DCMotor()
    rate = 1000.0
    a, limit = qp.internal_force_sample_bound(motor, rate)
    # the one-sample model: f+ = (a - (1 - a) G) f, G = K_I K_m / (r R), at the limit |.| = 1
    G = limit * motor.joint_torque_per_ampere / motor.resistance
    assert a == pytest.approx(math.exp(-motor.resistance / (rate * motor.inductance)))
    assert a - (1.0 - a) * G == pytest.approx(-1.0, abs=1e-12)
    assert limit == pytest.approx(0.3726, abs=1e-4)


def _sampled(k_internal: float) -> qp.Scenario:
    return qp.with_values(
        qp.load_scenario("paper-sampled-1khz"),
        {
            "gains.k_internal": k_internal,
            "gains.internal_force_law": "paper",
            "simulation.delay_samples": 0,
        },
    )


def test_sampled_rule_warns_at_the_edge_and_the_run_diverges():
    # K_I = 0.40 at 1 kHz: above the exact bound 0.373, below the old "about 2" rule's 0.434
    scenario = _sampled(0.40)
    controller = qp.build_controller("full", scenario, qp.build_cell(scenario))
    (message,) = controller.sampled_data_warnings(1000.0)
    assert "K_I = 0.4" in message and "0.373" in message
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = qp.simulate_scenario(scenario, "full", horizon=0.3)
    assert not result.completed
    assert result.metadata["failure"]["time_s"] < 0.3
    below = qp.build_controller("full", _sampled(0.35), qp.build_cell(scenario))
    assert below.sampled_data_warnings(1000.0) == []


def test_gain_conditions_of_the_proof_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        qp.ControlGains()  # the paper's: k_v = 15 > mu = 10, l_v = 45 > 2 K_v = 40
        qp.ControlGains(k_v=12.0)
    with pytest.warns(qp.GainConditionWarning, match=r"l_v = 45 <= 2 K_v = 50"):
        qp.ControlGains(k_v=20.0)
    with pytest.warns(qp.GainConditionWarning, match=r"k_v = 15 <= mu = 16"):
        qp.ControlGains(mu=16.0)
    assert qp.ControlGains(k_v=20.0, l_v=60.0).proof_conditions() == []


def test_desired_internal_force_must_be_internal():
    scenario = qp.load_scenario("paper")
    cell = qp.build_cell(scenario)
    squeeze = qp.with_values(scenario, {"gains.F_Id": [5.0, 0.0, 0.0, -5.0, 0.0, 0.0]})
    controller = qp.build_controller("observer", squeeze, cell)
    x_d = controller.trajectory.evaluate(0.0)[0]
    np.testing.assert_allclose(cell.grasp_matrix(x_d).T @ controller.F_Id, 0.0, atol=1e-12)
    np.testing.assert_allclose(controller.F_Id, [5.0, 0.0, 0.0, -5.0, 0.0, 0.0])
    push = qp.with_values(scenario, {"gains.F_Id": [5.0, 0.0, 0.0, 0.0, 0.0, 0.0]})
    for name in ("full", "observer", "full-filtered"):
        with pytest.raises(ParameterError, match="is not an internal force"):
            qp.build_controller(name, push, cell)
    with pytest.raises(ParameterError, match="is not an internal force"):
        qp.TaskSpacePID(cell, controller.trajectory, F_Id=[0.0, 1.0, 0.0, 0.0, 0.0, 0.0])


def test_predicted_adaptation_limit_covers_the_end_of_the_horizon():
    # |Z|^2 = 3 at t = 0 and again at t = T_f (the last basis function): both ends are tested
    from qbss_pin.studies.stability import predicted_adaptation_gain_limit

    paper = qp.load_scenario("paper")
    start = predicted_adaptation_gain_limit(paper, "observer", 1e3, 1e5, whole_run=False)
    whole = predicted_adaptation_gain_limit(paper, "observer", 1e3, 1e5)
    assert whole < 0.9 * start  # the end of the run binds for the observer on this cell
    assert 3e3 < whole  # the scenario's gain is inside the whole-run limit
    regressor = qp.build_regressor(paper)
    for t in (0.0, paper.regressor_time_scale):
        Z, _ = regressor.evaluate(t, np.zeros(3), np.zeros(3))
        assert float(Z @ Z) == pytest.approx(3.0)  # three stacked unit vectors


def test_full_filtered_is_law_19_with_another_q():
    # Q = diag(2 K_p mu I_3, 2 (K_v - mu) I_3) in (22) gives (E B)^T x = e_dot + mu e exactly
    scenario = qp.load_scenario("paper")
    cell, trajectory = qp.build_cell(scenario), qp.build_trajectory(scenario)
    g = qp.ControlGains()
    Q = np.diag([2 * g.K_p * g.mu] * 3 + [2 * (g.K_v - g.mu)] * 3)
    np.testing.assert_allclose(np.diag(Q), [4000.0] * 3 + [20.0] * 3)
    regressor = qp.build_regressor(scenario)
    full = qp.FullStateController(cell, trajectory, regressor, gains=g, Q=Q)
    twin = qp.FilteredErrorController(cell, trajectory, regressor, gains=g)
    np.testing.assert_allclose(full.EB.T, twin._weighting, atol=1e-9)


def test_the_fidelity_page_names_the_eight_points_of_the_review():
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "fidelity.md").read_text()
    for heading in (
        "## 1. (36)",
        "## 2. The stacked regressor",
        "## 3. The sampled-data bound",
        "## 4. The gain conditions",
        "## 5. Law (19) is law (68)",
        "## 6. The sign in (66)",
        "## 7. Where the velocity-free form",
        "## 8. `F_Id` must be internal",
    ):
        assert heading in page, heading
