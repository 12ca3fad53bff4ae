"""The spatial sampled loop's fused RK4 step and the sample's compiled parts (issue 27, "Speed").

Each replaces Python between kernels with the same operations in one compiled call, so each
is held to the path it replaces bit for bit (``np.array_equal``), except the measured
Jacobians, which come from the kernels' own forward kinematics instead of Pinocchio's and
are held to Pinocchio's to 1e-12:

- :meth:`SpatialPlant.rk4_step` (three stages and ``rk4_combine``) against three
  :meth:`SpatialPlant.rk4_stage` calls and ``rk4_combine`` at random states of both shipped
  cells, with a scalar and a per-joint disturbance scale; where it does not apply it gives
  ``None`` and leaves the warm start as it was;
- the mechanics with the compiled (84) (:func:`spatial_mechanics_at`) against the mechanics
  through ``disturbance_at`` (a disturbance the plant only calls);
- :meth:`PaperDisturbance.write_into` (compiled for spatial arms) against its Python pattern;
- the compiled law's time regressor against :meth:`Regressor.evaluate`;
- a 0.1 s run of each law against the run through the stages one by one, and the measured
  Jacobians against Pinocchio's.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_spatial_fast_path import SHIPPED, _random_state

import qbss_pin as qp
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.disturbance import NoDisturbance, PaperDisturbance
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.simulation.kernels.stepping import axpy, rk4_combine
from qbss_pin.studies.study import simulate_scenario


@pytest.fixture(scope="module", params=SHIPPED)
def described(request):
    """The shipped cell's description and its built cell."""
    described = load_spatial_cell_description(request.param)
    return described, described.build()


def _plants(cell, scale, count: int = 2) -> list[SpatialPlant]:
    disturbance = PaperDisturbance(scale, arm_joints=cell.arm_sizes)
    return [SpatialPlant(cell, disturbance, voltage_limit=48.0) for _ in range(count)]


@pytest.mark.parametrize("per_joint", [False, True])
def test_the_fused_step_is_three_stages_and_rk4_combine(described, per_joint):
    described, cell = described
    rng = np.random.default_rng(21 + per_joint)
    scale = tuple(rng.uniform(0.2, 2.0, cell.nq)) if per_joint else 1.3
    fused, staged = _plants(cell, scale)
    for _ in range(15):
        y = _random_state(fused, described.nominal_pose, rng)
        t, h = float(rng.uniform(0.0, 20.0)), float(rng.choice([5e-4, 1e-3, 2e-3]))
        v = rng.uniform(-48.0, 48.0, cell.nq)  # [V], within the limit
        k1 = fused.state_derivative(t, y, v)
        staged._q_last = fused._q_last.copy()  # the same warm start
        y_next = fused.rk4_step(t, y, k1, v, h)
        assert y_next is not None
        y2 = axpy(0.5 * h, k1, y)
        k2, y3 = staged.rk4_stage(t + 0.5 * h, y2, v, 0.5 * h, y)
        k3, y4 = staged.rk4_stage(t + 0.5 * h, y3, v, h, y)
        k4, _ = staged.rk4_stage(t + h, y4, v, h, y)
        assert np.array_equal(y_next, rk4_combine(y, h, k1, k2, k3, k4))
        assert np.array_equal(fused._q_last, staged._q_last)  # the last stage's solution
        assert fused._fast_mech is None  # no stale mechanics for the next evaluation


def test_where_the_fused_step_does_not_apply_it_declines(described):
    described, cell = described
    rng = np.random.default_rng(4)
    (plant,) = _plants(cell, 1.0, count=1)
    y = _random_state(plant, described.nominal_pose, rng)
    v = rng.uniform(-10.0, 10.0, cell.nq)
    k1 = plant.state_derivative(0.2, y, v)
    assert plant.rk4_step(0.2, y, k1, v.astype(np.float32), 1e-3) is None  # not float64
    assert plant.rk4_step(0.2, y, k1[:-1], v, 1e-3) is None  # not the plant's state
    far = np.concatenate([a.home for a in cell.arms]) + 0.6
    plant._q_last = far.copy()  # a warm start the kernels leave to Python
    assert plant.rk4_step(0.2, y, k1, v, 1e-3) is None
    assert np.array_equal(plant._q_last, far)  # the stages one by one start from it again
    quiet = SpatialPlant(cell, NoDisturbance(cell.nq), voltage_limit=48.0)
    assert quiet.rk4_step(0.2, y, k1, v, 1e-3) is None  # not the compiled (84): by stage

    class Traced(SpatialPlant):  # a subclass's own derivatives: never bypassed
        def derivatives(self, t, y, v):
            return super().derivatives(t, y, v)

    traced = Traced(cell, PaperDisturbance(1.0, arm_joints=cell.arm_sizes), voltage_limit=48.0)
    assert traced.rk4_step(0.2, y, k1, v, 1e-3) is None


