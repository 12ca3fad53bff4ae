"""The engine on a spatial plant (issue 27, step 5): ``qp.simulate`` through the general path.

- continuous time with the engine's BDF at the paper's internal-force gain ``K_I = 100``
  (stiff through the motors: an explicit step of 2 ms runs away): the run completes, the
  recorded fields have the spatial sizes, the closure residual stays at rounding, the
  recorded ``pose_error`` is the cell's error map of the recorded poses, and the internal
  wrench stays below 1 N where ``K_I = 0.3`` lets it reach about 100 N;
- sampled data against continuous time (RK45): the gap in the object motion falls at least
  in proportion to the period (1 and 4 kHz), as a zero-order hold's should;
- a planar controller on a spatial plant is refused before the run, with the reason;
- a non-finite controller output stops the run with ``NonFiniteStateError`` naming it;
- the planar special case: the spatial cell of the planar URDF arms, driven by the planar
  controller's law (its readings written in the plane), gives the planar engine's run (object
  pose to 1e-9, measured 1.6e-11, over 0.05 s and 57 mm of motion);
- the stalled-solver diagnosis's condition numbers are the measured Jacobians'.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

import qbss_pin as qp
from qbss_pin.control.spatial_adaptive_controller import SpatialFullStateController
from qbss_pin.control.spatial_trajectories import ConstantPlacement
from qbss_pin.errors import NonFiniteStateError, ParameterError
from qbss_pin.model.spatial_arm import pose_placement
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.spatial_plant import SpatialPlant

_REGRESSOR = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)


@pytest.fixture(scope="module")
def ur5():
    described = load_spatial_cell_description("ur5-pair-spatial")
    return described, described.build()


def _run(ur5, k_internal: float, options: qp.SimulationOptions, cls=SpatialFullStateController):
    described, cell = ur5
    plant = SpatialPlant(cell, voltage_limit=48.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        gains = qp.ControlGains(k_v=45.0, mu=80.0, k_internal=k_internal)
    controller = cls(
        cell,
        ConstantPlacement(described.nominal_pose),
        _REGRESSOR,
        gains=gains,
        adaptation_gain=0.0,
    )
    offset = pin.SE3(pin.exp3(np.array([0.0, 0.03, 0.03])), np.array([0.01, -0.01, 0.01]))
    y0 = plant.initial_state(described.nominal_pose * offset)
    return plant, controller, qp.simulate(plant, controller, y0, options)


def test_a_continuous_run_with_the_paper_internal_force_gain_completes(ur5, tmp_path):
    _, cell = ur5
    options = qp.SimulationOptions(t_final=0.05, output_rate=100.0)  # BDF [s], [Hz]
    _, controller, result = _run(ur5, 100.0, options)
    assert result.completed and len(result) == 6
    k, n = 6, cell.nq
    assert result.x_o.shape == (6, 7) and result.x_d.shape == (6, 7)
    assert result.xd_o.shape == result.xdd_o.shape == (6, k)
    assert result.q.shape == result.voltages.shape == result.currents.shape == (6, n)
    assert result.F.shape == result.F_I.shape == (6, 2 * k)
    assert result.controller_states.shape == (6, controller.n_states)
    assert result.metadata["task_dimension"] == 6 and "quaternion" in result.metadata["pose_layout"]
    assert len(result.metadata["joint_limits"]["lower"]) == n
    assert result.metadata["jacobian_evaluations"] > 0
    assert np.allclose(np.linalg.norm(result.x_o[:, 3:], axis=1), 1.0)
    assert np.max(result.closure_residual) < 1e-9  # [m | rad]
    # the recorded error is the cell's error map of the recorded poses (independent of the law)
    for row in (0, -1):
        expected = cell.pose_error(pose_placement(result.x_o[row]), pose_placement(result.x_d[row]))
        assert np.allclose(result.signals["pose_error"][row], expected, atol=1e-12)
    error = np.linalg.norm(result.signals["pose_error"][:, :3], axis=1)
    assert error[-1] < 0.8 * error[0]  # [m]
    assert np.max(np.abs(result.F_I[1:])) < 1.0  # [N, N m]: the internal-wrench loop acts
    assert result.position_error is result.signals["pose_error"]  # not a quaternion difference
    loaded = qp.SimulationResult.load(result.save(tmp_path / "spatial"))
    assert loaded.x_o.shape == (6, 7) and np.array_equal(loaded.F_I, result.F_I)
    assert np.array_equal(loaded.position_error, result.position_error)
    # and the joint angles are the ones that close the chain at the recorded poses
    assert np.allclose(
        cell.object_pose(result.q[-1]).homogeneous,
        pose_placement(result.x_o[-1]).homogeneous,
        atol=1e-9,
    )


def test_sampled_data_converges_to_the_continuous_motion_at_first_order_in_the_period(ur5):
    continuous = _run(
        ur5,
        0.3,
        qp.SimulationOptions(t_final=0.05, output_rate=100.0, method="RK45", rtol=1e-8, atol=1e-10),
    )[2]
    moved = np.max(np.abs(continuous.x_o[-1, :3] - continuous.x_o[0, :3]))
    assert moved > 3e-3  # [m]: the comparison is of a real motion
    gaps = []
    for rate in (1000.0, 4000.0):  # [Hz]
        sampled = _run(
            ur5,
            0.3,
            qp.SimulationOptions(
                t_final=0.05, mode="sampled", rate=rate, substep=2.5e-4, output_rate=100.0
            ),
        )[2]
        assert sampled.completed and np.allclose(sampled.t, continuous.t)
        assert np.max(sampled.closure_residual) < 1e-9
        gaps.append(np.max(np.abs(sampled.x_o[:, :3] - continuous.x_o[:, :3])))  # [m]
    # the zero-order hold delays the law by half a period: the gap falls at least as the
    # period (measured: 6.9e-5 m at 1 kHz, 1.1e-5 m at 4 kHz)
    assert gaps[0] / gaps[1] > 3.0, gaps
    assert gaps[1] < 0.01 * moved


def test_a_planar_controller_on_a_spatial_plant_is_refused_before_the_run(ur5):
    described, cell = ur5
    plant = SpatialPlant(cell, voltage_limit=48.0)
    scenario = qp.load_scenario("paper")
    planar = qp.build_controller("observer", scenario, qp.build_cell(scenario))
    y0 = plant.initial_state(described.nominal_pose)
    with pytest.raises(ParameterError, match=r"task dimensions \(3,\).*spatial plant"):
        qp.simulate(plant, planar, y0, qp.SimulationOptions(t_final=0.01))
    # and the other way round: a spatial controller on a planar plant
    spatial = SpatialFullStateController(
        cell, ConstantPlacement(described.nominal_pose), _REGRESSOR
    )
    planar_plant = qp.build_plant(scenario, qp.build_cell(scenario))
    with pytest.raises(ParameterError, match=r"task dimensions \(6,\).*planar plant"):
        qp.simulate(planar_plant, spatial, qp.initial_plant_state(scenario, planar_plant))
    with pytest.raises(ParameterError, match="spatial plant state of shape"):
        qp.simulate(plant, spatial, np.zeros(12))


class _FailingAt(SpatialFullStateController):
    """A spatial controller whose voltages become NaN from ``t = 0.01 s``."""

    def evaluate(self, t, z, meas):
        v, dz = super().evaluate(t, z, meas)
        return (v * np.nan if t >= 0.01 else v), dz


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_a_nonfinite_controller_output_is_reported(ur5, mode):
    options = qp.SimulationOptions(
        t_final=0.03,
        mode=mode,
        rate=1000.0 if mode == "sampled" else None,
        output_rate=200.0,
        method="RK45",
    )
    with pytest.raises(NonFiniteStateError, match="voltages") as caught:
        _run(ur5, 0.3, options, cls=_FailingAt)
    error = caught.value
    assert 0.005 <= error.time <= 0.0105 and "voltages" in error.quantity
    assert error.result is not None and not error.result.completed
    assert error.result.metadata["failure"]["kind"] == error.kind
    assert error.result.x_o.shape[1] == 7 and len(error.result) >= 1


class _PlanarLawOnTheSpatialCell(qp.Controller):
    """A planar controller's law driving the spatial cell of the same planar arms.

    It reads the spatial measurements, writes them in the planar coordinates (the pose in the
    arms' plane, ``xd = D V``, ``F_I`` and the Jacobians through ``D``) and returns the planar
    law's voltages: the same joints, motors and order.
    """

    task_dimensions = (6,)  # it reads SpatialMeasurements

    def __init__(self, planar: qp.Controller, in_plane: pin.SE3, D: np.ndarray) -> None:
        self.planar, self.in_plane, self.D = planar, in_plane, D
        self.name, self.n_states = planar.name, planar.n_states

    def _planar(self, meas):
        local = self.in_plane.inverse() * pose_placement(meas.pose)
        R = local.rotation
        x_o = np.array([local.translation[0], local.translation[1], np.arctan2(R[1, 0], R[0, 0])])
        D, D2 = self.D, np.kron(np.eye(2), self.D)
        J = np.stack([D @ J_i for J_i in meas.J])
        return qp.Measurements(meas.t, x_o, D @ meas.twist, meas.q, meas.qd, D2 @ meas.F_I,
                               meas.currents, J)  # fmt: skip

    def initial_state(self, meas):
        return self.planar.initial_state(self._planar(meas))

    def evaluate(self, t, z, meas):
        return self.planar.evaluate(t, z, self._planar(meas))


def test_the_planar_special_case_gives_the_planar_run():
    from test_spatial_model import _D, _planar_and_spatial, _spatial_pose

    planar_cell, spatial_cell, in_plane = _planar_and_spatial()
    scenario = qp.load_scenario("paper")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        gains = qp.ControlGains(k_v=45.0, mu=80.0, k_internal=1.0)
    law = qp.FullStateController(planar_cell, qp.build_trajectory(scenario),
                                 qp.build_regressor(scenario), gains=gains)  # fmt: skip
    planar_plant = qp.CooperativePlant(planar_cell, qp.PaperDisturbance(1.0), voltage_limit=48.0)
    spatial_plant = SpatialPlant(spatial_cell, qp.PaperDisturbance(1.0), voltage_limit=48.0)
    x0, xd0 = np.array([0.05, 1.60, 0.05]), np.array([0.0, 0.0, 0.0])  # [m, m, rad]
    options = qp.SimulationOptions(t_final=0.05, output_rate=200.0, method="RK45", rtol=1e-10,
                                   atol=1e-12)  # fmt: skip
    planar = qp.simulate(planar_plant, law, planar_plant.initial_state(x0, xd0), options)
    spatial_plant._q_last = planar_cell.ik(x0)  # the planar branch as the IK's warm start
    y0 = spatial_plant.initial_state(_spatial_pose(in_plane, x0), _D @ xd0)
    adapter = _PlanarLawOnTheSpatialCell(law, in_plane, _D)
    spatial = qp.simulate(spatial_plant, adapter, y0, options)
    assert planar.completed and spatial.completed and np.allclose(spatial.t, planar.t)
    moved = np.max(np.abs(planar.x_o[-1] - planar.x_o[0]))
    assert moved > 1e-3
    pose = [in_plane.inverse() * pose_placement(row) for row in spatial.x_o]
    x = np.array([[p.translation[0], p.translation[1],
                   np.arctan2(p.rotation[1, 0], p.rotation[0, 0])] for p in pose])  # fmt: skip
    assert np.max(np.abs(x - planar.x_o)) < 1e-9  # [m, m, rad] (measured 1.6e-11)
    assert np.max(np.abs(spatial.currents - planar.currents)) < 1e-6  # [A] (1.1e-7)
    assert np.max(np.abs(spatial.q - planar.q)) < 1e-9  # [rad]


def test_the_loop_condition_numbers_are_the_measured_jacobians(ur5):
    from qbss_pin.simulation.spatial_loop import _SpatialLoop

    described, cell = ur5
    plant = SpatialPlant(cell)
    controller = SpatialFullStateController(cell, ConstantPlacement(described.nominal_pose),
                                            _REGRESSOR)  # fmt: skip
    loop = _SpatialLoop(plant, controller, qp.SimulationOptions(t_final=0.01))
    y = plant.initial_state(described.nominal_pose)
    meas = plant.measure(0.0, y, plant.mechanics(0.0, y))
    expected = [np.linalg.svd(J, compute_uv=False) for J in meas.J]
    expected = [s[0] / s[-1] for s in expected]
    Y = np.concatenate([y, np.zeros(loop.nz)])
    assert np.allclose(loop.condition_numbers(Y), expected, rtol=1e-9)
    far = Y.copy()
    far[:3] += 5.0  # [m]: out of both arms' reach
    assert np.all(np.isinf(loop.condition_numbers(far)))


def test_joint_limits_are_checked_on_every_joint_of_a_spatial_cell(ur5):
    from qbss_pin.simulation.joint_limits import first_violation
    from qbss_pin.simulation.spatial_loop import spatial_joint_limit_table

    _, cell = ur5
    table = spatial_joint_limit_table(cell)
    assert len(table["joints"]) == cell.nq == 12
    assert table["joints"][7] == [2, str(cell.arms[1].joint_names[1])]
    assert table["lower"][7] == float(cell.arms[1].lower[1])
    t = np.array([0.0, 0.1, 0.2])  # [s]
    q = np.zeros((3, 12))
    assert first_violation(t, q, table) is None
    q[2, 7] = float(cell.arms[1].upper[1]) + 0.01  # [rad]
    violation = first_violation(t, q, table)
    assert violation is not None and violation["arm"] == 2 and violation["time_s"] == 0.2
    assert violation["joint"] == str(cell.arms[1].joint_names[1])
