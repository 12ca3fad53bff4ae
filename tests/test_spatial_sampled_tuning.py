"""Tuning the spatial laws for a robot's rate (issue 27): the task input gain, the adaptation limit.

- ``spatial_task_input_gain`` (the steady response of the object's acceleration to the command
  ``u`` of (17), through the exact torque sensitivity) equals the response of the closed-chain
  forward dynamics to the voltages of (17) at settled currents, by differences, on both shipped
  cells; its rotation block is several times its translation block, which is why the shipped
  spatial scenarios give the rotation axes their own, lower gains;
- the adaptation-gain limit that bisection on short sampled runs finds (a voltage criterion:
  no command at the drives' limit over the second half) predicts a longer run's internal
  wrench, a different quantity: at half the limit the box is held, at twice the limit it is
  squeezed with tens of newtons or more;
- the shipped scenarios' learning rates are inside the limits the stability tool reports.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import qbss_pin as qp
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.studies.scenario import with_horizon
from qbss_pin.studies.stability import (
    _set_learning_rate,
    spatial_largest_stable_adaptation_gain,
    spatial_run_holds,
    spatial_task_input_gain,
)
from qbss_pin.studies.study import simulate_scenario


@pytest.mark.parametrize("name", ["ur5-pair-spatial", "panda-pair-spatial"])
def test_the_task_input_gain_is_the_forward_dynamics_response_to_the_voltages_of_17(name):
    described = load_spatial_cell_description(name)
    cell, pose = described.build(), described.nominal_pose
    plant = SpatialPlant(cell)
    q = cell.ik(pose)
    G_pinv = cell.grasp_matrix_pinv(pose)
    J1, J2 = cell.arm_jacobians(q)
    s1, s2 = cell.arm_slices

    def acceleration(u: np.ndarray) -> np.ndarray:
        load = G_pinv @ u  # (17): v = J_e^T G^+ u
        v = np.zeros(cell.nq)
        v[s1], v[s2] = J1.T @ load[:6], J2.T @ load[6:]
        tau = plant.torque_per_ampere * v / plant.resistance  # settled currents I = v / R
        return cell.forward_dynamics(pose, np.zeros(6), tau, q)[0]

    rest = acceleration(np.zeros(6))
    by_differences = np.column_stack([acceleration(e) - rest for e in np.eye(6)])
    B = spatial_task_input_gain(cell, pose, q)
    np.testing.assert_allclose(B, by_differences, rtol=1e-9, atol=1e-9 * np.abs(B).max())
    translation, rotation = np.diag(B)[:3], np.diag(B)[3:]
    assert rotation.min() > 2.0 * translation.max()


def test_the_short_run_adaptation_limit_predicts_a_longer_runs_internal_wrench():
    scenario = qp.load_scenario("ur5-pair-spatial")
    limit = spatial_largest_stable_adaptation_gain(
        scenario, "full", low=3e3, high=3e6, horizon=0.3, tol=0.5
    )
    assert 3e3 < limit < 3e6
    assert 1.0 / scenario.adaptation.learning_rate.full < limit  # the shipped rate is inside
    rms_force = {}
    for factor in (0.5, 2.0):
        run = with_horizon(_set_learning_rate(scenario, "full", factor * limit), 0.6)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = simulate_scenario(run, "full", progress=False, check=False)
        late = result.t >= 0.3
        forces = result.F_I[late][:, [0, 1, 2, 6, 7, 8]]
        rms_force[factor] = float(np.sqrt(np.mean(np.sum(forces**2, axis=1))))
    assert rms_force[0.5] < 0.5, rms_force  # held [N]
    assert rms_force[2.0] > 20.0, rms_force  # squeezed


def test_spatial_run_holds_refuses_a_planar_or_continuous_scenario():
    message = "needs a sampled spatial scenario; 'paper' is planar"
    with pytest.raises(qp.QbssPinError, match=message):
        spatial_run_holds(qp.load_scenario("paper"), "full")