def test_the_compiled_disturbance_gives_the_mechanics_of_disturbance_at(described):
    described, cell = described
    rng = np.random.default_rng(9)
    scale = tuple(rng.uniform(0.2, 2.0, cell.nq))
    paper = PaperDisturbance(scale, arm_joints=cell.arm_sizes)
    compiled = SpatialPlant(cell, paper, voltage_limit=48.0)
    asked = SpatialPlant(cell, lambda t: paper(t), voltage_limit=48.0)  # called, not compiled
    for _ in range(10):
        y = _random_state(compiled, described.nominal_pose, rng)
        t = float(rng.uniform(0.0, 20.0))
        asked._q_last = None if compiled._q_last is None else compiled._q_last.copy()
        mine, reference = compiled.mechanics(t, y), asked.mechanics(t, y)
        assert mine is compiled._fast_mech and reference is asked._fast_mech  # both compiled
        for name in ("q", "qd", "twist_dot", "qdd", "F", "F_I", "tau", "tau_d"):
            assert np.array_equal(getattr(mine, name), getattr(reference, name)), name
        assert not mine.tau_d.flags.writeable  # read-only, as disturbance_at's


@pytest.mark.parametrize("arm_joints", [(6, 6), (6, 7), (3, 4), (1, 2)])
def test_the_compiled_disturbance_pattern_is_the_python_pattern(arm_joints):
    rng = np.random.default_rng(sum(arm_joints))
    n = sum(arm_joints)
    for scale in (1.0, -0.4, tuple(rng.uniform(-2.0, 2.0, n))):
        disturbance = PaperDisturbance(scale, arm_joints=arm_joints)
        reference = np.empty(n)
        for t in rng.uniform(-50.0, 50.0, 200):
            disturbance._pattern_into(float(t), reference)
            assert np.array_equal(disturbance(float(t)), reference)
        other, python = np.empty(n, dtype=np.float32), np.empty(n, dtype=np.float32)
        disturbance.write_into(0.7, other)  # not the compiled pattern's array: Python's
        disturbance._pattern_into(0.7, python)
        assert np.array_equal(other, python)


@pytest.mark.parametrize("basis_input", ["time", "phase"])
def test_the_compiled_laws_regressor_is_regressor_evaluate(described, basis_input):
    described, cell = described
    rng = np.random.default_rng(2)
    regressor = qp.Regressor(qp.QBSSBasis(N=8), basis_input=basis_input, time_scale=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        law = qp.SpatialObserverController(
            cell, qp.SpatialLemniscate(center=tuple(described.nominal_pose.translation)),
            regressor,
        )  # fmt: skip
    write = law._time_regressor_writer(regressor)
    assert write is not None
    Z, Z_dot = np.empty(regressor.size), np.empty(regressor.size)
    for t in np.concatenate([rng.uniform(0.0, 20.0, 50), [0.0, 20.0]]):
        write(float(t), Z, Z_dot)
        reference = regressor.evaluate(float(t), np.zeros(3), np.zeros(3))
        assert np.array_equal(Z, reference[0]) and np.array_equal(Z_dot, reference[1])
    regressor.basis_input = "error"  # changed after the first evaluation: evaluate again
    assert law._time_regressor_writer(regressor) is None


def _run(law: str, fused: bool, monkeypatch) -> qp.SimulationResult:
    with monkeypatch.context() as patch:
        if not fused:  # the stages one by one, as before the fused step
            patch.setattr(SpatialPlant, "rk4_step", lambda self, t, y, k1, v, h: None)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = simulate_scenario("ur5-pair-spatial", law, horizon=0.1, progress=False)
    assert result.completed
    return result


@pytest.mark.parametrize("law", ["full", "observer", "full-filtered"])
def test_a_run_with_the_fused_step_is_the_run_stage_by_stage(law, monkeypatch):
    fused, staged = _run(law, True, monkeypatch), _run(law, False, monkeypatch)
    assert len(fused.t) > 10
    for name in ("x_o", "q", "currents", "voltages", "F_I", "controller_states"):
        assert np.array_equal(getattr(fused, name), getattr(staged, name)), name


def test_the_measured_jacobians_are_pinocchios(described):
    described, cell = described
    rng = np.random.default_rng(17)
    (plant,) = _plants(cell, 1.0, count=1)
    for _ in range(20):
        y = _random_state(plant, described.nominal_pose, rng)
        mech = plant.mechanics(0.0, y)
        assert mech is plant._fast_mech  # the kernels' Jacobians
        measured = plant.measure(0.0, y, mech).J
        for J, reference in zip(measured, cell.arm_jacobians(mech.q), strict=True):
            assert J.flags.c_contiguous and J.shape == reference.shape
            assert np.abs(J - reference).max() <= 1e-12
