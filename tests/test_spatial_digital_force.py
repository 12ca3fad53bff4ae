"""The sampled-data internal-force law in 6-D and the spatial sampled-data stability check.

Independent references:

- the internal-wrench coordinates against the grasp matrix (``G U = 0``, ``U E P = P``);
- the steady sensitivity of the internal wrench to the law's command, from the cell's exact
  torque-to-wrench map (``SpatialCell.torque_sensitivity``), against ``b I_6`` (the lever
  arms cancel between (17) and the wrist sensors);
- the 6-D design and the closed-form map against the planar law's design and the planar
  closed forms ``(1 + a) / ((1 - a) b)`` and ``1 / ((1 - a) b)`` (docs/digital-control.md);
- short sampled runs of the UR5 pair at 1 kHz with one sample of delay and the disturbance
  (84) on every joint: the paper's ``K_I = 100`` squeezes the box at the voltage limit and
  is warned about before the run; the digital law is not warned about and holds the internal
  force within 0.5 N and the internal moment within 0.05 N m after 60 ms; ``K_I`` at 0.8 and
  1.25 times the predicted limit decays and grows as predicted.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import qbss_pin as qp
from qbss_pin.control.internal_force import (
    DigitalInternalWrenchLaw,
    internal_wrench_coordinates,
    internal_wrench_sample_matrix,
    internal_wrench_sensitivity,
    spectral_radius,
)
from qbss_pin.control.spatial_adaptive_controller import (
    SpatialFilteredErrorController,
    SpatialFullStateController,
    SpatialObserverController,
)
from qbss_pin.control.spatial_trajectories import ConstantPlacement
from qbss_pin.errors import ParameterError
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.simulation.options import SampledDataWarning
from qbss_pin.studies.stability import (
    spatial_largest_stable_internal_gain,
    spatial_sampled_verdict,
)

_REGRESSOR = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)
_RATE = 1000.0  # [Hz]


@pytest.fixture(scope="module")
def ur5():
    described = load_spatial_cell_description("ur5-pair-spatial")
    return described, described.build()


def _controller(ur5, k_internal=100.0, law=None, cls=SpatialFilteredErrorController):
    described, cell = ur5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        gains = qp.ControlGains(k_v=45.0, mu=80.0, k_internal=k_internal)
    return cls(
        cell,
        ConstantPlacement(described.nominal_pose),
        _REGRESSOR,
        gains=gains,
        adaptation_gain=0.0,
        internal_force_law=law,
    )


def _run(ur5, controller, t_final, voltage_limit=48.0):
    """A sampled run at 1 kHz, one sample of delay, the disturbance (84) on every joint."""
    described, cell = ur5
    plant = SpatialPlant(
        cell,
        disturbance=qp.PaperDisturbance(arm_joints=cell.arm_sizes),
        voltage_limit=voltage_limit,
    )
    options = qp.SimulationOptions(
        t_final=t_final, mode="sampled", rate=_RATE, delay_samples=1, substep=1e-3,
        output_rate=_RATE,
    )  # fmt: skip
    y0 = plant.initial_state(described.nominal_pose)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = qp.simulate(plant, controller, y0, options)
    sampled = [w for w in caught if issubclass(w.category, SampledDataWarning)]
    return result, sampled


def _motor_channel(cell):
    motor = cell.motors[0]
    a = np.exp(-motor.resistance / (_RATE * motor.inductance))
    return a, motor.joint_torque_per_ampere / motor.resistance


def test_the_internal_wrench_coordinates_span_the_internal_subspace(ur5):
    described, cell = ur5
    pose = described.nominal_pose
    U = internal_wrench_coordinates(cell.grasp_points(pose))
    P = cell.internal_wrench_projector(pose)
    assert np.allclose(cell.grasp_matrix(pose) @ U, 0.0, atol=1e-12)  # internal
    assert np.allclose(U[:6], np.eye(6))  # fixed by the first grasp's wrench
    assert np.allclose(U @ P[:6], P, atol=1e-12)  # every internal wrench is U E w


@pytest.mark.parametrize("name", ["ur5-pair-spatial", "panda-pair-spatial"])
def test_the_sensitivity_of_the_internal_wrench_to_the_command_is_b(name):
    described = load_spatial_cell_description(name)
    cell = described.build()
    _, b = _motor_channel(cell)
    for pose in (described.nominal_pose, described.nominal_pose * qp_offset()):
        S = internal_wrench_sensitivity(cell, pose)
        assert np.allclose(S, b * np.eye(6), atol=1e-9 * b), np.abs(S - b * np.eye(6)).max()


def qp_offset():
    import pinocchio as pin

    return pin.SE3(pin.exp3(np.array([0.1, -0.2, 0.15])), np.array([0.03, -0.02, 0.04]))


def test_the_6d_design_is_the_planar_design_with_one_motor(ur5):
    described, cell = ur5
    planar = qp.DigitalInternalForceLaw.design(cell.motors[0], _RATE, 1)
    for pose in (None, described.nominal_pose):
        law = DigitalInternalWrenchLaw.design(cell, _RATE, 1, pose)
        for block in (law.force_gains, law.moment_gains):
            assert np.allclose(block, (planar.k_p, planar.k_i, planar.k_ii), rtol=1e-9)
    assert (law.rate, law.delay) == (_RATE, 1)


def test_the_closed_form_map_is_the_planar_channel(ur5):
    described, cell = ur5
    pose = described.nominal_pose
    a, b = _motor_channel(cell)
    for delay in (0, 1):
        law = DigitalInternalWrenchLaw.design(cell, _RATE, delay)
        M = internal_wrench_sample_matrix(cell, pose, _RATE, delay, law)
        planar = qp.DigitalInternalForceLaw.design(cell.motors[0], _RATE, delay)
        nominal = planar.nominal_spectral_radius(cell.motors[0], _RATE, delay)
        # the six internal coordinates are the planar channel; the other torques decay by a
        assert spectral_radius(M) == pytest.approx(max(nominal, a), rel=1e-6)
        # (18): f+ = (a - (1 - a) G) f without delay
        M = internal_wrench_sample_matrix(cell, pose, _RATE, 0, None, 100.0)
        assert spectral_radius(M) == pytest.approx(abs(a - (1 - a) * b * 100.0), rel=1e-9)
    controller = _controller(ur5)
    limits = [spatial_largest_stable_internal_gain(controller, _RATE, d) for d in (0, 1)]
    assert limits[0] == pytest.approx((1 + a) / ((1 - a) * b), rel=2e-3)
    assert limits[1] == pytest.approx(1 / ((1 - a) * b), rel=2e-3)


def test_the_controllers_take_the_law_with_the_planar_keyword(ur5):
    described, cell = ur5
    planar = qp.DigitalInternalForceLaw.design(cell.motors[0], _RATE, 1, voltage_limit=48.0)
    plant = SpatialPlant(cell)
    y = plant.initial_state(described.nominal_pose)
    meas0 = plant.measure(0.0, y, plant.mechanics(0.0, y))
    for cls in (SpatialFullStateController, SpatialObserverController,
                SpatialFilteredErrorController):  # fmt: skip
        paper = _controller(ur5, cls=cls)
        digital = _controller(ur5, law=planar, cls=cls)
        assert paper.internal_force_law is None
        assert isinstance(digital.internal_force_law, DigitalInternalWrenchLaw)
        assert digital.internal_force_law.voltage_limit == 48.0
        assert digital.n_states == paper.n_states + 12
        # the integrators ride at the end of the state: their rates are the law's own
        F = np.zeros(12)
        F[1], F[7] = 2.0, -2.0  # a 2 N squeeze along the grasp line (internal)
        meas = meas0._replace(F=F, F_I=cell.internal_wrench(described.nominal_pose, F))
        z = digital.initial_state(meas)
        v, dz = digital.evaluate(0.0, z, meas)
        assert v.shape == (cell.nq,) and dz.shape == (digital.n_states,)
        F_Ic, dx = digital.internal_force_law.command(
            meas.F_I, digital.F_Id, z[-12:], cell.internal_wrench_projector(described.nominal_pose),
            cell.grasp_points(described.nominal_pose),
        )  # fmt: skip
        assert np.allclose(dz[-12:], dx) and np.allclose(dx[7], -planar.k_ii * 2.0)
        assert np.allclose(digital.signals(0.0, z, meas)["F_Ic"], F_Ic)
    with pytest.raises(ParameterError, match="internal_force_law must be"):
        _controller(ur5, law="digital")
    # the study builder gives the 6-D law for a spatial cell
    scenario = qp.load_scenario("paper-sampled-1khz")
    law = qp.build_internal_force_law(scenario, cell)
    assert isinstance(law, DigitalInternalWrenchLaw) and (law.rate, law.delay) == (1000.0, 1)


def test_the_digital_law_is_refused_in_continuous_time(ur5):
    described, cell = ur5
    controller = _controller(ur5, law=DigitalInternalWrenchLaw.design(cell, _RATE, 1))
    plant = SpatialPlant(cell)
    with pytest.raises(ParameterError, match="sampled mode only"):
        qp.simulate(plant, controller, plant.initial_state(described.nominal_pose),
                    qp.SimulationOptions(t_final=0.01))  # fmt: skip


def test_the_paper_gain_squeezes_the_box_sampled_and_is_warned_about(ur5):
    controller = _controller(ur5, k_internal=100.0)
    verdict = spatial_sampled_verdict(controller, _RATE, 1)
    assert not verdict["stable"] and verdict["spectral_radius"] > 10
    result, sampled = _run(ur5, controller, 0.03)
    assert any("unstable" in str(w.message) for w in sampled)
    late = result.t >= 0.01
    assert np.max(np.abs(result.F_I[late, :3])) > 100.0  # [N] on a 3 kg box
    assert np.max(np.abs(result.voltages[late])) == pytest.approx(48.0)  # at the limit


def test_the_digital_law_holds_the_internal_wrench_and_is_not_warned_about(ur5):
    _, cell = ur5
    law = DigitalInternalWrenchLaw.design(cell, _RATE, 1, voltage_limit=48.0)
    controller = _controller(ur5, k_internal=100.0, law=law)  # K_I unused with the law
    verdict = spatial_sampled_verdict(controller, _RATE, 1)
    assert verdict["stable"] and verdict["largest_stable_force_gain_scale"] > 2.0
    result, sampled = _run(ur5, controller, 0.12)
    assert result.completed and not sampled
    after = result.t >= 0.06  # [s]: past the transient of the disturbance's step at t = 0
    error = result.F_I[after] - controller.F_Id
    assert np.max(np.abs(result.F_I[:, :3])) > 1.0  # the disturbance does load the grasp
    assert np.max(np.abs(error[:, :3])) <= 0.5  # [N], internal force (f_1)
    assert np.max(np.abs(error[:, 3:6])) <= 0.05  # [N m], internal moment (m_1)


@pytest.mark.parametrize("factor, grows", [(0.8, False), (1.25, True)])
def test_the_predicted_internal_gain_limit_agrees_with_short_runs(ur5, factor, grows):
    limit = spatial_largest_stable_internal_gain(_controller(ur5), _RATE, 1)
    controller = _controller(ur5, k_internal=factor * limit)
    assert spatial_sampled_verdict(controller, _RATE, 1)["stable"] is not grows
    result, sampled = _run(ur5, controller, 0.04, voltage_limit=None)
    assert bool(sampled) is grows  # warned before the run exactly when predicted unstable
    size = np.linalg.norm(result.F_I[:, :6], axis=1)
    ratio = size[-1] / size[result.t >= 0.01][0]
    assert (ratio > 10.0) if grows else (ratio < 1.0), ratio
